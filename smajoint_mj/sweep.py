"""Parameter sweeps: every combination of the given values, on all cores, batched per core.

``smajoint sweep open-loop --vary wire.length_mm=50:120:8 --vary joint.r2_mm=8.2:12.2:5``
is Fig. 3 as a dynamic open-loop sweep. The variants are split over worker processes;
each worker advances its share together in one MuJoCo model (:mod:`smajoint_mj.batch`);
``--ray`` sends the same chunks to a Ray runtime or cluster (:mod:`smajoint_mj.parallel`).
"""
from __future__ import annotations

import itertools
import math
import os
from dataclasses import dataclass

import numpy as np

from .params import JointParams, ParamError

MAX_BATCH = 64  # bigger batches gain nothing more (scripts/bench.py) and use more memory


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
            values = [float(v) for v in np.linspace(float(a), float(b), n)]
        else:
            values = [_number_or_text(v) for v in spec.split(",") if v.strip()]
    except ValueError:
        raise ParamError(f"--vary {key}: cannot read '{spec}' (use a:b:n or v1,v2,...)") from None
    if not values:
        raise ParamError(f"--vary {key}: no values")
    return Axis(key, values)


def _number_or_text(v: str):
    v = v.strip()
    for cast in (int, float):
        try:
            return cast(v)
        except ValueError:
            pass
    return v


def make_variants(base: JointParams, axes: list[Axis]) -> tuple[list[dict], list[JointParams]]:
    """The cartesian product of the axes, each checked like a parameter file (one-line errors)."""
    settings, variants = [], []
    for combo in itertools.product(*(a.values for a in axes)):
        overrides = {a.key: v for a, v in zip(axes, combo)}
        variants.append(base.with_overrides(overrides, origin="--vary"))
        settings.append(overrides)
    return settings, variants


def common_stable_timestep(variants: list[JointParams]) -> float | None:
    """A time step that divides the control period and is stable for every variant, or None if the
    variants' own time step already is (variants step together, so they share one)."""
    from .joint import max_stable_timestep

    dt = variants[0].sim.timestep_s
    limit = min(max_stable_timestep(p) for p in variants)
    if dt <= limit:
        return None
    period = variants[0].control.period_s
    return period / math.ceil(period / limit)


def _run_chunk(args):
    name, variants, duration, freq, seed = args
    from .batch import run_batch

    return [r.metrics for r in run_batch(name, variants, duration=duration, freq=freq, seed=seed)]


def run_sweep(name: str, variants: list[JointParams], duration=None, freq=None, jobs: int | None = None,
              progress=None, seed: int | None = None, ray: str | None = None) -> list[dict]:
    """Metrics of every variant, in order. ``progress(n_done)`` is called as chunks finish.

    The variants go out in chunks (each batched in one MuJoCo model) through
    :func:`smajoint_mj.parallel.map_chunks`: local worker processes, or Ray tasks with
    ``ray`` ("local", "auto" or "HOST:PORT"). The chunks are the same either way, so the
    metrics are too. The returned list's ``retries`` says how many chunks were resubmitted.
    """
    from .parallel import Results, map_chunks

    workers = max(1, min(jobs or os.cpu_count() or 1, len(variants)))
    per_chunk = max(1, min(MAX_BATCH, math.ceil(len(variants) / workers)))
    chunks = [variants[i:i + per_chunk] for i in range(0, len(variants), per_chunk)]
    tasks = [(name, c, duration, freq, seed) for c in chunks]
    done = map_chunks(_run_chunk, tasks, jobs=workers, ray=ray,
                      progress=(lambda i: progress(len(chunks[i]))) if progress else None)
    out = Results(m for chunk in done for m in chunk)
    out.backend, out.retries = done.backend, done.retries
    return out


def plot_sweep(settings: list[dict], metrics: list[dict], axes: list[Axis], metric: str, path, title: str):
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
