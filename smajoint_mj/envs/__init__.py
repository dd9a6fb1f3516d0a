"""Gymnasium environments of the SMA joint: ``smajoint/Joint-v0`` and its vectorised form.

Importing this package registers the id, as gymnasium's own third-party environments do
(gymnasium 1.x loads no plugins: an environment is registered by importing its module)::

    import gymnasium as gym
    import smajoint_mj.envs

    gym.register_envs(smajoint_mj.envs)  # a no-op that tells linters and IDEs the import is used
    env = gym.make("smajoint/Joint-v0", reference="sine-0.1")
    envs = gym.make_vec("smajoint/Joint-v0", num_envs=64, vectorization_mode="vector_entry_point")

With nothing imported, the id ``"smajoint_mj.envs:smajoint/Joint-v0"`` makes gymnasium import
this package first (``gymnasium.make`` and ``gymnasium.make_vec`` split an id at ``:`` and import
the module on its left). The entry points are strings, so registering imports nothing of numpy,
MuJoCo or the simulation: they load when an environment is made.
"""
from __future__ import annotations

import gymnasium

ENV_ID = "smajoint/Joint-v0"
MAX_EPISODE_STEPS = 6000  # the staircase: 12 levels x 5 s (Section 4.3) at the 10 ms control period

__all__ = ["ENV_ID", "MAX_EPISODE_STEPS", "register"]


def register() -> None:
    """Register :data:`ENV_ID` with gymnasium (idempotent: a second call changes nothing)."""
    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(
        id=ENV_ID,
        entry_point="smajoint_mj.envs.env:JointEnv",
        vector_entry_point="smajoint_mj.envs.vector:JointVectorEnv",
        # The env truncates at its episode's own length; the TimeLimit make() adds is the longest
        # of the paper's references, the 60 s staircase (Fig. 9). A longer episode (a sine below
        # 1/30 Hz, episode_s > 60) needs gym.make(..., max_episode_steps=N) or -1.
        max_episode_steps=MAX_EPISODE_STEPS,
        disable_env_checker=False,
    )


register()

# One id per shipped mechanism (smajoint/Finger-v0 ...) and smajoint/Mechanism-v0: envs/mechanism.py
from smajoint_mj.envs.mechanism import register_mechanisms  # noqa: E402

register_mechanisms()
