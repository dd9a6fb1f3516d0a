"""Gymnasium environments of the SMA joint: ``smajoint/Joint-v0`` and its vectorised form.

After ``pip install`` (``-e`` or a wheel) nothing needs importing first: the installed startup
hook ``smajoint_gym_hook.pth`` (:mod:`smajoint_mj.gym_hook`) registers the id, with string entry
points, as soon as gymnasium is imported (gymnasium 1.x loads no plugin entry points itself).
``SMAJOINT_NO_GYM_HOOK=1`` turns the hook off; then ``import smajoint_mj.envs`` (this package
registers the id on import) or the id ``"smajoint_mj.envs:smajoint/Joint-v0"`` does it. The
``gymnasium.envs`` entry point in pyproject.toml names :func:`register_envs` for tools, and
gymnasium < 1.0, that load them::

    import gymnasium as gym
    env = gym.make("smajoint/Joint-v0", reference="sine-0.1")
    envs = gym.make_vec("smajoint/Joint-v0", num_envs=64, vectorization_mode="vector_entry_point")
"""
from __future__ import annotations

from smajoint_mj.gym_hook import ENV_ID, register

__all__ = ["ENV_ID", "register_envs"]


def register_envs() -> None:
    """Register ``smajoint/Joint-v0`` with gymnasium (idempotent; the hook's own registration)."""
    import gymnasium

    register(gymnasium)


register_envs()
