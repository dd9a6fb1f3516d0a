"""The SMA wire model against analytic solutions and the paper's phase boundaries."""
from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smajoint_mj.core.params import ZERO_C_K, JointParams
from smajoint_mj.core.sma import WireConstants, WireState, wire_step
from smajoint_mj.sim.joint import SmaTendons


class SoftWire:
    """Table 2 with a near-zero wire modulus (1 Pa), so that the stress stays at the pre-stress: a
    probe of the phase kinetics alone. It is below ``wire.young_*_gpa``'s physical range, so it is
    set on the SI view, past the parameter set's checks."""

    def __init__(self, **wire) -> None:
        self.params = JointParams().with_overrides({"wire": wire})
        self.wire = self.params.wire

    def si(self):
        return dataclasses.replace(self.params.si(), E_A=1.0, E_M=1.0)


def bundles(params_list):
    c = WireConstants.from_si([p.si() for p in params_list])
    s = WireState.initial(c, [p.si().prestress for p in params_list], [p.wire.initial_strain for p in params_list])
    return c, s


def run_wires(c, s, dt, n, duty, fan=1.0, strain=None):
    """Advance n steps; return per-step (temp, xi, tension) arrays of shape (n, N)."""
    N = c.n
    duty = np.broadcast_to(np.asarray(duty, float), (N,)).copy()
    fan = np.full(N, float(fan))
    strain = s.strain.copy() if strain is None else np.broadcast_to(strain, (N,)).copy()
    out = np.empty(N)
    temps, xis, tens = np.empty((n, N)), np.empty((n, N)), np.empty((n, N))
    for k in range(n):
        wire_step(s, c, dt, strain, duty, fan, out)
        temps[k], xis[k], tens[k] = s.temp, s.xi, out
    return temps, xis, tens


def test_heating_matches_analytic_solution_for_constant_h():
    """h2 = 0: m c_p dT/dt = P - h0 S (T - T0) has T = T_inf + (T0 - T_inf) exp(-t / tau)."""
    p = JointParams().with_overrides({"thermal": {"h2_forced_w_m2_c3": 0.0}})
    si = p.si()
    for dt in (1e-4, 5e-3):
        c, s = bundles([p])
        temps, _, _ = run_wires(c, s, dt, int(round(1.5 / dt)), duty=0.5)
        t = dt * np.arange(1, temps.shape[0] + 1)
        v = si.supply_voltage * 0.5 / si.n_wires  # Eq. 19, two wires in series
        power = v * v / si.resistance
        hs = si.h0_forced * si.surface
        t_inf = si.T_ambient + power / hs
        tau = si.mass * si.cp / hs
        exact = t_inf + (si.T_ambient - t_inf) * np.exp(-t / tau)
        np.testing.assert_allclose(temps[:, 0], exact, rtol=1e-9)


def test_steady_temperature_with_quadratic_h():
    """With h = h0 + h2 T^2 the wire settles where P = h(T) S (T - T0) (Eq. 9)."""
    p = JointParams()
    si = p.si()
    c, s = bundles([p])
    temps, _, _ = run_wires(c, s, 5e-3, 20000, duty=0.3)  # 100 s, ~20 time constants
    t_c = temps[-1, 0] - ZERO_C_K
    power = (si.supply_voltage * 0.3 / 2) ** 2 / si.resistance
    loss = (80 + 0.001 * t_c**2) * si.surface * (t_c - 20.0)
    assert loss == pytest.approx(power, rel=1e-6)


def test_series_and_parallel_wiring_power():
    """Two wires in series each see V/2; in parallel each sees V (4x the power)."""
    ser = JointParams()
    par = ser.with_overrides({"wire": {"wiring": "parallel"}})
    c, _ = bundles([ser, par])
    p = c.heating_power_w(np.array([1.0, 1.0]))
    assert p[0] == pytest.approx((4.5 / 2) ** 2 / (12.2 * 0.08))
    assert p[1] == pytest.approx(4 * p[0])
    pwm = ser.with_overrides({"drive": {"power_model": "pwm"}})
    c2, _ = bundles([ser, pwm])
    half = c2.heating_power_w(np.array([0.5, 0.5]))
    assert half[0] == pytest.approx(0.25 * p[0])  # Eq. 19: (duty V)^2 / R
    assert half[1] == pytest.approx(0.5 * p[0])  # switched average: duty V^2 / R


