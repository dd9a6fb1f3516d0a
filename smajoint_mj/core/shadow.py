"""The shadow twin's residual test: when the joint stops matching its fitted twin, and why.

The twin (:mod:`smajoint_mj.sim.shadow`) is fed the duties the joint got and predicts its angle;
the residual r = measured - predicted angle is normalised by the fit's residual level sigma (the
RMS angle error ``identify`` reports for the fitted twin, ``identify.json``): z = r / sigma.

The detector runs two tests side by side on each tick and raises one alarm, from whichever
crosses its threshold first; both are two-sided CUSUMs (Page's test).

**The level test** catches a residual that jumps (a slack side, an offset, a stopped fan)::

    S+ = max(0, S+ + z - k),   S- = max(0, S- - z - k),   detection when S+ or S- > h

with drift k = :data:`DRIFT` (a residual within k sigma of zero, as the fit's own residuals
are, never accumulates) and threshold h = :data:`THRESHOLD` (in sigma x ticks: a residual held
at 6 sigma is detected after h / (6 - k) = 15 ticks).

**The gain test** catches a slow change of the joint's gain (wire fatigue: eps_L drifting down),
a residual proportional to the twin's excursion p, r = -g p, long before it reaches k sigma.
Its sums are the log-likelihood ratio of r = -gamma p (G-, a loss) and of r = +gamma p (G+)
against r = 0, for Gaussian white residuals of level sigma_g a tick::

    a = gamma p / sigma_g,   y = r / sigma_g
    G- = max(0, G- - a y - a^2 / 2),   G+ = max(0, G+ + a y - a^2 / 2),   detection when G- or G+ > H

gamma = :data:`GAIN_DESIGN`; a sum grows only while the gain has changed by more than gamma / 2
(its allowance). sigma_g = sigma sqrt(:data:`CORRELATION_S` / period): the residual's slow part
stays correlated for about a second, so the test counts one independent sample of level sigma
per second, not one per tick. H = :data:`GAIN_THRESHOLD` nats: for such white residuals Page's
test raises a false alarm at most once in e^H samples. A gain drifting at beta per second is
detected about gamma / (2 beta) + sqrt(2 H sigma^2 T / (gamma mean(p^2) beta)) after it starts
(T = CORRELATION_S).

The change's onset is the last tick at which the detecting sum was zero.

**The cause** is read from the residual's pattern between the onset and a diagnosis window of
:data:`DIAGNOSIS_S` later (the alarm is raised then, except for a slack side, at once):

- *slack side*: the residual moved by more than :data:`SLACK_JUMP_DEG` within
  :data:`SLACK_WINDOW_S` (a bundle that lost its tension lets the other side pull the joint over
  in tens of milliseconds); the left bundle pulls the angle up, so a fall is a slack left side;
- *encoder offset*: the residual stepped at once (its sharpest step, from :data:`STEP_LOOKBACK_S`
  before the onset to :data:`STEP_TICKS` ticks after it, is most of its change) from the nominal
  level (within :data:`NOMINAL_SIGMA` sigma of zero) to a new one and stayed flat (within
  :data:`FLAT_SIGMA` sigma), and a constant fits it at least as well as a share of the twin's
  move since the step (:func:`pattern_fits`): a shifted sensor reads the same amount more
  whatever the joint does, where a gain loss that comes as the joint moves grows with the move;
- *slower cooling (fan failure)*: the joint is further from rest than the twin (mean of
  r sign(prediction) > 0) by a large share of the twin's own excursion (>= :data:`FAN_SHARE`): a joint whose
  wires stay hot reaches its angles on much less drive than the twin needs;
- *gain loss (recoverable strain drop)*: any other lasting residual, the joint falling short of
  the twin's excursion by a share of it.

Nothing here reads or writes a file: :meth:`ResidualMonitor.update` returns an :class:`Alarm`
(or None), the writers record it.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass

DRIFT = 4.0  # k, in sigma: 10 minutes of a nominal sine under 2 mV noise peaked at S = 4 (k = 3: 36, k = 2: 168)
THRESHOLD = 30.0  # h, in sigma x ticks
DIAGNOSIS_S = 1.5  # the pattern read after the onset before the cause is named
SLACK_JUMP_DEG = 8.0
SLACK_WINDOW_S = 0.2
STEP_TICKS = 3
FLAT_SIGMA = 2.5
STEP_LOOKBACK_S = 0.5
NOMINAL_SIGMA = 2.0  # the residual's mean before an offset's step: at the nominal level, within this of zero
FAN_SHARE = 0.25
MIN_EXCURSION_DEG = 1.0  # ticks where the twin is this close to rest say nothing of a gain
HISTORY_S = 10.0  # the residuals kept for the diagnosis
# The gain test. gamma: the change of the joint's gain it is tuned to (its allowance gamma / 2 = 1 %
# is above the gain error a twin fitted to the residual level can hide, sigma / RMS excursion:
# 0.169 / 21 deg = 0.8 % on the 30 deg sine).
GAIN_DESIGN = 0.02
# The residual's slow part (the twin's model error) stays correlated for about a second (the
# nominal sine's residual keeps an autocorrelation of 0.2 at 1 s): the test counts one
# independent sample of level sigma per CORRELATION_S, i.e. white noise of sigma sqrt(T / period) a tick.
CORRELATION_S = 1.0
GAIN_THRESHOLD = 20.0  # nats: under that white model, a false alarm once in e^20 = 5e8 seconds at most

CAUSES = {
    "slack": "a slack side (the bundle lost its tension: a slipped crimp)",
    "encoder_offset": "an encoder offset (the sensor shifted)",
    "slower_cooling": "slower cooling (fan failure)",
    "gain_loss": "a gain loss (the recoverable strain dropped: wire fatigue)",
}


@dataclass(frozen=True)
class Alarm:
    t_s: float  # when it was raised
    onset_s: float  # the CUSUM's estimate of when the change began
    detected_s: float  # when the CUSUM crossed its threshold
    cause: str  # a key of CAUSES
    side: str  # "left", "right" or "" (both, or not a side's)
    statistic: str  # the sum that crossed: "cusum+", "cusum-" (the level test), "gain-", "gain+" (the gain test)
    residual_deg: float  # the mean residual over the diagnosis window
    detail: str

    def line(self) -> str:
        side = f" ({self.side} side)" if self.side else ""
        test = (f"the level CUSUM on the normalised residual, {self.statistic} over h = {THRESHOLD:g}"
                if self.statistic.startswith("cusum") else
                f"the gain CUSUM on the residual against the twin's excursion, {self.statistic} over "
                f"{GAIN_THRESHOLD:g} nats")
        return (f"shadow alarm at t = {self.t_s:.2f} s: {CAUSES[self.cause]}{side}; {self.detail} "
                f"({test} from t = {self.onset_s:.2f} s)")

    def to_dict(self) -> dict:
        return {**asdict(self), "description": self.line()}


class ResidualMonitor:
    """The CUSUM and the diagnosis over one run's ticks; latched after the first alarm."""

    def __init__(self, sigma_deg: float, count_deg: float, period_s: float) -> None:
        if not sigma_deg > 0:
            raise ValueError(f"the residual level must be > 0 deg, not {sigma_deg!r}")
        self.sigma = float(sigma_deg)
        self.count_deg = float(count_deg)  # one ADC count, for an offset's size
        self.period = float(period_s)
        self.sigma_gain = self.sigma * math.sqrt(CORRELATION_S / self.period)  # the gain test's level a tick
        self.s_pos = self.s_neg = 0.0
        self._zero_pos = self._zero_neg = 0  # the last tick at which each sum was zero
        self.g_loss = self.g_rise = 0.0  # the gain test's sums (nats)
        self._zero_loss = self._zero_rise = 0
        self.k = 0
        self.history: deque[tuple[int, float, float, float]] = deque(maxlen=max(10, round(HISTORY_S / period_s)))
        self.detection: tuple[int, int, str] | None = None  # (tick detected, onset tick, statistic)
        self.alarm: Alarm | None = None

    @property
    def statistic(self) -> float:
        """max(S+, S-): the level test's sum, in sigma x ticks (an alarm above THRESHOLD)."""
        return max(self.s_pos, self.s_neg)

    @property
    def gain_statistic(self) -> float:
        """max(G-, G+): the gain test's sum, in nats (an alarm above GAIN_THRESHOLD)."""
        return max(self.g_loss, self.g_rise)

    def update(self, t_s: float, residual_deg: float, predicted_deg: float) -> Alarm | None:
        """One tick; returns the alarm on the tick it is raised, else None."""
        k = self.k
        self.k += 1
        self.history.append((k, t_s, residual_deg, predicted_deg))
        if self.alarm is not None:
            return None
        z = residual_deg / self.sigma
        self.s_pos = max(0.0, self.s_pos + z - DRIFT)
        self.s_neg = max(0.0, self.s_neg - z - DRIFT)
        if self.s_pos == 0.0:
            self._zero_pos = k
        if self.s_neg == 0.0:
            self._zero_neg = k
        # the gain test: the log-likelihood ratio of r = -+GAIN_DESIGN x p against r = 0
        a, y = GAIN_DESIGN * predicted_deg / self.sigma_gain, residual_deg / self.sigma_gain
        self.g_loss = max(0.0, self.g_loss - a * y - 0.5 * a * a)
        self.g_rise = max(0.0, self.g_rise + a * y - 0.5 * a * a)
        if self.g_loss == 0.0:
            self._zero_loss = k
        if self.g_rise == 0.0:
            self._zero_rise = k
        if self.detection is None:
            if self.s_pos > THRESHOLD:
                self.detection = (k, self._zero_pos + 1, "cusum+")
            elif self.s_neg > THRESHOLD:
                self.detection = (k, self._zero_neg + 1, "cusum-")
            elif self.g_loss > GAIN_THRESHOLD:
                self.detection = (k, self._zero_loss + 1, "gain-")
            elif self.g_rise > GAIN_THRESHOLD:
                self.detection = (k, self._zero_rise + 1, "gain+")
        if self.detection is not None:
            self.alarm = self._diagnose(t_s)
            return self.alarm
        return None

    def _step(self, hist: list[tuple[int, float, float, float]], onset: int) -> int:
        """The index in ``hist`` of the sharpest step of the residual near ``onset``: where the mean of the
        STEP_TICKS + 2 ticks after differs most from the mean of as many before, from STEP_LOOKBACK_S before
        the onset (a CUSUM starts counting once the residual passes its drift, after the change began)
        to STEP_TICKS after it."""
        n = STEP_TICKS + 2
        r = [h[2] for h in hist]
        lookback = round(STEP_LOOKBACK_S / self.period)
        best, where = -1.0, None
        for i, h in enumerate(hist):
            if onset - lookback <= h[0] <= onset + STEP_TICKS and n <= i <= len(hist) - n:
                jump = abs(sum(r[i:i + n]) - sum(r[i - n:i])) / n
                if jump > best:
                    best, where = jump, i
        if where is None:  # no room around the onset (the history's first ticks)
            where = next((i for i, h in enumerate(hist) if h[0] >= onset), 0)
        return where

    def _window(self, onset: int) -> list[tuple[int, float, float, float]]:
        return [h for h in self.history if h[0] >= onset]

    def _diagnose(self, t_s: float) -> Alarm | None:
        detected, onset, stat = self.detection
        hist = list(self.history)
        tick_t = {h[0]: h[1] for h in hist}
        onset_s = tick_t.get(onset, hist[0][1])
        detected_s = tick_t[detected]
        window = self._window(onset)
        r = [h[2] for h in window]
        mean_r = sum(r) / len(r)

        def alarm(cause: str, side: str, detail: str) -> Alarm:
            return Alarm(t_s, onset_s, detected_s, cause, side, stat, mean_r, detail)

        # a slack side: a fast, large move of the residual (any time since the onset)
        span = max(1, round(SLACK_WINDOW_S / self.period))
        seq = [h[2] for h in hist if h[0] >= onset - span]
        for i in range(span, len(seq)):
            move = seq[i] - seq[i - span]
            if abs(move) > SLACK_JUMP_DEG:
                return alarm("slack", "left" if move < 0 else "right",
                             f"the residual moved {move:+.1f} deg within {SLACK_WINDOW_S:g} s")
        if t_s < onset_s + DIAGNOSIS_S:
            return None  # not yet: the pattern needs the diagnosis window
        # an encoder offset: the residual steps at once from the nominal level to a new one and stays
        # there, a constant whatever the twin does (a gain loss that comes as the joint moves is a
        # step too, but one that grows with the twin's move, over the joint's own response time)
        split = self._step(hist, onset)
        after = hist[split:]
        ra = [h[2] for h in after]
        level = sum(ra) / len(ra)
        before = [h[2] for h in hist[max(0, split - 50):split]]
        base = sum(before) / len(before) if before else 0.0
        n = STEP_TICKS + 2
        size = sum(ra[:n]) / n - (sum(before[-n:]) / len(before[-n:]) if before else 0.0)
        spread = math.sqrt(sum((x - level) ** 2 for x in ra) / len(ra))
        offset_fit, gain_fit = pattern_fits([x - base for x in ra], [h[3] - after[0][3] for h in after])
        # (a step needs the level before it: none where the onset is as old as the history kept)
        if len(before) >= n and abs(base) <= NOMINAL_SIGMA * self.sigma and abs(level - base) >= 0.5 * self.count_deg \
                and abs(size) >= 0.7 * abs(level - base) and spread <= FLAT_SIGMA * self.sigma \
                and offset_fit <= gain_fit:
            counts = (level - base) / self.count_deg
            return alarm("encoder_offset", "", f"the residual stepped by {level - base:+.2f} deg "
                                               f"({counts:+.1f} counts) and stayed flat")
        # slower cooling or a gain loss: the joint beyond or short of the twin's excursion
        moving = [(x, p) for (_, _, x, p) in window if abs(p) >= MIN_EXCURSION_DEG]
        excess = sum(x * math.copysign(1.0, p) for x, p in moving) / len(moving) if moving else 0.0
        reach = sum(abs(p) for _, p in moving) / len(moving) if moving else 0.0
        # a twin that barely moves while the joint does: all of the joint's excursion is excess
        share = abs(mean_r) / max(reach, MIN_EXCURSION_DEG)
        if (excess > 0 or not moving) and share >= FAN_SHARE:
            return alarm("slower_cooling", "", f"the joint is {abs(mean_r):.2f} deg further from rest than the "
                                               f"twin ({share:.0%} of its excursion)")
        return alarm("gain_loss", "", f"the joint falls short of the twin's moves by {abs(mean_r):.2f} deg "
                                      f"({share:.0%} of its excursion), not in one step")


