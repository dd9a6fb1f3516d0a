#!/usr/bin/env python3
"""Design a controller on the twin fitted to *your* joint: excite -> identify -> tune -> run.

    python scripts/design_workflow.py                       # on the emulated board (simavr)
    python scripts/design_workflow.py --sim                 # the same sequence in simulation
    python scripts/design_workflow.py --joint my-joint.toml --out work
    python scripts/design_workflow.py --docs docs/results/design-workflow.md

A lab's sequence, command by command (each is printed as it runs; the same commands by hand do the
same, see docs/design-workflow.md):

1. ``smajoint hil --emulate excite --params JOINT`` (60 s program, seed 0) and a held-out
   ``excite --seed 2 --duration 30``: the joint's angle under known duties;
2. ``smajoint identify`` on the first log, validated on the second: ``fit/fitted.toml``;
3. ``smajoint tune sine --freq 0.1 --warmup 5 --controller safe-bias-pi --params twin.toml``, started
   from the shipped gains (controllers/tuned/safe-bias-pi-sine-0.1.toml), where ``twin.toml`` is
   ``fit/fitted.toml`` plus the sensor noise left in the fit's residual (``identify.json``:
   ``residual_rms``) once the ADC's rounding is taken out: gains for the twin of this joint;
4. ``smajoint hil --emulate sine --freq 0.1 --warmup 5 --params JOINT --controller safe-bias-pi
   --controller-params tune/safe-bias-pi.toml --design-params fit/fitted.toml``, on the joint itself.

The joint ("JOINT") is a parameter file that the design never reads: the emulated board's plant.
Beside the workflow's run the table gives the same controller designed on Table 2 (what a lab gets
without identifying), the paper's PI, and the model-based options that are off by default
(``preheat_deg``, ``conv_margin`` near 1) on the Table 2 design and on the fitted one, each with
its peak true wire temperature (the emulated board's plant is a simulation: its wires' truth is
known) and the thermal guard's share of the run.

The default joints (docs/examples/joint-*.toml) are moved away from Table 2 in the parameters a
batch of wire and a build change (recoverable strain, convection, transformation temperatures,
drive efficiency); pass ``--joint FILE`` (repeatable) for others.
"""
from __future__ import annotations

import argparse
import json
import math
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from smajoint_mj.core.params import JointParams  # noqa: E402

TUNED_START = ROOT / "controllers" / "tuned" / "safe-bias-pi-sine-0.1.toml"
TARGET_RMSE_DEG = 0.5  # 0.1 Hz RMSE on the joint, designed on its fitted twin
WARMUP_S = 5.0

# Joints that are not Table 2 (the design never sees these values): docs/examples/joint-*.toml.
JOINT_FILES = sorted((ROOT / "docs" / "examples").glob("joint-*.toml"))


class StepFailed(RuntimeError):
    pass


def smajoint(args: list[str], log: Path, ok=(0,)) -> float:
    """Run ``smajoint ARGS`` (this interpreter's), its output to ``log``; wall seconds."""
    print("  $ smajoint " + " ".join(args), flush=True)
    t0 = time.perf_counter()
    with open(log, "w") as f:
        code = subprocess.run([sys.executable, "-m", "smajoint_mj", *args], stdout=f, stderr=subprocess.STDOUT,
                              cwd=ROOT).returncode
    wall = time.perf_counter() - t0
    if code not in ok:
        tail = log.read_text().strip().splitlines()[-3:]
        raise StepFailed(f"smajoint {args[0]} exited {code}: {' / '.join(tail)}")
    return wall


def summary(run_dir: Path) -> tuple[dict, dict]:
    """(metrics, the guard's report: its interventions and, the plant being simulated, the true peak)."""
    s = json.loads((run_dir / "summary.json").read_text())
    return s["metrics"], s.get("meta", {}).get("guard") or {}


def sensor_noise_v(residual_rms_deg: float, params) -> float:
    """The encoder noise, V RMS, that with the ADC's rounding gives ``residual_rms_deg``."""
    from smajoint_mj.core.sensor import one_count_deg

    s = params.sensor
    left = residual_rms_deg ** 2 - one_count_deg(s) ** 2 / 12.0
    return math.sqrt(max(0.0, left)) * s.adc_vref_v / s.encoder_range_deg


def plant_args(sim: bool) -> list[str]:
    return [] if sim else ["hil", "--emulate"]


