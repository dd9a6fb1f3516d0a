"""Replaying a log: its duties in, open loop, through many parameter variants at once; angles out.

A chunk's variants are one batched plant (:class:`~smajoint_mj.sim.plant.BatchPlant`) run by the one
loop (:func:`~smajoint_mj.experiments.loop.run_loop`) on the log's own time base, with a controller
that plays the log's duties back tick by tick (:class:`controllers.open_loop.RecordedDuties`). The
plant quantises them as it quantises any command (a board's applied duties already are, so they go
in as they are) and holds each for ``control.actuation_delay_s``, as in a run. The angle compared
with the measurement is the twin's exact hinge angle (an encoder without quantiser or noise): the
encoder's quantiser would make the fit's objective piecewise constant in the parameters (a
finite-difference Jacobian of zeros), and the exact angle is its expectation to within the
quantiser's bias, which the encoder model puts at zero (theta = 0 in the middle of a count).

:func:`parallel_map` is the one place that spreads chunks over processes (or Ray tasks).
"""
from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from controllers.open_loop import RecordedDuties
from smajoint_mj.core.params import JointParams
from smajoint_mj.core.sensor import Encoder
from smajoint_mj.experiments.loop import run_loop
from smajoint_mj.sim.plant import BatchPlant
from smajoint_mj.studies.identify.logs import Log


def _no_reference(t: float) -> float:
    return 0.0


def replay_chunk(variants: list[JointParams], log: Log) -> np.ndarray:
    """Angles (deg), shape (len(variants), len(log)): each variant driven by the log's duties."""
    exact = Encoder(dataclasses.replace(variants[0].sensor, quantize=False, noise_v_rms=0.0))
    plant = BatchPlant(variants, encoder=exact, quantize=log.source == "commanded", state_telemetry=False)
    rec = run_loop(plant, RecordedDuties(log.duty_left, log.duty_right, log.fan), _no_reference, log.duration_s,
                   variants[0].control.period_s, times=log.time_s, keep_partial=False)
    return np.ascontiguousarray(rec["theta_deg"].T)


def _task(args):
    variants, log = args
    return replay_chunk(variants, log)


_POOL: dict[int, ProcessPoolExecutor] = {}


def default_jobs() -> int:
    return max(1, os.cpu_count() or 1)


def parallel_map(fn: Callable, tasks: Iterable, jobs: int, ray: str | None = None) -> list:
    """``[fn(t) for t in tasks]``, in order, over ``jobs`` worker processes (kept for the next call),
    or, with ``ray``, as Ray tasks through the shared executor (:func:`smajoint_mj.studies.executor.map_chunks`).

    Locally this keeps its own pool alive across calls rather than use ``map_chunks``, which opens
    a pool per call: a fit makes one call per Jacobian (25 by default), and each fresh worker
    re-imports mujoco and loads numba's kernels first. Measured (2 workers, 3 variants of a 6 s
    log, 2 loaded cores): 0.06 s per call on the kept pool, 2 s per call with a pool per call. On Ray, workers persist by themselves as long as the runtime
    does (``parallel.ray_session``, held by ``smajoint identify`` for the whole fit). Either way a
    task's result depends only on the task, so both give the same numbers for the same ``jobs``.
    """
    tasks = list(tasks)
    if ray is not None:
        from smajoint_mj.studies.executor import map_chunks

        return list(map_chunks(fn, tasks, jobs, ray=ray))
    if jobs <= 1 or len(tasks) <= 1:
        return [fn(t) for t in tasks]
    pool = _POOL.get(jobs)
    if pool is None:
        pool = _POOL[jobs] = ProcessPoolExecutor(max_workers=jobs)
    return list(pool.map(fn, tasks))


def shutdown() -> None:
    for pool in _POOL.values():
        pool.shutdown(cancel_futures=True)
    _POOL.clear()


def replay(variants: list[JointParams], logs: list[Log], jobs: int = 1, ray: str | None = None) -> list[np.ndarray]:
    """Every variant on every log: one array (len(variants), len(log)) per log.

    The variants of a log are split into ``jobs`` chunks (one batched model each) so that both
    the logs and the variants spread over the workers (local processes, or Ray tasks with ``ray``).
    """
    per_log = max(1, -(-jobs // max(1, len(logs))))  # chunks per log so that all workers have work
    size = max(1, -(-len(variants) // per_log))
    tasks, index = [], []
    for i, log in enumerate(logs):
        for start in range(0, len(variants), size):
            tasks.append((variants[start:start + size], log))
            index.append(i)
    results = parallel_map(_task, tasks, jobs, ray)
    out: list[list[np.ndarray]] = [[] for _ in logs]
    for i, r in zip(index, results):
        out[i].append(r)
    return [np.vstack(parts) for parts in out]