def pattern_fits(residual: list[float], moved: list[float]) -> tuple[float, float]:
    """The RMS misfit (deg) of the two patterns a new residual can follow over a window after its
    onset: a constant (an offset: the sensor reads the same amount more whatever the joint does)
    and a share of the twin's move since the onset, r = g (p - p_onset) (a gain: the joint goes
    that share less far, or further, on each move it makes; it starts at zero and grows as the
    joint moves). Each is the least-squares fit of its one parameter."""
    n = len(residual)
    mean = sum(residual) / n
    offset = sum((x - mean) ** 2 for x in residual) / n
    mm = sum(m * m for m in moved)
    g = sum(x * m for x, m in zip(residual, moved)) / mm if mm > 0 else 0.0
    gain = sum((x - g * m) ** 2 for x, m in zip(residual, moved)) / n
    return math.sqrt(offset), math.sqrt(gain)


def detector_settings() -> dict:
    """The two tests and their settings, as a run's summary records them."""
    return {"statistic": "two-sided CUSUM on residual / residual_level_deg (level) and two-sided CUSUM of the "
                         "log-likelihood ratio of residual = -+gain_design x predicted (gain)",
            "drift_sigma": DRIFT, "threshold": THRESHOLD, "gain_design": GAIN_DESIGN,
            "gain_correlation_s": CORRELATION_S, "gain_threshold_nats": GAIN_THRESHOLD}
