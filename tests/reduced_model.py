"""An independent reduced-order model of the joint: Eq. 15 as a plain fixed-step ODE.

No MuJoCo and none of smajoint_mj's physics: the joint is the single coordinate
theta (Eq. 11-15) and the SMA wire model is written again here, in plain Python
floats, from the paper's equations (Eq. 1-9) and the same documented choices
(b_A = -a_A/C_A, reversal anchors through the present point, slack wire carries
no tension, h with T in deg C, series wiring). It is a plant like the MuJoCo one
(read / write / wait_until), so the same loop runner and controllers drive it.

    theta'' = [k n A (sigma_1 - sigma_2) - k^2 (b_1 + b_2) theta'] / [J_1 + 2 k^2 m_1]   (Eq. 15)

with k = (r1 - r2) / 2 (Eq. 11) unless another transmission is given, and strains
eps_1 = eps_0 - k theta / l, eps_2 = eps_0 + k theta / l (Eq. 12). Integrated with
semi-implicit Euler; the wire states advance once per step, the phase fraction and
stress solved together by a root find (scipy's brentq) as the paper's coupled
equations require.
"""
from __future__ import annotations

import math

from scipy.optimize import brentq

from smajoint_mj.core.params import JointParams
from smajoint_mj.core.plant import Sample
from smajoint_mj.core.sensor import Encoder

C_TO_K = 273.15


class Wire:
    """One side's bundle, from Section 3.1's equations."""

    def __init__(self, p: JointParams) -> None:
        w, th, d = p.wire, p.thermal, p.drive
        self.EA, self.EM = w.young_austenite_gpa * 1e9, w.young_martensite_gpa * 1e9
        self.epsL = w.max_recoverable_strain
        self.n = w.wires_per_side
        dia, self.l = w.diameter_mm * 1e-3, w.length_mm * 1e-3
        self.A = math.pi * dia**2 / 4
        self.As, self.Af = w.austenite_start_c + C_TO_K, w.austenite_finish_c + C_TO_K
        self.Ms, self.Mf = w.martensite_start_c + C_TO_K, w.martensite_finish_c + C_TO_K
        self.CA, self.CM = w.stress_coeff_austenite_mpa_per_c * 1e6, w.stress_coeff_martensite_mpa_per_c * 1e6
        self.mcp = self.A * self.l * w.density_kg_m3 * w.specific_heat_j_per_kg_c
        self.R = w.resistance_ohm_per_m * self.l
        self.S = math.pi * dia * self.l
        self.series = w.wiring == "series"
        self.h_forced = (th.h0_forced_w_m2_c, th.h2_forced_w_m2_c3)
        self.h_natural = (th.h0_natural_w_m2_c, th.h2_natural_w_m2_c3)
        self.T0 = th.ambient_c + C_TO_K
        self.V = d.supply_voltage_v
        self.pwm = d.power_model == "pwm"
        # state
        self.T = self.T0
        self.xi = 1.0
        self.s = w.prestress_mpa * 1e6  # integrated stress; the wire carries max(s, 0)
        self.eps = w.initial_strain
        self.mode = 0
        self.xiM, self.xiA = 1.0, 1.0
        self.ra = self.T - self.s / self.CA
        self.rm = self.T - self.s / self.CM

    @property
    def sigma(self) -> float:
        return max(self.s, 0.0)

    def f_heat(self, ra: float) -> float:
        # Eq. 8 divided by xi_M: cos(a_A (T - A_s) + b_A sigma) with b_A = -a_A / C_A
        if ra <= self.As:
            return 1.0
        if ra >= self.Af:
            return 0.0
        return 0.5 * (math.cos(math.pi / (self.Af - self.As) * (ra - self.As)) + 1.0)

    def f_cool(self, rm: float) -> float:
        # Eq. 7 written as xi = 1 - (1 - xi_A) g, g = (1 - cos(a_M (T - M_f) + b_M sigma)) / 2
        if rm <= self.Mf:
            return 0.0
        if rm >= self.Ms:
            return 1.0
        return 0.5 * (1.0 - math.cos(math.pi / (self.Ms - self.Mf) * (rm - self.Mf)))

    def step(self, dt: float, eps_new: float, duty: float, fan: bool) -> None:
        duty = min(max(duty, 0.0), 1.0)
        v = self.V / (self.n if self.series else 1)
        power = (duty if self.pwm else duty * duty) * v * v / self.R
        h0, h2 = self.h_forced if fan else self.h_natural
        hs = (h0 + h2 * (self.T - C_TO_K) ** 2) * self.S
        t_inf = self.T0 + power / hs
        T = t_inf + (self.T - t_inf) * math.exp(-dt * hs / self.mcp)
        xi0, d_eps = self.xi, eps_new - self.eps

        def stress(xi):  # Eq. 4 over the step, E (Eq. 2) at the mean xi
            return self.s + (self.EA + 0.5 * (xi + xi0) * (self.EM - self.EA)) * (d_eps - self.epsL * (xi - xi0))

        sig = max(stress(xi0), 0.0)
        xi = xi0
        # xi and sigma are solved together: xi lies on its branch at the stress it produces.
        if T - sig / self.CA > self.ra:
            if self.mode != 1:
                self.xiM, self.mode = xi0 / max(self.f_heat(self.ra), 1e-12), 1
            branch = lambda x: x - self.xiM * self.f_heat(T - max(stress(x), 0.0) / self.CA)
            if branch(xi0) > 0:
                xi = brentq(branch, 0.0, xi0, xtol=1e-13)
        elif T - sig / self.CM < self.rm:
            if self.mode != -1:
                self.xiA, self.mode = 1.0 - (1.0 - xi0) / max(self.f_cool(self.rm), 1e-12), -1
            branch = lambda x: x - (1.0 - (1.0 - self.xiA) * self.f_cool(T - max(stress(x), 0.0) / self.CM))
            if branch(xi0) < 0:
                xi = brentq(branch, xi0, 1.0, xtol=1e-13)
        self.s = stress(xi)
        ra, rm = T - self.sigma / self.CA, T - self.sigma / self.CM
        self.T, self.xi, self.eps, self.ra, self.rm = T, xi, eps_new, ra, rm


