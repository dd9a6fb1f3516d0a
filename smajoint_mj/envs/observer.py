"""The wire-state estimate an observation may carry: the observer of the model-based controllers.

:class:`controllers.cascade.ThermalCascade` keeps a copy of the wire model
(:mod:`smajoint_mj.core.sma`) fed only with what a board has: the 8-bit duties it sent and the
strains the measured angle implies (Eq. 10-12), stepped once per control period on the design
model's constants (nominal, not an episode's randomised plant). :class:`WireObserver` is that
observer over N sub-environments, with the same parts and the same strain law; its estimate is
what a learned policy could also compute on the board.

:func:`held_temperature_k` and :func:`hold_wires` put wires (the plant's and the observer's) in
the steady state of a held duty: how an episode starts.
"""
from __future__ import annotations

import numpy as np

from smajoint_mj.core.params import ZERO_C_K, JointParams
from smajoint_mj.core.sma import WireConstants, WireState, wire_step


def held_temperature_k(params: JointParams, duty) -> np.ndarray:
    """Each wire's steady temperature (K) when held at ``duty`` with the fan on (Eq. 9's balance
    P(duty) = h(T) S (T - T_amb), solved by fixed point: h(T) varies slowly)."""
    from controllers.thermal import HeatLaw

    heat = HeatLaw.from_params(params)
    p = heat.power(np.asarray(duty, float))
    t = np.full(np.shape(p), heat.t_ambient)
    for _ in range(12):
        t = heat.t_ambient + p / heat.conductance(t)
    return t


def hold_wires(state: np.ndarray, constants: np.ndarray, temp_k) -> None:
    """Wires (columns of WireState/WireConstants ``.array``) at ``temp_k``: martensite still, so
    only the temperature and the reduced temperatures of Eq. 5-8 change (no stroke below A_s)."""
    from smajoint_mj.core.sma import C_CA, C_CM, S_RED_A, S_RED_M, S_STRESS, S_TEMP

    state[S_TEMP] = temp_k
    sigma = np.maximum(state[S_STRESS], 0.0)
    state[S_RED_A] = state[S_TEMP] - sigma / constants[C_CA]
    state[S_RED_M] = state[S_TEMP] - sigma / constants[C_CM]


class WireObserver:
    def __init__(self, params: JointParams, n: int) -> None:
        from controllers.cascade import ThermalCascade

        self.params, self.n = params, n
        si = params.si()
        self.si = si
        self.strain_per_rad = ThermalCascade(params).strain_per_rad  # Eq. 11's transmission, the controllers' own
        self.constants = WireConstants.from_si([si] * (2 * n))
        self.state = WireState.initial(self.constants, si.prestress, si.initial_strain)
        self.fan = np.ones(2 * n)

    def start(self, i: int, held_duty) -> None:
        """Sub-env ``i`` at the start of an episode: its wires at rest, at the steady state of
        ``held_duty`` (2,) on the design model (the duties the history shows)."""
        cols = slice(2 * i, 2 * i + 2)
        c = WireConstants.from_si([self.si, self.si])
        fresh = WireState.initial(c, self.si.prestress, self.si.initial_strain).array
        hold_wires(fresh, c.array, held_temperature_k(self.params, held_duty))
        self.state.array[:, cols] = fresh

    def step(self, mask: np.ndarray, duties: np.ndarray, theta_deg: np.ndarray, dt: float) -> None:
        """One control period for sub-envs ``mask``: ``duties`` (N, 2) sent, ``theta_deg`` (N,) measured
        when they were computed (as ThermalCascade.update steps its observer)."""
        theta = np.radians(np.asarray(theta_deg, float))
        strain = np.empty(2 * self.n)
        strain[0::2] = self.si.initial_strain - self.strain_per_rad * theta
        strain[1::2] = self.si.initial_strain + self.strain_per_rad * theta
        before = self.state.array.copy()
        wire_step(self.state, self.constants, dt, strain, np.asarray(duties, float).reshape(-1), self.fan)
        keep = ~np.repeat(np.asarray(mask, bool), 2)
        self.state.array[:, keep] = before[:, keep]

    def estimate(self) -> np.ndarray:
        """(N, 6): temperatures (degC), phase fractions, stresses (MPa), left and right."""
        s, n = self.state, self.n
        return np.column_stack([s.temp.reshape(n, 2) - ZERO_C_K, s.xi.reshape(n, 2), s.sigma.reshape(n, 2) * 1e-6])
