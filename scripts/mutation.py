"""Mutation testing of the core modules with mutmut, module by module, and the score.

    python scripts/mutation.py                      # every core module (tens of minutes)
    python scripts/mutation.py metrics experiments  # some of them
    python scripts/mutation.py --report             # only print the score of the last run
    python scripts/mutation.py --report --docs docs/results/mutation.md   # and write the docs page

mutmut's configuration (which files, which tests) is ``[tool.mutmut]`` in pyproject.toml; the
mutants and their results live in ``mutants/`` (git-ignored; ``mutants-slaved/`` for slaved.py, see
SEPARATE). One
``mutmut run`` covers all the modules asked for, under ``nice`` (the tests are CPU-bound). The score
per module is killed / (mutants - listed equivalents); "unrun" counts mutants the last run did not
check (a module not asked for, or results reset by a test change); the equivalent mutants are in
``scripts/mutation_equivalent.toml`` with the reason each cannot change behaviour.
Not run in CI: it takes minutes per module.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# short name -> the module mutmut names its mutants by
MODULES = {
    "metrics": "smajoint_mj.core.metrics",
    "power": "smajoint_mj.core.power",
    "experiments": "smajoint_mj.experiments.paper",
    "registry": "smajoint_mj.experiments.spec",
    "pi": "controllers.pi",
    "cascade": "controllers.cascade",
    "thermal": "controllers.thermal",
    "open_loop": "controllers.open_loop",
    "controller_registry": "controllers.registry",
    "sensor": "smajoint_mj.core.sensor",
    "params": "smajoint_mj.core.params",
    "plant": "smajoint_mj.core.plant",
    "protocol": "hardware.protocol",
    "sma": "smajoint_mj.core.sma",
    "joint": "smajoint_mj.sim.joint",
}
# Modules scored in a project of their own (a directory of links to this tree, with its own
# [tool.mutmut]). slaved.py's kernel ``_run`` is compiled once a run is long enough
# (core/kernels.py), and numba cannot compile the trampoline mutmut puts in its place: with the
# kernels kept in Python (SMAJOINT_KERNELS=python, NUMBA_DISABLE_JIT=1), the kernel's Python path can be
# mutated and its tests run as plain Python. Only short runs go in its selection (the
# comparisons with the full model take minutes without numba); the numba cache test needs numba.
SEPARATE = {
    "slaved": {
        "env": {"NUMBA_DISABLE_JIT": "1", "SMAJOINT_KERNELS": "python"},
        "tests": [
            "tests/test_slaved_steps.py",
            "tests/test_slaved.py::test_tables_follow_mujoco_geometry",
            "tests/test_slaved.py::test_pulley_poses_and_telemetry_keys_follow_the_hinge",
            "tests/test_slaved.py::test_a_slack_wire_pushes_nothing",
            "tests/test_slaved.py::test_slack_wire_on_heating_side_does_not_pull_back",
            "tests/test_slaved.py::test_time_step_above_the_stable_limit_is_refused",
            "tests/test_slaved.py::test_the_cli_stops_with_one_line_naming_the_limit",
            "tests/test_slaved.py::test_the_limit_is_where_the_integrator_diverges",
        ],
    },
}
MODULES["slaved"] = "smajoint_mj.sim.slaved"
# mutmut: a failing test, pytest's internal error, the type checker, and a test process that
# crashed (-11, SIGSEGV: e.g. mj_name2id given None); a crash fails the suite as surely as a red test
KILLED = {1, 3, 37, -11}
TIMEOUT = {36, -24, 24, 152, 255}  # a mutant that hangs the tests is caught too


def project_dir(short: str) -> Path:
    """Where mutmut runs for module ``short``: this tree, or a project of its own (SEPARATE)."""
    return ROOT / f"mutants-{short}" if short in SEPARATE else ROOT


def make_separate_project(short: str) -> Path:
    """A directory of links to this tree with a pyproject.toml that mutates only ``short``."""
    spec, proj = SEPARATE[short], project_dir(short)
    proj.mkdir(exist_ok=True)
    for name in ("smajoint_mj", "controllers", "hardware", "models", "tests"):
        link = proj / name
        if not link.exists():
            link.symlink_to(ROOT / name)
    main = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]
    cfg = dict(main["mutmut"], only_mutate=[MODULES[short].replace(".", "/") + ".py"],
               pytest_add_cli_args_test_selection=spec["tests"])
    lines = ["[tool.mutmut]"] + [f"{k} = {json.dumps(v)}" for k, v in cfg.items()]
    lines += ["", "[tool.pytest.ini_options]"] + [f"{k} = {json.dumps(v)}" for k, v in
                                                 main["pytest"]["ini_options"].items() if k != "testpaths"]
    text = "\n".join(lines) + "\n"
    path = proj / "pyproject.toml"
    if not path.exists() or path.read_text() != text:  # unchanged: mutmut keeps its results
        path.write_text(text)
    return proj


def results(module: str) -> dict[str, int | None]:
    short = next(k for k, v in MODULES.items() if v == module)
    meta = project_dir(short) / "mutants" / (module.replace(".", "/") + ".py.meta")
    if not meta.exists():
        return {}
    return json.loads(meta.read_text())["exit_code_by_key"]


def equivalents() -> dict[str, str]:
    path = ROOT / "scripts" / "mutation_equivalent.toml"
    return tomllib.loads(path.read_text()).get("equivalent", {}) if path.exists() else {}


def report(modules: list[str], docs: Path | None = None, command: str = "") -> int:
    eq = equivalents()
    lines: list[str] = []
    say = lines.append  # every line goes to stdout and, with --docs, to the page
    say(f"{'module':26s} {'mutants':>7s} {'killed':>6s} {'equiv':>5s} {'survived':>8s} {'unrun':>5s} {'score':>6s}")
    total = [0, 0, 0, 0]
    surviving = []
    for short in modules:
        codes = results(MODULES[short])
        if not codes:
            say(f"{MODULES[short]:26s} {'(not run)':>7s}")
            continue
        killed = sum(1 for c in codes.values() if c in KILLED or c in TIMEOUT)
        n_eq = sum(1 for k, c in codes.items() if k in eq and c is not None and c not in KILLED | TIMEOUT)
        unrun = sum(1 for c in codes.values() if c is None)  # not (re)checked in the last run
        alive = [k for k, c in codes.items() if c is not None and c not in KILLED | TIMEOUT and k not in eq]
        surviving += alive
        denom = len(codes) - n_eq
        score = 100.0 * killed / denom if denom else 100.0
        say(f"{MODULES[short]:26s} {len(codes):7d} {killed:6d} {n_eq:5d} {len(alive):8d} {unrun:5d} {score:5.1f}%")
        total = [total[0] + len(codes), total[1] + killed, total[2] + n_eq, total[3] + unrun]
    if total[0]:
        denom = total[0] - total[2]
        say(f"{'all':26s} {total[0]:7d} {total[1]:6d} {total[2]:5d} {len(surviving):8d} {total[3]:5d} "
              f"{100.0 * total[1] / denom:5.1f}%")
    for name in surviving:
        say(f"  survived (neither killed nor listed as equivalent): {name}")
    stale = [k for short in modules for k, c in results(MODULES[short]).items() if k in eq and c in KILLED]
    for name in stale:
        say(f"  listed as equivalent but killed (renumbered? update the list): {name}")
    print("\n".join(lines))
    if docs is not None:
        sys.path.insert(0, str(ROOT))
        from smajoint_mj.io.results_page import code, write_page

        write_page(docs, "Mutation scores", command,
                   "Score = killed / (mutants - listed equivalents), per module, of the last `mutmut` run "
                   "(`[tool.mutmut]` in pyproject.toml names the modules and the tests that score them; the "
                   "equivalent mutants and why each cannot change behaviour are in "
                   "`scripts/mutation_equivalent.toml`). How to run it: [contributing](../contributing.md).",
                   code("\n".join(lines)))
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("modules", nargs="*", metavar="MODULE",
                    help=f"short names: {', '.join(MODULES)} (default: all)")
    ap.add_argument("--report", action="store_true", help="print the last run's score, run nothing")
    ap.add_argument("--jobs", type=int, default=2, help="mutmut worker processes (default 2)")
    ap.add_argument("--nice", type=int, default=15, help="niceness of the run (default 15)")
    ap.add_argument("--docs", type=Path, metavar="PAGE.md",
                    help="also write the scores as a docs results page (docs/results/mutation.md)")
    args = ap.parse_args(argv)
    modules = args.modules or list(MODULES)
    unknown = [m for m in modules if m not in MODULES]
    if unknown:
        print(f"unknown module '{unknown[0]}' (known: {', '.join(MODULES)})", file=sys.stderr)
        return 2
    if not args.report:
        # One mutmut run for all the modules asked for (of this tree; one more per SEPARATE
        # module): mutmut re-collects its test statistics whenever the tests changed, and that
        # resets earlier results, so modules run apart after a test edit would not add up.
        here = [m for m in modules if m not in SEPARATE]
        runs = ([(ROOT, here, {})] if here else []) + [
            (make_separate_project(m), [m], SEPARATE[m]["env"]) for m in modules if m in SEPARATE]
        for cwd, group, extra_env in runs:
            env = {**os.environ, "PYTHONPATH": str(cwd), **extra_env}
            patterns = [f"{MODULES[short]}.*" for short in group]
            cmd = ["nice", "-n", str(args.nice), sys.executable, "-m", "mutmut", "run",
                   "--max-children", str(args.jobs), *patterns]
            (cwd / "mutants").mkdir(exist_ok=True)
            log = cwd / "mutants" / "run.log"  # mutmut's own progress output
            print(f"mutmut on {', '.join(group)} (progress in {log})", flush=True)
            with open(log, "w") as out:
                proc = subprocess.run(cmd, check=False, cwd=cwd, env=env, stdout=out, stderr=subprocess.STDOUT)
            if proc.returncode != 0:
                print(f"mutmut failed (exit {proc.returncode}); see {log}", file=sys.stderr)
                return 1
    command = "python scripts/mutation.py " + " ".join([*(args.modules or []), "--report" if args.report else "",
                                                        f"--docs {args.docs}"]).strip()
    return report(modules, args.docs, " ".join(command.split()))


if __name__ == "__main__":
    sys.exit(main())
