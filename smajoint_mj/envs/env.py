"""``smajoint/Joint-v0``: one simulated joint as a gymnasium environment.

One step is one control period, one tick of the experiments' plant (:class:`~smajoint_mj.sim.plant.SimPlant`:
``write``, ``wait_until``, ``read``, as :mod:`smajoint_mj.experiments.loop` runs it): the two duties
(and, with ``fan_action=True``, the fan) are quantised to the UNO's 8-bit PWM, held for the
period's physics steps, and the angle is read through the encoder and 10-bit ADC model. One
difference, by design: an action acts at once, without the board's sample-to-pin latency
(``control.actuation_delay_s`` is 0 here, whatever the parameters say), so the observation an
action is computed from is the state it acts on. What is observed, rewarded and randomised: :mod:`smajoint_mj.envs.core`.

    import gymnasium as gym
    import smajoint_mj.envs  # registers smajoint/Joint-v0 (gymnasium 1.x loads no plugins itself)

    gym.register_envs(smajoint_mj.envs)
    env = gym.make("smajoint/Joint-v0", reference="staircase", randomize=True)
    obs, info = env.reset(seed=0)
"""
from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np

from smajoint_mj.core.params import ZERO_C_K, JointParams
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
from smajoint_mj.sim.joint import SimJoint
from smajoint_mj.sim.model import load_model
from smajoint_mj.sim.plant import SimPlant

RENDER_SIZE = (320, 240)


def _model_key(p: JointParams):
    """What the compiled model depends on (model.apply_params): equal keys share one model."""
    return (p.joint, p.wire.length_mm, p.wire.damping_n_s_per_m, p.sim)


def rrd_path(pattern: str | Path, episode: int) -> Path:
    """``runs/env.rrd`` -> ``runs/env-003.rrd``; a pattern with ``{episode}`` is formatted."""
    s = str(pattern)
    if "{episode" in s:
        return Path(s.format(episode=episode))
    p = Path(s)
    return p.with_name(f"{p.stem}-{episode:03d}{p.suffix or '.rrd'}")


