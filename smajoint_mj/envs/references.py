"""The references an episode tracks: the paper's, and random ones drawn from the episode's seed.

==================  ============================================================  ==============
name                what                                                          default length
==================  ============================================================  ==============
``staircase``       Fig. 9: 0 -> 30 -> -30 -> 0 deg, 10 deg every 5 s (Sec. 4.3)  60 s
``sine-<f>``        Fig. 10-11: 30 deg sinusoid at f Hz (Section 4.4)             two periods
``random-steps``    levels uniform in [-amp, amp], held 2-6 s each                20 s
``random-sines``    one sinusoid, amplitude 10 deg-amp, 0.03-0.2 Hz, either sign  20 s
``random-smooth``   a C1 curve through random knots every 3 s (cosine blend)      20 s
``random``          one of the three random kinds, chosen from the seed           20 s
==================  ============================================================  ==============

Every reference starts at 0 deg (the joint starts at rest at 0), and every random one stays
within +-``amp`` (default 30 deg, the paper's tracking amplitude). A reference is a plain
function of time (s) -> degrees, drawn once per episode from the episode's generator.
"""
from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from smajoint_mj.experiments.paper import SINE_AMPLITUDE_DEG, STEP_LEVELS_DEG, STEP_PERIOD_S, sinusoid, staircase

RANDOM_KINDS = ("random-steps", "random-sines", "random-smooth")
NAMES = ("staircase", "sine-<f>", *RANDOM_KINDS, "random")
RANDOM_LENGTH_S = 20.0
HOLD_S = (2.0, 6.0)  # random steps: how long each level is held
SINE_FREQ_HZ = (0.03, 0.2)  # random sines: the paper's 0.05 and 0.1 Hz lie inside
SINE_MIN_AMP_DEG = 10.0
KNOT_S = 3.0  # random smooth curves: a knot every 3 s


def check_name(name: str) -> str:
    """``name`` if it names a reference, else a one-line ValueError."""
    if name in ("staircase", "random", *RANDOM_KINDS):
        return name
    if name.startswith("sine-"):
        try:
            f = float(name[5:])
        except ValueError:
            f = math.nan
        if math.isfinite(f) and f > 0:
            return name
    raise ValueError(f"unknown reference '{name}' (known: staircase, sine-<Hz> e.g. sine-0.05, "
                     f"{', '.join(RANDOM_KINDS)}, random)")


def default_length_s(name: str) -> float:
    if name == "staircase":
        return STEP_PERIOD_S * len(STEP_LEVELS_DEG)
    if name.startswith("sine-"):
        return 2.0 / float(name[5:])
    return RANDOM_LENGTH_S


def reference_bound_deg(amp_deg: float = SINE_AMPLITUDE_DEG) -> float:
    """The largest ``abs(theta_ref)`` any reference reaches: the staircase's and the sines' 30 deg, or ``amp_deg``."""
    return max(float(amp_deg), SINE_AMPLITUDE_DEG, max(abs(v) for v in STEP_LEVELS_DEG))


def make_reference(name: str, rng: np.random.Generator, length_s: float,
                   amp_deg: float = SINE_AMPLITUDE_DEG) -> tuple[str, Callable[[float], float]]:
    """(the kind drawn, t -> theta_ref in deg). Only the random kinds draw from ``rng``."""
    name = check_name(name)
    if name == "staircase":
        return name, staircase
    if name.startswith("sine-"):
        return name, sinusoid(float(name[5:]))
    if name == "random":
        name = RANDOM_KINDS[int(rng.integers(len(RANDOM_KINDS)))]
    if name == "random-steps":
        return name, _random_steps(rng, length_s, amp_deg)
    if name == "random-sines":
        a = float(rng.uniform(min(SINE_MIN_AMP_DEG, amp_deg), amp_deg)) * (1.0 if rng.random() < 0.5 else -1.0)
        return name, sinusoid(float(rng.uniform(*SINE_FREQ_HZ)), a)
    return name, _random_smooth(rng, length_s, amp_deg)


def _random_steps(rng, length_s, amp_deg):
    times, levels, t = [], [], 0.0
    while t < length_s:
        t += float(rng.uniform(*HOLD_S))
        times.append(t)
        levels.append(float(rng.uniform(-amp_deg, amp_deg)))
    times_a, levels_a = np.array(times), np.array([0.0, *levels])

    def ref(t: float) -> float:
        return float(levels_a[np.searchsorted(times_a, t, side="right")])
    return ref


def _random_smooth(rng, length_s, amp_deg):
    n = int(math.ceil(length_s / KNOT_S)) + 1
    knots = np.concatenate([[0.0], rng.uniform(-amp_deg, amp_deg, n)])

    def ref(t: float) -> float:
        k = min(int(t // KNOT_S), len(knots) - 2)
        s = min(max(t / KNOT_S - k, 0.0), 1.0)
        w = 0.5 - 0.5 * math.cos(math.pi * s)  # zero slope at every knot: C1
        return float(knots[k] + (knots[k + 1] - knots[k]) * w)
    return ref