def run_joint(name: str, joint: Path, work: Path, sim: bool, generations: int, population: int,
              resume: bool = False) -> dict:
    work.mkdir(parents=True, exist_ok=True)
    logs = work / "logs"
    logs.mkdir(exist_ok=True)
    table2 = work / "table2.toml"
    table2.write_text("# Table 2 as written: what a lab designs on without identifying\n")
    on_joint = [*plant_args(sim)]
    walls = {}
    print(f"{name}: excite, identify, tune, run", flush=True)
    fitted = work / "fit" / "fitted.toml"
    if resume and fitted.exists():  # the logs and the fit of an earlier run of this script
        print(f"  (resumed: {fitted} and its logs are kept)", flush=True)
    else:
        walls["excite"] = smajoint([*on_joint, "excite", "--seed", "0", "--params", str(joint), "--no-guard",
                                    "--no-figure", "--out", str(work / "excite")], logs / "excite.txt")
        walls["excite"] += smajoint([*on_joint, "excite", "--seed", "2", "--duration", "30", "--params",
                                     str(joint), "--no-guard", "--no-figure", "--out", str(work / "check")],
                                    logs / "check.txt")
        walls["identify"] = smajoint(["identify", str(work / "excite" / "excite.csv"), "--validate",
                                      str(work / "check" / "excite.csv"), "--out", str(work / "fit")],
                                     logs / "identify.txt", ok=(0, 1))
    report = json.loads((work / "fit" / "identify.json").read_text())
    # The twin to tune on is the fit plus the sensor's noise: a fit at the noise floor leaves a residual
    # that is the noise and the quantiser's rounding (one count^2 / 12), so the noise is what is left.
    noise_v = sensor_noise_v(report["residual_rms"], JointParams.from_toml(fitted))
    twin = work / "twin.toml"
    twin.write_text(fitted.read_text() + f"\n# the sensor noise left in the fit's residual ({report['residual_rms']:.3f} "
                    f"deg RMS) once the quantiser's rounding is taken out\n[sensor]\nnoise_v_rms = {noise_v:.6g}\n")
    walls["tune"] = smajoint(["tune", "sine", "--freq", "0.1", "--warmup", str(WARMUP_S), "--controller",
                              "safe-bias-pi", "--controller-params", str(TUNED_START), "--params", str(twin),
                              "--generations", str(generations), "--population", str(population),
                              "--out", str(work / "tune")], logs / "tune.txt")
    tuned = work / "tune" / "safe-bias-pi.toml"
    preheat = work / "preheat.toml"  # the tuned gains with the options that need a model that fits
    preheat.write_text(tuned.read_text().replace("preheat_deg = 0\n", "preheat_deg = 10\n")
                       .replace("conv_margin = 0.5\n", "conv_margin = 0.9\n"))
    if preheat.read_text() == tuned.read_text():
        raise StepFailed(f"{tuned}: no preheat_deg / conv_margin line to change")

    rows = []
    cases = (  # (label, controller args, design file)
        ("paper's PI (Table 2 gains)", [], None),
        ("safe-bias-pi, shipped gains, Table 2 design", ["--controller", "safe-bias-pi", "--controller-params",
                                                         str(TUNED_START)], table2),
        ("safe-bias-pi, shipped gains, fitted design", ["--controller", "safe-bias-pi", "--controller-params",
                                                        str(TUNED_START)], fitted),
        ("safe-bias-pi, tuned on the fitted twin, fitted design (the workflow)",
         ["--controller", "safe-bias-pi", "--controller-params", str(tuned)], fitted),
        ("+ preheat 10 deg, conv_margin 0.9, Table 2 design",
         ["--controller", "safe-bias-pi", "--controller-params", str(preheat)], table2),
        ("+ preheat 10 deg, conv_margin 0.9, fitted design",
         ["--controller", "safe-bias-pi", "--controller-params", str(preheat)], fitted),
    )
    for i, (label, ctl, design) in enumerate(cases):
        out = work / f"run{i}"
        args = [*on_joint, "sine", "--freq", "0.1", "--warmup", str(WARMUP_S), "--params", str(joint), *ctl,
                "--no-figure", "--out", str(out)]
        if design is not None:
            args += ["--design-params", str(design)]
        walls[f"run{i}"] = smajoint(args, logs / f"run{i}.txt")
        m, guard = summary(out)
        rows.append({"case": label, "rmse_deg": m["rmse_deg"], "peak_after_start_deg": m.get(
            "peak_abs_error_after_start_deg"), "peak_temp_c": guard.get("peak_temp_c"),
            "guard_capped_s": guard.get("guard_active_s"), "over_limit": guard.get("over_limit")})
    fit = {q["key"]: q["fitted"] for q in report["parameters"]}
    return {"joint": name, "file": joint.read_text(), "rows": rows, "walls": walls, "fit": fit, "noise_v": noise_v,
            "rms_before_after": report.get("rms_deg") or report.get("rms"), "identify_exit_ok": fitted.exists()}


def fmt(v, spec=".2f") -> str:
    return "-" if v is None else format(v, spec)


