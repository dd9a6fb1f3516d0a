"""The two things ``smajoint identify`` can fit: recorded logs, or the paper's reported numbers."""
from __future__ import annotations

import numpy as np

from smajoint_mj.core.params import JointParams
from smajoint_mj.studies.identify.fit import FitParam, Problem
from smajoint_mj.studies.identify.logs import Log
from smajoint_mj.studies.identify.replay import replay


def log_problem(base: JointParams, fit: list[FitParam], logs: list[Log], executor=None) -> Problem:
    """Residual: twin angle minus measured angle (deg), every tick of every log, one after the other.
    Every Jacobian's replays go through ``executor`` (:func:`~smajoint_mj.studies.identify.replay.replay`)."""
    def evaluate(variants: list[JointParams]):
        traces = replay(variants, logs, executor)  # per log: (len(variants), len(log))
        residuals = [np.concatenate([t[v] - log.theta_deg for t, log in zip(traces, logs)])
                     for v in range(len(variants))]
        extras = [[t[v] for t in traces] for v in range(len(variants))]
        return residuals, extras

    return Problem(base, fit, evaluate, segments=[(log.name, len(log)) for log in logs])


def rms_per_log(residual: np.ndarray, logs: list[Log]) -> list[float]:
    out, i = [], 0
    for log in logs:
        r = residual[i:i + len(log)]
        out.append(float(np.sqrt(np.mean(r**2))))
        i += len(log)
    return out
