"""The fit: bounded least squares on normalised parameters, a batched finite-difference Jacobian,
and the statistics that say which parameters the data determine.

Optimiser: ``scipy.optimize.least_squares`` (trust-region reflective, bounds). The objective is a
sum of squared angle residuals of a smooth model with a handful of parameters, which is what a
Gauss-Newton / trust-region method is built for: it converges in a few Jacobians, and the
Jacobian it ends with is the one the standard errors need. CMA-ES would need hundreds of
evaluations for six parameters and gives no covariance. The Jacobian is computed here, not by
scipy: each evaluation runs the point and its k forward-difference neighbours as k + 1 variants
of one batched model (and over all cores), so a Jacobian costs one batched run.

Parameters are fitted as z = (x - x_start) / scale (scale = abs(x_start), or a quarter of the
bounds' width where the start is 0), so one step size and one tolerance fit them all.
"""
from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from smajoint_mj.core.params import SECTIONS, JointParams, ParamError

# The default set: what an angle log of `smajoint excite` determines (docs/identification.md).
# key: (lower, upper) bound, in the key's own unit.
DEFAULT_FIT: dict[str, tuple[float, float]] = {
    "wire.max_recoverable_strain": (0.004, 0.05),  # eps_L: the settled angles
    "thermal.h0_forced_w_m2_c": (15.0, 400.0),  # fan-on cooling time constant
    "wire.transformation_shift_c": (-25.0, 25.0),  # when the joint starts and stops moving
    "drive.efficiency": (0.2, 1.5),  # heating rate: the delay before the joint moves
    "thermal.h0_natural_w_m2_c": (5.0, 200.0),  # fan-off cooling
    "wire.damping_n_s_per_m": (0.1, 40.0),  # the wire's damping (b1, b2): how fast the pulley follows
}
# Bounds for other keys worth fitting; any float key of `smajoint params` works with KEY=LO:HI.
KNOWN_BOUNDS: dict[str, tuple[float, float]] = {
    **DEFAULT_FIT,
    "wire.prestress_mpa": (0.0, 300.0),
    "wire.stress_coeff_austenite_mpa_per_c": (3.0, 60.0),
    "wire.stress_coeff_martensite_mpa_per_c": (3.0, 60.0),
    "wire.young_austenite_gpa": (20.0, 150.0),
    "wire.young_martensite_gpa": (5.0, 80.0),
    "wire.specific_heat_j_per_kg_c": (200.0, 3000.0),
    "wire.resistance_ohm_per_m": (3.0, 50.0),
    "thermal.h2_forced_w_m2_c3": (0.0, 0.02),
}
REL_STEP = 2e-3  # forward-difference step in z (relative to scale)
DETERMINED_REL_WIDTH = 0.10  # a parameter whose 95 % half-interval exceeds 10 % of its value is not determined
CORRELATION_LIMIT = 0.99  # beyond this, two parameters move the angle the same way: only a combination is known
Z95 = 1.959964
MAX_RESTARTS = 3
RESTART_GAIN = 1e-3  # restart while a run of the solver still lowers the cost by more than 0.1 %


@dataclass(frozen=True)
class FitParam:
    key: str
    start: float
    lo: float
    hi: float

    @property
    def scale(self) -> float:
        return abs(self.start) if self.start != 0 else (self.hi - self.lo) / 4

    @property
    def reference(self) -> float:
        """What a relative interval is measured against (a zero start has no relative scale)."""
        return abs(self.start) if self.start != 0 else (self.hi - self.lo) / 2


def _float_fields() -> dict[str, dataclasses.Field]:
    out = {}
    base = JointParams()
    for s in SECTIONS:
        for f in dataclasses.fields(getattr(base, s)):
            if isinstance(getattr(getattr(base, s), f.name), float):
                out[f"{s}.{f.name}"] = f
    return out