class JointEnv(gym.Env):
    """``smajoint/Joint-v0``: the SMA joint of Zhu et al. (2024) under a learned (or any) policy.

    .. rubric:: Description

    The digital twin of the paper's bionic joint: two antagonistic bundles of NiTi wires turn a
    double-diameter pulley; heating one bundle (a PWM duty on its MOSFET) contracts it and turns
    the joint its way. The task is to track a reference angle, as the paper's PI does in
    Section 4.3-4.4, without overheating the wires. One step is one control period (10 ms,
    ``control.period_s``): the duties are quantised to the UNO's 8-bit PWM and held for the
    period's physics steps, and the angle is read through the encoder and 10-bit ADC model, the
    plant of ``smajoint step`` (a test runs the paper's PI through the env and gets the same
    angle trace). The action acts at once: the env has no actuation delay (the board's 6 ms from
    the sample to the pins, ``control.actuation_delay_s``, which ``smajoint step`` models), so
    that an action is the drive of the step it is taken in.

    .. rubric:: Action Space

    ``Box(-1, 1, (2,), float32)``: the left and right drive, 0 the safe duty
    (:func:`~smajoint_mj.envs.core.safe_duty`, 0.20: it holds a wire below A_s even with half the
    design's convection), -1 off, 1 full duty, linear in between; ``action="duty"`` gives
    ``Box(0, 1)``, the duties themselves. An action outside the space, of the wrong shape, NaN
    or None is a one-line ``ValueError``. With ``fan_action=True`` a third entry switches the
    fan (on at >= 0, or >= 0.5 for duties); otherwise the fan is always on, as in Section 4.
    ``env.action_for_duties(duties)`` is the action that applies given duties.

    .. rubric:: Observation Space

    ``Box(float32)`` with the names in ``env.unwrapped.observation_names``
    (:func:`~smajoint_mj.envs.core.observation_names`): the measured (quantised) angle, the
    reference, the last ``history`` (4) measured angles and the last ``history`` duty pairs
    (``history_stride`` steps apart, 1 by default), in deg and duty; 14 entries by default.
    ``preview_s=(0.5, ...)`` adds the reference that far ahead, ``observer=True`` the
    wire-model observer's estimate of the wire temperatures, phases and stresses
    (:class:`~smajoint_mj.envs.observer.WireObserver`), ``time_left=True`` the share of the
    episode left, ``privileged=True`` the true wire temperatures, phase fractions, stresses and
    angle: simulation only, not measurable on the hardware (for asymmetric actor-critic
    training). ``normalize=True`` scales every entry to about [-1, 1]
    (:data:`~smajoint_mj.envs.core.OBS_SCALES`).

    .. rubric:: Rewards

    ``r = -(0.01/deg^2 e^2 + 1.0/J E + 0.1/degC sum max(0, T - 110 degC))`` per step, with e the
    measured tracking error at the end of the step, E the electrical energy both bundles drew
    during it and T the wire temperatures (:func:`~smajoint_mj.envs.core.step_costs`; weights
    and limit in ``weights=``, :class:`~smajoint_mj.envs.core.RewardWeights`). Each term is
    bounded, so a step costs at most c_max (152.2, :func:`~smajoint_mj.envs.core.worst_step_cost`);
    the step that ends an episode early also pays c_max per step left, so ending early never
    pays. ``info`` has each term (``reward_tracking``, ``reward_energy``, ``reward_heat``,
    ``reward_termination``), the episode's RMSE so far (``rmse_deg``) and ``is_success`` (that
    RMSE at most ``success_rmse_deg``, 2 deg).

    .. rubric:: Starting State

    The joint at rest at 0 deg, both wires martensite under the pre-stress, each held at a duty
    drawn in [0, safe duty] in its steady state (the duty history shows it); ``random_start=False``
    is the paper's cold start at ambient. The reference, any randomised parameters and the start
    are drawn from the seed at ``reset`` (same seed, same plant, same reference, same episode).

    .. rubric:: Episode End

    *Terminated*: a safety violation, a wire above 150 degC or the joint beyond +-90 deg (true
    angle; ``safety=``, :class:`~smajoint_mj.envs.core.SafetyLimits`), charged c_max per
    remaining step. *Truncated*: at the episode length (``episode_s``, default the reference's
    own: the 60 s staircase, two periods of a sine, 20 s for a random reference); the registered
    spec's ``max_episode_steps`` is 6000, the staircase's. A ``step()`` after the end raises
    :class:`~smajoint_mj.envs.core.EpisodeOver`.

    .. rubric:: Arguments

    The keyword arguments of ``gymnasium.make("smajoint/Joint-v0", ...)``
    (:class:`~smajoint_mj.envs.core.EnvConfig`):

    * ``reference``: ``"staircase"`` (Fig. 9), ``"sine-<Hz>"`` (Fig. 10-11), ``"random-steps"``,
      ``"random-sines"``, ``"random-smooth"`` or ``"random"`` (one of the three, the default);
      ``reset(options={"reference": ...})`` changes it for one episode.
    * ``randomize``: ``{"wire.prestress_mpa": (40, 60), ...}``, any numeric parameter of
      ``smajoint params`` drawn uniformly per episode; ``True`` takes
      :data:`~smajoint_mj.envs.core.DEFAULT_RANDOMIZATION` (ambient 15-30 degC, h_0 60-100,
      pre-stress 40-60 MPa, R_0 +-10 %, supply 4.3-4.7 V, A_s 77-83 degC). Both ends of every
      range are checked like a ``--set``: one line on error.
    * ``params`` (a :class:`~smajoint_mj.core.params.JointParams` or a mapping of overrides),
      ``episode_s``, ``history``, ``history_stride``, ``observer``, ``preview_s``, ``time_left``,
      ``privileged``, ``normalize``, ``action``, ``fan_action``, ``random_start``, ``amp_deg``
      (random references stay within +-amp, default 30 deg), ``success_rmse_deg``, ``weights``,
      ``safety``.
    * ``render_mode="rgb_array"``: ``render()`` returns a (240, 320, 3) uint8 frame from
      MuJoCo's offscreen renderer (EGL or OSMesa, headless).
    * ``rrd="runs/env.rrd"`` writes every episode as a rerun recording (``runs/env-000.rrd``,
      ...), the same recording as ``smajoint step --rrd``; ``rrd_video=True`` adds camera frames.

    .. rubric:: Version History

    * v0: the first version; since then (same id, not yet released): the bounded reward with the
      termination term, the symmetric action space, the random start, the observation options.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}  # 1 / dt at the default 10 ms period

    def __init__(self, render_mode: str | None = None, rrd: str | Path | None = None, rrd_video: bool = False,
                 **config) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.cfg = EnvConfig.make(**config)
        self.dt = self.cfg.dt  # s per step: one control period
        self.metadata = {**JointEnv.metadata, "render_fps": round(1.0 / self.dt)}  # a video plays in real time
        self.render_mode = render_mode
        self.episodes = Episodes(self.cfg, 1)
        self.observation_names = observation_names(self.cfg)
        self.observation_space = gym.spaces.Box(self.episodes.low, self.episodes.high, dtype=np.float32)
        self.action_space = gym.spaces.Box(*action_bounds(self.cfg), dtype=np.float32)
        self.zero_duty = self.episodes.zero_duty
        self.rrd, self.rrd_video = rrd, bool(rrd_video)
        self.plant: SimPlant | None = None
        self.params = self.cfg.params
        self._models: dict = {}
        self._theta_deg = 0.0
        self._rows: list[dict] = []
        self._episode = -1
        self._return = 0.0
        self._over: str | None = "reset() was not called"
        self._renderer = None

    # --- gymnasium API ---------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if isinstance(seed, np.integer):  # numpy's integers are seeds too
            seed = int(seed)
        super().reset(seed=seed)
        self._write_recording()
        params, noise_seed = self.episodes.draw(0, self.np_random, options, vector=False)
        key = _model_key(params)
        if key not in self._models:  # a new geometry: compile it once (~5 ms), reuse it after
            self._models = {key: load_model(params)}
        self.params = params
        # An action acts at once (one period per action, as the vector env): no actuation delay.
        self.plant = SimPlant(params, SimJoint(params, model=self._models[key]), actuation_delay_s=0.0)
        self.plant.encoder._rng = np.random.default_rng(noise_seed)  # noise from the episode's seed
        joint = self.plant.joint
        hold_wires(joint.state.array, joint.wires.constants.array, held_temperature_k(params, self.episodes.init_duty[0]))
        self._theta_deg = math.degrees(self.plant.read().theta_rad)
        self.episodes.start(0, self._theta_deg)
        self.episodes.measure(np.array([True]), np.array([self._theta_deg]), float(self.episodes.period[0]))
        self._episode += 1
        self._return = 0.0
        self._over = None
        return self._observe(), {"reference": self.episodes.kinds[0], "randomized": dict(self.episodes.overrides[0])}

    def step(self, action):
        if self._over is not None:
            raise EpisodeOver(f"step() after {self._over}: call reset() first")
        a = check_actions(action, self.action_space.low, self.action_space.high, None)
        ep, plant, joint = self.episodes, self.plant, self.plant.joint
        duties, fan = ep.duties(a[None, :])
        if self.rrd is not None:
            self._record(duties[0], bool(fan[0]))
        plant.write(float(duties[0, 0]), float(duties[0, 1]), bool(fan[0]))  # quantised to 8 bits
        duties = joint.wires.duty.copy()  # applied at once (no actuation delay)
        energy = float(bundle_power_w(joint.wires.constants.array, duties).sum() * ep.period[0])
        plant.wait_until(joint.time_s + ep.period[0])  # one period: whole physics steps
        theta_prev = self._theta_deg
        self._theta_deg = math.degrees(plant.read().theta_rad)
        ep.advance(np.array([True]), np.array([theta_prev]), duties[None, :])
        ep.measure(np.array([True]), np.array([self._theta_deg]), float(ep.period[0]))
        temps = joint.state.temp - ZERO_C_K
        theta_true = math.degrees(joint.theta_rad)
        r, term, trunc, err, terms = ep.outcome(np.array([True]), np.array([self._theta_deg]), np.array([energy]),
                                                temps[None, :], np.array([theta_true]))
        self._return += float(r[0])
        info = {"error_deg": float(err[0]), "energy_j": energy, "theta_true_deg": theta_true,
                "temp_left_c": float(temps[0]), "temp_right_c": float(temps[1]),
                **{k: (bool(v[0]) if v.dtype == bool else float(v[0])) for k, v in terms.items()}}
        if term[0] or trunc[0]:
            self._over = "the episode was terminated (a safety limit)" if term[0] else "the episode was truncated (its end)"
            self._write_recording()
        return self._observe(), float(r[0]), bool(term[0]), bool(trunc[0]), info

    def action_for_duties(self, duties) -> np.ndarray:
        """The action that asks for ``duties`` (2,) (fan on): for policies that compute duties
        (with ``residual``: the correction from the base's duties of the present step)."""
        return self.episodes.actions(np.asarray(duties, float)[None, :])[0]

    def render(self):
        if self.render_mode != "rgb_array" or self.plant is None:
            return None
        from smajoint_mj.io.render import CameraFrames, make_renderer

        joint = self.plant.joint
        if self._renderer is None or self._renderer[0] is not joint.model:
            self._close_renderer()
            r = make_renderer(joint.model, *RENDER_SIZE)
            cam = CameraFrames(joint.model, RENDER_SIZE).camera  # the docs' free camera on the joint
            self._renderer = (joint.model, r, cam)
        _, r, cam = self._renderer
        joint.forward()  # poses and tendon paths of the current state
        r.update_scene(joint.data, camera=cam)
        return r.render().copy()

    def close(self) -> None:
        self._write_recording()
        self._close_renderer()
        if self.plant is not None:
            self.plant.close()  # zero duty
        super().close()

    # --- helpers ---------------------------------------------------------------------------
    def _observe(self) -> np.ndarray:
        priv = None
        if self.cfg.privileged:
            s, j = self.plant.joint.state, self.plant.joint
            priv = np.array([[s.temp[0] - ZERO_C_K, s.temp[1] - ZERO_C_K, s.xi[0], s.xi[1],
                              s.sigma[0] * 1e-6, s.sigma[1] * 1e-6, math.degrees(j.theta_rad)]])
        return self.episodes.observe(np.array([self._theta_deg]), priv)[0]

    def _record(self, duties, fan) -> None:
        """The row the experiments' loop records for this tick (before the step), for rerun."""
        ep = self.episodes
        t = float(ep.k[0] * ep.period[0])
        ref = float(ep.ref_now[0])
        self._rows.append({"time_s": t, "plant_time_s": self.plant.joint.time_s, "theta_deg": self._theta_deg,
                           "theta_ref_deg": ref, "error_deg": ref - self._theta_deg,
                           "duty_left": float(duties[0]), "duty_right": float(duties[1]),
                           "fan": float(fan), **self.plant.telemetry()})

    def _write_recording(self) -> None:
        if self.rrd is None or not self._rows:
            return
        from smajoint_mj.experiments.loop import Recording
        from smajoint_mj.experiments.paper import RunResult
        from smajoint_mj.io.rerun.log import RerunSink

        rows, self._rows = self._rows, []
        cols = {k: np.array([r.get(k, np.nan) for r in rows], float) for k in dict.fromkeys(k for r in rows for k in r)}
        err = cols["error_deg"]
        run = RunResult(f"Joint-v0 episode {self._episode}", Recording(cols),
                        {"return": self._return, "rmse_deg": float(np.sqrt(np.mean(err**2)))},
                        {"period_s": float(self.episodes.period[0]), "reference": self.episodes.kinds[0]})
        RerunSink(self.params, name=run.name, rrd=rrd_path(self.rrd, self._episode), video=self.rrd_video).finish(run)

    def _close_renderer(self) -> None:
        if self._renderer is not None:
            self._renderer[1].close()
            self._renderer = None
