"""``smajoint identify --targets paper``: the same fit, to the numbers the paper reports.

The residual is one entry per reported number (Section 4.2-4.4: Fig. 8's peak and final angle,
Fig. 9's RMSE and response times, Fig. 10-11's RMSE and peak errors), each divided by the
tolerance it is asked to meet, so the weights say how much each number counts. Every candidate
runs all four experiments as batched variants (``smajoint_mj.experiments.batch.run_batch``), spread over the
workers. The metrics of a closed loop are not smooth in the parameters (a PWM race between two
wires moves switching instants), so the finite-difference step is 3 %, not 0.2 %.
"""
from __future__ import annotations

import numpy as np

from smajoint_mj.core.params import JointParams
from smajoint_mj.experiments.paper import PAPER_VALUES
from smajoint_mj.studies.identify.fit import FitParam, Problem

# (run key, metric, tolerance in the metric's unit): a residual of 1 = one tolerance off.
PAPER_TARGETS: tuple[tuple[str, str, float], ...] = (
    ("open-loop", "peak_angle_deg", 1.0),
    ("open-loop", "final_angle_deg", 1.0),
    ("step", "rmse_deg", 0.2),
    ("step", "response_time_increase_1_s", 0.1),
    ("step", "response_time_decrease_s", 0.1),
    ("step", "response_time_increase_2_s", 0.1),
    ("sine-0.05", "rmse_deg", 0.2),
    ("sine-0.05", "peak_abs_error_deg", 1.0),
    ("sine-0.1", "rmse_deg", 0.2),
    ("sine-0.1", "peak_abs_error_deg", 1.0),
)
PAPER_FIT = ("wire.max_recoverable_strain,thermal.h0_forced_w_m2_c,drive.efficiency,"
             "wire.transformation_shift_c")
TARGET_REL_STEP = 0.03
RUNS = (("open-loop", None), ("step", None), ("sine-0.05", 0.05), ("sine-0.1", 0.1))


def _run(args):
    from smajoint_mj.core import signals
    from smajoint_mj.experiments.batch import run_batch

    key, freq, variants = args
    name = key.split("-0")[0] if key.startswith("sine") else key
    # the paper's runs as the paper made them: no thermal guard (its open loop holds full power 2 s)
    return [r.metrics for r in run_batch(name, variants, freq=freq, on_tick=lambda k: signals.check_stop(),
                                         guard=False)]


def paper_metrics(variants: list[JointParams], executor) -> list[dict[str, dict[str, float]]]:
    """Per variant: {run key: metrics} of the four paper experiments, through ``executor`` (its
    ``jobs`` decide the chunks)."""
    jobs = executor.jobs
    size = max(1, -(-len(variants) // max(1, jobs // len(RUNS) or 1)))
    tasks, where = [], []
    for key, freq in RUNS:
        for s in range(0, len(variants), size):
            tasks.append((key, freq, variants[s:s + size]))
            where.append((key, s))
    results = executor.map(_run, tasks)
    out: list[dict[str, dict[str, float]]] = [{} for _ in variants]
    for (key, s), metrics in zip(where, results):
        for j, m in enumerate(metrics):
            out[s + j][key] = m
    return out


def target_residuals(metrics: dict[str, dict[str, float]]) -> np.ndarray:
    r = []
    for key, metric, tol in PAPER_TARGETS:
        ours = metrics[key].get(metric, np.nan)
        paper = PAPER_VALUES[key][metric][0]
        r.append((ours - paper) / tol if np.isfinite(ours) else 10.0)  # an undefined metric: far off
    return np.array(r)


def target_problem(base: JointParams, fit: list[FitParam], executor) -> Problem:
    """Every Jacobian's runs go through ``executor`` (the command's: its workers serve every one)."""
    def evaluate(variants):
        ms = paper_metrics(variants, executor)
        return [target_residuals(m) for m in ms], ms

    return Problem(base, fit, evaluate, rel_step=TARGET_REL_STEP)


def target_table(metrics_before, metrics_after) -> list[dict]:
    rows = []
    for key, metric, tol in PAPER_TARGETS:
        paper, source = PAPER_VALUES[key][metric]
        rows.append({"run": key, "metric": metric, "paper": paper, "source": source, "tolerance": tol,
                     "before": metrics_before[key].get(metric), "after": metrics_after[key].get(metric),
                     "residual_after": metrics_after[key].get(metric, np.nan) - paper})
    return rows
