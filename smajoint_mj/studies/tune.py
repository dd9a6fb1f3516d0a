"""``smajoint tune``: a controller's gains optimised for one experiment on the twin.

Objective (lower is better), from one run of the experiment on the design parameters::

    J = RMSE + peak error + TEMP_WEIGHT * max(0, peak wire temperature - limit)
          + STRESS_WEIGHT * max(0, peak wire stress - STRESS_LIMIT_MPA)

with the peak error taken after the cold start (the first 2 s) on the sines, and as the
largest overshoot on the staircase (its error right at a step is the step itself, whatever
the controller). All in degrees; the temperature penalty is TEMP_WEIGHT deg per kelvin.

Search: the cross-entropy method over the gains that have a search range in the controller's
registry entry (log-uniform where the range spans more than a decade and starts above 0).
Generation 0 is the starting gains plus random candidates; each next generation is drawn
around the best quarter of all candidates so far. Every generation is one batch of candidates
per worker process, each batch advancing all its candidates in one MuJoCo model
(:func:`smajoint_mj.experiments.batch.run_batch` with one gain per variant).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from controllers.registry import ControllerSpec
from controllers.registry import spec as controller_spec
from smajoint_mj.core.metrics import combine, wire_metrics
from smajoint_mj.core.params import JointParams

TEMP_WEIGHT = 1.0  # deg of objective per kelvin above the limit
TEMP_LIMIT_C = 110.0  # default: 10 K below the 120 C the wires must never reach
# Co-contraction shows as stress before it shows as heat: both wires pulling raise the stress, which
# raises the transformation temperatures (Eq. 5-8), which asks for more heat. Holding 30 deg needs
# ~200 MPa by the geometry alone (the antagonist stretched elastically, E_M a); gains that go well
# past it on the nominal twin are the ones that ratchet to 350-380 C on a plant that keeps more heat
# or under one count of ADC noise (docs/controllers.md: the benchmark). NiTi actuator wire is
# usually rated for ~170 MPa for long cycle life, so 300 MPa is a loose ceiling, not a design point.
STRESS_LIMIT_MPA = 300.0
STRESS_WEIGHT = 0.01  # deg of objective per MPa above the limit (100 MPa over costs 1 deg)
MAX_BATCH = 32  # candidates per MuJoCo model


def objective(m: dict, experiment: str, temp_limit_c: float = TEMP_LIMIT_C) -> float:
    peak = m.get("overshoot_max_deg") if experiment == "step" else m.get("peak_abs_error_after_start_deg")
    j = m["rmse_deg"] + (peak if peak is not None and math.isfinite(peak) else 0.0)
    j += TEMP_WEIGHT * max(0.0, m["peak_temp_c"] - temp_limit_c)
    j += STRESS_WEIGHT * max(0.0, m.get("peak_stress_mpa", 0.0) - STRESS_LIMIT_MPA)
    return float(j) if math.isfinite(j) else math.inf


def batched_controller(s: ControllerSpec, gain_sets: list[dict], params: JointParams):
    """One controller object whose gains are arrays, one entry per candidate."""
    full = [s.check(g) for g in gain_sets]
    arrays = {k: np.array([g[k] for g in full]) for k in full[0]}
    return s.make(params, **arrays)


def _eval_chunk(task) -> list[dict]:
    """Run one batch of candidates (a worker process); metrics of each, objective included."""
    from smajoint_mj.core import signals
    from smajoint_mj.experiments.batch import run_batch

    name, gain_sets, experiment, params, duration, freq, temp_limit, warmup_s = task
    controller = batched_controller(controller_spec(name), gain_sets, params)
    runs = run_batch(experiment, [params] * len(gain_sets), duration=duration, freq=freq, controller=controller,
                     on_tick=lambda k: signals.check_stop(), warmup_s=warmup_s)
    out = []
    for r in runs:
        m = combine(r.metrics, wire_metrics(r.recording, params))
        m["objective"] = objective(m, experiment, temp_limit)
        out.append(m)
    return out


def evaluate(name: str, gain_sets: list[dict], experiment: str, params: JointParams, duration=None, freq=None,
             jobs: int | None = None, temp_limit_c: float = TEMP_LIMIT_C, progress=None,
             ray: str | None = None, executor=None, warmup_s: float | None = None) -> list[dict]:
    """Metrics (with ``objective``) of every gain set, in order, in batches through ``executor``
    (:class:`smajoint_mj.studies.executor.Executor`; default: one for this call, from ``jobs`` and
    ``ray``). The batches depend only on the executor's ``jobs`` and the gain sets, never on where
    they run: the same ``jobs`` gives the same numbers. ``progress(n)`` as n candidates finish.
    ``warmup_s``: each run's warm-up (the metrics, and so the objective, over the reference's time)."""
    from smajoint_mj.studies.executor import using

    with using(executor, jobs, ray) as ex:
        n_jobs = max(1, min(ex.jobs, len(gain_sets)))
        size = max(1, min(MAX_BATCH, math.ceil(len(gain_sets) / n_jobs)))
        tasks = [(name, gain_sets[i:i + size], experiment, params, duration, freq, temp_limit_c, warmup_s)
                 for i in range(0, len(gain_sets), size)]
        done = ex.map(_eval_chunk, tasks, (lambda i: progress(len(tasks[i][1]))) if progress else None)
    return [m for chunk in done for m in chunk]


@dataclass
class TuneResult:
    controller: str
    experiment: str
    start: dict[str, float]
    start_metrics: dict
    best: dict[str, float]
    best_metrics: dict
    history: list[dict] = field(default_factory=list)  # one row per candidate: generation, gains, objective


class _Space:
    """The searched gains, mapped to [0, 1] (log where the range spans more than a decade)."""

    def __init__(self, s: ControllerSpec, only: list[str] | None = None) -> None:
        self.names = [k for k, g in s.gains.items() if g.search and (only is None or k in only)]
        self.lo = np.array([s.gains[k].search[0] for k in self.names])
        self.hi = np.array([s.gains[k].search[1] for k in self.names])
        self.log = (self.lo > 0) & (self.hi / np.where(self.lo > 0, self.lo, 1) > 10)

    def _logs(self):
        lo = np.where(self.log, self.lo, 1.0)  # placeholders where the axis is linear
        return np.log(lo), np.log(np.where(self.log, self.hi, np.e))

    def to_unit(self, gains: dict) -> np.ndarray:
        x = np.clip(np.array([gains[k] for k in self.names], float), self.lo, self.hi)
        lin = (x - self.lo) / (self.hi - self.lo)
        l0, l1 = self._logs()
        lg = (np.log(np.where(self.log, x, 1.0)) - l0) / (l1 - l0)
        return np.where(self.log, lg, lin)

    def from_unit(self, u: np.ndarray) -> dict:
        u = np.clip(u, 0.0, 1.0)
        l0, l1 = self._logs()
        x = np.where(self.log, np.exp(l0 + u * (l1 - l0)), self.lo + u * (self.hi - self.lo))
        return {k: float(f"{v:.4g}") for k, v in zip(self.names, x)}


def tune(name: str, experiment: str, params: JointParams, start: dict | None = None, generations: int = 4,
         population: int = 16, seed: int = 0, duration=None, freq=None, jobs: int | None = None,
         temp_limit_c: float = TEMP_LIMIT_C, only: list[str] | None = None, progress=None,
         ray: str | None = None, executor=None, warmup_s: float | None = None) -> TuneResult:
    """Cross-entropy search of controller ``name``'s gains; see the module docstring. Every
    generation is one map of ``executor`` (default: one for the whole search, from ``jobs`` and
    ``ray``), so its workers serve all generations."""
    from smajoint_mj.studies.executor import using

    with using(executor, jobs, ray) as ex:
        return _tune(name, experiment, params, start, generations, population, seed, duration, freq,
                     temp_limit_c, only, progress, ex, warmup_s)


def _tune(name, experiment, params, start, generations, population, seed, duration, freq, temp_limit_c, only,
          progress, ex, warmup_s=None) -> TuneResult:
    s = controller_spec(name)
    space = _Space(s, only)
    if not space.names:
        raise ValueError(f"controller '{name}' has no gains to tune")
    base = s.check(start or {})
    fixed = {k: v for k, v in base.items() if k not in space.names}
    rng = np.random.default_rng(seed)
    cands_u = [space.to_unit(base)] + [rng.uniform(0, 1, len(space.names)) for _ in range(population - 1)]
    history: list[dict] = []
    scored: list[tuple[float, dict, dict]] = []
    start_metrics = None
    for gen in range(generations):
        gains = [{**fixed, **space.from_unit(u)} for u in cands_u]
        if gen == 0:
            gains[0] = dict(base)  # the starting point exactly as given
        metrics = evaluate(name, gains, experiment, params, duration, freq, temp_limit_c=temp_limit_c,
                           progress=progress, executor=ex, warmup_s=warmup_s)
        if gen == 0:
            start_metrics = metrics[0]
        for g, m in zip(gains, metrics):
            history.append({"generation": gen, **{k: g[k] for k in space.names}, "objective": m["objective"],
                            "rmse_deg": m["rmse_deg"], "peak_temp_c": m["peak_temp_c"]})
            scored.append((m["objective"], g, m))
        scored.sort(key=lambda x: x[0])
        elite = np.array([space.to_unit(g) for _, g, _ in scored[:max(2, population // 4)]])
        mean, std = elite.mean(axis=0), np.maximum(elite.std(axis=0), 0.03)
        cands_u = [rng.normal(mean, std) for _ in range(population)]
    best_j, best, best_m = scored[0]
    return TuneResult(name, experiment, base, start_metrics, best, best_m, history)


def gains_toml(result: TuneResult, note: str = "") -> str:
    """The tuned gains as a file ``--controller-params`` takes ([controller] table)."""
    lines = [f"# smajoint tune: {result.controller} on {result.experiment}{note}",
             f"# objective {result.best_metrics['objective']:.4g} (start {result.start_metrics['objective']:.4g}); "
             f"rmse {result.best_metrics['rmse_deg']:.3f} deg, peak temperature "
             f"{result.best_metrics['peak_temp_c']:.1f} C",
             "[controller]", f'name = "{result.controller}"']
    for k, v in result.best.items():
        if math.isfinite(v):
            lines.append(f"{k} = {v:.6g}")
    return "\n".join(lines) + "\n"
