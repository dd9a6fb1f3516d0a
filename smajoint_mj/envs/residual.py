"""Residual control: the action is a bounded correction to a base controller's duties.

Residual reinforcement learning (Johannink et al. 2019, "Residual reinforcement learning for
robot control"; Silver et al. 2018, "Residual policy learning") learns a correction on top of a
controller that already works, instead of the whole law. With ``residual="pi"`` the env runs the
base controller itself, on what a board has (the reference and the measured angle, once per
control period), and an action ``a`` in ``[-1, 1]^2`` applies::

    duty = clip(base_duty + residual_scale * a, 0, 1)        (each side; then the 8-bit PWM)

so ``a = 0`` is the base controller exactly, and the correction is bounded by ``residual_scale``
(duty). A policy whose mean action starts at zero (the last layer at zero,
:func:`smajoint_mj.envs.sb3.zero_correction`) starts as the base controller: the exploration
around it tracks, where a policy from scratch explores near full duty and overheats. The
observation then also holds the base's duties for the coming step (``duty_base_left``,
``duty_base_right``).

The base (:data:`BASES`): ``"pi"`` is :class:`~smajoint_mj.envs.feedback.FeedbackPolicy`, the
paper's antagonistic PI (Section 3.3, Eq. 17-18) at Section 4.4's tracking gains (kP = 0.3,
kI = 0.1) unless ``residual_gains`` says otherwise (``kp``, ``ki``, ``kd``, ``bias``: the
CMA-ES example's four numbers). It is one gain set for every reference: a controller does not
know which reference it is given.

The configuration is part of the env's keyword arguments, so a policy file
(:mod:`smajoint_mj.envs.learned`) carries it, and :class:`~smajoint_mj.envs.learned.LearnedController`
runs base + correction on any plant as the env did in training.
"""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from controllers import PI_PRESETS
from smajoint_mj.core.params import ParamError
from smajoint_mj.envs.feedback import FeedbackPolicy

BASES = {"pi": "the paper's antagonistic PI (Section 3.3) at Section 4.4's tracking gains"}
GAINS = ("kp", "ki", "kd", "bias")  # FeedbackPolicy's
DEFAULT_SCALE = 0.25  # duty: the correction is at most a quarter of full duty either way


def base_gains(residual_gains: Mapping | None) -> dict[str, float]:
    """The base's gains: Section 4.4's tracking PI (kP = 0.3, kI = 0.1, no kd, no bias) under ``residual_gains``."""
    g = PI_PRESETS["tracking"]
    return {"kp": g.kp, "ki": g.ki, "kd": 0.0, "bias": 0.0, **dict(residual_gains or {})}


def check_residual(base, gains, scale) -> tuple[str | None, dict, float]:
    """(base, gains, scale) checked; a one-line ParamError. ``base`` None: no residual (gains and scale unused)."""
    if base is None:
        if gains:
            raise ParamError("residual_gains needs residual (a base controller: " + ", ".join(BASES) + ")")
        return None, {}, float(scale)
    if base not in BASES:
        raise ParamError(f"residual must be one of {', '.join(BASES)} (or None), got {base!r}")
    gains = dict(gains or {})
    unknown = set(gains) - set(GAINS)
    if unknown:
        raise ParamError(f"residual_gains: unknown {', '.join(sorted(unknown))} (known: {', '.join(GAINS)})")
    for k, v in gains.items():
        if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise ParamError(f"residual_gains: {k} must be a finite number >= 0, got {v!r}")
    if isinstance(scale, bool) or not (isinstance(scale, (int, float)) and 0 < scale <= 1):
        raise ParamError(f"residual_scale must be a duty in (0, 1], got {scale!r}")
    return base, {k: float(v) for k, v in gains.items()}, float(scale)


class ResidualBase:
    """The base controller of N sub-environments and its duties for the coming step (``duty``, (N, 2))."""

    def __init__(self, gains: Mapping | None, n: int) -> None:
        self.n = n
        self.law = FeedbackPolicy(**base_gains(gains), n=n)
        self.duty = np.zeros((n, 2))

    def start(self, i: int) -> None:
        """Sub-env ``i`` starts an episode: the base's cold start (no integral, no previous error)."""
        mask = np.zeros(self.n, bool)
        mask[i] = True
        self.law.reset(mask)
        self.duty[i] = 0.0

    def measure(self, mask: np.ndarray, error_deg: np.ndarray, dt: float) -> None:
        """A new measurement for sub-envs ``mask`` (errors theta_ref - theta, deg): the base computes
        its duties for the step to come (once per step: it integrates)."""
        mask = np.asarray(mask, bool)
        self.duty = self.law.duties(error_deg, dt, None if mask.all() else mask)
