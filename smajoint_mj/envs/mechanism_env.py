"""The environment of any mechanism (registered by :mod:`smajoint_mj.envs.mechanism`, which
documents its spaces, reward and arguments)."""
from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

from smajoint_mj.core.params import ZERO_C_K
from smajoint_mj.core.plant import quantize_duty
from smajoint_mj.envs.core import EpisodeOver, RewardWeights, SafetyLimits, bundle_power_w, reward, step_costs
from smajoint_mj.envs.mechanism import RANDOM_EPISODE_S
from smajoint_mj.experiments.mechanism import joint_reference
from smajoint_mj.experiments.paper import EXPERIMENTS
from smajoint_mj.experiments.spec import RunOptions


class MechanismEnv(gym.Env):
    """A mechanism under a policy: one duty per channel in, the measured joints and their references out."""

    metadata = {"render_modes": []}

    def __init__(self, mechanism: str | None = None, reference: str = "random-steps", episode_s: float | None = None,
                 weights: RewardWeights = RewardWeights(), safety: SafetyLimits = SafetyLimits()) -> None:
        from smajoint_mj.sim.mechanism import load_mechanism, load_model

        if mechanism is None:
            raise ValueError("smajoint/Mechanism-v0 needs mechanism='NAME' (a shipped one) or a folder")
        self.mechanism = mech = load_mechanism(mechanism)
        self._model = load_model(mech)
        self.reference_kind = reference
        self._reference_opts = self._check_reference(reference)
        self.episode_s = episode_s if episode_s is not None else self._default_length()
        self.weights, self.safety = weights, safety
        self.period = mech.control.period_s
        self.n_steps = int(round(self.episode_s / self.period))
        nj, nc = len(mech.joints), len(mech.channels)
        self.observation_names = [f"{'position' if j.slide else 'theta'}_{j.name}_{j.unit}" for j in mech.joints] + \
            [f"{'position' if j.slide else 'theta'}_ref_{j.name}_{j.unit}" for j in mech.joints]
        bound = np.array([j.sensor.encoder_range_deg for j in mech.joints] * 2, np.float32)
        self.observation_space = gym.spaces.Box(-bound, bound, (2 * nj,), dtype=np.float32)
        self.action_space = gym.spaces.Box(0.0, 1.0, (nc,), dtype=np.float32)
        self._levels = np.array([b.params.drive.pwm_levels for b in mech.bundles])
        # the farthest a measured position can be from a reference: the error's clip (as the joint env's e_max)
        self.e_max = float(max(j.sensor.encoder_range_deg + j.reference_span for j in mech.joints))
        self.plant = None
        self._k = 0
        self._over = ""

    def _check_reference(self, kind: str):
        if kind in ("step", "random-steps"):
            return None
        if kind.startswith("sine-"):
            try:
                f = float(kind[5:])
            except ValueError:
                f = math.nan
            if math.isfinite(f) and 0 < f <= 0.5 / self.mechanism.control.period_s:
                return RunOptions(freq_hz=f)
        raise ValueError(f"reference {kind!r}: one of 'step', 'sine-<Hz>', 'random-steps'")

    def _default_length(self) -> float:
        if self.reference_kind == "step":
            return EXPERIMENTS["step"].duration_s(RunOptions())
        if self._reference_opts is not None:
            return 2.0 / self._reference_opts.freq_hz
        return RANDOM_EPISODE_S

    def _make_reference(self):
        joints = list(self.mechanism.joints)
        if self.reference_kind == "step":
            ref = joint_reference("step", RunOptions(), joints)
        elif self._reference_opts is not None:
            ref = joint_reference("sine", self._reference_opts, joints)
        else:  # a level per joint every 2-5 s, in its span (one-sided joints: [0, span])
            spans = np.array([j.reference_span for j in joints])
            lo = np.where([j.one_sided for j in joints], 0.0, -spans)
            times = np.cumsum(self.np_random.uniform(2.0, 5.0, size=int(self.episode_s / 2.0) + 2))
            levels = self.np_random.uniform(lo, spans, size=(len(times) + 1, len(joints)))
            ref = lambda t: levels[int(np.searchsorted(times, t, side="right"))]  # noqa: E731
        return lambda t: np.atleast_1d(np.asarray(ref(t), float))

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        from smajoint_mj.sim.mechanism import MechanismSim
        from smajoint_mj.sim.mechanism_plant import MechanismPlant

        super().reset(seed=seed)
        self.sim = MechanismSim(self.mechanism, model=self._model, check=False)  # checked when the model was built
        self.plant = MechanismPlant(self.sim, actuation_delay_s=0.0)
        self.reference = self._make_reference()
        self._k = 0
        self._over = ""
        wires = self.sim.wires  # c_max: the worst step (every bundle at full duty and at the safety limit)
        full_j = float(bundle_power_w(wires.constants.array, np.ones(len(wires.duty))).sum() * self.period)
        self.c_max = float(sum(step_costs(np.array([self.e_max]), np.array([full_j]),
                                          np.full((1, len(wires.duty)), self.safety.temp_c), self.weights,
                                          self.safety, self.e_max).values())[0])
        return self._observe(), {}

    def _positions(self) -> np.ndarray:
        theta = np.atleast_1d(self.plant.read().theta_rad)
        return np.degrees(theta)  # deg for a hinge, mm for a slide (the plant's scale)

    def _observe(self) -> np.ndarray:
        return np.concatenate([self._positions(), self.reference(self._k * self.period)]).astype(np.float32)

    def step(self, action):
        if self.plant is None:
            raise RuntimeError("call reset() before step()")
        if self._over:
            raise EpisodeOver(f"step() after {self._over}: call reset() first")
        a = np.asarray(action, dtype=float).reshape(-1)
        duties = quantize_duty(np.fmin(np.fmax(a, 0.0), 1.0), self._levels)
        self.sim.set_channels(duties, True)
        wires = self.sim.wires
        energy = float(bundle_power_w(wires.constants.array, wires.duty).sum() * self.period)
        self._k += 1
        t = self._k * self.period
        self.plant.wait_until(t)
        obs = self._observe()
        nj = len(self.mechanism.joints)
        error = obs[nj:] - obs[:nj]
        temps = wires.state.temp - ZERO_C_K
        r = float(reward(np.array([math.sqrt(float(error @ error))]), np.array([energy]), temps[None, :],
                         self.weights, self.safety, self.e_max)[0])
        terminated = bool((temps > self.safety.temp_c).any())
        if terminated:  # the joint env's termination term: the worst step for every step left
            r -= self.c_max * (self.n_steps - self._k)
        truncated = self._k >= self.n_steps and not terminated
        if terminated or truncated:
            self._over = "termination" if terminated else "truncation"
        info = {"error": error.astype(float), "energy_j": energy, "temps_c": temps.copy()}
        return obs, r, terminated, truncated, info
