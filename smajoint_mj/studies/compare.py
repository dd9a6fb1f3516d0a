"""``smajoint compare-controllers``: every controller on the paper's runs, nominal and perturbed.

Each controller is designed on the design parameters (nominal Table 2 unless a fitted file is
given) and then run, unchanged, on the nominal plant and on plants moved away from it
(:data:`PERTURBATIONS`). One task is one (controller, run): all plants of it advance together
in one batched MuJoCo model (:func:`smajoint_mj.experiments.batch.run_batch`); tasks go to worker processes
through the one executor (:class:`smajoint_mj.studies.executor.Executor`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from smajoint_mj.core.metrics import combine, wire_metrics
from smajoint_mj.core.metrics import update_time_us as replay_update_time_us
from smajoint_mj.core.params import JointParams
from smajoint_mj.core.sensor import one_count_deg

TUNED_DIR = Path(__file__).resolve().parents[2] / "controllers" / "tuned"

# (label, overrides of the plant, what it stands for)
PERTURBATIONS: tuple[tuple[str, dict], ...] = (
    ("nominal", {}),
    ("eps_L-20%", {"wire.max_recoverable_strain": 0.8, "wire.initial_strain": 0.8}),
    ("eps_L+20%", {"wire.max_recoverable_strain": 1.2, "wire.initial_strain": 1.2}),
    ("h0x0.5", {"thermal.h0_forced_w_m2_c": 0.5}),
    ("h0x2", {"thermal.h0_forced_w_m2_c": 2.0}),
    ("ambient10C", {"thermal.ambient_c": ("=", 10.0)}),
    ("ambient35C", {"thermal.ambient_c": ("=", 35.0)}),
    ("prestress30", {"wire.prestress_mpa": ("=", 30.0)}),
    ("prestress100", {"wire.prestress_mpa": ("=", 100.0)}),
    ("noise1count", {"sensor.noise_v_rms": ("=", 5.0 / 1024)}),  # one ADC count RMS (5 V / 2^10)
)
# the staircase, the sines of Section 4.4 and a faster one, the load pulse during a hold
# and the closed-loop bandwidth (a +-10 deg stepped sine)
RUNS: tuple[tuple[str, float | None], ...] = (("step", None), ("sine", 0.05), ("sine", 0.1), ("sine", 0.2),
                                              ("disturbance", None), ("bandwidth", None))
TRACE_EVERY = 5  # ticks between the points kept for the figure


def perturbed(base: JointParams, change: dict) -> JointParams:
    """``base`` with each key scaled by a factor, or set (``("=", value)``)."""
    over = {}
    for key, how in change.items():
        section, name = key.split(".")
        value = getattr(getattr(base, section), name)
        over[key] = how[1] if isinstance(how, tuple) else value * how
    return base.with_overrides(over, origin="perturbation")


def plants(base: JointParams, which: list[str] | None = None) -> list[tuple[str, JointParams]]:
    return [(label, perturbed(base, ch)) for label, ch in PERTURBATIONS if which is None or label in which]


@dataclass(frozen=True)
class Entry:
    """One row of the comparison: a registered controller with gains (None: the experiment's own)."""

    label: str
    controller: str
    gains: dict | None = None
    source: str = ""
    per_run: dict | None = None  # run key ("step", "sine-0.1") -> gains, where a run has its own

    def gains_for(self, run: str) -> dict | None:
        return (self.per_run or {}).get(run, self.gains)


def tuned_entry(label: str, name: str, runs=RUNS) -> Entry:
    """``name`` with the gains `smajoint tune` wrote to controllers/tuned/: NAME-RUN.toml for one run
    (e.g. pi-step.toml), else NAME.toml for all, else the registry's defaults."""
    from controllers.registry import load_gains

    def rel(p: Path) -> str:
        return str(p.relative_to(TUNED_DIR.parent.parent))

    common = TUNED_DIR / f"{name}.toml"
    per_run, sources = {}, []
    for exp, f in runs:
        path = TUNED_DIR / f"{name}-{run_key(exp, f)}.toml"
        if path.exists():
            per_run[run_key(exp, f)] = load_gains(path)
            sources.append(rel(path))
    if common.exists():
        sources.append(rel(common))
    return Entry(label, name, load_gains(common) if common.exists() else {}, ", ".join(sources) or "defaults",
                 per_run or None)


def default_entries(runs=RUNS) -> list[Entry]:
    return [Entry("pi-paper", "pi", None, "the paper's gains (Section 4.3 for the staircase, 4.4 for the sines)"),
            tuned_entry("pi-tuned", "pi", runs), tuned_entry("bias-pi", "bias-pi", runs),
            tuned_entry("cascade", "cascade", runs), tuned_entry("signed-pi", "signed-pi", runs),
            # ours: one gain set for every run, the registry's (bias-pi's tuned 0.1 Hz gains, rounded)
            Entry("safe-bias", "safe-bias-pi", {}, "registry defaults"),
            tuned_entry("safe-tuned", "safe-bias-pi", runs)]


def runs_text(runs=RUNS) -> str:
    """``step,sine-0.05,...``: runs as ``--runs`` takes them."""
    return ",".join(run_key(e, f) for e, f in runs)


def run_key(experiment: str, freq: float | None) -> str:
    return f"{experiment}-{freq:g}" if freq is not None else experiment


def make(entry: Entry, experiment: str, freq: float | None, design: JointParams):
    from smajoint_mj.experiments.paper import make_controller

    gains = entry.gains_for(run_key(experiment, freq))
    return make_controller(experiment, entry.controller, gains, params=design) if gains is not None \
        else make_controller(experiment, params=design)


def _task(task) -> dict:
    """One controller on one run over every plant at once (a worker process)."""
    from smajoint_mj.experiments.batch import run_batch
    from smajoint_mj.experiments.paper import make_guard

    entry, experiment, freq, labels, variants, design, duration, warmup_s, guard_on = task
    controller = make(entry, experiment, freq, design)
    # the guard knows what the controller knows: the design model, not the plant it runs on
    guard = make_guard([design] * len(variants)) if guard_on else False
    runs = run_batch(experiment, variants, duration=duration, freq=freq, controller=controller,
                     warmup_s=warmup_s, guard=guard)
    rows, traces = [], {}
    for label, p, r in zip(labels, variants, runs):
        g = r.meta["guard"]
        m = combine(r.metrics, wire_metrics(r.recording, p),
                    {k: g[k] for k in ("guard_active_s", "guard_max_cut", "over_limit") if k in g})
        rows.append({"controller": entry.label, "run": run_key(experiment, freq), "plant": label, **m})
        rec = r.recording
        traces[label] = rec["error_deg"][::TRACE_EVERY].copy()
    t = runs[0].recording["time_s"][::TRACE_EVERY].copy()
    theta = runs[0].recording["theta_deg"].copy()
    ref = runs[0].recording["theta_ref_deg"].copy()
    return {"rows": rows, "time_s": t, "errors": traces, "entry": entry.label, "run": run_key(experiment, freq),
            "experiment": experiment, "freq": freq,
            "nominal_theta": theta, "nominal_ref": ref}


def update_time_us(entry: Entry, experiment: str, freq, design: JointParams, ref, theta, repeat: int = 3) -> dict:
    """Per-update wall time of a fresh scalar controller replaying a recorded run (median, worst)."""
    return replay_update_time_us(lambda: make(entry, experiment, freq, design), ref, theta,
                                 design.control.period_s, repeat)


def compare(entries: list[Entry], base: JointParams, design: JointParams, runs=RUNS, which=None,
            duration=None, jobs=None, progress=None, executor=None, warmup_s: float | None = None,
            guard: bool = True) -> dict:
    """Run the matrix; returns rows (one per controller x run x plant), traces and update times.
    The tasks go through ``executor`` (default: one for this call, of ``jobs`` workers);
    ``progress(task)`` is called as each finishes. ``warmup_s``: every run's warm-up; ``guard``: the
    thermal guard (on the design model, with the base plant's ``[control]`` limit and margin)."""
    from smajoint_mj.studies.executor import using

    pl = plants(base, which)
    labels, variants = [a for a, _ in pl], [b for _, b in pl]
    import dataclasses

    design = dataclasses.replace(design, control=base.control)  # the limit and margin are the run's
    tasks = [(e, exp, f, labels, variants, design, duration, warmup_s, guard) for e in entries for exp, f in runs]
    # longest runs first: they are the tail of the parallel map
    from smajoint_mj.experiments.paper import EXPERIMENTS, options

    tasks.sort(key=lambda t: -(t[6] or EXPERIMENTS[t[1]].duration_s(options(t[1], t[2]))))
    with using(executor, jobs) as ex:
        results = ex.map(_task, tasks, (lambda i: progress(tasks[i])) if progress else None)
    rows = [r for res in results for r in res["rows"]]
    timing = {}
    for e in entries:  # on the nominal 0.1 Hz sine (or the first run), in this process
        res = next((r for r in results if r["entry"] == e.label and r["run"] == "sine-0.1"),
                   next(r for r in results if r["entry"] == e.label))
        timing[e.label] = update_time_us(e, res["experiment"], res["freq"], design, res["nominal_ref"],
                                         res["nominal_theta"])
    return {"rows": rows, "results": results, "timing": timing, "plants": labels,
            "one_count_deg": one_count_deg(base.sensor)}


# --- the tables -------------------------------------------------------------------------------
NOMINAL_COLUMNS = (
    ("rmse_deg", "RMSE", "{:.2f}"), ("peak_abs_error_after_start_deg", "peak>2s", "{:.2f}"),
    ("response_time_mean_s", "t_resp", "{:.2f}"), ("overshoot_max_deg", "oversh", "{:.2f}"),
    ("settle_to_ref_max_s", "t_1cnt", "{:.2f}"), ("peak_temp_c", "T_peak", "{:.1f}"),
    ("peak_stress_mpa", "s_peak", "{:.0f}"),
    ("energy_j", "energy_J", "{:.0f}"),
    ("disturbance_peak_error_deg", "d_peak", "{:.2f}"), ("recovery_s", "t_recov", "{:.2f}"),
    ("bandwidth_hz", "bw_Hz", "{:.2f}"), ("guard_active_s", "guard_s", "{:.2f}"),
)


def _fmt(fmt: str, v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if isinstance(v, float) and math.isinf(v):
        return "never"
    return fmt.format(v)


def _cell(key: str, fmt: str, v) -> str:
    if key == "bandwidth_hz" and isinstance(v, float) and math.isinf(v):  # above the stepped sine's range
        from smajoint_mj.experiments.paper import BANDWIDTH_FREQS_HZ

        return f">{BANDWIDTH_FREQS_HZ[-1]:g}"
    return _fmt(fmt, v)


def nominal_table(rows: list[dict]) -> str:
    head = f"{'controller':10s} {'run':9s} " + " ".join(f"{h:>8s}" for _, h, _ in NOMINAL_COLUMNS)
    lines = [head, "-" * len(head)]
    for r in rows:
        if r["plant"] != "nominal":
            continue
        lines.append(f"{r['controller']:10s} {r['run']:9s} "
                     + " ".join(f"{_cell(k, f, r.get(k)):>8s}" for k, _, f in NOMINAL_COLUMNS))
    return "\n".join(lines)


def robustness_table(rows: list[dict], plant_labels: list[str]) -> str:
    """RMSE on every plant; '*' where it is more than twice the nominal, '~' for a limit cycle."""
    short = [p.replace("ambient", "amb").replace("prestress", "ps").replace("noise1count", "noise")
             for p in plant_labels]
    head = f"{'controller':10s} {'run':9s} " + " ".join(f"{s:>9s}" for s in short) + f" {'T_max':>6s} {'s_max':>6s}"
    lines = [head, "-" * len(head)]
    keys = list(dict.fromkeys((r["controller"], r["run"]) for r in rows))
    lines_over: list[str] = []
    for c, run in keys:
        by = {r["plant"]: r for r in rows if r["controller"] == c and r["run"] == run}
        nom = by.get("nominal", {}).get("rmse_deg", math.nan)
        cells = []
        for p in plant_labels:
            r = by.get(p)
            if r is None:
                cells.append(f"{'-':>9s}")
                continue
            mark = ("*" if r["rmse_deg"] > 2 * nom else "") + ("~" if r.get("limit_cycle", 0) > 0 else "")
            cells.append(f"{r['rmse_deg']:.2f}{mark}".rjust(9))
        t_max = max(r["peak_temp_c"] for r in by.values())
        if any(r.get("over_limit", 0) > 0 for r in by.values()):
            lines_over.append(f"{c} {run}")
        s_max = max(r["peak_stress_mpa"] for r in by.values())
        lines.append(f"{c:10s} {run:9s} " + " ".join(cells) + f" {t_max:6.1f} {s_max:6.0f}"
                     + (" !" if lines_over and lines_over[-1] == f"{c} {run}" else ""))
    return "\n".join(lines)


def over_limit_rows(rows: list[dict]) -> list[dict]:
    """The rows whose true wire temperature passed the limit (``control.wire_limit_c``)."""
    return [r for r in rows if r.get("over_limit", 0) > 0]


def guard_table(rows: list[dict], plant_labels: list[str]) -> str:
    """Seconds the thermal guard capped a duty, per controller, run and plant ('-': never)."""
    head = f"{'controller':10s} {'run':9s} " + " ".join(f"{p[:9]:>9s}" for p in plant_labels)
    lines = [head, "-" * len(head)]
    for c, run in dict.fromkeys((r["controller"], r["run"]) for r in rows):
        by = {r["plant"]: r for r in rows if r["controller"] == c and r["run"] == run}
        cells = [f"{by[p]['guard_active_s']:.2f}" if p in by and by[p].get("guard_active_s", 0) > 0 else "-"
                 for p in plant_labels]
        lines.append(f"{c:10s} {run:9s} " + " ".join(f"{x:>9s}" for x in cells))
    return "\n".join(lines)


def plot(result: dict, path: Path) -> None:
    """Error traces: one panel per run, one colour per controller; nominal bold, perturbed thin."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = list(dict.fromkeys(r["run"] for r in result["results"]))
    order = {k: i for i, k in enumerate(dict.fromkeys(r["entry"] for r in result["results"]))}
    fig, axes = plt.subplots(len(runs), 1, figsize=(10, 2.8 * len(runs)), squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, run in zip(axes[:, 0], runs):
        for res in sorted((r for r in result["results"] if r["run"] == run), key=lambda r: order[r["entry"]]):
            col = colours[order[res["entry"]] % len(colours)]
            for label, err in res["errors"].items():
                if label != "nominal":
                    ax.plot(res["time_s"], err, color=col, lw=0.4, alpha=0.35)
            ax.plot(res["time_s"], res["errors"]["nominal"], color=col, lw=1.2, label=res["entry"])
        ax.axhspan(-result["one_count_deg"], result["one_count_deg"], color="0.85", zorder=0)
        ax.set_ylim(-6, 6)
        ax.set_ylabel("error, deg")
        ax.set_title(f"{run}: nominal plant (bold) and the perturbed plants (thin); grey: +-1 ADC count",
                     fontsize=9)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("time, s")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
