"""What the single and the vector environment share: configuration, domain randomisation, the
observation, the action, the reward and the safety check, over arrays of N sub-environments (N = 1 alone).

Only the plant differs between the two: :class:`~smajoint_mj.envs.env.JointEnv` steps a
:class:`~smajoint_mj.sim.plant.SimPlant`, :class:`~smajoint_mj.envs.vector.JointVectorEnv` a
:class:`~smajoint_mj.sim.plant.BatchPlant` (N joints in one world), both without actuation delay. Everything an episode
draws (parameters, reference, sensor noise, initial state) comes from the sub-environment's own generator in
one fixed order, so the same seed gives the same episode in either.

Reward per step (the defaults, :class:`RewardWeights`): a sum of costs, each >= 0 and bounded::

    r = -( 0.01 /deg^2 * min(|e|, e_max)^2  +  1.0 /J * E  +  0.1 /degC * sum_sides clip(T - 110 degC, 0, 40 degC) )

with e = theta_ref - theta (deg, the *measured* angle at the end of the step, as the paper's
metrics use), E the electrical energy both bundles drew during the step (J; Eq. 9 and 19's
power at the applied 8-bit duty, :func:`smajoint_mj.core.power.wire_power`) and T each bundle's temperature at the end of the step.
110 degC is above A_f = 98 degC (Table 2): a hotter wire gains no stroke, it only ages. The
scales make a 10 deg error and 10 degC over the limit cost 1 per step each, full duty on one side
0.1 (0.10 J). e_max = 90 deg + the largest reference (120 deg by default) is as far as a joint
inside its safety angle can be from any reference: the clip changes nothing before the episode
ends, it only makes the bound exact. So every step's reward lies in [-c_max, 0] with

    c_max = 0.01 e_max^2 + 1.0 E_full + 0.1 * 2 * (150 - 110)      (152.2 per step by default)

E_full the energy of both bundles at full duty for one step (:func:`worst_step_cost`).

``terminated`` (a safety violation, :class:`SafetyLimits`): a wire above 150 degC or the joint
beyond +-90 deg (true angle). Assumptions, not from the paper: trained NiTi wire loses its
memory well above A_f, and 90 deg keeps the model's wrap paths away from its 100 deg limit.
The step that ends an episode early also pays the ``termination`` term: c_max for each of the
episode's remaining steps. **Ending early never pays**, by construction: whatever a policy
would have done in the remaining steps, they would have cost at most c_max each, so the return
of an episode that ends early is at most that of any continuation of it to the end. The
termination term is the worst continuation's return, a number a critic can learn: it is c_max
times the steps left, which ``time_left=True`` puts in the observation. ``truncated``: the
episode's length (the reference's own by default) is reached; there is no reward past it (a
step after the end raises, :class:`EpisodeOver`).
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from smajoint_mj.core.params import SECTIONS, ZERO_C_K, JointParams, ParamError
from smajoint_mj.envs.references import check_name, default_length_s, make_reference, reference_bound_deg
from smajoint_mj.sim.joint import check_timestep

# Domain randomisation used with ``randomize=True`` (none by default). Each range is a
# plausible spread of a quantity the paper gives one value for or leaves open.
DEFAULT_RANDOMIZATION: dict[str, tuple[float, float]] = {
    "thermal.ambient_c": (15.0, 30.0),  # the lab's temperature (Table 2 T_0 = 20 degC)
    "thermal.h0_forced_w_m2_c": (60.0, 100.0),  # the fan's airflow: +-25 % of Table 2's h_0 = 80
    "wire.prestress_mpa": (40.0, 60.0),  # the adjustment units' preload (an assumption: 50 MPa)
    "wire.resistance_ohm_per_m": (11.0, 13.4),  # +-10 % of Table 2's R_0 = 12.2 ohm/m
    "drive.supply_voltage_v": (4.3, 4.7),  # the 4.5 V supply (Section 4.1) under load
    "wire.austenite_start_c": (77.0, 83.0),  # batch spread of Table 2's A_s = 80 degC
}

# Parameters all sub-environments of the vector env share: they shape the one compiled MuJoCo
# model (geometry, inertia, wire length, tendon damping, time step), or the one sensor model,
# control period and PWM resolution. The vector env refuses to randomise them; JointEnv does not.
SHARED_SECTIONS = ("joint", "sim", "control", "sensor")
SHARED_KEYS = ("wire.length_mm", "wire.damping_n_s_per_m", "drive.pwm_levels")


def is_shared(key: str) -> bool:
    return key.split(".", 1)[0] in SHARED_SECTIONS or key in SHARED_KEYS


@dataclass(frozen=True)
class RewardWeights:
    error_per_deg2: float = 0.01
    energy_per_j: float = 1.0
    over_temp_per_c: float = 0.1
    temp_limit_c: float = 110.0


@dataclass(frozen=True)
class SafetyLimits:
    temp_c: float = 150.0
    angle_deg: float = 90.0


class EpisodeOver(RuntimeError):
    """A step after the episode ended (terminated or truncated): there is nothing left to reward."""


REWARD_TERMS = ("tracking", "energy", "heat", "termination")  # info["reward_<term>"], each <= 0


def step_costs(error_deg, energy_j, temps_c, w: RewardWeights = RewardWeights(), s: SafetyLimits = SafetyLimits(),
               e_max_deg: float = math.inf) -> dict[str, np.ndarray]:
    """The three per-step costs (each >= 0, bounded: :func:`worst_step_cost`) for arrays of N:
    error (N,), energy (N,), temperatures (N, 2)."""
    e = np.minimum(np.abs(np.asarray(error_deg, float)), e_max_deg)
    over = np.clip(np.asarray(temps_c, float) - w.temp_limit_c, 0.0, max(s.temp_c - w.temp_limit_c, 0.0))
    return {"tracking": w.error_per_deg2 * np.square(e), "energy": w.energy_per_j * np.asarray(energy_j, float),
            "heat": w.over_temp_per_c * over.sum(axis=-1)}


def reward(error_deg, energy_j, temps_c, w: RewardWeights = RewardWeights(), s: SafetyLimits = SafetyLimits(),
           e_max_deg: float = math.inf) -> np.ndarray:
    """The step reward for arrays of N (without the termination term): minus the sum of :func:`step_costs`."""
    return -sum(step_costs(error_deg, energy_j, temps_c, w, s, e_max_deg).values())


def worst_step_cost(w: RewardWeights, s: SafetyLimits, e_max_deg: float, energy_full_j) -> np.ndarray:
    """c_max: the largest cost one step can have (the bound of :func:`step_costs`, term by term):
    the clipped error, both bundles at full duty for the whole step, both wires at the safety limit."""
    return (w.error_per_deg2 * e_max_deg**2 + w.energy_per_j * np.asarray(energy_full_j, float)
            + w.over_temp_per_c * 2.0 * max(s.temp_c - w.temp_limit_c, 0.0))


def violation(temps_c, theta_true_deg, s: SafetyLimits = SafetyLimits()) -> np.ndarray:
    """True where a sub-environment left its safe region (N,)."""
    return (np.asarray(temps_c) > s.temp_c).any(axis=-1) | (np.abs(theta_true_deg) > s.angle_deg)


def bundle_power_w(constants: np.ndarray, duty: np.ndarray) -> np.ndarray:
    """Electrical power of each bundle (all its wires) at ``duty``: Eq. 9's P with Eq. 19 (or PWM).

    ``constants`` is :class:`~smajoint_mj.core.sma.WireConstants` ``.array`` (fields x bundles),
    whose full-power row :func:`~smajoint_mj.core.power.wire_power` filled (drive efficiency
    included): the power the wire kernel heats with, the energy metric's law.
    """
    from smajoint_mj.core.power import duty_fraction
    from smajoint_mj.core.sma import C_FULL_POWER, C_N, C_PWM

    c = constants
    return c[C_N] * c[C_FULL_POWER] * duty_fraction(duty, c[C_PWM] > 0.5)


# --- the wires' thermal state: the safe duty (the held start: observer.py) --------------------------
def safe_duty(params: JointParams) -> float:
    """The duty that holds a wire at ``safe-bias-pi``'s bias at the pre-stress (its defaults:
    :meth:`controllers.cascade.SafeBiasPI.safe_bias`): ~53 degC on the nominal model, and below
    A_s even on a plant with half the design's convection (0.20 by default). The symmetric
    action's zero."""
    from controllers.cascade import SafeBiasPI

    law = SafeBiasPI(params)
    si, heat = law.si, law.heat
    t = law.safe_bias(np.array([si.As + si.prestress / si.C_A - float(law.margin)]))
    return float(heat.quantize(heat.duty_for_power(heat.conductance(t) * (t - heat.t_ambient)))[0])


