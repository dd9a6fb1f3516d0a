"""The SMA wire model (Section 3.1), over numpy arrays of bundles.

One *bundle* is one side of one joint: ``n`` identical wires in mechanical
parallel (Table 2: n = 2). Every array here has one entry per bundle, so the
two sides of one joint, or both sides of a thousand joint variants, advance
with the same numpy calls. All values are SI: K, Pa, m, s, W.

The model, per physics step of length ``dt`` (called exactly once per step,
with the strain from the step's fresh tendon length):

1. **Joule heating with convection** (Eq. 9)::

       m c_p dT/dt = P - h(T) S (T - T_0),    h = h0 + h2 T^2   (T in deg C in h)

   integrated exactly over the step for h frozen at the step's start (an
   exponential step: exact for constant h, stable for any dt).

2. **Liang-Rogers phase kinetics** (Eq. 7-8) in the stress-shifted (reduced)
   temperatures ``T_A = T - sigma / C_A`` and ``T_M = T - sigma / C_M``. The
   printed b_A, b_M lost their signs; b_A = -a_A / C_A and b_M = -a_M / C_M are
   the only choice for which the paper's own windows hold (xi = xi_M at
   T = A_s + sigma/C_A and 0 at A_f + sigma/C_A; xi = xi_A at M_s + sigma/C_M and
   1 at M_f + sigma/C_M): tension raises the transformation temperatures.
   With f_A = (1 + cos(pi clip((T_A - A_s)/(A_f - A_s)))) / 2 and
   g_M = (1 - cos(pi clip((T_M - M_f)/(M_s - M_f)))) / 2::

       heating (T_A rising):  xi = min(xi, xi_M f_A(T_A))             (Eq. 8)
       cooling (T_M falling): xi = max(xi, 1 - (1 - xi_A) g_M(T_M))   (Eq. 7)

   **Reversal bookkeeping**: xi_M and xi_A are the fractions where the current
   transformation started. At a reversal they are re-anchored so that the new
   branch passes through the present point (xi_M = xi / f_A(T_A), 1 - xi_A =
   (1 - xi) / g_M(T_M)); outside the window this is the textbook
   xi_M = xi (xi_A = xi), inside it keeps xi continuous, where the textbook
   anchor would jump. With min/max, heating never raises xi and cooling never
   lowers it, so minor loops stay inside the major loop and xi stays in [0, 1].

3. **Rate-form constitutive law** (Eq. 1-5), with E(xi) = (1 - xi) E_A + xi E_M::

       d sigma = E(xi) (d eps - eps_L d xi)

   E is taken at the step's mean xi (exact for the d xi term, as E is linear
   in xi). Steps 2 and 3 are solved together: the new xi is the one that lies on
   its branch at the stress it itself produces (a scalar root, bracketed). An
   explicit update (xi from the old stress) overshoots and ratchets, because the
   stress one step of transformation releases, E eps_L d xi, shifts the window by
   ~9x that step's temperature rise; on a light free wire it recovered 6 % more
   than eps_L at dt = 0.2 ms. The integral is kept as a "virtual" stress s; the wire's stress is
   max(s, 0): a slack wire carries no compression, and because s keeps
   integrating while slack, the wire takes load again at the same length at
   which it went slack.

The paper neglects the thermoelastic term (Theta = 0) and latent heat; so do we.

The step is one loop over bundles, a :func:`~smajoint_mj.core.kernels.kernel`: plain Python for a
short run, numba-compiled (one call of ~1 us for two bundles) once a process has run enough steps
to pay for numba's start-up (:mod:`smajoint_mj.core.kernels`); both give the same bits.
"""
from __future__ import annotations

import math

import numpy as np

from smajoint_mj.core.kernels import kernel
from smajoint_mj.core.params import ZERO_C_K, SiParams
from smajoint_mj.core.power import wire_power

HEATING, IDLE, COOLING = 1.0, 0.0, -1.0
_TINY = 1e-12

