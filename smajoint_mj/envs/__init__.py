"""Gymnasium environments of the SMA joint: ``smajoint/Joint-v0`` and its vectorised form.

Importing this package registers the environment (gymnasium 1.x loads no plugin entry points
by itself, so ``import smajoint_mj.envs`` or ``gymnasium.make("smajoint_mj.envs:smajoint/Joint-v0")``
is needed; the ``gymnasium.envs`` entry point in pyproject.toml names :func:`register_envs` for
tools, and gymnasium < 1.0, that do load them)::

    import gymnasium as gym
    import smajoint_mj.envs  # noqa: F401
    env = gym.make("smajoint/Joint-v0", reference="sine-0.1")
    envs = gym.make_vec("smajoint/Joint-v0", num_envs=64, vectorization_mode="vector_entry_point")
"""
from __future__ import annotations

ENV_ID = "smajoint/Joint-v0"


def register_envs() -> None:
    """Register ``smajoint/Joint-v0`` with gymnasium (idempotent)."""
    import gymnasium

    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(
        id=ENV_ID,
        entry_point="smajoint_mj.envs.env:JointEnv",
        vector_entry_point="smajoint_mj.envs.vector:JointVectorEnv",
        # no max_episode_steps: the env truncates at its reference's length itself
        disable_env_checker=False,
    )


register_envs()
