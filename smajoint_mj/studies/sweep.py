"""Parameter sweeps: every combination of the given values, on all cores, batched per core.

``smajoint sweep open-loop --vary wire.length_mm=50:120:8 --vary joint.r2_mm=8.2:12.2:5``
is Fig. 3 as a dynamic open-loop sweep. The variants are split over worker processes;
each worker advances its share together in one MuJoCo model (:mod:`smajoint_mj.sim.batch`);
``--ray`` sends the same chunks to a Ray runtime or cluster, through the one executor
(:mod:`smajoint_mj.studies.executor`).
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from smajoint_mj.core.params import JointParams, ParamError

MAX_BATCH = 64  # bigger batches gain nothing more (scripts/bench.py) and use more memory
MAX_VALUES = 1000  # values of one --vary axis
MAX_VARIANTS = 4096  # variants of one sweep
MAX_VARIANT_TICKS = 20_000_000  # variants x control ticks (~25 min of compute here; ~40 MB per 64 variants)


@dataclass
class Axis:
    key: str
    values: list


def parse_axis(text: str) -> Axis:
    """``section.key=a:b:n`` (n values from a to b) or ``section.key=v1,v2,...``."""
    if "=" not in text:
        raise ParamError(f"--vary expects section.key=a:b:n or section.key=v1,v2; got '{text}'")
    key, spec = (s.strip() for s in text.split("=", 1))
    try:
        if ":" in spec:
            a, b, n = spec.split(":")
            n = int(n)
            if n < 1:
                raise ValueError
            if n > MAX_VALUES:
                raise ParamError(f"--vary {key}: {n} values; at most {MAX_VALUES} per axis")
            a, b = float(a), float(b)
            if not (math.isfinite(a) and math.isfinite(b)):
                raise ValueError
            values = [float(v) for v in np.linspace(a, b, n)]
        else:
            values = [_number_or_text(v) for v in spec.split(",") if v.strip()]
    except ValueError:
        raise ParamError(f"--vary {key}: cannot read '{spec}' (use a:b:n or v1,v2,...)") from None
    if not values:
        raise ParamError(f"--vary {key}: no values")
    if len(values) > MAX_VALUES:
        raise ParamError(f"--vary {key}: {len(values)} values; at most {MAX_VALUES} per axis")
    return Axis(key, values)


def _number_or_text(v: str):
    v = v.strip()
    for cast in (int, float):
        try:
            return cast(v)
        except ValueError:
            pass
    return v


def make_variants(base, axes: list[Axis]) -> tuple[list[dict], list]:
    """The cartesian product of the axes over ``base`` (a JointParams or a mechanism: anything with
    ``with_overrides(overrides, origin=)``), each checked like its file (one-line errors)."""
    total = math.prod(len(a.values) for a in axes)
    if total > MAX_VARIANTS:
        raise ParamError(f"--vary: {total} combinations; at most {MAX_VARIANTS} variants per sweep")
    settings, variants = [], []
    for combo in itertools.product(*(a.values for a in axes)):
        overrides = {a.key: v for a, v in zip(axes, combo)}
        variants.append(base.with_overrides(overrides, origin="--vary"))
        settings.append(overrides)
    return settings, variants


def common_stable_timestep(variants: list[JointParams]) -> float | None:
    """A time step that divides the control period and is stable for every variant, or None if the
    variants' own time step already is (variants step together, so they share one)."""
    from smajoint_mj.sim.joint import max_stable_timestep

    dt = variants[0].sim.timestep_s
    limit = min(max_stable_timestep(p) for p in variants)
    if dt <= limit:
        return None
    period = variants[0].control.period_s
    return period / math.ceil(period / limit)