# --- domain randomisation ------------------------------------------------------------------
def _field(base: JointParams, key: str) -> dataclasses.Field:
    section, _, name = key.partition(".")
    if section not in SECTIONS or not name:
        raise ParamError(f"randomize: '{key}' is not a parameter (use section.key, see `smajoint params`)")
    known = {f.name: f for f in dataclasses.fields(getattr(base, section))}
    if name not in known:
        raise ParamError(f"randomize: unknown key '{key}' (see `smajoint params`)")
    return known[name]


def _kind(base: JointParams, key: str) -> type:
    section, _, name = key.partition(".")
    return type(getattr(getattr(base, section), name))


def check_ranges(base: JointParams, ranges: Mapping[str, Any] | None, vector: bool = False) -> dict[str, tuple]:
    """The randomisation ranges ``{"section.key": (lo, hi)}``, each checked; one-line ParamError.

    Both ends must be valid values of the parameter (``JointParams.with_overrides``: type,
    sign, relations with the other parameters, and a parameter's physical bounds where
    params.py declares them as ``bounds`` metadata), stable at the time step
    (``joint.check_timestep``), and ``lo <= hi``. In the vector env, parameters that all
    sub-environments share (:data:`SHARED_SECTIONS`, :data:`SHARED_KEYS`) are refused.
    """
    out: dict[str, tuple] = {}
    for key, spec in (ranges or {}).items():
        f = _field(base, key)
        kind = _kind(base, key)
        where = f"randomize {key}"
        if kind not in (int, float):
            raise ParamError(f"{where}: only numeric parameters can be randomised ({key} is a {kind.__name__})")
        try:
            lo, hi = (float(v) for v in spec)
        except (TypeError, ValueError):
            raise ParamError(f"{where}: expects a range (lo, hi), got {spec!r}") from None
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ParamError(f"{where}: expects finite lo <= hi, got ({lo:g}, {hi:g})")
        if vector and is_shared(key):
            raise ParamError(f"{where}: the vector env shares this parameter between its sub-environments "
                             "(one MuJoCo model); randomise it with JointEnv, or set it for all")
        bounds = f.metadata.get("bounds")
        if bounds is not None and not (bounds[0] <= lo and hi <= bounds[1]):
            raise ParamError(f"{where}: ({lo:g}, {hi:g}) is outside the parameter's bounds "
                             f"[{bounds[0]:g}, {bounds[1]:g}]")
        if kind is int:
            lo, hi = math.ceil(lo), math.floor(hi)
            if lo > hi:
                raise ParamError(f"{where}: no integer in the range")
        for v in (lo, hi):
            variant = base.with_overrides({key: kind(v)}, origin=where)
            try:
                check_timestep(variant)
            except ParamError as err:
                raise ParamError(f"{where} = {kind(v)!r}: {err}") from None
        out[key] = (kind(lo), kind(hi))
    return out


