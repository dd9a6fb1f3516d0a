"""Mutation testing of the core modules with mutmut (issue 14), module by module, and the score.

    python scripts/mutation.py                      # every core module (tens of minutes)
    python scripts/mutation.py metrics experiments  # some of them
    python scripts/mutation.py --report             # only print the score of the last run

mutmut's configuration (which files, which tests) is ``[tool.mutmut]`` in pyproject.toml; the
mutants and their results live in ``mutants/`` (git-ignored). One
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
    "metrics": "smajoint_mj.metrics",
    "control_metrics": "smajoint_mj.control_metrics",
    "experiments": "smajoint_mj.experiments",
    "registry": "smajoint_mj.registry",
    "pi": "controllers.pi",
    "cascade": "controllers.cascade",
    "thermal": "controllers.thermal",
    "open_loop": "controllers.open_loop",
    "controller_registry": "controllers.registry",
    "sensor": "smajoint_mj.sensor",
    "params": "smajoint_mj.params",
    "plant": "smajoint_mj.plant",
    "protocol": "hardware.protocol",
    "sma": "smajoint_mj.sma",
    "joint": "smajoint_mj.joint",
}
KILLED = {1, 3, 37}  # mutmut: a failing test, pytest's internal error, the type checker
TIMEOUT = {36, -24, 24, 152, 255}  # a mutant that hangs the tests is caught too


def results(module: str) -> dict[str, int | None]:
    meta = ROOT / "mutants" / (module.replace(".", "/") + ".py.meta")
    if not meta.exists():
        return {}
    return json.loads(meta.read_text())["exit_code_by_key"]


def equivalents() -> dict[str, str]:
    path = ROOT / "scripts" / "mutation_equivalent.toml"
    return tomllib.loads(path.read_text()).get("equivalent", {}) if path.exists() else {}


def report(modules: list[str]) -> int:
    eq = equivalents()
    print(f"{'module':26s} {'mutants':>7s} {'killed':>6s} {'equiv':>5s} {'survived':>8s} {'unrun':>5s} {'score':>6s}")
    total = [0, 0, 0, 0]
    surviving = []
    for short in modules:
        codes = results(MODULES[short])
        if not codes:
            print(f"{MODULES[short]:26s} {'(not run)':>7s}")
            continue
        killed = sum(1 for c in codes.values() if c in KILLED or c in TIMEOUT)
        n_eq = sum(1 for k, c in codes.items() if k in eq and c is not None and c not in KILLED | TIMEOUT)
        unrun = sum(1 for c in codes.values() if c is None)  # not (re)checked in the last run
        alive = [k for k, c in codes.items() if c is not None and c not in KILLED | TIMEOUT and k not in eq]
        surviving += alive
        denom = len(codes) - n_eq
        score = 100.0 * killed / denom if denom else 100.0
        print(f"{MODULES[short]:26s} {len(codes):7d} {killed:6d} {n_eq:5d} {len(alive):8d} {unrun:5d} {score:5.1f}%")
        total = [total[0] + len(codes), total[1] + killed, total[2] + n_eq, total[3] + unrun]
    if total[0]:
        denom = total[0] - total[2]
        print(f"{'all':26s} {total[0]:7d} {total[1]:6d} {total[2]:5d} {len(surviving):8d} {total[3]:5d} "
              f"{100.0 * total[1] / denom:5.1f}%")
    for name in surviving:
        print(f"  survived (neither killed nor listed as equivalent): {name}")
    stale = [k for short in modules for k, c in results(MODULES[short]).items() if k in eq and c in KILLED]
    for name in stale:
        print(f"  listed as equivalent but killed (renumbered? update the list): {name}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("modules", nargs="*", metavar="MODULE",
                    help=f"short names: {', '.join(MODULES)} (default: all)")
    ap.add_argument("--report", action="store_true", help="print the last run's score, run nothing")
    ap.add_argument("--jobs", type=int, default=2, help="mutmut worker processes (default 2)")
    ap.add_argument("--nice", type=int, default=15, help="niceness of the run (default 15)")
    args = ap.parse_args(argv)
    modules = args.modules or list(MODULES)
    unknown = [m for m in modules if m not in MODULES]
    if unknown:
        print(f"unknown module '{unknown[0]}' (known: {', '.join(MODULES)})", file=sys.stderr)
        return 2
    if not args.report:
        # One mutmut run for all the modules asked for: mutmut re-collects its test statistics
        # whenever the tests changed, and that resets earlier results, so modules run apart
        # after a test edit would not add up.
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        patterns = [f"{MODULES[short]}.*" for short in modules]
        cmd = ["nice", "-n", str(args.nice), sys.executable, "-m", "mutmut", "run",
               "--max-children", str(args.jobs), *patterns]
        (ROOT / "mutants").mkdir(exist_ok=True)
        log = ROOT / "mutants" / "run.log"  # mutmut's own progress output
        print(f"mutmut on {', '.join(modules)} (progress in {log})", flush=True)
        with open(log, "w") as out:
            proc = subprocess.run(cmd, check=False, cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT)
        if proc.returncode != 0:
            print(f"mutmut failed (exit {proc.returncode}); see {log}", file=sys.stderr)
            return 1
    return report(modules)


if __name__ == "__main__":
    sys.exit(main())