# The per-bundle constants, one row each of WireConstants.array.
CONST_FIELDS = (
    "E_A", "E_M", "eps_L", "n_wires", "area", "length", "As", "Af", "Ms", "Mf", "C_A", "C_M",
    "heat_capacity",  # m c_p of one wire, J/K
    "full_power",  # W in one wire at duty 1: power.wire_power(1, params) / n (drive efficiency included)
    "surface",  # one wire, m^2
    "h0_forced", "h2_forced", "h0_natural", "h2_natural", "T_ambient",
    "pwm_power",  # 1: P = duty P_full; 0: Eq. 19's P = duty^2 P_full (power.duty_fraction)
)
# The per-bundle state, one row each of WireState.array.
STATE_FIELDS = (
    "temp", "xi",
    "stress",  # the virtual stress s; the wire carries max(s, 0)
    "strain",
    "xi_M",  # heating branch anchor (Eq. 8)
    "one_minus_xi_A",  # cooling branch anchor (Eq. 7), kept as 1 - xi_A
    "mode",  # HEATING, COOLING or IDLE (no direction yet)
    "reduced_A", "reduced_M",  # T - sigma/C_A and T - sigma/C_M at the last step
)
_C = {name: i for i, name in enumerate(CONST_FIELDS)}
_S = {name: i for i, name in enumerate(STATE_FIELDS)}
# The same rows as plain integers, for the compiled kernel (numba folds them as constants).
(C_EA, C_EM, C_EPS_L, C_N, C_AREA, C_LENGTH, C_AS, C_AF, C_MS, C_MF, C_CA, C_CM, C_HEAT_CAP, C_FULL_POWER,
 C_SURFACE, C_H0_FORCED, C_H2_FORCED, C_H0_NATURAL, C_H2_NATURAL, C_T_AMB, C_PWM) = range(len(CONST_FIELDS))
(S_TEMP, S_XI, S_STRESS, S_STRAIN, S_XI_M, S_ONE_MINUS_XI_A, S_MODE, S_RED_A, S_RED_M) = range(len(STATE_FIELDS))


class _Rows:
    """Named row views into a 2-D array (rows = fields, columns = bundles)."""

    _fields: tuple[str, ...] = ()

    def __init__(self, array: np.ndarray) -> None:
        object.__setattr__(self, "array", array)

    def __getattr__(self, name: str) -> np.ndarray:
        try:
            return self.array[self._index[name]]
        except KeyError:
            raise AttributeError(name) from None

    def __setattr__(self, name: str, value) -> None:
        self.array[self._index[name]] = value

    @property
    def n(self) -> int:
        return self.array.shape[1]


class WireConstants(_Rows):
    _index = _C

    @classmethod
    def from_si(cls, sis: list[SiParams]) -> WireConstants:
        """One bundle per entry of ``sis``."""
        a = np.full((len(CONST_FIELDS), len(sis)), np.nan)  # a row left unset is NaN, not stale memory
        for j, s in enumerate(sis):
            values = dict(
                E_A=s.E_A, E_M=s.E_M, eps_L=s.eps_L, n_wires=s.n_wires, area=s.area, length=s.length,
                As=s.As, Af=s.Af, Ms=s.Ms, Mf=s.Mf, C_A=s.C_A, C_M=s.C_M, heat_capacity=s.mass * s.cp,
                full_power=float(wire_power(1.0, s)) / s.n_wires, surface=s.surface,
                h0_forced=s.h0_forced, h2_forced=s.h2_forced, h0_natural=s.h0_natural,
                h2_natural=s.h2_natural, T_ambient=s.T_ambient, pwm_power=float(s.pwm_power),
            )
            for name, v in values.items():
                a[_C[name], j] = v
        return cls(a)

    def heating_power_w(self, duty) -> np.ndarray:
        """The kernel's Joule power in ONE wire of each bundle at a MOSFET duty (Eq. 9, 19): what
        the wires are heated with (``power.wire_power`` / n, which a test holds it to)."""
        return np.array([_wire_power(self.array, i, float(d)) for i, d in enumerate(np.broadcast_to(duty, (self.n,)))])


class WireState(_Rows):
    _index = _S

    @classmethod
    def initial(cls, c: WireConstants, prestress, strain, xi: float = 1.0) -> WireState:
        """Bundles at ambient temperature, pre-stressed, in phase ``xi`` (1 = martensite)."""
        n = c.n
        a = np.zeros((len(STATE_FIELDS), n))
        s = cls(a)
        s.temp = c.T_ambient
        s.xi = xi
        s.stress = np.broadcast_to(np.asarray(prestress, float), (n,))
        s.strain = np.broadcast_to(np.asarray(strain, float), (n,))
        s.xi_M = xi
        s.one_minus_xi_A = 1.0 - xi
        s.mode = IDLE
        sigma = np.maximum(s.stress, 0.0)
        s.reduced_A = s.temp - sigma / c.C_A
        s.reduced_M = s.temp - sigma / c.C_M
        return s

    @property
    def sigma(self) -> np.ndarray:
        """The stress the wires carry (no compression), Pa."""
        return np.maximum(self.stress, 0.0)

    def copy(self) -> WireState:
        return WireState(self.array.copy())


# --- the model's pieces (scalar functions, compiled) --------------------------------------
@kernel
def convection_coefficient(temp_k, h0, h2):
    """h = h0 + h2 T^2 (Eq. 9), T in degrees Celsius as Table 2's h2 = 0.001 implies."""
    t_c = temp_k - ZERO_C_K
    return h0 + h2 * t_c * t_c