def sample_params(base: JointParams, ranges: Mapping[str, tuple], rng: np.random.Generator) -> tuple[JointParams, dict]:
    """A parameter set drawn from ``ranges`` (one draw per key, in sorted key order)."""
    overrides: dict[str, Any] = {}
    for key in sorted(ranges):
        lo, hi = ranges[key]
        overrides[key] = int(rng.integers(lo, hi + 1)) if isinstance(lo, int) else float(rng.uniform(lo, hi))
    if not overrides:
        return base, {}
    p = base.with_overrides(overrides, origin="randomize")
    check_timestep(p)
    return p, overrides


# --- configuration ---------------------------------------------------------------------------
ACTIONS = ("symmetric", "duty")


@dataclass(frozen=True)
class EnvConfig:
    """Everything a ``Joint-v0`` is made with (the keyword arguments of ``gymnasium.make``)."""

    params: JointParams = field(default_factory=JointParams)
    reference: str = "random"
    episode_s: float | None = None  # None: the reference's own length (references.default_length_s)
    history: int = 4  # past measured angles and past duty pairs in the observation
    history_stride: int = 1  # steps between two of them (history 8 x stride 25: the last 2 s)
    observer: bool = False  # add the wire-model observer's estimate (what a board can know)
    preview_s: tuple[float, ...] = ()  # add the reference this far ahead (s)
    time_left: bool = False  # add the share of the episode left
    privileged: bool = False  # add the true wire state (not available on hardware)
    normalize: bool = False  # observations scaled to about [-1, 1] (OBS_SCALES)
    action: str = "symmetric"  # "symmetric": [-1, 1], 0 = safe_duty; "duty": [0, 1], the duties
    fan_action: bool = False  # a third action: the fan, on at >= the action's middle (else always on, Section 4)
    residual: str | None = None  # a base controller ("pi"): the action corrects its duties (envs/residual.py)
    residual_gains: Mapping[str, float] = field(default_factory=dict)  # the base's gains over its defaults
    residual_scale: float = 0.25  # the largest correction, duty
    random_start: bool = True  # each wire starts held at a duty drawn in [0, safe_duty] (False: cold)
    randomize: Mapping[str, tuple] = field(default_factory=dict)  # checked ranges
    amp_deg: float = 30.0  # random references stay within +-amp (Section 4.4's 30 deg)
    success_rmse_deg: float = 2.0  # info["is_success"]: the episode's tracking RMSE so far at most this
    weights: RewardWeights = RewardWeights()
    safety: SafetyLimits = SafetyLimits()

    @classmethod
    def make(cls, params: JointParams | None = None, reference: str = "random", episode_s: float | None = None,
             history: int = 4, history_stride: int = 1, observer: bool = False, preview_s=(),
             time_left: bool = False, privileged: bool = False, normalize: bool = False, action: str = "symmetric",
             fan_action: bool = False, residual: str | None = None, residual_gains: Mapping | None = None,
             residual_scale: float = 0.25, random_start: bool = True, randomize=None, amp_deg: float = 30.0,
             success_rmse_deg: float = 2.0, weights: RewardWeights | Mapping | None = None,
             safety: SafetyLimits | Mapping | None = None, vector: bool = False) -> EnvConfig:
        from smajoint_mj.envs.residual import check_residual

        params = params if params is not None else JointParams()
        if not isinstance(params, JointParams):
            params = JointParams().with_overrides(dict(params), origin="params")
        check_timestep(params)
        check_name(reference)
        if episode_s is not None:
            check_episode_s(episode_s, "episode_s")
        for name, v in (("history", history), ("history_stride", history_stride)):
            if isinstance(v, bool) or not (isinstance(v, (int, np.integer)) and v >= 1):
                raise ParamError(f"{name} must be an integer >= 1, got {v!r}")
        try:
            preview = tuple(float(t) for t in np.atleast_1d(np.asarray(preview_s, float)))
        except (TypeError, ValueError):
            preview = (math.nan,)
        if not all(math.isfinite(t) and t > 0 for t in preview):
            raise ParamError(f"preview_s must be positive times in s, got {preview_s!r}")
        if action not in ACTIONS:
            raise ParamError(f"action must be one of {', '.join(ACTIONS)}, got {action!r}")
        residual, residual_gains, residual_scale = check_residual(residual, residual_gains, residual_scale)
        if residual is not None and action != "symmetric":
            raise ParamError(f"residual: the action is a correction in [-1, 1] (action='symmetric'), not {action!r}")
        if not (0 < amp_deg <= 90):
            raise ParamError(f"amp_deg must be in (0, 90], got {amp_deg!r}")
        if not (math.isfinite(success_rmse_deg) and success_rmse_deg > 0):
            raise ParamError(f"success_rmse_deg must be > 0, got {success_rmse_deg!r}")
        ranges = DEFAULT_RANDOMIZATION if randomize is True else (randomize or {})
        weights = weights if isinstance(weights, RewardWeights) else RewardWeights(**(weights or {}))
        safety = safety if isinstance(safety, SafetyLimits) else SafetyLimits(**(safety or {}))
        for name, v in [*dataclasses.asdict(weights).items(), *dataclasses.asdict(safety).items()]:
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):  # costs >= 0: the bound needs it
                raise ParamError(f"{name} must be a finite number >= 0, got {v!r}")
        return cls(params, reference, episode_s, int(history), int(history_stride), bool(observer), preview,
                   bool(time_left), bool(privileged), bool(normalize), action, bool(fan_action), residual,
                   residual_gains, residual_scale, bool(random_start),
                   check_ranges(params, ranges, vector), float(amp_deg), float(success_rmse_deg), weights, safety)

    def substeps(self, p: JointParams) -> int:
        """Physics steps per env step: one control period, rounded to whole time steps."""
        return max(1, round(p.control.period_s / p.sim.timestep_s))

    @property
    def dt(self) -> float:
        """One env step (s): the control period in whole physics steps of the base parameters."""
        return self.substeps(self.params) * self.params.sim.timestep_s

    @property
    def e_max_deg(self) -> float:
        """The largest error the tracking cost counts: a joint at its safety angle, the reference at its extreme."""
        return self.safety.angle_deg + reference_bound_deg(self.amp_deg)


