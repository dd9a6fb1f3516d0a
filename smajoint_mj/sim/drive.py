"""The wire-drive surface: what a plant (:mod:`smajoint_mj.sim.plant`) drives and reads.

Two stepping schemes step the SMA bundles: the full 3-DOF MuJoCo model
(:class:`~smajoint_mj.sim.joint.SmaTendons`) and the slaved one-DOF joint
(:class:`~smajoint_mj.sim.slaved.SlavedJoints`); both are :class:`WireBundles`. One joint
(:class:`~smajoint_mj.sim.joint.SimJoint`) or N in one world (:class:`~smajoint_mj.sim.batch.BatchJoint`)
wrap either scheme as a :class:`WireDrive`: one joint reads out floats, N joints arrays of N.
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from smajoint_mj.core.sma import WireConstants, WireState


@runtime_checkable
class WireBundles(Protocol):
    """The SMA bundles of one or more joints and their stepping (joint j's left and right are
    bundles 2j and 2j + 1). ``duty``, ``fan`` (1.0 on) and ``tension`` (N) have one entry per bundle;
    ``state`` and ``constants`` one column per bundle."""

    state: WireState
    constants: WireConstants
    duty: np.ndarray
    fan: np.ndarray
    tension: np.ndarray
    strain0: np.ndarray

    def run(self, n_steps: int, compiled: bool = True) -> None:
        """``n_steps`` physics steps with the drive held."""
        ...

    def step(self) -> None: ...


@runtime_checkable
class WireDrive(Protocol):
    """One joint or N joints stepped together, at one time step ``dt`` (s) on one clock.

    Readings are floats for one joint (:class:`~smajoint_mj.sim.joint.SimJoint`, ``n = 1``) and
    arrays of ``n`` for a batch (:class:`~smajoint_mj.sim.batch.BatchJoint`); ``set_drive`` takes
    either (a float drives every joint alike).
    """

    n: int
    dt: float
    scheme: str  # "slaved" or "full" (sim.scheme)
    wires: WireBundles

    def set_drive(self, duty_left, duty_right, fan) -> None:
        """Both bundles' duty (clipped to [0, 1]) and the fan, held by the next :meth:`run`."""
        ...

    def run(self, n_steps: int) -> None:
        """``n_steps`` physics steps with the drive held."""
        ...

    @property
    def time_s(self) -> float: ...

    @property
    def theta_rad(self): ...

    def telemetry(self) -> dict:
        """Both bundles' state in the units of the output files (``temp_left_c`` ...)."""
        ...

    def pose(self) -> tuple:
        """(hinge angle rad, movable pulley 1 m, movable pulley 2 m): the model's coordinates."""
        ...