@kernel
def austenite_curve(reduced_temp, As, Af):
    """f_A: 1 below A_s, 0 above A_f, the cosine of Eq. 8 between."""
    x = min(max((reduced_temp - As) / (Af - As), 0.0), 1.0)
    return 0.5 * (1.0 + math.cos(math.pi * x))


@kernel
def martensite_curve(reduced_temp, Mf, Ms):
    """g_M: 0 below M_f, 1 above M_s, the cosine of Eq. 7 between."""
    x = min(max((reduced_temp - Mf) / (Ms - Mf), 0.0), 1.0)
    return 0.5 * (1.0 - math.cos(math.pi * x))


@kernel
def _wire_power(c, i, duty):
    # power.wire_power inline (numba cannot call it): the full power per wire from the row it
    # filled, times power.duty_fraction
    d = min(max(duty, 0.0), 1.0)
    full = c[C_FULL_POWER, i]
    return d * full if c[C_PWM, i] > 0.5 else d * d * full


@kernel
def heat_step(temp, power, h0, h2, dt, t_amb, surface, heat_capacity):
    """T after dt with power P in one wire, h frozen at the start (exact for constant h)."""
    hs = convection_coefficient(temp, h0, h2) * surface  # W/K
    if hs <= _TINY:
        return temp + dt * power / heat_capacity
    t_inf = t_amb + power / hs
    return t_inf + (temp - t_inf) * math.exp(-dt * hs / heat_capacity)


@kernel
def _stress_after(xi_new, xi, stress, d_eps, E_A, E_M, eps_L):
    """Eq. 4 over one step with E (Eq. 2) at the step's mean xi (exact for the d xi term)."""
    e_mid = E_A + 0.5 * (xi + xi_new) * (E_M - E_A)
    return stress + e_mid * (d_eps - eps_L * (xi_new - xi))


_ROOT_TOL = 1e-12
_ROOT_MAX_ITER = 100


@kernel
def _heating_residual(x, xi, xi_M, temp, stress, d_eps, E_A, E_M, eps_L, C_A, As, Af):
    sig = max(_stress_after(x, xi, stress, d_eps, E_A, E_M, eps_L), 0.0)
    return x - xi_M * austenite_curve(temp - sig / C_A, As, Af)


@kernel
def _cooling_residual(x, xi, one_minus_xi_A, temp, stress, d_eps, E_A, E_M, eps_L, C_M, Mf, Ms):
    sig = max(_stress_after(x, xi, stress, d_eps, E_A, E_M, eps_L), 0.0)
    return x - (1.0 - one_minus_xi_A * martensite_curve(temp - sig / C_M, Mf, Ms))


@kernel
def _solve_heating(xi, xi_M, temp, stress, d_eps, E_A, E_M, eps_L, C_A, As, Af):
    """xi_new = min(xi, xi_M f_A(T - sigma(xi_new)/C_A)), sigma(xi_new) from Eq. 4.

    Solving this, instead of using the step's old stress, keeps a blocked wire on its
    branch: an explicit update overshoots (the stress it releases shifts A_s by
    E eps_L dxi / C_A, ~9x the temperature step) and ratchets. The residual rises
    monotonically with xi_new (more martensite, less stress, higher reduced temperature,
    lower f_A), so the root in [0, xi] is unique: Illinois false position, bracketed.
    """
    hi, f_hi = xi, _heating_residual(xi, xi, xi_M, temp, stress, d_eps, E_A, E_M, eps_L, C_A, As, Af)
    if f_hi <= 0.0:
        return xi  # no transformation in this step
    lo, f_lo = 0.0, _heating_residual(0.0, xi, xi_M, temp, stress, d_eps, E_A, E_M, eps_L, C_A, As, Af)
    if f_lo >= 0.0:
        return 0.0  # past A_f even at full austenite: done
    return _illinois(lo, f_lo, hi, f_hi, True, xi, xi_M, temp, stress, d_eps, E_A, E_M, eps_L, C_A, As, Af)


@kernel
def _solve_cooling(xi, one_minus_xi_A, temp, stress, d_eps, E_A, E_M, eps_L, C_M, Mf, Ms):
    """xi_new = max(xi, 1 - (1 - xi_A) g_M(T - sigma(xi_new)/C_M)), the root in [xi, 1]."""
    lo, f_lo = xi, _cooling_residual(xi, xi, one_minus_xi_A, temp, stress, d_eps, E_A, E_M, eps_L, C_M, Mf, Ms)
    if f_lo >= 0.0:
        return xi
    hi, f_hi = 1.0, _cooling_residual(1.0, xi, one_minus_xi_A, temp, stress, d_eps, E_A, E_M, eps_L, C_M, Mf, Ms)
    if f_hi <= 0.0:
        return 1.0  # below M_f even at full martensite: done
    return _illinois(lo, f_lo, hi, f_hi, False, xi, one_minus_xi_A, temp, stress, d_eps, E_A, E_M, eps_L,
                     C_M, Mf, Ms)