def check_episode_s(v, where: str) -> float:
    if isinstance(v, bool) or not (isinstance(v, (int, float, np.integer, np.floating)) and math.isfinite(v) and v > 0):
        raise ParamError(f"{where} must be a positive number of seconds, got {v!r}")
    return float(v)


# --- actions -----------------------------------------------------------------------------------
def action_bounds(cfg: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
    dim = 3 if cfg.fan_action else 2
    lo = -1.0 if cfg.action == "symmetric" else 0.0
    return np.full(dim, lo, np.float32), np.ones(dim, np.float32)


def check_actions(actions, low: np.ndarray, high: np.ndarray, n: int | None) -> np.ndarray:
    """``actions`` as float (n, dim) (or (dim,) for ``n`` None), or a one-line ValueError: None, a wrong
    shape, NaN or a value outside [low, high] is refused, nothing is clipped or guessed."""
    shape = (low.size,) if n is None else (n, low.size)
    if actions is None:
        raise ValueError(f"action is None; expected an array of shape {shape} in [{low[0]:g}, {high[0]:g}]")
    try:
        a = np.asarray(actions, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"action {actions!r} is not an array of numbers of shape {shape}") from None
    if a.shape != shape:
        raise ValueError(f"action has shape {a.shape}, expected {shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"action has a non-finite entry: {np.array2string(a.reshape(-1)[:8], precision=3)}")
    if (a < low).any() or (a > high).any():
        raise ValueError(f"action outside [{low[0]:g}, {high[0]:g}]: "
                         f"{np.array2string(a.reshape(-1)[:8], precision=4)}")
    return a


def to_duties(a: np.ndarray, cfg: EnvConfig, zero_duty: float,
              base: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(duties (n, 2), fan on (n,)) of checked actions (n, dim). Symmetric: a = 0 is ``zero_duty``,
    -1 is off, 1 full duty, linear on each side of 0. Residual (``cfg.residual``): ``base`` (n, 2)
    is the base controller's duties and a the correction, ``clip(base + residual_scale a, 0, 1)``."""
    a = np.atleast_2d(a)
    if cfg.residual is not None:
        duties = np.clip(base + cfg.residual_scale * a[:, :2], 0.0, 1.0)
        fan = a[:, 2] >= 0.0 if cfg.fan_action else np.ones(len(a), bool)
    elif cfg.action == "symmetric":
        u = a[:, :2]
        duties = np.where(u >= 0.0, zero_duty + u * (1.0 - zero_duty), zero_duty * (1.0 + u))
        fan = a[:, 2] >= 0.0 if cfg.fan_action else np.ones(len(a), bool)
    else:
        duties = a[:, :2].copy()
        fan = a[:, 2] >= 0.5 if cfg.fan_action else np.ones(len(a), bool)
    return duties, fan


def to_actions(duties, cfg: EnvConfig, zero_duty: float, base: np.ndarray | None = None) -> np.ndarray:
    """The actions (float32, in the space) that ask for ``duties`` (..., 2) with the fan on: the inverse of
    :func:`to_duties`, for policies that compute duties (the paper's PI, ``FeedbackPolicy``); residual:
    the correction from ``base``, clipped to the bound."""
    d = np.clip(np.asarray(duties, float), 0.0, 1.0)
    if cfg.residual is not None:
        a, fan = (d - base) / cfg.residual_scale, 1.0
    elif cfg.action == "symmetric":
        a = np.where(d >= zero_duty, (d - zero_duty) / (1.0 - zero_duty), d / zero_duty - 1.0)
        fan = 1.0
    else:
        a, fan = d, 1.0
    if cfg.fan_action:
        a = np.concatenate([a, np.full(a.shape[:-1] + (1,), fan)], axis=-1)
    return np.clip(a, *action_bounds(cfg)).astype(np.float32)


# --- observations ------------------------------------------------------------------------------
TEMP_OBS_MAX_C = 1000.0
STRESS_OBS_MAX_MPA = 2000.0
PRIVILEGED = ("temp_left_c", "temp_right_c", "xi_left", "xi_right", "stress_left_mpa", "stress_right_mpa",
              "theta_true_deg")
ESTIMATED = ("temp_est_left_c", "temp_est_right_c", "xi_est_left", "xi_est_right", "stress_est_left_mpa",
             "stress_est_right_mpa")
# normalize=True: each entry becomes (x - offset) / scale, by the start of its name
OBS_SCALES = {  # (offset, scale)
    "theta": (0.0, 90.0),  # angles and the reference: +-90 deg (the safety angle) -> +-1
    "duty": (0.5, 0.5),  # [0, 1] -> [-1, 1]
    "temp": (20.0, 100.0),  # Table 2's T_0 = 20 degC -> 0, A_f = 98 degC -> ~0.8
    "xi": (0.5, 0.5),
    "stress": (0.0, 200.0),  # MPa: the 50 MPa pre-stress -> 0.25
    "time": (0.5, 0.5),
}


def preview_name(t: float) -> str:
    return f"theta_ref_deg_in_{round(t * 1000)}ms"


def observation_names(cfg: EnvConfig) -> list[str]:
    """The observation's entries, in order (the env's ``observation_names``). ``prev<j>`` is
    ``j * history_stride`` steps back."""
    h = cfg.history
    names = ["theta_deg", "theta_ref_deg"] + [preview_name(t) for t in cfg.preview_s]
    names += [f"theta_deg_prev{j}" for j in range(1, h + 1)]
    names += [f"duty_{side}_prev{j}" for j in range(1, h + 1) for side in ("left", "right")]
    names += ["duty_base_left", "duty_base_right"] if cfg.residual is not None else []
    names += list(ESTIMATED) if cfg.observer else []
    names += ["time_left"] if cfg.time_left else []
    return names + (list(PRIVILEGED) if cfg.privileged else [])


def _raw_bounds(name: str) -> tuple[float, float]:
    if name.startswith("theta"):  # the encoder's one turn
        return -180.0, 180.0
    if name.startswith(("duty", "xi", "time")):
        return 0.0, 1.0
    if name.startswith("temp"):  # far beyond the safety limit: an episode ends long before
        return -ZERO_C_K, TEMP_OBS_MAX_C
    return 0.0, STRESS_OBS_MAX_MPA  # stress: no compression; NiTi breaks near 1.5 GPa


def observation_scaling(cfg: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
    """(offset, scale) per entry: zeros and ones unless ``normalize``."""
    names = observation_names(cfg)
    if not cfg.normalize:
        return np.zeros(len(names)), np.ones(len(names))
    pairs = [OBS_SCALES[name.split("_", 1)[0]] for name in names]
    return np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])


def observation_bounds(cfg: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
    raw = np.array([_raw_bounds(name) for name in observation_names(cfg)])
    offset, scale = observation_scaling(cfg)
    return ((raw[:, 0] - offset) / scale).astype(np.float32), ((raw[:, 1] - offset) / scale).astype(np.float32)


class Episodes:
    """The episode bookkeeping of N sub-environments: what each drew, its clock, its histories,
    the observer's estimate, and the reward."""

    def __init__(self, cfg: EnvConfig, n: int) -> None:
        from smajoint_mj.envs.observer import WireObserver
        from smajoint_mj.envs.residual import ResidualBase

        self.cfg, self.n = cfg, n
        span = cfg.history * cfg.history_stride
        self.theta_hist = np.zeros((n, span))  # most recent first, every step
        self.duty_hist = np.zeros((n, span, 2))
        self.k = np.zeros(n, dtype=np.int64)  # env steps taken in the episode
        self.n_steps = np.ones(n, dtype=np.int64)
        self.max_steps: int | None = None  # a TimeLimit's (the vector env's max_episode_steps)
        self.period = np.full(n, cfg.dt)  # env step length (whole physics steps)
        self.refs: list[Callable[[float], float]] = [lambda t: 0.0] * n
        self.kinds = [""] * n
        self.overrides: list[dict] = [{} for _ in range(n)]
        self.ref_now = np.zeros(n)
        self.init_duty = np.zeros((n, 2))
        self.sq_error = np.zeros(n)  # the episode's sum of squared errors (deg^2)
        self.worst_cost = np.zeros(n)  # c_max of each sub-env's episode (worst_step_cost)
        self.zero_duty = safe_duty(cfg.params)  # of the design model: the action's meaning never depends on a draw
        self.observer = WireObserver(cfg.params, n) if cfg.observer else None
        self.base = ResidualBase(cfg.residual_gains, n) if cfg.residual is not None else None
        self.low, self.high = observation_bounds(cfg)
        self.offset, self.scale = observation_scaling(cfg)

    def draw(self, i: int, rng: np.random.Generator, options: Mapping | None, vector: bool) -> tuple[JointParams, int]:
        """Draw sub-env ``i``'s episode: (its parameters, its sensor-noise seed). Fixed order of draws."""
        from smajoint_mj.core.power import wire_power

        options = dict(options or {})
        unknown = set(options) - {"reference", "randomize", "episode_s"}
        if unknown:
            raise ParamError(f"reset options: unknown {', '.join(sorted(unknown))} (known: reference, randomize, episode_s)")
        cfg = self.cfg
        ranges = cfg.randomize
        if "randomize" in options:
            r = options["randomize"]
            ranges = check_ranges(cfg.params, DEFAULT_RANDOMIZATION if r is True else (r or {}), vector)
        name = check_name(options.get("reference", cfg.reference))
        length = options.get("episode_s", cfg.episode_s)
        length = default_length_s(name) if length is None else check_episode_s(length, "reset options: episode_s")
        params, self.overrides[i] = sample_params(cfg.params, ranges, rng)
        self.kinds[i], self.refs[i] = make_reference(name, rng, length, cfg.amp_deg)
        noise_seed = int(rng.integers(2**32))  # drawn always: the stream does not depend on the noise level
        start = rng.uniform(0.0, self.zero_duty, 2)  # drawn always too
        self.init_duty[i] = start if cfg.random_start else 0.0
        self.period[i] = cfg.substeps(params) * params.sim.timestep_s
        self.n_steps[i] = max(1, round(length / self.period[i]))
        if self.max_steps is not None:
            self.n_steps[i] = min(self.n_steps[i], self.max_steps)
        self.worst_cost[i] = worst_step_cost(cfg.weights, cfg.safety, cfg.e_max_deg,
                                             2.0 * float(wire_power(1.0, params)) * self.period[i])
        return params, noise_seed

    def start(self, i: int, theta_deg: float) -> None:
        self.k[i] = 0
        self.sq_error[i] = 0.0
        self.theta_hist[i] = theta_deg
        self.duty_hist[i] = self.init_duty[i]  # the duties that held the wires where they start
        self.ref_now[i] = self.refs[i](0.0)
        if self.observer is not None:
            self.observer.start(i, self.init_duty[i])
        if self.base is not None:
            self.base.start(i)

    def measure(self, mask: np.ndarray, theta_deg: np.ndarray, dt: float) -> None:
        """The angle measured at the present tick (after :meth:`start` or :meth:`advance`) for sub-envs
        ``mask``: the residual's base controller computes its duties for the coming step from it and
        the present reference. Once per tick (the base integrates); nothing without ``residual``."""
        if self.base is not None:
            self.base.measure(mask, self.ref_now - np.asarray(theta_deg, float), dt)

    def duties(self, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:func:`to_duties` of checked actions (N, dim) at the present tick (with the base's duties)."""
        return to_duties(a, self.cfg, self.zero_duty, None if self.base is None else self.base.duty)

    def actions(self, duties) -> np.ndarray:
        """:func:`to_actions`: the actions (N, dim) that ask for ``duties`` (N, 2) at the present tick."""
        return to_actions(duties, self.cfg, self.zero_duty, None if self.base is None else self.base.duty)

    def observe(self, theta_deg: np.ndarray, privileged: np.ndarray | None = None) -> np.ndarray:
        """(N, dim) float32 observations at the present tick (before the histories move on)."""
        cfg, s = self.cfg, self.cfg.history_stride
        parts = [theta_deg[:, None], self.ref_now[:, None]]
        if cfg.preview_s:
            parts.append(np.array([[self.refs[i](float(self.k[i] * self.period[i] + t)) for t in cfg.preview_s]
                                   for i in range(self.n)]))
        parts += [self.theta_hist[:, s - 1::s], self.duty_hist[:, s - 1::s].reshape(self.n, -1)]
        if self.base is not None:
            parts.append(self.base.duty)
        if self.observer is not None:
            parts.append(self.observer.estimate())
        if cfg.time_left:
            parts.append(((self.n_steps - self.k) / self.n_steps)[:, None])
        if cfg.privileged:
            parts.append(privileged)
        x = (np.concatenate(parts, axis=1) - self.offset) / self.scale
        return np.clip(x, self.low, self.high).astype(np.float32)

    def advance(self, mask: np.ndarray, theta_prev_deg: np.ndarray, duties: np.ndarray) -> None:
        """Sub-envs ``mask`` took a step from ``theta_prev_deg`` with ``duties`` (N, 2): move the clocks."""
        idx = np.flatnonzero(mask)
        rows = slice(None) if len(idx) == self.n else idx  # a slice shifts in place, without copies
        self.theta_hist[rows, 1:] = self.theta_hist[rows, :-1]
        self.theta_hist[rows, 0] = theta_prev_deg[rows]
        self.duty_hist[rows, 1:] = self.duty_hist[rows, :-1]
        self.duty_hist[rows, 0] = duties[rows]
        if self.observer is not None:  # the observer sees what a board sees: the duties sent, the angle measured
            self.observer.step(mask, duties, theta_prev_deg, self.period[0])
        self.k[idx] += 1
        for i in idx:
            self.ref_now[i] = self.refs[i](float(self.k[i] * self.period[i]))

    def outcome(self, mask, theta_deg, energy_j, temps_c, theta_true_deg):
        """(reward, terminated, truncated, error, info) of the step just taken, for sub-envs ``mask``;
        ``info`` holds each reward term (``reward_<term>``, summing to the reward), the episode's RMSE
        so far and ``is_success``."""
        cfg = self.cfg
        error = self.ref_now - theta_deg
        costs = step_costs(error, energy_j, temps_c, cfg.weights, cfg.safety, cfg.e_max_deg)
        terminated = violation(temps_c, theta_true_deg, cfg.safety) & mask
        costs["termination"] = np.where(terminated, self.worst_cost * (self.n_steps - self.k), 0.0)
        truncated = (self.k >= self.n_steps) & ~terminated & mask
        self.sq_error = np.where(mask, self.sq_error + error**2, self.sq_error)
        rmse = np.sqrt(self.sq_error / np.maximum(self.k, 1))
        info = {f"reward_{k}": np.where(mask, -costs[k], 0.0) for k in REWARD_TERMS}
        r = sum(info.values())
        info.update({"rmse_deg": rmse, "is_success": (rmse <= cfg.success_rmse_deg) & ~terminated})
        return r, terminated, truncated, error, info
