"""The env's feedback policy is the project's antagonistic PI (controllers/pi.py) read from the
observation, plus a derivative and a bias term: checked against the law it used to carry itself."""
from __future__ import annotations

import numpy as np
import pytest

from controllers.pi import AntagonisticPI, PIController, back_calculation_gain
from smajoint_mj.envs.policies import FeedbackPolicy


class _PreviousLaw:
    """FeedbackPolicy's own antagonistic PI as it was written before it used controllers.pi."""

    def __init__(self, kp, ki, kd=0.0, bias=0.0, n=1):
        b = lambda v: np.broadcast_to(np.asarray(v, float), (n,)).copy()
        self.n = n
        self.kp, self.ki, self.kd, self.bias = b(kp), b(ki), b(kd), b(bias)
        self.kc = np.divide(self.ki, self.kp, out=np.zeros(n), where=self.kp > 0)
        self.integral = np.zeros((n, 2))
        self.prev_error = np.full(n, np.nan)

    def reset(self, mask):
        self.integral[mask] = 0.0
        self.prev_error[mask] = np.nan

    def __call__(self, obs, dt):
        obs = np.atleast_2d(obs).astype(float)
        e = obs[:, 1] - obs[:, 0]
        de = np.where(np.isnan(self.prev_error), 0.0, (e - self.prev_error) / dt)
        self.prev_error = e
        out = np.empty((self.n, 2))
        for side, sign in ((0, 1.0), (1, -1.0)):
            es = sign * e
            u = self.bias + self.kp * es + self.integral[:, side] + self.kd * sign * de
            us = np.clip(u, 0.0, 1.0)
            self.integral[:, side] += dt * (self.ki * es + self.kc * (us - u))
            out[:, side] = us
        return out


def test_the_policy_gives_the_previous_laws_duties_on_a_recorded_sequence():
    """A population of 4 (one with kP = 0: no back-calculation), derivative and bias terms, a
    reference that saturates both sides and a reset of two members half-way."""
    rng = np.random.default_rng(3)
    gains = dict(kp=[0.3, 0.125, 0.0, 1.5], ki=[0.1, 0.0004, 0.2, 0.05], kd=[0.0, 0.02, 0.01, 0.05],
                 bias=[0.0, 0.1, 0.05, 0.2], n=4)
    new, old = FeedbackPolicy(**gains), _PreviousLaw(**gains)
    ref = np.repeat([10.0, 30.0, -30.0, 0.0], 50)
    theta = np.cumsum(rng.normal(0.0, 1.5, (ref.size, 4)), axis=0)
    worst = 0.0
    for k in range(ref.size):
        if k == 100:
            mask = np.array([True, False, True, False])
            new.reset(mask)
            old.reset(mask)
        obs = np.column_stack([theta[k], np.full(4, ref[k]), np.zeros((4, 3))])
        a, b = new(obs, 0.01), old(obs, 0.01)
        worst = max(worst, float(np.max(np.abs(a - b))))
        assert a.shape == (4, 2) and np.all((a >= 0) & (a <= 1))
    assert worst < 1e-12  # only the order of the additions differs
    assert np.allclose(new.pi.left.integral, old.integral[:, 0], atol=1e-12)


def test_without_derivative_and_bias_it_is_the_papers_pi_exactly():
    pol, pi = FeedbackPolicy(0.3, 0.1), AntagonisticPI(0.3, 0.1)
    for ref, th in [(10.0, 0.0), (10.0, 3.0), (-5.0, 8.0), (0.0, 0.0), (40.0, -3.0)]:
        out = pol(np.array([th, ref, 0.0]), 0.01)
        assert out.shape == (2,)
        assert tuple(out) == pi.update(ref, th, 0.01)  # the same arithmetic, bit for bit


def test_pi_controller_takes_the_back_calculation_gain_rule():
    assert PIController(0.3, 0.1).kc == pytest.approx(0.1 / 0.3, rel=1e-15)
    assert PIController(0.0, 0.1).kc == 0.0 and PIController(-0.5, 0.1).kc == 0.0  # no kP: no back-calculation
    assert PIController(0.3, 0.1, kc=2.0).kc == 2.0
    arrays = PIController(np.array([0.3, 0.0]), np.array([0.1, 0.2]))  # a population: one gain each
    np.testing.assert_array_equal(arrays.kc, back_calculation_gain([0.3, 0.0], [0.1, 0.2]))