@pytest.mark.parametrize("sigma_mpa", [0.0, 60.0, 150.0])
def test_liang_rogers_boundaries_shift_with_stress(sigma_mpa):
    """Heating: xi leaves 1 at A_s + sigma/C_A and reaches 0 at A_f + sigma/C_A (Eq. 8);
    cooling: xi leaves 0 at M_s + sigma/C_M and reaches 1 at M_f + sigma/C_M (Eq. 7).
    A near-zero modulus keeps the stress at the pre-stress throughout."""
    p = SoftWire(prestress_mpa=sigma_mpa)
    c, s = bundles([p])
    shift = sigma_mpa / 15.0
    temps, xis, _ = run_wires(c, s, 1e-3, 8000, duty=0.5)
    tc, xi = temps[:, 0] - ZERO_C_K, xis[:, 0]
    assert xi[-1] == 0.0 and tc.max() > 98 + shift + 5
    first_change = tc[np.argmax(xi < 1.0)]
    first_zero = tc[np.argmax(xi <= 0.0)]
    assert first_change == pytest.approx(80 + shift, abs=0.2)
    assert first_zero == pytest.approx(98 + shift, abs=0.2)
    # inside the window: Eq. 8 literally, b_A = -a_A / C_A
    a_A = math.pi / (98 - 80)
    inside = (tc > 80 + shift + 1) & (tc < 98 + shift - 1)
    eq8 = 0.5 * (np.cos(a_A * (tc[inside] - 80) - a_A / 15.0 * sigma_mpa) + 1)
    np.testing.assert_allclose(xi[inside], eq8, atol=1e-9)
    # cooling back (natural convection, duty 0)
    temps, xis, _ = run_wires(c, s, 1e-3, 40000, duty=0.0)
    tc, xi = temps[:, 0] - ZERO_C_K, xis[:, 0]
    assert xi[-1] == 1.0
    assert tc[np.argmax(xi > 0.0)] == pytest.approx(78 + shift, abs=0.2)
    assert tc[np.argmax(xi >= 1.0)] == pytest.approx(60 + shift, abs=0.2)
    a_M = math.pi / (78 - 60)
    inside = (tc > 60 + shift + 1) & (tc < 78 + shift - 1)
    eq7 = 0.5 * np.cos(a_M * (tc[inside] - 60) - a_M / 15.0 * sigma_mpa) + 0.5  # xi_A = 0
    np.testing.assert_allclose(xi[inside], eq7, atol=1e-9)


segment = st.tuples(st.floats(0.0, 1.0), st.integers(1, 300), st.floats(-2e-5, 2e-5), st.booleans())


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.lists(segment, min_size=2, max_size=25))
def test_reversals_keep_xi_continuous_bounded_and_monotone(segments):
    """Random heating/cooling (and stretching) histories: xi stays in [0, 1], moves only as far as
    the reduced temperatures allow (no jump at a reversal), never rises while heating nor falls
    while cooling."""
    p = JointParams()
    c, s = bundles([p])
    lipschitz = math.pi / 2 / min(98 - 80, 78 - 60)  # steepest slope of the cosine curves, 1/K
    strain = s.strain.copy()
    dt = 2e-3
    out = np.empty(1)
    for duty, steps, rate, fan in segments:
        for _ in range(steps):
            xi0, ra0, rm0 = s.xi[0], s.reduced_A[0], s.reduced_M[0]
            strain = np.clip(strain + rate, 0.0, 0.06)
            wire_step(s, c, dt, strain, np.array([duty]), np.array([float(fan)]), out)
            xi1, ra1, rm1 = s.xi[0], s.reduced_A[0], s.reduced_M[0]
            assert 0.0 <= xi1 <= 1.0
            assert out[0] >= 0.0
            assert abs(xi1 - xi0) <= lipschitz * max(abs(ra1 - ra0), abs(rm1 - rm0)) + 1e-12
            if ra1 > ra0:
                assert xi1 <= xi0
            elif rm1 < rm0:
                assert xi1 >= xi0


