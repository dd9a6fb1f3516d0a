"""Gymnasium environments of any mechanism (docs/mechanisms.md): ``smajoint/Finger-v0``,
``smajoint/BiasSpring-v0``, ``smajoint/PaperJoint-v0`` (one id per shipped mechanism, the folder's
name in CamelCase), and ``smajoint/Mechanism-v0`` with ``mechanism="NAME|DIR"`` for any folder.

Registering reads only the folder names (no numpy, MuJoCo or simulation is imported until an
environment is made).

.. rubric:: Action Space

``Box(0, 1, (channels,), float32)``: one duty per channel, in the order of the description's
``[channel.*]`` tables; quantised to each channel's PWM and held for one control period (no
actuation delay: an action is the drive of its step). Every fan runs (Section 4).

.. rubric:: Observation Space

``Box(float32, (2 x joints,))``: every measured joint's position through its sensor (deg for a
hinge, mm for a slide), then its reference, in the description's joint order
(``env.unwrapped.observation_names``).

.. rubric:: Rewards

:func:`~smajoint_mj.envs.core.reward` with the error over every joint (the root of the sum of
the squared errors, each in its joint's unit), the energy every bundle drew during the step, and
every bundle's temperature over the limit, the error clipped at the largest sensor range plus
span. *Terminated*: a wire above the safety limit (:class:`~smajoint_mj.envs.core.SafetyLimits`;
the joints' own ranges are the MJCF's limits), with the joint env's termination term (the worst
step's cost for every step left). *Truncated*: the episode's length; a step after the end raises
:class:`~smajoint_mj.envs.core.EpisodeOver`.

.. rubric:: Arguments

``mechanism`` (``Mechanism-v0`` only), ``reference``: ``"step"`` (the staircase on every joint),
``"sine-<Hz>"``, or ``"random-steps"`` (the default: a level per joint every 2-5 s, drawn in its
reference span); ``episode_s`` (default: the staircase's 60 s, a sine's two periods, 20 s random).
References are the experiments' (:func:`~smajoint_mj.experiments.mechanism.joint_reference`).
"""
from __future__ import annotations

import gymnasium

from smajoint_mj.core.mechanism import shipped_mechanisms

GENERIC_ID = "smajoint/Mechanism-v0"
RANDOM_EPISODE_S = 20.0


def env_id(name: str) -> str:
    """``smajoint/<CamelCase of the folder name>-v0``: finger -> Finger-v0, bias_spring -> BiasSpring-v0."""
    return "smajoint/" + "".join(part.capitalize() for part in name.split("_")) + "-v0"


def register_mechanisms() -> list[str]:
    """Register :data:`GENERIC_ID` and one id per shipped mechanism (idempotent); the ids."""
    ids = [GENERIC_ID] + [env_id(n) for n in shipped_mechanisms()]
    kwargs = {GENERIC_ID: {}} | {env_id(n): {"mechanism": n} for n in shipped_mechanisms()}
    for i in ids:
        if i not in gymnasium.registry:
            gymnasium.register(id=i, entry_point="smajoint_mj.envs.mechanism_env:MechanismEnv", kwargs=kwargs[i],
                               disable_env_checker=False)
    return ids
