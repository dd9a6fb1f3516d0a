"""Stable-baselines3 on the batched vector env: :class:`JointSB3VecEnv`, an SB3 ``VecEnv``.

    from stable_baselines3 import PPO
    from smajoint_mj.envs.sb3 import JointSB3VecEnv

    venv = JointSB3VecEnv(64, reference="random", randomize=True)   # JointEnv's keyword arguments
    PPO("MlpPolicy", venv).learn(200_000)

SB3 cannot take a gymnasium ``VectorEnv`` (it expects a list of single envs, stepped one by
one in Python: ``DummyVecEnv``), and its own vector envs step the joints one at a time. This
class is SB3's ``VecEnv`` over one :class:`~smajoint_mj.envs.vector.JointVectorEnv` (N joints
in one batched model), with SB3's conventions, which differ from gymnasium's:

* ``step`` returns ``(obs, rewards, dones, infos)``: ``dones = terminated | truncated``, one
  ``info`` dict per sub-env (the vector env's info entries that sub-env has), with
  ``"TimeLimit.truncated"`` (truncated and not terminated: SB3 then bootstraps the value).
* Autoreset in the same step: a sub-env whose episode ended is reset at once
  (``reset(options={"reset_mask": done})`` on a vector env made with
  ``autoreset_mode=DISABLED``); ``obs`` holds its new episode's first observation and
  ``info["terminal_observation"]`` the last one of the episode that ended.
* ``seed(s)`` seeds the next ``reset()``: sub-env ``i`` gets ``s + i``, as ``DummyVecEnv`` does,
  and as gymnasium's int seed does for the vector env. With the same seed, the adapter's
  transitions are a ``DummyVecEnv`` of N ``JointEnv`` (tests/test_sb3.py checks it).

stable-baselines3 is imported by this module only, and only if it is there: the package works
without it, and making the adapter then says what to install (``pip install torch==2.13.0``,
then ``pip install -e '.[rl]'``).
"""
from __future__ import annotations

from typing import Any

import numpy as np

try:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv

    MISSING = None
except ImportError as err:  # the module still imports (the docs build documents it); using it says why not
    VecEnv, MISSING = object, (f"smajoint_mj.envs.sb3 needs stable-baselines3 and torch: pip install torch==2.13.0, "
                               f"then pip install -e '.[rl]' ({err})")

from smajoint_mj.envs.vector import JointVectorEnv