def parse_fit(spec: str | None, start: JointParams) -> list[FitParam]:
    """``KEY,KEY=LO:HI,...`` (None: the default set) -> the parameters, checked against ``start``."""
    items = list(DEFAULT_FIT) if not spec else [s.strip() for s in spec.split(",") if s.strip()]
    if not items:
        raise ParamError("--fit: no parameter given")
    fields = _float_fields()
    out, seen = [], set()
    for item in items:
        key, _, bounds = item.partition("=")
        key = key.strip()
        if key not in fields:
            raise ParamError(f"--fit: unknown parameter '{key}' (any number key of `smajoint params`)")
        if key in seen:
            raise ParamError(f"--fit: '{key}' given twice")
        seen.add(key)
        section, name = key.split(".")
        x0 = float(getattr(getattr(start, section), name))
        if bounds:
            try:
                lo, hi = (float(v) for v in bounds.split(":"))
            except ValueError:
                raise ParamError(f"--fit: bounds of '{key}' must be LO:HI, got '{bounds}'") from None
        elif key in KNOWN_BOUNDS:
            lo, hi = KNOWN_BOUNDS[key]
        elif x0 > 0:
            lo, hi = x0 / 4, x0 * 4
        else:
            raise ParamError(f"--fit: '{key}' starts at {x0:g}: give its bounds as {key}=LO:HI")
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ParamError(f"--fit: bounds of '{key}' must be finite with LO < HI, got {lo:g}:{hi:g}")
        if not lo <= x0 <= hi:
            raise ParamError(f"--fit: bounds {lo:g}:{hi:g} of '{key}' exclude its start {x0:g}")
        out.append(FitParam(key, x0, lo, hi))
    return out


def with_values(base: JointParams, fit: list[FitParam], x) -> JointParams:
    return base.with_overrides({p.key: float(v) for p, v in zip(fit, x)}, origin="fit")


@dataclass
class Evaluation:
    z: np.ndarray
    residual: np.ndarray  # the objective's residual vector at z
    jacobian: np.ndarray  # d residual / d z, (len(residual), k)
    extra: object = None  # what the problem wants to keep (traces, metrics)
    steps: np.ndarray | None = None  # the forward-difference step of each parameter, in z


@dataclass
class Problem:
    """What is fitted: ``evaluate(variants) -> (residual vectors, extras)`` for a list of parameter sets."""

    base: JointParams
    fit: list[FitParam]
    evaluate: Callable[[list[JointParams]], tuple[list[np.ndarray], list[object]]]
    segments: list[tuple[str, int]] = field(default_factory=list)  # (name, length) of the residual's parts
    rel_step: float = REL_STEP