def metric_names(name: str, params: JointParams, duration=None, freq=None, seed=None) -> list[str]:
    """The metrics experiment ``name`` reports for a run of this length, without running it: its
    metrics function on a recording that follows the reference exactly (a dry computation)."""
    from smajoint_mj.experiments.loop import Recording, tick_count
    from smajoint_mj.experiments.paper import EXPERIMENTS
    from smajoint_mj.experiments.spec import RunOptions

    exp = EXPERIMENTS[name]
    opts = exp.resolve(RunOptions(freq_hz=freq, seed=seed))
    d = duration if duration is not None else exp.duration_s(opts)
    t = np.arange(tick_count(d, params.control.period_s)) * params.control.period_s
    reference = exp.reference(opts)
    ref = np.array([reference(x) for x in t])
    # every catalogued column a simulated run records (zeros: the wire state, the duties), the
    # angle on the reference; a metrics function may read any of them
    from smajoint_mj.core.columns import CATALOGUE

    cols = {name: np.zeros_like(t) for name in CATALOGUE}
    cols.update(time_s=t, theta_deg=ref, theta_ref_deg=ref, theta_true_deg=ref)
    return list(exp.metrics(Recording(cols), opts, params))


def make_mechanism_variants(mech, axes: list[Axis]) -> tuple[list[dict], list]:
    """The cartesian product of the axes over a mechanism's description (``bundle.NAME.key``,
    ``channel.NAME.key``, ``fan.NAME.key``, ``joint.NAME.key``), each variant read and checked as
    its file is, and stable at the mechanism's time step (variants step together)."""
    from smajoint_mj.sim.mechanism import _stable_timestep, load_model, wire_stiffness

    settings, variants = make_variants(mech, axes)
    model = load_model(variants[0])
    for s, v in zip(settings, variants):
        limit = _stable_timestep(model, [b.tendon for b in v.bundles], wire_stiffness(v))
        if model.opt.timestep > limit * (1 + 1e-9):
            raise ParamError(f"--vary: the variant {s} is stable only below {limit:.3g} s, under the mechanism's time "
                             f"step {model.opt.timestep:g} s; add --vary mechanism.timestep_s=... (it divides "
                             "the control period) or narrow the values")
    return settings, variants


def mechanism_metric_names(name: str, mech, duration=None, freq=None, seed=None) -> list[str]:
    """The metrics experiment ``name`` reports on ``mech`` (every joint; open loop: its first
    flexor's joint), without running it (:func:`metric_names` per joint)."""
    from smajoint_mj.experiments.mechanism import metric_key, open_loop_drive

    joints = [mech.joints[open_loop_drive(mech, None)[0]]] if name == "open-loop" else list(mech.joints)
    if name == "excite":
        keys = ["angle_min_deg", "angle_max_deg", "heated_fraction"]
    else:
        keys = metric_names(name, mech.joint_params(mech.joint_index(joints[0].name)), duration, freq, seed)
    return [metric_key(k, j, len(joints) > 1) for j in joints for k in keys] + ["peak_wire_temp_c"]


def non_finite(rec) -> str:
    """The first state quantity of ``rec`` that is not finite, and when ("" if none)."""
    from smajoint_mj.core.plant import STATE_COLUMNS

    for col in STATE_COLUMNS:
        if col in rec.columns:
            bad = np.flatnonzero(~np.isfinite(rec.columns[col]))
            if bad.size:
                return f"{col} non-finite at t = {rec.columns['time_s'][bad[0]]:.3f} s"
    return ""


def _run_chunk(args):
    """Metrics and the first non-finite quantity of every variant of a chunk (one executor task)."""
    name, variants, duration, freq, seed = args
    from smajoint_mj.core import signals
    from smajoint_mj.core.mechanism import Mechanism

    if isinstance(variants[0], Mechanism):  # variants of a mechanism: one world of them
        from smajoint_mj.experiments.mechanism import is_finite_run, run_mechanism_batch

        results = run_mechanism_batch(name, variants, duration=duration, freq=freq, seed=seed,
                                      on_tick=lambda k: signals.check_stop())
        return [(r.metrics, is_finite_run(r.recording)) for r in results]
    from smajoint_mj.experiments.batch import run_batch

    results = run_batch(name, variants, duration=duration, freq=freq, seed=seed,
                        on_tick=lambda k: signals.check_stop())
    return [(r.metrics, non_finite(r.recording)) for r in results]


