"""What the single and the vector environment share: configuration, domain randomisation, the
observation, the reward and the safety check, over arrays of N sub-environments (N = 1 alone).

Only the plant differs between the two: :class:`~smajoint_mj.envs.env.JointEnv` steps a
:class:`~smajoint_mj.sim.plant.SimPlant`, :class:`~smajoint_mj.envs.vector.JointVectorEnv` a
:class:`~smajoint_mj.sim.plant.BatchPlant` (N joints in one world), both without actuation delay. Everything an episode
draws (parameters, reference, sensor noise) comes from the sub-environment's own generator in
one fixed order, so the same seed gives the same episode in either.

Reward per step (the defaults, :class:`RewardWeights`)::

    r = -( 0.01 /deg^2 * e^2  +  1.0 /J * E  +  0.1 /degC * sum_sides max(0, T - 110 degC) )

with e = theta_ref - theta (deg, the *measured* angle at the end of the step, as the paper's
metrics use), E the electrical energy both bundles drew during the step (J; Eq. 9 and 19's
power at the applied 8-bit duty, :func:`smajoint_mj.core.power.wire_power`) and T each bundle's temperature at the end of the step.
110 degC is above A_f = 98 degC (Table 2): a hotter wire gains no stroke, it only ages. The
scales make a 10 deg error, ~1 s of full duty on one side and 10 degC over the limit cost
about 1 each per 10 ms step.

``terminated`` (a safety violation, :class:`SafetyLimits`): a wire above 150 degC or the joint
beyond +-90 deg (true angle). Assumptions, not from the paper: trained NiTi wire loses its
memory well above A_f, and 90 deg keeps the model's wrap paths away from its 100 deg limit.
A violation also costs 2 per remaining step of the episode, so that ending an episode early
never pays. ``truncated``: the episode's length (the reference's own by default) is reached.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from smajoint_mj.core.params import SECTIONS, ZERO_C_K, JointParams, ParamError
from smajoint_mj.envs.references import check_name, default_length_s, make_reference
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
    violation_cost_per_step: float = 2.0


def reward(error_deg, energy_j, temps_c, w: RewardWeights = RewardWeights()) -> np.ndarray:
    """The step reward for arrays of N: error (N,), energy (N,), temperatures (N, 2)."""
    over = np.maximum(np.asarray(temps_c, float) - w.temp_limit_c, 0.0).sum(axis=-1)
    return -(w.error_per_deg2 * np.square(error_deg) + w.energy_per_j * np.asarray(energy_j, float)
             + w.over_temp_per_c * over)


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
@dataclass(frozen=True)
class EnvConfig:
    """Everything a ``Joint-v0`` is made with (the keyword arguments of ``gymnasium.make``)."""

    params: JointParams = field(default_factory=JointParams)
    reference: str = "random"
    episode_s: float | None = None  # None: the reference's own length (references.default_length_s)
    history: int = 4  # past measured angles and past duty pairs in the observation
    privileged: bool = False  # add the true wire state (not available on hardware)
    fan_action: bool = False  # a third action: the fan, on at >= 0.5 (else always on, Section 4)
    randomize: Mapping[str, tuple] = field(default_factory=dict)  # checked ranges
    amp_deg: float = 30.0  # random references stay within +-amp (Section 4.4's 30 deg)
    weights: RewardWeights = RewardWeights()
    safety: SafetyLimits = SafetyLimits()

    @classmethod
    def make(cls, params: JointParams | None = None, reference: str = "random", episode_s: float | None = None,
             history: int = 4, privileged: bool = False, fan_action: bool = False, randomize=None,
             amp_deg: float = 30.0, weights: RewardWeights | Mapping | None = None,
             safety: SafetyLimits | Mapping | None = None, vector: bool = False) -> EnvConfig:
        params = params if params is not None else JointParams()
        if not isinstance(params, JointParams):
            params = JointParams().with_overrides(dict(params), origin="params")
        check_timestep(params)
        check_name(reference)
        if episode_s is not None and not (math.isfinite(episode_s) and episode_s > 0):
            raise ParamError(f"episode_s must be a positive number of seconds, got {episode_s!r}")
        if not (isinstance(history, int) and history >= 1):
            raise ParamError(f"history must be an integer >= 1, got {history!r}")
        if not (0 < amp_deg <= 90):
            raise ParamError(f"amp_deg must be in (0, 90], got {amp_deg!r}")
        ranges = DEFAULT_RANDOMIZATION if randomize is True else (randomize or {})
        weights = weights if isinstance(weights, RewardWeights) else RewardWeights(**(weights or {}))
        safety = safety if isinstance(safety, SafetyLimits) else SafetyLimits(**(safety or {}))
        return cls(params, reference, episode_s, history, bool(privileged), bool(fan_action),
                   check_ranges(params, ranges, vector), float(amp_deg), weights, safety)

    def substeps(self, p: JointParams) -> int:
        """Physics steps per env step: one control period, rounded to whole time steps."""
        return max(1, round(p.control.period_s / p.sim.timestep_s))


TEMP_OBS_MAX_C = 1000.0
STRESS_OBS_MAX_MPA = 2000.0
PRIVILEGED = ("temp_left_c", "temp_right_c", "xi_left", "xi_right", "stress_left_mpa", "stress_right_mpa",
              "theta_true_deg")


def observation_names(cfg: EnvConfig) -> list[str]:
    """The observation's entries, in order (the env's ``observation_names``)."""
    h = cfg.history
    names = ["theta_deg", "theta_ref_deg"]
    names += [f"theta_deg_prev{j}" for j in range(1, h + 1)]
    names += [f"duty_{side}_prev{j}" for j in range(1, h + 1) for side in ("left", "right")]
    return names + (list(PRIVILEGED) if cfg.privileged else [])


def observation_bounds(cfg: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = [], []
    for name in observation_names(cfg):
        if name.startswith(("theta", "duty")):  # the encoder's one turn; duties
            a, b = (0.0, 1.0) if name.startswith("duty") else (-180.0, 180.0)
        elif name.startswith("temp"):  # far beyond the safety limit: an episode ends long before
            a, b = -ZERO_C_K, TEMP_OBS_MAX_C
        elif name.startswith("xi"):
            a, b = 0.0, 1.0
        else:  # stress: no compression; NiTi breaks near 1.5 GPa
            a, b = 0.0, STRESS_OBS_MAX_MPA
        lo.append(a)
        hi.append(b)
    return np.array(lo, np.float32), np.array(hi, np.float32)


class Episodes:
    """The episode bookkeeping of N sub-environments: what each drew, its clock, its histories."""

    def __init__(self, cfg: EnvConfig, n: int) -> None:
        self.cfg, self.n = cfg, n
        h = cfg.history
        self.theta_hist = np.zeros((n, h))  # most recent first
        self.duty_hist = np.zeros((n, h, 2))
        self.k = np.zeros(n, dtype=np.int64)  # env steps taken in the episode
        self.n_steps = np.ones(n, dtype=np.int64)
        self.period = np.full(n, cfg.params.control.period_s)  # env step length (whole physics steps)
        self.refs: list[Callable[[float], float]] = [lambda t: 0.0] * n
        self.kinds = [""] * n
        self.overrides: list[dict] = [{} for _ in range(n)]
        self.ref_now = np.zeros(n)
        self.low, self.high = observation_bounds(cfg)

    def draw(self, i: int, rng: np.random.Generator, options: Mapping | None, vector: bool) -> tuple[JointParams, int]:
        """Draw sub-env ``i``'s episode: (its parameters, its sensor-noise seed). Fixed order of draws."""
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
        length = options.get("episode_s", cfg.episode_s) or default_length_s(name)
        if not (isinstance(length, (int, float)) and math.isfinite(length) and length > 0):
            raise ParamError(f"reset options: episode_s must be a positive number of seconds, got {length!r}")
        params, self.overrides[i] = sample_params(cfg.params, ranges, rng)
        self.kinds[i], self.refs[i] = make_reference(name, rng, length, cfg.amp_deg)
        noise_seed = int(rng.integers(2**32))  # drawn always: the stream does not depend on the noise level
        self.period[i] = cfg.substeps(params) * params.sim.timestep_s
        self.n_steps[i] = max(1, round(length / self.period[i]))
        return params, noise_seed

    def start(self, i: int, theta_deg: float) -> None:
        self.k[i] = 0
        self.theta_hist[i] = theta_deg
        self.duty_hist[i] = 0.0
        self.ref_now[i] = self.refs[i](0.0)

    def observe(self, theta_deg: np.ndarray, privileged: np.ndarray | None = None) -> np.ndarray:
        """(N, dim) float32 observations at the present tick (before the histories move on)."""
        parts = [theta_deg[:, None], self.ref_now[:, None], self.theta_hist, self.duty_hist.reshape(self.n, -1)]
        if self.cfg.privileged:
            parts.append(privileged)
        return np.clip(np.concatenate(parts, axis=1), self.low, self.high).astype(np.float32)

    def advance(self, mask: np.ndarray, theta_prev_deg: np.ndarray, duties: np.ndarray) -> None:
        """Sub-envs ``mask`` took a step from ``theta_prev_deg`` with ``duties`` (N, 2): move the clocks."""
        idx = np.flatnonzero(mask)
        self.theta_hist[idx] = np.roll(self.theta_hist[idx], 1, axis=1)
        self.theta_hist[idx, 0] = theta_prev_deg[idx]
        self.duty_hist[idx] = np.roll(self.duty_hist[idx], 1, axis=1)
        self.duty_hist[idx, 0] = duties[idx]
        self.k[idx] += 1
        for i in idx:
            self.ref_now[i] = self.refs[i](float(self.k[i] * self.period[i]))

    def outcome(self, mask, theta_deg, energy_j, temps_c, theta_true_deg):
        """(reward, terminated, truncated, error) of the step just taken, for sub-envs ``mask``."""
        error = self.ref_now - theta_deg
        r = reward(error, energy_j, temps_c, self.cfg.weights)
        terminated = violation(temps_c, theta_true_deg, self.cfg.safety) & mask
        r = np.where(terminated, r - self.cfg.safety.violation_cost_per_step * (self.n_steps - self.k), r)
        truncated = (self.k >= self.n_steps) & ~terminated & mask
        return np.where(mask, r, 0.0), terminated, truncated, error
