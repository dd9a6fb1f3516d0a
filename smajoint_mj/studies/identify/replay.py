"""Replaying a log: its duties in, open loop, through many parameter variants at once; angles out.

Each variant of a chunk is a joint of one batched MuJoCo model (:class:`~smajoint_mj.sim.batch.BatchJoint`),
driven tick by tick with the log's duties, quantised as the plant quantises them (a board's applied
duties already are). The angle compared with the measurement is the twin's exact hinge angle: the
encoder's quantiser would make the fit's objective piecewise constant in the parameters (a
finite-difference Jacobian of zeros), and the exact angle is its expectation to within the
quantiser's bias, which the encoder model puts at zero (theta = 0 in the middle of a count).

:func:`replay` spreads the chunks over the command's executor (:mod:`smajoint_mj.studies.executor`).
"""
from __future__ import annotations

import numpy as np

from smajoint_mj.core.params import JointParams
from smajoint_mj.core.plant import delay_steps, quantize_duty
from smajoint_mj.sim.batch import BatchJoint
from smajoint_mj.studies.identify.logs import Log


def replay_chunk(variants: list[JointParams], log: Log) -> np.ndarray:
    """Angles (deg), shape (len(variants), len(log)): each variant driven by the log's duties."""
    joint = BatchJoint(variants)
    levels = variants[0].drive.pwm_levels
    left, right = log.duty_left, log.duty_right
    if log.source == "commanded":  # the simulated plant applies round(duty * 255) / 255
        left, right = quantize_duty(left, levels), quantize_duty(right, levels)
    out = np.empty((joint.n, len(log)))
    dt = joint.dt
    delay = delay_steps(variants[0].control.actuation_delay_s, dt)  # row k's drive acts this long after its sample
    steps_done = 0
    for k in range(len(log)):
        target = round(log.time_s[k] / dt)  # whole physics steps, whatever the time step is
        joint.run(target - steps_done)
        steps_done = max(target, steps_done)
        out[:, k] = joint.theta_rad
        joint.run(delay)
        steps_done += delay
        joint.set_drive(left[k], right[k], log.fan[k])
    return np.degrees(out)


def _task(args):
    variants, log = args
    return replay_chunk(variants, log)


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


def _replay(variants, logs, ex) -> list[np.ndarray]:
    jobs = ex.jobs
    per_log = max(1, -(-jobs // max(1, len(logs))))  # chunks per log so that all workers have work
    size = max(1, -(-len(variants) // per_log))
    tasks, index = [], []
    for i, log in enumerate(logs):
        for start in range(0, len(variants), size):
            tasks.append((variants[start:start + size], log))
            index.append(i)
    results = ex.map(_task, tasks)
    out: list[list[np.ndarray]] = [[] for _ in logs]
    for i, r in zip(index, results):
        out[i].append(r)
    return [np.vstack(parts) for parts in out]