def terminal_table(result: dict) -> str:
    lines = [f"{'case':72s} {'RMSE':>6s} {'peak':>6s} {'T_peak':>7s} {'guard_s':>8s}"]
    for r in result["rows"]:
        lines.append(f"{r['case']:72s} {fmt(r['rmse_deg']):>6s} {fmt(r['peak_after_start_deg']):>6s} "
                     f"{fmt(r['peak_temp_c'], '.1f'):>7s} {fmt(r['guard_capped_s']):>8s}")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim", action="store_true", help="the joint in simulation instead of the emulated board")
    ap.add_argument("--joint", type=Path, action="append", help="a joint's parameter file (repeatable; default: "
                    "the two moved joints of this script)")
    ap.add_argument("--out", type=Path, default=Path("runs/design-workflow"), help="work folder")
    ap.add_argument("--generations", type=int, default=5, help="tune: generations (default 5)")
    ap.add_argument("--population", type=int, default=16, help="tune: candidates per generation (default 16)")
    ap.add_argument("--resume", action="store_true", help="keep the logs and fit an earlier run left in --out")
    ap.add_argument("--docs", type=Path, help="also write this results page")
    args = ap.parse_args()
    if not args.sim and shutil.which("simavr") is None:
        print("error: the emulated board needs simavr and the AVR toolchain (or give --sim)", file=sys.stderr)
        return 2
    joints = []
    if args.joint:
        for j in args.joint:
            if not j.is_file():
                print(f"error: --joint {j}: no such file", file=sys.stderr)
                return 2
            joints.append((j.stem, j.resolve()))
    else:
        joints = [(f.stem.removeprefix("joint-"), f) for f in JOINT_FILES]
    results = []
    t0 = time.perf_counter()
    try:
        for name, path in joints:
            results.append(run_joint(name, path, (args.out / name).resolve(), args.sim, args.generations,
                                     args.population, args.resume))
            print(terminal_table(results[-1]), flush=True)
    except StepFailed as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    wall = time.perf_counter() - t0
    (args.out / "design-workflow.json").write_text(json.dumps(results, indent=2) + "\n")
    met = all(r["rows"][3]["rmse_deg"] <= TARGET_RMSE_DEG for r in results)
    print(f"\nworkflow 0.1 Hz RMSE <= {TARGET_RMSE_DEG} deg on every joint: {'yes' if met else 'NO'} "
          f"({wall / 60:.1f} min)")
    if args.docs:
        write_docs(args, results, wall)
    return 0


def write_docs(args, results: list[dict], wall: float) -> None:
    from smajoint_mj.io.results_page import code, table, write_page

    plant = "simulation" if args.sim else "the emulated board (the firmware in simavr, the joint simulated)"
    command = ("python scripts/design_workflow.py" + (" --sim" if args.sim else "") + (" --resume" if args.resume else "")
               + f" --docs {args.docs}")
    sections = [
        f"Each joint below differs from Table 2; it runs on {plant}. The sequence is the one of "
        "[the design workflow](../design-workflow.md): a 60 s `excite` log and a 30 s held-out one, "
        "`identify`, `tune` (safe-bias-pi on the 0.1 Hz sine with the warm-up, on the fitted twin, "
        f"{args.generations} x {args.population} candidates, from the shipped gains), then the runs on the "
        f"joint: the 0.1 Hz sine after a {WARMUP_S:g} s warm-up, metrics over the reference's own time. "
        f"Target: the workflow's run within {TARGET_RMSE_DEG} deg RMSE. *peak* is the largest error after the "
        "first 2 s; *T peak* the true wire temperature's peak (the thermal guard, on in every run, caps at "
        "120 C on its own model: the design model); *guard* the seconds it capped a duty. "
        f"Whole script: {wall / 60:.1f} min."]
    for r in results:
        rows = [(x["case"], fmt(x["rmse_deg"]), fmt(x["peak_after_start_deg"]), fmt(x["peak_temp_c"], ".1f"),
                 fmt(x["guard_capped_s"])) for x in r["rows"]]
        walls = ", ".join(f"{k} {v:.0f} s" for k, v in r["walls"].items() if not k.startswith("run")) or "-"
        if args.resume:
            walls += " (the logs and the fit kept from an earlier run of this script: --resume)"
        fit = ", ".join(f"{k} {v:.4g}" for k, v in r["fit"].items())
        sections += [f"## {r['joint']}", code(r["file"]),
                     f"Fitted by `identify`: {fit}; the twin's sensor noise {1000 * r['noise_v']:.2f} mV RMS.",
                     table(("case", "RMSE, deg", "peak, deg", "T peak, C", "guard, s"), rows),
                     f"Wall time: {walls}."]
    write_page(args.docs, "Designing on the fitted twin", command, *sections)
    print(f"wrote {args.docs}")


if __name__ == "__main__":
    sys.exit(main())