class ReducedJoint:
    """Eq. 15 with semi-implicit Euler at ``dt``."""

    def __init__(self, p: JointParams, dt: float | None = None, transmission_m_per_rad: float | None = None):
        j = p.joint
        self.dt = dt or p.sim.timestep_s
        self.k = transmission_m_per_rad or (j.r1_mm - j.r2_mm) * 1e-3 / 2  # Eq. 11
        self.left, self.right = Wire(p), Wire(p)
        self.J = j.inertia_kg_mm2 * 1e-6
        self.m1 = j.movable_pulley_mass_g * 1e-3
        self.b = 2 * p.wire.damping_n_s_per_m
        self.eps0 = p.wire.initial_strain
        self.l = p.wire.length_mm * 1e-3
        self.theta = self.omega = self.time = 0.0
        self.duty = (0.0, 0.0)
        self.fan = True

    def step(self) -> None:
        dt, k = self.dt, self.k
        self.left.step(dt, self.eps0 - k * self.theta / self.l, self.duty[0], self.fan)  # Eq. 12
        self.right.step(dt, self.eps0 + k * self.theta / self.l, self.duty[1], self.fan)
        force = k * self.left.n * self.left.A * (self.left.sigma - self.right.sigma)
        self.omega += dt * (force - k * k * self.b * self.omega) / (self.J + 2 * k * k * self.m1)
        self.theta += dt * self.omega
        self.time += dt


class ReducedPlant:
    """The reduced joint behind the same sensor and 8-bit drive as the MuJoCo plant."""

    def __init__(self, p: JointParams, dt: float | None = None, transmission_m_per_rad: float | None = None):
        self.joint = ReducedJoint(p, dt, transmission_m_per_rad)
        self.encoder = Encoder(p.sensor)
        self.levels = p.drive.pwm_levels
        # the board's sample-to-pin latency, as the MuJoCo plant models it (control.actuation_delay_s)
        self.delay_steps = round(p.control.actuation_delay_s / self.joint.dt)
        self.pending = None

    def read(self) -> Sample:
        return Sample(self.joint.time, self.encoder.measure(self.joint.theta))

    def write(self, duty_left: float, duty_right: float, fan: bool) -> None:
        q = self.levels
        self.pending = ((round(min(max(duty_left, 0), 1) * q) / q, round(min(max(duty_right, 0), 1) * q) / q), fan)

    def wait_until(self, t: float) -> None:
        if self.pending is not None:  # the previous drive holds for the latency, then the new one acts
            for _ in range(min(self.delay_steps, max(0, round((t - self.joint.time) / self.joint.dt)))):
                self.joint.step()
            self.joint.duty, self.joint.fan = self.pending
            self.pending = None
        n = round((t - self.joint.time) / self.joint.dt)
        for _ in range(max(0, n)):
            self.joint.step()

    def telemetry(self) -> dict[str, float]:
        j = self.joint
        return {"theta_true_deg": math.degrees(j.theta),
                "temp_left_c": j.left.T - C_TO_K, "temp_right_c": j.right.T - C_TO_K,
                "xi_left": j.left.xi, "xi_right": j.right.xi,
                "stress_left_mpa": j.left.sigma * 1e-6, "stress_right_mpa": j.right.sigma * 1e-6}

    def close(self) -> None:
        self.joint.duty = (0.0, 0.0)
