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

:func:`replay` spreads the chunks over the command's executor (:mod:`smajoint_mj.studies.executor`).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from controllers.open_loop import RecordedDuties
from smajoint_mj.core.params import JointParams
from smajoint_mj.core.sensor import Encoder
from smajoint_mj.experiments.loop import run_loop
from smajoint_mj.sim.plant import BatchPlant
from smajoint_mj.studies.identify.logs import Log


def _no_reference(t: float) -> float:
    return 0.0


def replay_chunk(variants: list[JointParams], log: Log, on_tick=None) -> np.ndarray:
    """Angles (deg), shape (len(variants), len(log)): each variant driven by the log's duties
    (``on_tick(k, row)`` after every tick: a worker checks its stop flag there)."""
    exact = Encoder(dataclasses.replace(variants[0].sensor, quantize=False, noise_v_rms=0.0))
    plant = BatchPlant(variants, encoder=exact, quantize=log.source == "commanded", state_telemetry=False)
    rec = run_loop(plant, RecordedDuties(log.duty_left, log.duty_right, log.fan), _no_reference, log.duration_s,
                   variants[0].control.period_s, times=log.time_s, keep_partial=False,
                   on_tick=on_tick)
    return np.ascontiguousarray(rec["theta_deg"].T)


def _task(args):
    from smajoint_mj.core import signals

    variants, log = args
    return replay_chunk(variants, log, on_tick=lambda k, row: signals.check_stop())


def replay(variants: list[JointParams], logs: list[Log], executor=None) -> list[np.ndarray]:
    """Every variant on every log: one array (len(variants), len(log)) per log.

    The variants of a log are split into chunks (one batched model each) so that both the logs
    and the variants spread over the ``jobs`` workers of ``executor`` (the command's
    :class:`~smajoint_mj.studies.executor.Executor`, kept for every Jacobian of a fit; default: this
    process alone). The chunks depend only on ``jobs``: the same numbers on local processes and on Ray.
    """
    from smajoint_mj.studies.executor import using

    with using(executor, jobs=1) as ex:
        return _replay(variants, logs, ex)


def _replay(variants, logs, ex, task=None, join=np.vstack) -> list[np.ndarray]:
    """Every variant on every log, in chunks over ``ex``'s workers: ``task((variants, log))`` replays a
    chunk (default: the joint's), ``join`` puts a log's chunks together (one array per log)."""
    task = task or _task
    jobs = ex.jobs
    per_log = max(1, -(-jobs // max(1, len(logs))))  # chunks per log so that all workers have work
    size = max(1, -(-len(variants) // per_log))
    tasks, index = [], []
    for i, log in enumerate(logs):
        for start in range(0, len(variants), size):
            tasks.append((variants[start:start + size], log))
            index.append(i)
    results = ex.map(task, tasks)
    out: list[list[np.ndarray]] = [[] for _ in logs]
    for i, r in zip(index, results):
        out[i].append(r)
    return [join(parts) for parts in out]
