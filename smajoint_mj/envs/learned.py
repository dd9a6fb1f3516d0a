"""A learned policy as a controller: the network in numpy, its observation built from what a board has.

``scripts/train_sb3.py`` writes ``policy.npz``: the actor network of the SB3 policy (its
linear layers and activations, exported by :func:`smajoint_mj.envs.sb3.export_policy`) and the
environment configuration it was trained with (observation and action options). Running it
needs numpy only, not torch or SB3:

* :class:`MlpPolicy` maps observations (N, dim) to actions (N, 2), as ``model.predict(obs,
  deterministic=True)`` does (tests/test_sb3.py checks it);
* :class:`LearnedController` is the controller interface of :mod:`controllers`
  (``update(theta_ref_deg, theta_deg, dt) -> (duty_left, duty_right)``, ``reset()``), so
  :func:`smajoint_mj.experiments.paper.run_experiment` runs the policy on any plant: the twin,
  the emulated board, the board. It builds the observation as the env does
  (:class:`~smajoint_mj.envs.core.Episodes`: the angle, the reference, the histories, the
  observer's estimate) from the measured angle, the reference and the duties it sent, so a
  policy that needs what a controller cannot know (the reference's future, the time left, the
  true wire state) is refused when it is loaded.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from smajoint_mj.core.params import JointParams, ParamError
from smajoint_mj.envs.core import EnvConfig, Episodes

# The policy the package ships: PPO's correction of the CMA-ES example's PI, which its header carries
# (scripts/train_sb3.py --ship; docs/results/learning.md). In a wheel it lies in the controllers package,
# beside the tuned gains.
SHIPPED_POLICY = Path(__file__).resolve().parents[2] / "controllers" / "tuned" / "residual-pi-ppo.npz"

ACTIVATIONS = {"Tanh": np.tanh, "ReLU": lambda x: np.maximum(x, 0.0), "Identity": lambda x: x}
# what a controller cannot know: the reference's future, the episode's length, the true state
NOT_ON_A_BOARD = ("preview_s", "time_left", "privileged", "fan_action")


class MlpPolicy:
    """Linear layers with activations between them, then the output's own (``tanh`` for SAC)."""

    def __init__(self, weights: list[np.ndarray], biases: list[np.ndarray], activations: list[str]) -> None:
        unknown = [a for a in activations if a not in ACTIVATIONS]
        if unknown or len(activations) != len(weights):
            raise ParamError(f"policy: activations {activations} do not fit {len(weights)} layers "
                             f"(known: {', '.join(ACTIVATIONS)})")
        self.weights, self.biases, self.activations = weights, biases, activations

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.atleast_2d(np.asarray(obs, float))
        for w, b, act in zip(self.weights, self.biases, self.activations):
            x = ACTIVATIONS[act](x @ w.T + b)
        return np.clip(x, -1.0, 1.0)  # as SB3's predict clips (or squashes) into the action space


def save_policy(path: str | Path, policy: MlpPolicy, env_config: dict, meta: dict | None = None) -> Path:
    """``policy.npz``: the layers, and the env configuration as JSON (numbers, strings, lists), whole or absent."""
    from smajoint_mj.core import signals
    from smajoint_mj.core.files import atomic_path

    arrays = {f"w{i}": w for i, w in enumerate(policy.weights)} | {f"b{i}": b for i, b in enumerate(policy.biases)}
    header = {"activations": policy.activations, "env": env_config, "meta": meta or {}}
    path = Path(path)
    with signals.deferred(), atomic_path(path) as tmp:  # whole or absent
        with open(tmp, "wb") as f:
            np.savez(f, header=np.array(json.dumps(header)), **arrays)
    return path


def load_policy(path: str | Path) -> tuple[MlpPolicy, dict, dict]:
    """(the network, the env configuration it was trained with, what the trainer noted); one-line ParamError."""
    try:
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(str(z["header"]))
            n = len(header["activations"])
            policy = MlpPolicy([z[f"w{i}"] for i in range(n)], [z[f"b{i}"] for i in range(n)], header["activations"])
    except (OSError, ValueError, KeyError, json.JSONDecodeError) as err:
        raise ParamError(f"{path}: not a policy file of scripts/train_sb3.py ({type(err).__name__}: {err})") from None
    return policy, header["env"], header.get("meta", {})


class LearnedController:
    """A ``policy.npz`` as a controller (see the module docstring). ``params``: the design model
    the observer runs on (default: the one the policy was trained with, the nominal joint)."""

    def __init__(self, path: str | Path, params: JointParams | None = None) -> None:
        self.policy, env, self.meta = load_policy(path)
        asked = [k for k in NOT_ON_A_BOARD if env.get(k)]
        if asked:
            raise ParamError(f"{path}: the policy observes {', '.join(asked)}, which a controller cannot know")
        kwargs = {k: v for k, v in env.items() if k not in ("reference", "episode_s", "randomize")}
        self.cfg = EnvConfig.make(params=params, **kwargs)
        from controllers.thermal import HeatLaw

        self.quantize = HeatLaw.from_params(self.cfg.params).quantize  # the board's 8-bit PWM, as the env applies it
        self.fan = None  # the experiment's fan (on)
        self.reset()

    def reset(self) -> None:
        self.episodes = Episodes(self.cfg, 1)
        self._started = False

    def update(self, theta_ref_deg, theta_deg, dt: float):
        ep = self.episodes
        theta = np.array([float(theta_deg)])
        if not self._started:  # the experiments start cold, at rest: no duties held before
            ep.start(0, float(theta_deg))
            self._started = True
        ep.ref_now[0] = float(theta_ref_deg)
        ep.measure(np.array([True]), theta, dt)  # a residual policy's base controller: its duties for this tick
        action = self.policy(ep.observe(theta))
        duties, _ = ep.duties(action)  # residual: base + correction, as in training
        duties = self.quantize(duties)  # what the history and the observer see: the duties applied
        ep.advance(np.array([True]), theta, duties)  # the histories and the observer move on
        return float(duties[0, 0]), float(duties[0, 1])

    def terms(self) -> dict[str, float]:
        """A residual policy's base duties of the last update (the correction is the applied duty minus them)."""
        base = self.episodes.base
        if base is None:
            return {}
        return {"duty_base_left": float(base.duty[0, 0]), "duty_base_right": float(base.duty[0, 1])}