class JointSB3VecEnv(VecEnv):
    """N ``smajoint/Joint-v0`` joints as one SB3 ``VecEnv``; ``**config``: ``JointEnv``'s keyword arguments."""

    def __init__(self, num_envs: int = 64, **config) -> None:
        if MISSING:
            raise ImportError(MISSING)
        config.pop("autoreset_mode", None)  # SB3 resets in the same step: the adapter does it
        self.venv = JointVectorEnv(num_envs, autoreset_mode="Disabled", **config)
        super().__init__(self.venv.num_envs, self.venv.single_observation_space, self.venv.single_action_space)
        self.metadata = {"render_modes": [], "autoreset_mode": "SameStep"}
        self.dt = self.venv.dt
        self._actions: np.ndarray | None = None

    # --- SB3's VecEnv API ------------------------------------------------------------------
    def reset(self):
        seeds = list(self._seeds)
        seed = None if all(s is None for s in seeds) else seeds
        options = [o or {} for o in self._options]
        if any(o != options[0] for o in options):  # SB3 sets options per sub-env; ours are one per reset call
            obs, infos = self.venv.reset(seed=seed)
            for opt in {repr(sorted(o.items())): o for o in options}.values():
                mask = np.array([o == opt for o in options])
                obs, part = self.venv.reset(options={**opt, "reset_mask": mask})
                infos = _merge(infos, part)
        else:
            obs, infos = self.venv.reset(seed=seed, options=options[0] or None)
        self.reset_infos = _split(infos, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        dones = terminated | truncated
        infos = _split(info, self.num_envs)
        for i in range(self.num_envs):
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        if dones.any():
            for i in np.flatnonzero(dones):
                infos[i]["terminal_observation"] = obs[i].copy()
            obs, reset_info = self.venv.reset(options={"reset_mask": dones})
            for i, part in enumerate(_split(reset_info, self.num_envs)):
                if dones[i]:
                    self.reset_infos[i] = part
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        """The vector env's attribute, once per sub-env asked (they share one object)."""
        return [getattr(self.venv, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result] * len(self._get_indices(indices))

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(self._get_indices(indices))  # no gymnasium wrappers inside

    def get_images(self):
        return [None] * self.num_envs  # frames come from JointEnv(render_mode="rgb_array")


def _split(info: dict, n: int) -> list[dict]:
    """gymnasium's vector info (arrays and their ``_key`` masks) -> one dict per sub-env, of Python
    scalars (``tolist``: one C call per key, not one conversion per entry)."""
    out: list[dict] = [{} for _ in range(n)]
    for key, values in info.items():
        if key.startswith("_"):
            continue
        vals = values.tolist() if isinstance(values, np.ndarray) else list(values)
        mask = info.get(f"_{key}")
        if mask is None or mask.all():
            for d, v in zip(out, vals):
                d[key] = v
        else:
            for i in np.flatnonzero(mask):
                out[i][key] = vals[i]
    return out


def _merge(a: dict, b: dict) -> dict:
    """Vector infos of two resets: ``b``'s entries where its masks are set."""
    out = dict(a)
    for key, values in b.items():
        if key.startswith("_"):
            continue
        mask = b[f"_{key}"]
        base = np.array(out.get(key, values), dtype=object if values.dtype == object else values.dtype)
        base[mask] = values[mask]
        out[key] = base
        out[f"_{key}"] = out.get(f"_{key}", np.zeros_like(mask)) | mask
    return out


def export_policy(model, path, env_config: dict, meta: dict | None = None):
    """Write ``model``'s deterministic actor (PPO/A2C: the Gaussian's mean, clipped; SAC/TD3: the
    squashed mean) as ``policy.npz`` (:mod:`smajoint_mj.envs.learned`): numpy only from then on.
    ``env_config``: the keyword arguments of the env it was trained on."""
    import torch

    from smajoint_mj.envs.learned import MlpPolicy, save_policy

    policy = model.policy
    if hasattr(policy, "actor") and hasattr(policy.actor, "mu"):  # SAC (TD3's actor has mu as a Sequential)
        body, head, squash = policy.actor.latent_pi, policy.actor.mu, "Tanh"
    elif hasattr(policy, "mlp_extractor"):  # PPO, A2C
        body, head, squash = policy.mlp_extractor.policy_net, policy.action_net, "Identity"
    else:
        raise ValueError(f"export_policy: no MLP actor in {type(policy).__name__}")
    weights, biases, acts = [], [], []
    for layer in [*body, head]:
        if isinstance(layer, torch.nn.Linear):
            weights.append(layer.weight.detach().cpu().numpy().astype(float))
            biases.append(layer.bias.detach().cpu().numpy().astype(float))
            acts.append("Identity")
        else:
            acts[-1] = type(layer).__name__  # the activation after the last linear layer
    acts[-1] = squash
    return save_policy(path, MlpPolicy(weights, biases, acts), env_config, meta)


def zero_correction(model) -> None:
    """Set the actor's last layer of ``model`` (PPO/A2C's ``action_net``, SAC's ``mu``) to zero, so that its
    mean action is 0 for every observation: with ``residual`` (:mod:`smajoint_mj.envs.residual`) the
    untrained policy is then the base controller exactly, and training starts from a tracking policy."""
    import torch

    policy = model.policy
    head = policy.actor.mu if hasattr(policy, "actor") and hasattr(policy.actor, "mu") else getattr(policy, "action_net", None)
    if not isinstance(head, torch.nn.Linear):
        raise ValueError(f"zero_correction: no linear output layer in {type(policy).__name__}")
    with torch.no_grad():
        head.weight.zero_()
        head.bias.zero_()
