"""Model-based controllers: an observer of the wire model, the heat law inverted, wires biased below A_s.

The PI's three limits (Section 3.3 of the paper) and what answers each:

* **Slow, nonlinear heating** (the duty sets a power, the power a temperature through a
  4.8 s thermal time constant, and the angle follows the temperature only inside the
  transformation window): the controller knows each wire's temperature from an observer,
  a copy of the wire model (``smajoint_mj.core.sma``) fed only with what a board has: the 8-bit
  duties it sent and the strains the measured angle implies (Eq. 10-12). The heat law
  (Eq. 9, 19) inverted gives the duty that reaches a wanted temperature by the next tick.
* **Dead zone below A_s**: each wire is held at a bias just below its stress-shifted A_s,
  A_s + sigma / C_A - margin, with sigma the stress a quasi-static inverse of the nominal model
  expects at the reference (:meth:`ThermalCascade.static_model`), plus a tuned share
  ``stress_comp`` of the observer's departure from it. (Following the observer's stress fully
  is unstable: as both wires co-contract the stress rises, the bias follows it, and the stress
  ratchets; measured: 430 MPa and 115 C within 10 s.) The cost is the holding power, reported
  as the run's electrical energy.
* **Hysteresis**: the antagonist is the fast way back. A wire that must let go does not wait
  to cool through its M window: the other wire, already at the edge of its own A window,
  heats by a few kelvin and pulls.

Two laws use these parts:

:class:`ThermalCascade` commands temperatures (e = theta_ref - theta in degrees; left = flexion)::

    w     = kP e + I + kFF d(theta_ref)/dt                  (K; clipped to +-w_max)
    dI/dt = kI e + (w_s - w) kI / kP                        (back-calculation, like the PI's)
    T*_work = bias + max(ff_gain rise(theta_ref) + w, 0),  T*_idle = bias + max(-w, 0)
    duty  = heat-law inverse (T_est -> T* in one period), T* capped at T_max

with rise(theta_ref) the static inverse's reduced temperature above A_s (reference -> phase
fraction -> temperature). :class:`BiasedPI` keeps the paper's PI law on both wires and only
raises each duty to at least the one that holds the wire at its bias.

Both work on floats or on numpy arrays of gains (a batch of variants), like the PI.
"""
from __future__ import annotations

import numpy as np

from controllers.pi import AntagonisticPI, DifferentialPI, back_calculation_gain
from controllers.thermal import HeatLaw, WireObserver, strain_per_rad
from smajoint_mj.core.params import ZERO_C_K, JointParams


def _col(gain: np.ndarray) -> np.ndarray:
    """A per-variant gain as a column against (variants, 2 wires) arrays."""
    return gain[:, None] if gain.ndim else gain


