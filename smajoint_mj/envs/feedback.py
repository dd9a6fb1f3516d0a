"""The paper's antagonistic PI as a policy on ``Joint-v0`` observations, for N sub-environments at once.

:class:`FeedbackPolicy` is the paper's antagonistic PI (:class:`controllers.pi.AntagonisticPI`,
Section 3.3, Eq. 17-18: one PI per side, left on e, right on -e, back-calculation anti-windup
with kC = kI / kP) read from the observation, widened by two terms a search may use: a
derivative gain on the error and a common bias duty that keeps both wires warm, both added to
each side's u before its saturation. With ``kd = bias = 0`` it is the paper's controller. Gains
may differ per sub-environment (a population). It is the CMA-ES example's policy
(scripts/learn_policy.py) and the residual's base (:mod:`smajoint_mj.envs.residual`); it needs
nothing of the env, so the env's own modules can use it.
"""
from __future__ import annotations

import numpy as np

from controllers import PI_PRESETS
from controllers.pi import AntagonisticPI


class FeedbackPolicy:
    def __init__(self, kp, ki, kd=0.0, bias=0.0, n: int = 1) -> None:
        b = lambda v: np.broadcast_to(np.asarray(v, float), (n,)).copy()
        self.n = n
        self.kd, self.bias = b(kd), b(bias)
        self.pi = AntagonisticPI(b(kp), b(ki))  # kC = kI / kP per sub-environment (back_calculation_gain)
        self.reset()

    @classmethod
    def paper(cls, reference: str, n: int = 1) -> FeedbackPolicy:
        """The paper's gains for a reference: Section 4.3's for the staircase, 4.4's otherwise."""
        g = PI_PRESETS["step" if reference == "staircase" else "tracking"]
        return cls(g.kp, g.ki, n=n)

    def reset(self, mask=None) -> None:
        keep = np.zeros(self.n, bool) if mask is None else ~np.asarray(mask, bool)
        for side in (self.pi.left, self.pi.right):
            side.integral = np.where(keep, side.integral, 0.0)
        self.prev_error = np.where(keep, getattr(self, "prev_error", np.nan), np.nan)
        self.last = np.where(keep[:, None], getattr(self, "last", 0.0), 0.0)  # the duties of the last update

    def __call__(self, obs: np.ndarray, dt: float) -> np.ndarray:
        """Duties (n, 2) for observations (n, dim) (or one observation (dim,))."""
        single = obs.ndim == 1
        obs = np.atleast_2d(obs).astype(float)
        out = self.duties(obs[:, 1] - obs[:, 0], dt)  # theta_ref - theta (deg)
        return out[0] if single else out

    def duties(self, error_deg: np.ndarray, dt, mask: np.ndarray | None = None) -> np.ndarray:
        """Duties (n, 2) for the errors ``theta_ref - theta`` (n,) in deg, one period ``dt`` on. With
        ``mask``, only those members move on: the others keep their state (and get their last duties)."""
        e = np.asarray(error_deg, float)
        left, right = self.pi.left, self.pi.right
        kept = None if mask is None else (left.integral, right.integral, self.prev_error, self.last)
        de = np.where(np.isnan(self.prev_error), 0.0, (e - self.prev_error) / dt)
        self.prev_error = e
        kd_de = self.kd * de
        out = np.column_stack([left.update(e, dt, self.bias + kd_de), right.update(-e, dt, self.bias - kd_de)])
        if kept is not None:
            m = np.asarray(mask, bool)
            left.integral, right.integral = np.where(m, left.integral, kept[0]), np.where(m, right.integral, kept[1])
            self.prev_error = np.where(m, self.prev_error, kept[2])
            out = np.where(m[:, None], out, kept[3])
        self.last = out
        return out