class Objective:
    """fun / jac for least_squares; each new point is one batched run of the point and its k neighbours."""

    def __init__(self, problem: Problem, on_eval: Callable[[], None] | None = None) -> None:
        self.p = problem
        self.fit = problem.fit
        self.lb = np.array([(q.lo - q.start) / q.scale for q in self.fit])
        self.ub = np.array([(q.hi - q.start) / q.scale for q in self.fit])
        self.cache: dict[bytes, Evaluation] = {}
        self.history: list[Evaluation] = []
        self.on_eval = on_eval
        self.model_evals = 0
        self.eval_wall_s = 0.0

    def x(self, z) -> np.ndarray:
        return np.array([q.start + q.scale * zi for q, zi in zip(self.fit, z)])

    def evaluate(self, z) -> Evaluation:
        z = np.asarray(z, float)
        key = z.tobytes()
        if key in self.cache:
            return self.cache[key]
        h = self.p.rel_step
        points = [z]
        steps = []
        for i in range(len(z)):
            step = h if z[i] + h <= self.ub[i] else -h  # stay inside the bounds
            zz = z.copy()
            zz[i] += step
            points.append(zz)
            steps.append(step)
        t0 = time.perf_counter()
        variants = [with_values(self.p.base, self.fit, self.x(q)) for q in points]
        residuals, extras = self.p.evaluate(variants)
        self.eval_wall_s += time.perf_counter() - t0
        self.model_evals += len(points)
        r0 = residuals[0]
        jac = np.column_stack([(residuals[i + 1] - r0) / steps[i] for i in range(len(z))]) if len(z) else \
            np.zeros((len(r0), 0))
        ev = Evaluation(z, r0, jac, extras[0], np.array(steps))
        self.cache[key] = ev
        self.history.append(ev)
        if self.on_eval is not None:
            self.on_eval()
        return ev

    def central_jacobian(self, ev: Evaluation) -> np.ndarray:
        """The Jacobian at ``ev`` by central differences: one more batched run of the k points z - h.

        Forward differences are fine for the solver's steps, but their O(h) error separates
        parameters that the model only sees in combination (R and the drive efficiency enter only
        as eta / R, one linearly, one as 1 / R): the statistics need the O(h^2) difference.
        """
        points, cols = [], []
        for i, step in enumerate(ev.steps):
            zz = ev.z.copy()
            zz[i] -= step
            if self.lb[i] <= zz[i] <= self.ub[i]:
                points.append(zz)
                cols.append(i)
        jac = ev.jacobian.copy()
        if not points:
            return jac
        t0 = time.perf_counter()
        residuals, _ = self.p.evaluate([with_values(self.p.base, self.fit, self.x(q)) for q in points])
        self.eval_wall_s += time.perf_counter() - t0
        self.model_evals += len(points)
        for i, r_minus in zip(cols, residuals):
            r_plus = ev.residual + ev.steps[i] * ev.jacobian[:, i]
            jac[:, i] = (r_plus - r_minus) / (2 * ev.steps[i])
        return jac

    def fun(self, z):
        return self.evaluate(z).residual

    def jac(self, z):
        return self.evaluate(z).jacobian


@dataclass
class FitResult:
    fit: list[FitParam]
    start: Evaluation
    best: Evaluation
    x: np.ndarray
    converged: bool
    message: str
    n_evals: int
    model_evals: int
    wall_s: float
    eval_wall_s: float
    stats: dict


def run_fit(problem: Problem, max_evals: int = 30, on_eval=None) -> FitResult:
    from scipy.optimize import least_squares

    obj = Objective(problem, on_eval)
    z0 = np.zeros(len(problem.fit))
    t0 = time.perf_counter()
    start = obj.evaluate(z0)
    converged, message = False, ""
    z, previous = z0, float(start.residual @ start.residual)
    try:
        # A trust region that shrank on a kink of the hysteresis can stop the solver short of the
        # minimum (xtol): restart from the best point with a fresh region while that still gains.
        for _ in range(MAX_RESTARTS + 1):
            budget = max_evals - len(obj.history) + 1
            if budget < 2:
                message = "the evaluation limit was reached"
                break
            res = least_squares(obj.fun, z, jac=obj.jac, bounds=(obj.lb, obj.ub), method="trf", x_scale=1.0,
                                max_nfev=budget, xtol=1e-4, ftol=1e-5, gtol=1e-8)
            message = res.message
            best = min(obj.history, key=lambda e: float(e.residual @ e.residual))
            cost = float(best.residual @ best.residual)
            if res.status == 0:  # its evaluation limit
                break
            if cost >= previous * (1 - RESTART_GAIN):
                converged = True
                break
            z, previous = best.z, cost
        else:
            converged = True
    except ParamError as err:  # a variant the model refuses (e.g. a time step too large for it)
        message = f"stopped: {err}"
    best = min(obj.history, key=lambda e: float(e.residual @ e.residual))  # least_squares' x or better
    if len(best.z):
        best = dataclasses.replace(best, jacobian=obj.central_jacobian(best))
    wall = time.perf_counter() - t0
    stats = statistics(problem, best)
    return FitResult(problem.fit, start, best, obj.x(best.z), converged, message, len(obj.history),
                     obj.model_evals, wall, obj.eval_wall_s, stats)