class ThermalCascade:
    """See the module docstring. ``params`` is the design model (nominal unless told otherwise)."""

    def __init__(self, params: JointParams | None = None, kp: float = 2.0, ki: float = 5.0, kff: float = 0.0,
                 margin_k: float = 2.0, t_max_c: float = 115.0, w_max_k: float = 30.0,
                 stress_comp: float = 0.0, ff_gain: float = 1.0) -> None:
        params = params or JointParams()
        self.heat = HeatLaw.from_params(params)
        self.si = si = params.si()
        self.margin = np.asarray(margin_k, float)
        self.stress_comp = np.asarray(stress_comp, float)
        self.strain_per_rad = strain_per_rad(si)
        self.kp, self.ki, self.kff = (np.asarray(g, float) for g in (kp, ki, kff))
        self.ff_gain = np.asarray(ff_gain, float)
        self.kc = back_calculation_gain(self.kp, self.ki)
        self.t_max = np.asarray(t_max_c, float) + ZERO_C_K
        self.w_max = np.asarray(w_max_k, float)
        self.fan = None  # the experiment's fan (on)
        self.reset()

    def _observer(self, n: int) -> None:
        self._n = n
        self.observer = WireObserver([self.si] * n)
        self.wire = self.observer.state

    def reset(self) -> None:
        self._n = 0
        self.integral = 0.0
        self.prev_ref = None
        self._terms = {"w_k": 0.0, "i_k": 0.0, "t_est_left_c": 0.0, "t_est_right_c": 0.0,
                       "t_set_left_c": 0.0, "t_set_right_c": 0.0}

    def update(self, theta_ref_deg, theta_deg, dt: float):
        e = np.asarray(theta_ref_deg, float) - np.asarray(theta_deg, float)
        n = int(np.size(e)) if np.ndim(e) else 1
        if self._n != n:
            self._observer(n)
        st = self.wire
        temp = st.temp.reshape(n, 2)
        sigma = st.sigma.reshape(n, 2)
        # the edge of each wire's A window at the stress the static model expects at the reference
        # (plus a share of the estimated stress's departure from it), minus a margin
        sigma_ff, rise = self.static_model(theta_ref_deg)
        sigma_bias = sigma_ff + _col(self.stress_comp) * (sigma - sigma_ff)
        bias = self.si.As + sigma_bias / self.si.C_A - _col(self.margin)
        d_left, d_right = self._duties(e, theta_ref_deg, dt, temp, bias, rise)
        d_left, d_right = self.heat.quantize(d_left), self.heat.quantize(d_right)
        self._terms.update({"t_est_left_c": temp[:, 0] - ZERO_C_K, "t_est_right_c": temp[:, 1] - ZERO_C_K,
                            "t_bias_left_c": bias[:, 0] - ZERO_C_K, "t_bias_right_c": bias[:, 1] - ZERO_C_K,
                            "sigma_est_left_mpa": sigma[:, 0] * 1e-6, "sigma_est_right_mpa": sigma[:, 1] * 1e-6})
        self.observer.step(theta_deg, d_left, d_right, dt)
        if n == 1 and np.ndim(e) == 0:
            self._terms = {k: v[0] if np.ndim(v) else v for k, v in self._terms.items()}
            return float(d_left[0]), float(d_right[0])
        return d_left, d_right

    def _duties(self, e, theta_ref_deg, dt, temp, bias, rise):
        """The outer law in kelvin and the heat-law inverse (see the module docstring)."""
        rate = 0.0 if self.prev_ref is None else (theta_ref_deg - self.prev_ref) / dt
        self.prev_ref = theta_ref_deg
        w = self.kp * e + self.integral + self.kff * rate
        w_s = np.clip(w, -self.w_max, self.w_max)
        self.integral = self.integral + dt * (self.ki * e + self.kc * (w_s - w))
        w_col = np.reshape(w_s, (-1,)) if np.ndim(w_s) else np.array([w_s])
        ff = self.ff_gain * rise
        ff_left, ff_right = (ff, 0.0) if theta_ref_deg > 0 else (0.0, ff)
        t_left = np.minimum(bias[:, 0] + np.maximum(ff_left + w_col, 0.0), self.t_max)
        t_right = np.minimum(bias[:, 1] + np.maximum(ff_right - w_col, 0.0), self.t_max)
        self._terms = {"w_k": w_s, "i_k": self.integral, "t_set_left_c": t_left - ZERO_C_K,
                       "t_set_right_c": t_right - ZERO_C_K}
        return (self.heat.duty_to_reach(temp[:, 0], t_left, dt),
                self.heat.duty_to_reach(temp[:, 1], t_right, dt))

    def static_model(self, theta_deg: float) -> tuple[float, float]:
        """The quasi-static inverse of the nominal model at ``theta_deg``: (stress, K above A_s).

        The other wire is cold martensite stretched elastically (E_M) by the joint's strain change
        a = (r1 - r2)/2 abs(theta) / l (Eq. 10-12), so both carry sigma = sigma_0 + E_M a; the
        contracting wire has shortened by a at that stress, so its martensite fraction is
        xi = 1 - (a + (sigma - sigma_0) / E_A) / eps_L (Eq. 4); Eq. 8 on the major heating branch
        gives its reduced temperature A_s + (A_f - A_s) acos(2 xi - 1) / pi. Returned: sigma (Pa)
        and how far that reduced temperature is above A_s (K).
        """
        si = self.si
        a = self.strain_per_rad * abs(np.radians(theta_deg))
        sigma = si.prestress + si.E_M * a
        xi = np.clip(1.0 - (a + (sigma - si.prestress) / si.E_A) / si.eps_L, 0.0, 1.0)
        rise = (si.Af - si.As) * np.arccos(2.0 * xi - 1.0) / np.pi
        return float(sigma), float(rise)

    def terms(self) -> dict[str, float]:
        return {k: float(v) if np.ndim(v) == 0 else v for k, v in self._terms.items()}