def test_minor_loop_reversal_inside_window_is_continuous():
    """Heat into the middle of the window, cool a little, heat again: no jump (a textbook
    anchor xi_M = xi would drop xi at once from 0.5 to 0.25 here)."""
    p = SoftWire(prestress_mpa=0.0)
    c, s = bundles([p])
    dt = 1e-3
    for _ in range(20000):  # heat until xi ~ 0.5
        wire_step(s, c, dt, s.strain, np.array([0.35]), np.array([1.0]))
        if s.xi[0] < 0.5:
            break
    xi_mid = s.xi[0]
    _, xis_cool, _ = run_wires(c, s, dt, 30, duty=0.0)  # a short cool: still above M_s
    assert xis_cool[-1, 0] == pytest.approx(xi_mid)
    _, xis_heat, _ = run_wires(c, s, dt, 3, duty=0.35)
    assert abs(xis_heat[0, 0] - xi_mid) < 0.02


def test_slack_wire_carries_no_compression_and_reloads_at_same_length():
    p = JointParams()
    c, s = bundles([p])
    eps0 = s.strain.copy()
    tension = []
    path = np.concatenate([np.linspace(0, -0.01, 200), np.linspace(-0.01, 0.002, 240)])
    out = np.empty(1)
    for de in path:
        wire_step(s, c, 1e-3, eps0 + de, np.array([0.0]), np.array([1.0]), out)
        tension.append(out[0])
    tension = np.array(tension)
    assert tension.min() == 0.0
    slack = path[:200][tension[:200] == 0]
    # martensite, E_M: slack once the strain falls by prestress / E_M
    onset = -50e6 / 23e9
    assert slack.max() == pytest.approx(onset, abs=1e-4)
    reload = path[200:][tension[200:] > 0]
    assert reload.min() == pytest.approx(onset, abs=1e-4)
    assert tension[-1] == pytest.approx(p.si().n_wires * p.si().area * 23e9 * (0.002 - onset), rel=1e-6)


FREE_WIRE_XML = """
<mujoco>
  <option timestep="0.0002" integrator="implicitfast"/>
  <worldbody>
    <site name="anchor" pos="0 0 0.2"/>
    <body name="weight" pos="0 0 0.12">
      <joint name="drop" type="slide" axis="0 0 1" damping="0.2"/>
      <geom type="sphere" size="0.004" mass="0.01"/>
      <site name="hook"/>
    </body>
  </worldbody>
  <tendon><spatial name="wire" damping="2"><site site="anchor"/><site site="hook"/></spatial></tendon>
  <actuator><motor name="wire" tendon="wire" gear="-1"/></actuator>
</mujoco>
"""


def test_free_wire_recovers_eps_L():
    """A single pre-strained wire carrying only a 10 g weight shortens by eps_L l when heated
    through the transformation, whatever E_A and E_M (constant stress: d eps = eps_L d xi)."""
    m = mujoco.MjModel.from_xml_string(FREE_WIRE_XML)
    d = mujoco.MjData(m)
    area = math.pi * 0.31e-3**2 / 4
    p = JointParams().with_overrides({"wire": {"wires_per_side": 1, "prestress_mpa": 0.01 * 9.81 / area * 1e-6}})
    wires = SmaTendons(m, d, ["wire"], ["wire"], [p.si()])
    wires.duty[:] = 0.6

    def advance(seconds):
        for _ in range(int(seconds / m.opt.timestep)):
            mujoco.mj_step1(m, d)
            wires.update()
            mujoco.mj_step2(m, d)

    advance(3.0)
    assert wires.state.xi[0] == 0.0
    rise = d.qpos[0]
    assert rise == pytest.approx(0.02 * 0.080, rel=0.01)
    # and it stays taut: tension = the weight
    assert wires.tension[0] == pytest.approx(0.01 * 9.81, rel=0.02)
