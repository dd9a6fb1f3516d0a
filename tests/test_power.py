"""Duty -> electrical power: the one law (core/power.py) by hand from Table 2, and every user of it
(the wire kernel, the controllers' heat law, the environment's reward, the energy metric) on it."""
from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.thermal import HeatLaw
from smajoint_mj.core import metrics as M
from smajoint_mj.core.params import ZERO_C_K, JointParams
from smajoint_mj.core.power import duty_fraction, wire_power
from smajoint_mj.core.sma import WireConstants, WireState, wire_step

# Table 2: R_0 = 12.2 ohm/m, l = 80 mm, n = 2 wires per side (in series); Section 4.1: V_IN = 4.5 V.
R_WIRE = 12.2 * 0.080  # R = R_0 l (Section 3.1.3): 0.976 ohm

VARIANTS = {
    "table2": {},
    "parallel": {"wire.wiring": "parallel"},
    "pwm": {"drive.power_model": "pwm"},
    "efficiency": {"drive.efficiency": 0.8},
    "three wires, 9 V": {"wire.wires_per_side": 3, "drive.supply_voltage_v": 9.0},
}


def test_wire_power_by_hand_from_table2():
    """Eq. 19: V_i = V_IN u_s; Eq. 9: Joule heat V^2 / R per wire; two wires in series share V_i."""
    p = JointParams()
    # duty 0.5: V_i = 2.25 V over two wires in series, 1.125 V each: 1.125^2 / 0.976 = 1.2967 W per wire
    assert float(wire_power(0.5, p)) == pytest.approx(2 * 1.125**2 / R_WIRE, rel=1e-12)
    assert float(wire_power(0.5, p)) == pytest.approx(2.5935, abs=1e-4)
    assert float(wire_power(1.0, p)) == pytest.approx(2 * 2.25**2 / R_WIRE, rel=1e-12)  # 10.37 W
    assert float(wire_power(0.0, p)) == 0.0
    # a duty outside [0, 1] saturates (Eq. 18); arrays give one power per duty
    np.testing.assert_allclose(wire_power([-0.3, 0.25, 1.7], p), [0.0, 2 * (0.25 * 2.25) ** 2 / R_WIRE,
                                                                  2 * 2.25**2 / R_WIRE], rtol=1e-12)


def test_wire_power_follows_wiring_model_efficiency_and_supply():
    p = JointParams()
    full = float(wire_power(1.0, p))
    parallel = p.with_overrides({"wire.wiring": "parallel"})  # each wire sees all 4.5 V: 4x
    assert float(wire_power(1.0, parallel)) == pytest.approx(2 * 4.5**2 / R_WIRE, rel=1e-12) == 4 * full
    pwm = p.with_overrides({"drive.power_model": "pwm"})  # duty V^2 / R: linear in duty
    assert float(wire_power(0.5, pwm)) == pytest.approx(0.5 * full, rel=1e-12)
    assert float(wire_power(0.5, p)) == pytest.approx(0.25 * full, rel=1e-12)  # Eq. 19: quadratic
    lossy = p.with_overrides({"drive.efficiency": 0.8})
    assert float(wire_power(0.7, lossy)) == pytest.approx(0.8 * float(wire_power(0.7, p)), rel=1e-12)
    three = p.with_overrides({"wire.wires_per_side": 3, "drive.supply_voltage_v": 9.0})  # 3 V per wire
    assert float(wire_power(1.0, three)) == pytest.approx(3 * 3.0**2 / R_WIRE, rel=1e-12)
    assert float(wire_power(1.0, p.si())) == full  # SiParams or JointParams
    assert list(duty_fraction([0.5, 2.0], False)) == [0.25, 1.0] and list(duty_fraction([0.5, -1], True)) == [0.5, 0.0]


@pytest.mark.parametrize("name", list(VARIANTS))
def test_the_kernel_heats_with_wire_power(name):
    """One step of the compiled wire kernel from ambient: the temperature rise is Eq. 9's exponential
    step with P = wire_power / n, h = h0 + h2 T^2 at 20 C (Table 2: 80 + 0.001 * 20^2 = 80.4)."""
    p = JointParams().with_overrides(VARIANTS[name])
    si = p.si()
    c = WireConstants.from_si([si, si])
    duties = np.array([0.6, 1.0])
    np.testing.assert_allclose(c.heating_power_w(duties) * si.n_wires, wire_power(duties, p), rtol=1e-12)
    s = WireState.initial(c, prestress=0.0, strain=0.0, xi=1.0)
    dt = 1e-3
    wire_step(s, c, dt, np.zeros(2), duties, np.ones(2))
    hs = (80.4 * si.surface)  # W/K at T = 20 C, fan on
    power = wire_power(duties, p) / si.n_wires
    expected = si.T_ambient + power / hs * (1 - np.exp(-dt * hs / (si.mass * si.cp)))
    np.testing.assert_allclose(s.temp, expected, rtol=0, atol=1e-9)
    assert s.temp[1] - ZERO_C_K > 20.0


@pytest.mark.parametrize("name", list(VARIANTS))
def test_the_heat_law_is_wire_power_per_wire(name):
    p = JointParams().with_overrides(VARIANTS[name])
    law = HeatLaw.from_params(p)
    d = np.array([0.0, 0.3, 0.75, 1.0, 1.4])
    np.testing.assert_allclose(law.power(d) * p.wire.wires_per_side, wire_power(d, p), rtol=1e-12)
    np.testing.assert_allclose(law.duty_for_power(law.power(d[:4])), d[:4], rtol=1e-12, atol=1e-15)


def test_compare_and_the_env_count_the_same_energy_with_efficiency_below_one():
    """The same duties (the open-loop pulse, 1 then 0: exact at 8 bits) through the env and through
    compare-controllers' energy metric, on a drive of efficiency 0.8: the same joules, 0.8 of the
    lossless drive's (compare's used to leave the efficiency out)."""
    from smajoint_mj.envs.env import JointEnv
    from smajoint_mj.experiments.paper import run_experiment
    from smajoint_mj.sim.plant import SimPlant

    p = JointParams().with_overrides({"drive.efficiency": 0.8})
    run = run_experiment("open-loop", SimPlant(p), p, duration=3.0)
    rec = run.recording
    compare_j = M.wire_metrics(rec, p)["energy_j"]
    env = JointEnv(params=p, reference="staircase", episode_s=3.0, action="duty", random_start=False,
                   safety={"temp_c": 1000.0})  # the energy of the same duties, past 150 degC too
    env.reset(seed=0)
    env_j = 0.0
    for left, right in zip(rec["duty_left"][:-1], rec["duty_right"][:-1]):  # the last duty is held 0 s
        *_, info = env.step(np.array([left, right], np.float32))
        env_j += info["energy_j"]
    assert env_j == pytest.approx(compare_j, rel=1e-9)
    # 2 s of one side at full duty: 0.8 * 10.37 W * 2 s = 16.6 J
    assert compare_j == pytest.approx(0.8 * 2 * 2.25**2 / R_WIRE * 2.0, rel=1e-6)
    lossless = M.electrical_energy_j(rec["time_s"], rec["duty_left"], rec["duty_right"], JointParams())
    assert compare_j == pytest.approx(0.8 * lossless, rel=1e-12)
    assert not math.isclose(compare_j, lossless)