class BiasedPI(ThermalCascade):
    """The paper's PI (duty per degree, back-calculation) on wires that are never let cool below a bias.

    Each wire gets the larger of its PI duty and the duty that holds it at its bias just below the
    stress-shifted A_s (heat-law inverse from the observer's temperature, as in
    :class:`ThermalCascade`). The working wire runs above the bias, so there the PI is unchanged;
    the idle wire waits at the edge of its window instead of cooling to ambient, so the cold start
    heats both at once and a change of direction meets no dead zone. Optional feed-forward of the
    static inverse's rise, converted to duty by the loop's own gain ``ff_duty_per_k``.
    """

    def __init__(self, params: JointParams | None = None, kp: float = 0.8, ki: float = 0.5, kc: float = np.nan,
                 margin_k: float = 2.0, stress_comp: float = 0.0, t_max_c: float = 115.0) -> None:
        super().__init__(params, kp=0.0, ki=0.0, margin_k=margin_k, t_max_c=t_max_c, stress_comp=stress_comp)
        kp_a, ki_a, kc_a = (np.asarray(g, float) for g in (kp, ki, kc))
        kc_a = back_calculation_gain(kp_a, ki_a, kc_a)
        scalar = not (np.ndim(kp_a) or np.ndim(ki_a) or np.ndim(kc_a))
        self.pi = AntagonisticPI(float(kp_a), float(ki_a), float(kc_a)) if scalar else AntagonisticPI(kp_a, ki_a, kc_a)

    def reset(self) -> None:
        super().reset()
        if hasattr(self, "pi"):
            self.pi.reset()

    def _duties(self, e, theta_ref_deg, dt, temp, bias, rise):
        pl, pr = self.pi.update(theta_ref_deg, theta_ref_deg - e, dt)
        hold_l = self.heat.duty_to_reach(temp[:, 0], np.minimum(bias[:, 0], self.t_max), dt)
        hold_r = self.heat.duty_to_reach(temp[:, 1], np.minimum(bias[:, 1], self.t_max), dt)
        # never more than the duty that takes the (estimated) wire to the temperature cap
        pl = np.minimum(pl, self.heat.duty_to_reach(temp[:, 0], self.t_max, dt))
        pr = np.minimum(pr, self.heat.duty_to_reach(temp[:, 1], self.t_max, dt))
        self._terms = {k: v for k, v in self.pi.terms().items()}
        return np.maximum(pl, hold_l), np.maximum(pr, hold_r)


WINDOW_FLOOR_KPS = 20.0  # the slowest heating in the window: the 0.1 Hz sine's 19 deg/s needs ~9 K/s