def autocorrelation_time(r: np.ndarray) -> float:
    """1 + 2 sum of the residual's autocorrelation over the lags before it first turns negative.

    Residuals of one log are not independent (an ADC count held for many ticks, a model error
    that lasts a pulse), so the naive covariance would be too narrow by about this factor.
    """
    r = r - r.mean()
    n = len(r)
    if n < 4 or not r.any():
        return 1.0
    f = np.fft.rfft(r, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[:n]
    acf = acf / acf[0]
    tau = 1.0
    for lag in range(1, n // 4):
        if acf[lag] <= 0:
            break
        tau += 2 * acf[lag]
    return float(tau)


def statistics(problem: Problem, ev: Evaluation) -> dict:
    """Standard errors, 95 % intervals, correlations, and which parameters are not determined (why)."""
    fit = problem.fit
    r, J = ev.residual, ev.jacobian
    n, k = len(r), len(fit)
    dof = max(1, n - k)
    s2 = float(r @ r) / dof
    if problem.segments:
        taus, lens, i = [], [], 0
        for _, length in problem.segments:
            taus.append(autocorrelation_time(r[i:i + length]))
            lens.append(length)
            i += length
        tau = float(np.average(taus, weights=lens))
    else:
        tau = 1.0
    scale = np.array([q.scale for q in fit])
    col = np.linalg.norm(J, axis=0)
    if k:
        _, S, Vt = np.linalg.svd(J, full_matrices=False)
        floor = max(S.max(), 1e-300) * 1e-10
        inv = 1.0 / np.maximum(S, floor) ** 2
        cov_z = (Vt.T * inv) @ Vt * s2 * tau
    else:
        cov_z = np.zeros((0, 0))
    var_z = np.diag(cov_z).copy()
    se = np.sqrt(np.maximum(var_z, 0)) * scale
    d = np.sqrt(np.maximum(var_z, 1e-300))
    corr = cov_z / np.outer(d, d) if k else cov_z
    x = np.array([q.start + q.scale * zi for q, zi in zip(fit, ev.z)])
    params, undetermined = [], {}
    for i, q in enumerate(fit):
        half = Z95 * se[i]
        ref = abs(x[i]) if q.start != 0 else max(abs(x[i]), q.reference * 0.1)
        reasons = []
        partners = [fit[j].key for j in range(k) if j != i and abs(corr[i, j]) > CORRELATION_LIMIT]
        if col[i] == 0 or not math.isfinite(half):
            reasons.append("the recorded angle does not change with it")
        elif partners:
            j = [p.key for p in fit].index(partners[0])
            reasons.append(f"moves the angle as {', '.join(partners)} does (correlation {corr[i, j]:+.3f}): "
                           "only a combination of them is determined")
        elif half > DETERMINED_REL_WIDTH * ref:
            reasons.append(f"its 95 % interval (+-{half:.3g}) is wider than {DETERMINED_REL_WIDTH:.0%} of "
                           f"{ref:.3g}: the logs hardly move the angle with it")
        at_bound = math.isclose(x[i], q.lo, rel_tol=1e-6, abs_tol=1e-12) or math.isclose(x[i], q.hi, rel_tol=1e-6,
                                                                                        abs_tol=1e-12)
        if at_bound:
            reasons.append(f"it ended at its bound ({q.lo:g}:{q.hi:g}): the data want it beyond")
        if reasons:
            undetermined[q.key] = "; ".join(reasons)
        params.append({"key": q.key, "start": q.start, "bounds": [q.lo, q.hi], "fitted": float(x[i]),
                       "std_error": float(se[i]), "ci95": [float(x[i] - half), float(x[i] + half)],
                       "determined": not reasons})
    return {"parameters": params, "correlation": corr.tolist(), "undetermined": undetermined,
            "residual_rms": math.sqrt(float(r @ r) / max(1, n)), "autocorrelation_time": tau,
            "samples": n, "noise_variance": s2}
