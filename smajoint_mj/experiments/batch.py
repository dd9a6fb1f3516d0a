"""An experiment on many joint variants at once: :func:`~smajoint_mj.experiments.loop.run_loop` on the
batched plant (:class:`~smajoint_mj.sim.plant.BatchPlant`), one RunResult per variant (``smajoint
sweep``, ``tune``, ``compare-controllers``)."""
from __future__ import annotations

from smajoint_mj.core.params import JointParams
from smajoint_mj.experiments.loop import run_loop
from smajoint_mj.experiments.paper import (
    EXPERIMENTS,
    RunResult,
    apply_load,
    compute_metrics,
    default_controller,
    make_guard,
    run_meta,
)
from smajoint_mj.experiments.spec import RunOptions
from smajoint_mj.sim.plant import BatchPlant


def run_batch(name: str, variants: list[JointParams], duration: float | None = None,
              freq: float | None = None, on_tick=None, seed: int | None = None,
              controller=None, warmup_s: float | None = None, guard=True) -> list[RunResult]:
    """Run experiment ``name`` on every variant at once; one RunResult per variant.

    The same loop, plant tick and sensor model as a single run, over arrays: the PI state, the
    ADC quantisation and the 8-bit duty are arrays over the variants, and every variant's
    recording has the single run's columns (the controller's terms, the plant's telemetry).
    ``controller`` (default: the experiment's own) must take arrays of angles, one per variant;
    its gains may be arrays too (one set per variant: how ``smajoint tune`` evaluates candidates).
    Variants whose sensors differ (noise, resolution) are each measured through their own.
    ``on_tick(k)`` is called after every tick; a signal or an error propagates (nothing is kept).
    ``warmup_s`` and ``guard`` as in :func:`~smajoint_mj.experiments.paper.run_experiment`; the guard
    (True: one on each variant's own parameters) must be a batched one (over ``len(variants)``).
    """
    exp = EXPERIMENTS[name]
    opts = exp.resolve(RunOptions(freq_hz=freq, seed=seed, warmup_s=warmup_s))
    duration = duration if duration is not None else exp.duration_s(opts)
    plant = BatchPlant(variants)
    period = variants[0].control.period_s
    controller = controller if controller is not None else default_controller(name, opts)
    guard = make_guard(list(variants)) if guard is True else (guard or None)
    if exp.load is not None:  # one pulse for every variant: the first's holding torque
        apply_load(exp, opts, variants[0], plant)
    rec = run_loop(plant, controller, exp.reference(opts), duration, period, fan=exp.fan,
                   on_tick=None if on_tick is None else lambda k, row: on_tick(k), keep_partial=False,
                   guard=guard, warmup_s=opts.warmup_s)
    results = []
    for i in range(plant.n):
        one = rec.variant(i)
        meta = run_meta(name, opts, duration, variants[i], one, guard)
        meta.update(batch_index=i, batch_size=plant.n)
        results.append(RunResult(name, one, compute_metrics(name, one, opts, variants[i]), meta))
    return results