def run_sweep(name: str, variants: list[JointParams], duration=None, freq=None, jobs: int | None = None,
              progress=None, seed: int | None = None, ray: str | None = None, executor=None) -> list[dict]:
    """Metrics of every variant, in order. ``progress(n_done)`` is called as chunks finish.

    The variants go out in chunks (each batched in one MuJoCo model) through ``executor`` (a
    :class:`smajoint_mj.studies.executor.Executor`; default: one for this call, from ``jobs`` and
    ``ray``). The chunks depend only on the executor's ``jobs``, so the metrics are the same on
    local processes and on Ray. The returned list's ``retries`` says how many chunks were
    resubmitted. A signal raises ``KeyboardInterrupt`` (:func:`run_sweep_kept` keeps the variants
    done instead).
    """
    from smajoint_mj.studies.executor import Results

    results = run_sweep_kept(name, variants, duration, freq, jobs, progress, seed, ray, executor)
    if results.stopped_by:
        raise KeyboardInterrupt(results.stopped_by)
    out = Results(m for m, _ in results)
    out.backend, out.retries = results.backend, results.retries
    return out


def run_sweep_kept(name: str, variants: list[JointParams], duration=None, freq=None, jobs: int | None = None,
                   progress=None, seed: int | None = None, ray: str | None = None, executor=None):
    """``[(metrics, problem) or None per variant]`` (a :class:`~smajoint_mj.studies.executor.Results`):
    a signal (``.stopped_by``, e.g. "SIGTERM") ends the sweep and keeps the chunks done so far
    (None for the variants of the others), on local processes and on Ray alike; ``problem`` names
    a variant's first non-finite quantity ("" if none)."""
    from smajoint_mj.studies.executor import Results, using

    with using(executor, jobs, ray) as ex:
        n_jobs = max(1, min(ex.jobs, len(variants)))
        per_chunk = max(1, min(MAX_BATCH, math.ceil(len(variants) / n_jobs)))
        chunks = [variants[i:i + per_chunk] for i in range(0, len(variants), per_chunk)]
        tasks = [(name, c, duration, freq, seed) for c in chunks]
        done = ex.map(_run_chunk, tasks, progress=(lambda i: progress(len(chunks[i]))) if progress else None,
                      keep=True)
    flat = Results()
    for c, chunk in zip(chunks, done):
        flat.extend(chunk if chunk is not None else [None] * len(c))
    flat.backend, flat.retries, flat.stopped_by = done.backend, done.retries, done.stopped_by
    return flat


def plot_sweep(settings: list[dict], metrics: list[dict], axes: list[Axis], metric: str, path, title: str):
    """Plot ``metric`` over the first axis, one line per value of the second (``path``: written whole)."""
    from smajoint_mj.core.files import atomic_path

    with atomic_path(path) as tmp:
        _plot_sweep(settings, metrics, axes, metric, tmp, title)


def _plot_sweep(settings, metrics, axes, metric, path, title) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    x_axis = axes[0]
    groups = axes[1].values if len(axes) > 1 else [None]
    for g in groups:
        xs, ys = [], []
        for s, m in zip(settings, metrics):
            if g is None or s[axes[1].key] == g:
                xs.append(s[x_axis.key])
                ys.append(m.get(metric, math.nan))
        label = f"{axes[1].key} = {g:g}" if g is not None and isinstance(g, (int, float)) else (
            f"{axes[1].key} = {g}" if g is not None else None)
        ax.plot(xs, ys, marker="o", label=label)
    ax.set_xlabel(x_axis.key)
    ax.set_ylabel(metric)
    ax.set_title(title)
    if len(axes) > 1:
        ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