@kernel
def _illinois(lo, f_lo, hi, f_hi, heating, xi, anchor, temp, stress, d_eps, E_A, E_M, eps_L, C, T1, T2):
    """Root of the residual bracketed by f_lo < 0 < f_hi (false position, Illinois variant)."""
    side = 0
    for _ in range(_ROOT_MAX_ITER):
        x = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
        if heating:
            f = _heating_residual(x, xi, anchor, temp, stress, d_eps, E_A, E_M, eps_L, C, T1, T2)
        else:
            f = _cooling_residual(x, xi, anchor, temp, stress, d_eps, E_A, E_M, eps_L, C, T1, T2)
        if f > 0.0:
            hi, f_hi = x, f
            if side == 1:
                f_lo *= 0.5
            side = 1
        elif f < 0.0:
            lo, f_lo = x, f
            if side == -1:
                f_hi *= 0.5
            side = -1
        else:
            return x
        if hi - lo < _ROOT_TOL or abs(f) < _ROOT_TOL:
            break
    return x


@kernel
def _step(s, c, dt, strain_new, duty, fan, tension):
    for i in range(s.shape[1]):
        E_A, E_M, eps_L = c[C_EA, i], c[C_EM, i], c[C_EPS_L, i]
        As, Af, Ms, Mf, C_A, C_M = c[C_AS, i], c[C_AF, i], c[C_MS, i], c[C_MF, i], c[C_CA, i], c[C_CM, i]
        temp, xi, stress = s[S_TEMP, i], s[S_XI, i], s[S_STRESS, i]
        # 1. Joule heating with convection (Eq. 9); the fan switches forced/natural h.
        if fan[i] > 0.5:
            h0, h2 = c[C_H0_FORCED, i], c[C_H2_FORCED, i]
        else:
            h0, h2 = c[C_H0_NATURAL, i], c[C_H2_NATURAL, i]
        temp_new = heat_step(temp, _wire_power(c, i, duty[i]), h0, h2, dt, c[C_T_AMB, i], c[C_SURFACE, i],
                             c[C_HEAT_CAP, i])
        # 2. Liang-Rogers kinetics in the stress-shifted temperatures (Eq. 7-8), solved
        #    implicitly with 3.: xi_new must sit on its branch at the stress it produces.
        d_eps = strain_new[i] - s[S_STRAIN, i]
        sigma = max(_stress_after(xi, xi, stress, d_eps, E_A, E_M, eps_L), 0.0)  # trial: no transformation
        mode = s[S_MODE, i]
        xi_new = xi
        if temp_new - sigma / C_A > s[S_RED_A, i]:  # heating: xi may only fall
            if mode != HEATING:  # reversal: the new branch passes through the last point
                s[S_XI_M, i] = xi / max(austenite_curve(s[S_RED_A, i], As, Af), _TINY)
                mode = HEATING
            xi_new = _solve_heating(xi, s[S_XI_M, i], temp_new, stress, d_eps, E_A, E_M, eps_L, C_A, As, Af)
        elif temp_new - sigma / C_M < s[S_RED_M, i]:  # cooling: xi may only rise
            if mode != COOLING:
                s[S_ONE_MINUS_XI_A, i] = (1.0 - xi) / max(martensite_curve(s[S_RED_M, i], Mf, Ms), _TINY)
                mode = COOLING
            xi_new = _solve_cooling(xi, s[S_ONE_MINUS_XI_A, i], temp_new, stress, d_eps, E_A, E_M, eps_L, C_M, Mf, Ms)
        # 3. Rate-form constitutive law (Eq. 4), E(xi) (Eq. 2) at the step's mean xi.
        stress = _stress_after(xi_new, xi, stress, d_eps, E_A, E_M, eps_L)
        sigma = max(stress, 0.0)
        red_a = temp_new - sigma / C_A
        red_m = temp_new - sigma / C_M
        s[S_TEMP, i], s[S_XI, i], s[S_STRESS, i], s[S_STRAIN, i] = temp_new, xi_new, stress, strain_new[i]
        s[S_MODE, i], s[S_RED_A, i], s[S_RED_M, i] = mode, red_a, red_m
        tension[i] = c[C_N, i] * c[C_AREA, i] * max(stress, 0.0)  # Eq. 6, n wires


def wire_step(s: WireState, c: WireConstants, dt: float, strain_new, duty, fan, out=None) -> np.ndarray:
    """Advance every bundle by one step of ``dt``; return each bundle's tension n A max(s, 0), N.

    ``strain_new``, ``duty`` and ``fan`` are arrays with one entry per bundle (fan: 1.0 on).
    """
    out = np.empty(s.n) if out is None else out
    _step(s.array, c.array, dt, np.asarray(strain_new, float), np.asarray(duty, float),
          np.asarray(fan, float), out)
    return out
