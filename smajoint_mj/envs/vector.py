"""N joints in one batched MuJoCo model, as a ``gymnasium.vector.VectorEnv``.

    envs = gymnasium.make_vec("smajoint/Joint-v0", num_envs=64, vectorization_mode="vector_entry_point")

Sub-environment ``i`` behaves as ``JointEnv`` would with seed ``seed + i`` (gymnasium's
convention for an int seed), and autoresets on the step after its episode ended (gymnasium's
default ``NEXT_STEP`` mode; ``autoreset_mode="Disabled"`` leaves resets to the caller), so its
rollout equals a ``SyncVectorEnv`` of N single envs (tests/test_env.py checks it). All N step together through one batched plant
(:class:`~smajoint_mj.sim.plant.BatchPlant`, ``write``, ``wait_until``, ``read``: the experiments' tick),
one compiled call per control period for all of them. As in ``JointEnv``, an action acts at once:
no actuation delay (``control.actuation_delay_s`` is 0 here). A sub-environment that resets alone
gets its joint's coordinates and its wires' constants and state rewritten in place; what all
share (the model's geometry, the time step, the sensor, the control period:
:data:`.core.SHARED_SECTIONS`) cannot be randomised here (a one-line ParamError).
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv

from smajoint_mj.core.params import ZERO_C_K
from smajoint_mj.core.sensor import Encoder
from smajoint_mj.envs.core import (
    EnvConfig,
    EpisodeOver,
    Episodes,
    action_bounds,
    bundle_power_w,
    check_actions,
    observation_names,
)
from smajoint_mj.envs.observer import held_temperature_k, hold_wires
from smajoint_mj.sim.plant import BatchPlant

AUTORESET_MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.DISABLED)


class JointVectorEnv(VectorEnv):
    """N ``smajoint/Joint-v0`` joints stepping together in one batched MuJoCo model.

    .. rubric:: Description

    The vector form of :class:`~smajoint_mj.envs.env.JointEnv`, made by
    ``gymnasium.make_vec("smajoint/Joint-v0", num_envs=N, vectorization_mode="vector_entry_point")``.
    Sub-environment ``i`` is ``JointEnv`` seeded ``seed + i``; all N advance in one
    :class:`~smajoint_mj.sim.batch.BatchJoint`, one compiled call per control period (a test
    compares a rollout with a ``SyncVectorEnv`` of N single envs, randomisation and autoresets
    included). As in ``JointEnv``, an action acts at once (no actuation delay).

    .. rubric:: Action Space

    ``Box(-1, 1, (N, 2), float32)`` (``(N, 3)`` with ``fan_action=True``; ``Box(0, 1)`` with
    ``action="duty"``): each sub-env's ``JointEnv`` action, checked as there.

    .. rubric:: Observation Space

    ``Box(float32)`` of shape ``(N, dim)``: each row ``JointEnv``'s observation.

    .. rubric:: Rewards

    Each sub-env's ``JointEnv`` reward (:func:`~smajoint_mj.envs.core.reward`).

    .. rubric:: Starting State

    As ``JointEnv``, per sub-env from its own seed.

    .. rubric:: Episode End

    As ``JointEnv``, per sub-env. ``metadata["autoreset_mode"]`` says what follows an end:
    ``NEXT_STEP`` (the default, gymnasium's): the sub-env resets on its next step, whose action
    is ignored (it is not driven), with reward 0, not terminated or truncated, and its ``info``
    entries masked out; ``DISABLED``: the caller resets it with
    ``reset(options={"reset_mask": mask})``, and a step before that raises
    :class:`~smajoint_mj.envs.core.EpisodeOver`. A step before the first reset raises too.
    ``max_episode_steps`` (``make_vec`` passes the spec's) truncates as the single env's
    TimeLimit does.

    .. rubric:: Arguments

    ``num_envs`` and ``JointEnv``'s keyword arguments except the rendering ones (frames come from
    ``JointEnv``). Parameters that shape the shared model (geometry, wire length, time step,
    sensor, control period: :data:`~smajoint_mj.envs.core.SHARED_SECTIONS`) cannot be
    randomised per sub-env here (a one-line ``ParamError``); ``JointEnv`` can.

    .. rubric:: Version History

    * v0: the first version.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 8, autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 max_episode_steps: int | None = None, **config) -> None:
        if isinstance(num_envs, bool) or not (isinstance(num_envs, (int, np.integer)) and num_envs >= 1):
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            mode = None
        if mode not in AUTORESET_MODES:
            raise ValueError(f"autoreset_mode must be one of {', '.join(m.value for m in AUTORESET_MODES)} "
                             f"(gymnasium.vector.AutoresetMode), got {autoreset_mode!r}")
        config.pop("render_mode", None)  # make_vec passes it; frames come from JointEnv
        self.cfg = EnvConfig.make(**config, vector=True)
        self.dt = self.cfg.dt
        self.metadata = {**JointVectorEnv.metadata, "autoreset_mode": mode}
        self.num_envs = n = int(num_envs)
        self.episodes = Episodes(self.cfg, n)
        if max_episode_steps is not None and max_episode_steps != -1:  # make_vec passes the spec's: the TimeLimit
            if isinstance(max_episode_steps, bool) or not (isinstance(max_episode_steps, (int, np.integer))
                                                           and max_episode_steps >= 1):
                raise ValueError(f"max_episode_steps must be an integer >= 1 (or -1: none), got {max_episode_steps!r}")
            self.episodes.max_steps = int(max_episode_steps)
        self.zero_duty = self.episodes.zero_duty
        self.observation_names = observation_names(self.cfg)
        self.single_observation_space = gym.spaces.Box(self.episodes.low, self.episodes.high, dtype=np.float32)
        self.single_action_space = gym.spaces.Box(*action_bounds(self.cfg), dtype=np.float32)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, n)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, n)
        base = self.cfg.params
        self._encoders = [Encoder(base.sensor) for _ in range(n)]  # each sub-env's noise stream
        # without noise one encoder measures all at once; with noise each its own (one per episode)
        encoder = Encoder(base.sensor) if base.sensor.noise_v_rms == 0 else self._encoders
        self.plant = BatchPlant([base] * n, actuation_delay_s=0.0, encoder=encoder)  # acts at once
        self.joint = self.plant.joint
        self._rngs = [seeding.np_random(None)[0] for _ in range(n)]
        self._done = np.zeros(n, dtype=bool)  # the episode ended at the last step
        self._started = False
        self._theta_deg = np.zeros(n)
        self.render_mode = None
        self.closed = False

    # --- gymnasium API ---------------------------------------------------------------------
    def reset(self, *, seed: int | list | None = None, options: dict | None = None):
        n = self.num_envs
        if isinstance(seed, np.integer):
            seed = int(seed)
        seeds = [seed + i for i in range(n)] if isinstance(seed, int) else (list(seed) if seed is not None else [None] * n)
        if len(seeds) != n:
            raise ValueError(f"seed list must have {n} entries, got {len(seeds)}")
        seeds = [int(s) if isinstance(s, np.integer) else s for s in seeds]
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(n, dtype=bool)
        elif not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_ and mask.shape == (n,) and mask.any()):
            raise ValueError(f"options['reset_mask'] must be a numpy bool array of shape ({n},) with a True entry, "
                             f"got {mask!r}")
        elif not self._started and not mask.all():
            raise ValueError("the first reset() resets every sub-environment: no reset_mask")
        for i in np.flatnonzero(mask):
            if seeds[i] is not None or self._rngs[i] is None:
                self._rngs[i] = seeding.np_random(seeds[i])[0]
        infos = self._reset_envs(mask, options)
        self._done[mask] = False
        self._started = True
        return self._observe(), infos

    def step(self, actions):
        if not self._started:
            raise EpisodeOver("step() before reset(): call reset() first")
        n = self.num_envs
        mode = self.metadata["autoreset_mode"]
        if mode == AutoresetMode.DISABLED and self._done.any():
            raise EpisodeOver(f"step() after the episode of sub-env(s) {np.flatnonzero(self._done).tolist()} ended "
                              "(autoreset disabled): reset them first, reset(options={'reset_mask': ...})")
        a = check_actions(actions, self.single_action_space.low, self.single_action_space.high, n)
        ep, joint = self.episodes, self.joint
        resetting = self._done.copy()  # NEXT_STEP: they reset now, their action is ignored
        stepping = ~resetting
        commands, fan = ep.duties(a)
        commands[resetting] = 0.0  # a sub-env that resets this step is not driven
        self.plant.write(commands[:, 0], commands[:, 1], fan.astype(float))  # 8 bits, at once
        duties = joint.wires.duty.reshape(n, 2).copy()
        power = bundle_power_w(joint.wires.constants.array, joint.wires.duty).reshape(n, 2).sum(axis=1)
        energy = power * ep.period
        self.plant.wait_until(joint.time_s + ep.period[0])  # one period: whole physics steps, all alike
        theta_prev = self._theta_deg.copy()
        theta_true = joint.theta_rad
        self._theta_deg = np.degrees(self.plant.read().theta_rad)
        ep.advance(stepping, theta_prev, duties)
        ep.measure(stepping, self._theta_deg, float(ep.period[0]))
        temps = joint.wires.state.temp.reshape(n, 2) - ZERO_C_K
        r, term, trunc, err, terms = ep.outcome(stepping, self._theta_deg, energy, temps, np.degrees(theta_true))
        infos = {"error_deg": err, "energy_j": energy, "theta_true_deg": np.degrees(theta_true),
                 "temp_left_c": temps[:, 0].copy(), "temp_right_c": temps[:, 1].copy(), **terms}
        infos.update({f"_{k}": stepping.copy() for k in list(infos)})
        if resetting.any():
            self._reset_envs(resetting, {})  # NEXT_STEP autoreset: reward 0, not terminated
        self._done = term | trunc
        return self._observe(), r, term, trunc, infos

    def action_for_duties(self, duties) -> np.ndarray:
        """The actions (N, dim) that ask for ``duties`` (N, 2) (fan on): for policies that compute duties
        (with ``residual``: the corrections from the base's duties of the present step)."""
        return self.episodes.actions(duties)

    def close_extras(self, **kwargs) -> None:
        self.plant.close()  # zero duty

    # --- helpers ---------------------------------------------------------------------------
    def _reset_envs(self, mask: np.ndarray, options: dict) -> dict:
        joint, ep = self.joint, self.episodes
        idx = np.flatnonzero(mask)
        kinds = np.array([""] * self.num_envs, dtype=object)
        w = joint.wires
        for i in idx:
            params, noise_seed = ep.draw(i, self._rngs[i], options, vector=True)
            joint.reset_joint(i, params.si())  # pose at rest, fresh wires with this episode's constants
            cols = slice(2 * i, 2 * i + 2)
            state = w.state.array[:, cols]
            hold_wires(state, w.constants.array[:, cols], held_temperature_k(params, ep.init_duty[i]))
            w.state.array[:, cols] = state
            self._encoders[i] = Encoder(params.sensor)
            self._encoders[i]._rng = np.random.default_rng(noise_seed)
            kinds[i] = ep.kinds[i]
        joint.forward()  # positions of the sub-envs just reset
        theta = self.plant.read().theta_rad
        for i in idx:
            self._theta_deg[i] = np.degrees(theta[i])
            ep.start(i, self._theta_deg[i])
        ep.measure(mask, self._theta_deg, float(ep.period[0]))
        return {"reference": kinds, "_reference": mask.copy()}

    def _observe(self) -> np.ndarray:
        priv = None
        if self.cfg.privileged:
            n, s = self.num_envs, self.joint.wires.state
            priv = np.column_stack([s.temp.reshape(n, 2) - ZERO_C_K, s.xi.reshape(n, 2),
                                    s.sigma.reshape(n, 2) * 1e-6, np.degrees(self.joint.theta_rad)])
        return self.episodes.observe(self._theta_deg, priv)