class SafeBiasPI(ThermalCascade):
    """The signed PI (:class:`~controllers.pi.DifferentialPI`) on wires biased at a level that is safe
    even if the real joint loses heat more slowly than the design model says.

    :class:`BiasedPI` holds each wire 2-5 K below its stress-shifted A_s by the design model's heat
    law. The hold duty that does that on the design model takes a wire with half the convection
    tens of kelvin *above* A_s: both wires contract, the stress ratchets and the wires reach 157 C
    (``smajoint compare-controllers``, h0 x0.5). Here the bias temperature is lowered until the
    power that holds it on the design model would still leave a plant with ``conv_margin`` times
    the design's convection coefficient at or below the margin under A_s::

        T_b      = A_s + sigma_ff / C_A - margin           (as in BiasedPI; sigma_ff: static model)
        P_safe   = conv_margin h(T_b) S (T_b - T_amb)      (what the worst plant takes at T_b)
        T_bias   = min(T_b, T such that h(T) S (T - T_amb) = P_safe)

    On the design model that is ~53 C instead of ~81 C for conv_margin = 0.5: half the dead zone is
    gone, and on the worst plant the wire sits below A_s. The heat-law inverse still takes a wire to
    its bias at full duty (a capacity-dominated transient, the same on any plant), and the duty the
    PI asks for is not capped on the observer's temperature: such a cap stops a plant that cools
    faster than the model short (18 deg RMSE on h0 x2 for BiasedPI) and does not protect one that
    cools slower; with one signed integrator the peak temperature is bounded by the loop itself.

    Inside the window the heating rate is bounded by the error: at most ``window_gain * abs(e)`` K/s
    (between 20 and ``window_rate_kps``) once the observer puts a wire within 2 K of its
    stress-shifted A_s (A_s + sigma_est / C_A). Through the dead zone a wire gets full power
    (159 K/s); inside the window the joint moves ~2 deg per kelvin (the static inverse mid-range,
    where the antagonist's stretch shifts the window), so at full power it would move ~5 deg between
    a sample and the duty computed from it (10 ms period + the board's 6 ms,
    ``control.actuation_delay_s``) and snap past the reference (0.1 Hz peak error after 2 s
    5.08 deg, staircase overshoot 7.8 deg, without the bound). With the bound proportional to the
    error the joint approaches a level with a time constant of ~1 / (window_gain x 2 deg/K):
    23 ms at 20 K/(s deg). docs/controllers.md ("Entering the window") gives the settings tried and why these.

    ``preheat_deg`` > 0 gives the wire the reference is heading for the full (unsafe) bias while the
    reference is within that many degrees of 0, so it meets the crossing at the edge of its window
    instead of ~30 K below it. Off by default: on the nominal twin it halves the 0.1 Hz peak error
    after 2 s (2.40 -> 1.16 deg at 18 deg), but on the worst plant the safe bias already *is* the
    full one, so the pre-heat lands in the window and the wires ratchet (231 C at 35 C ambient,
    134 C on h0 x0.5). It is for a design model whose convection and ambient were identified
    (``smajoint identify``, ``--design-params``), together with a ``conv_margin`` near 1.
    """

    def __init__(self, params: JointParams | None = None, kp: float = 0.9, ki: float = 0.6, kc: float = np.nan,
                 kff: float = 0.0, margin_k: float = 2.0, conv_margin: float = 0.5,
                 t_max_c: float = 115.0, preheat_deg: float = 0.0, window_rate_kps: float = 200.0,
                 window_gain: float = 20.0) -> None:
        super().__init__(params, kp=0.0, ki=0.0, margin_k=margin_k, t_max_c=t_max_c)
        kp_a, ki_a, kc_a, kff_a = (np.asarray(g, float) for g in (kp, ki, kc, kff))
        kc_a = back_calculation_gain(kp_a, ki_a, kc_a)
        if not (np.ndim(kp_a) or np.ndim(ki_a) or np.ndim(kc_a) or np.ndim(kff_a)):
            kp_a, ki_a, kc_a, kff_a = float(kp_a), float(ki_a), float(kc_a), float(kff_a)
        self.pi = DifferentialPI(kp_a, ki_a, kc_a, kff_a)
        self.conv_margin = np.asarray(conv_margin, float)
        self.preheat = np.asarray(preheat_deg, float)
        self.window_rate = np.asarray(window_rate_kps, float)
        self.window_gain = np.asarray(window_gain, float)
        self.prev_ref_pre = None

    def reset(self) -> None:
        super().reset()
        if hasattr(self, "pi"):
            self.pi.reset()
        self.prev_ref_pre = None

    def safe_bias(self, t_bias_k):
        """The bias temperature (K) the worst plant (``conv_margin`` x the convection) still holds below
        ``t_bias_k`` at the design model's hold power (fixed point of the design's heat balance)."""
        h, amb = self.heat, self.heat.t_ambient
        p_safe = _col(self.conv_margin) * h.conductance(t_bias_k) * (t_bias_k - amb)
        t = t_bias_k
        for _ in range(6):  # h(T) varies slowly (h2 T^2 is ~10 % of h0): a few iterations converge
            t = amb + p_safe / h.conductance(t)
        return np.minimum(t_bias_k, t)

    def _duties(self, e, theta_ref_deg, dt, temp, bias, rise):
        pl, pr = self.pi.update(theta_ref_deg, theta_ref_deg - e, dt)
        full = np.minimum(bias, _col(self.t_max))
        target = self.safe_bias(full)
        rate = 0.0 if self.prev_ref_pre is None else theta_ref_deg - self.prev_ref_pre
        self.prev_ref_pre = theta_ref_deg
        if np.any(self.preheat):
            # the wire the reference is heading for, within preheat_deg of the crossing: the full bias
            band = _col(self.preheat)  # per variant; 0 (off) must stay off in a batch with others on
            pre = np.concatenate([(rate > 0) & (theta_ref_deg > -band), (rate < 0) & (theta_ref_deg < band)], axis=-1) \
                if np.ndim(band) else np.array([(rate > 0) & (theta_ref_deg > -band), (rate < 0) & (theta_ref_deg < band)])
            target = np.where(np.broadcast_to(pre & (band > 0), target.shape), full, target)
        hold_l = self.heat.duty_to_reach(temp[:, 0], target[:, 0], dt)
        hold_r = self.heat.duty_to_reach(temp[:, 1], target[:, 1], dt)
        if np.any(self.window_rate):
            # within 2 K of its (stress-shifted) A_s a wire heats at most window_gain |e|, between
            # WINDOW_FLOOR_KPS and window_rate_kps
            edge = self.si.As + self.wire.sigma.reshape(temp.shape) / self.si.C_A - 2.0
            err = np.abs(np.reshape(e, (-1, 1)) if np.ndim(e) else np.full((temp.shape[0], 1), abs(e)))
            rate = np.minimum(_col(self.window_rate), np.maximum(WINDOW_FLOOR_KPS, _col(self.window_gain) * err))
            rate = rate * np.ones_like(temp)
            cap = self.heat.duty_to_reach(temp, np.maximum(temp, edge) + rate * dt, dt)
            cap = np.where(rate > 0, cap, 1.0)
            pl = np.minimum(np.broadcast_to(pl, cap[:, 0].shape), cap[:, 0])
            pr = np.minimum(np.broadcast_to(pr, cap[:, 1].shape), cap[:, 1])
        self._terms = {**{k: v for k, v in self.pi.terms().items()},
                       "t_safe_left_c": target[:, 0] - ZERO_C_K, "t_safe_right_c": target[:, 1] - ZERO_C_K}
        return np.maximum(pl, hold_l), np.maximum(pr, hold_r)
