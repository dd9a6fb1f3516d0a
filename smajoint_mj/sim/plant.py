"""The simulated plant: joints seen through the paper's sensor and drive, one joint or N at once.

The controller reads the angle through the encoder and ADC model
(:class:`~smajoint_mj.core.sensor.Encoder`) and writes duties that are quantised like
the UNO's 8-bit ``analogWrite``. Time only moves when the loop calls ``wait_until``. A written
drive acts ``control.actuation_delay_s`` after the sample (into the next ``wait_until``): the
previous duty holds that long, as on the board, where the new duty reaches the pins 6 ms after
the ADC read it was computed from.

One tick, one implementation (:class:`JointPlant`) over any :class:`~smajoint_mj.sim.drive.WireDrive`:
:class:`SimPlant` is one joint (floats in and out), :class:`BatchPlant` N variants in one world
(arrays of N; a controller may answer one value for all). Each variant of a batch moves exactly as
it would alone.
"""
from __future__ import annotations

import math

import mujoco
import numpy as np

from smajoint_mj.core.params import JointParams
from smajoint_mj.core.plant import NonFiniteState, Sample, delay_steps, quantize_duty
from smajoint_mj.core.sensor import Encoder
from smajoint_mj.sim.batch import BatchJoint
from smajoint_mj.sim.drive import WireDrive
from smajoint_mj.sim.joint import SimJoint

# MuJoCo's own alarms: a NaN, infinite or huge (> 1e10) position, velocity, acceleration or control.
# On them MuJoCo resets the state to the model's rest pose and carries on, so a diverged run would
# otherwise look like a finite but meaningless one.
_BAD_PHYSICS = {
    mujoco.mjtWarning.mjWARN_BADQPOS: "joint position", mujoco.mjtWarning.mjWARN_BADQVEL: "joint velocity",
    mujoco.mjtWarning.mjWARN_BADQACC: "joint acceleration", mujoco.mjtWarning.mjWARN_BADCTRL: "wire tension",
}


def check_physics(data) -> None:
    """Raise :class:`~smajoint_mj.core.plant.NonFiniteState` if MuJoCo flagged a non-finite quantity."""
    for warning, what in _BAD_PHYSICS.items():
        if data.warning[warning].number:
            raise NonFiniteState(f"the physics diverged at t = {data.time:.4f} s: MuJoCo found a NaN, infinite or "
                                 f"huge {what} (index {data.warning[warning].lastinfo})")


def check_slaved(joint) -> None:
    """The slaved scheme's equivalent of MuJoCo's alarms (MuJoCo does not step its data there):
    raise :class:`~smajoint_mj.core.plant.NonFiniteState` on a NaN, infinite or huge (> 1e10, MuJoCo's
    limit) hinge angle or velocity."""
    w = joint.wires
    theta, omega = float(w.theta[0]), float(w.omega[0])
    if not (abs(theta) < 1e10 and abs(omega) < 1e10):  # NaN fails both comparisons
        what = "joint position" if not abs(theta) < 1e10 else "joint velocity"
        raise NonFiniteState(f"the physics diverged at t = {joint.time_s:.4f} s: the slaved joint has a NaN, "
                             f"infinite or huge {what} (theta = {theta:g} rad, omega = {omega:g} rad/s)")


def _check_one(joint: SimJoint) -> None:
    if joint.scheme == "slaved":
        check_slaved(joint)
    else:
        check_physics(joint.data)


def sensor_of(variants: list[JointParams]) -> Encoder | list[Encoder]:
    """One encoder over arrays when every variant has the same sensor, else one per variant."""
    sensors = [p.sensor for p in variants]
    if all(sp == sensors[0] for sp in sensors):
        return Encoder(sensors[0])
    return [Encoder(sp) for sp in sensors]


class JointPlant:
    """The plant tick over a :class:`~smajoint_mj.sim.drive.WireDrive`: quantise the duties, hold the
    previous drive for the actuation delay, step, measure through the encoder, report telemetry.

    ``encoder`` is one :class:`~smajoint_mj.core.sensor.Encoder` (over floats or arrays) or a list of
    one per joint (their parameters or noise streams differ). ``check`` raises
    :class:`~smajoint_mj.core.plant.NonFiniteState` when the physics diverged (one joint: the run
    ends there); a batch has none, a variant that diverges shows it in its own values and the others
    go on. ``quantize=False`` applies the duties as written (a board's log of applied duties).
    ``state_telemetry=False`` reports no telemetry (a replay that needs only the angle).
    """

    def __init__(self, joint: WireDrive, encoder: Encoder | list[Encoder], levels: int, actuation_delay_s: float,
                 check=None, quantize: bool = True, state_telemetry: bool = True) -> None:
        self.joint = joint
        self.n = joint.n
        self.encoder = encoder
        self.levels = levels
        self.quantize = quantize
        self.state_telemetry = state_telemetry
        self.fan = True
        self.delay_steps = delay_steps(actuation_delay_s, joint.dt)
        self._check = check
        self._pending: tuple | None = None  # a drive on its way to the pins
        # a FaultInjector (smajoint_mj/sim/faults.py): the schedule's changes, set before each tick's physics
        self.faults = None
        self._degrees = math.degrees if isinstance(joint.theta_rad, float) else np.degrees  # floats stay floats

    def read(self) -> Sample:
        return Sample(self.joint.time_s, self._measure(self.joint.theta_rad))

    def _measure(self, theta):
        enc = self.encoder
        if isinstance(enc, list):  # one encoder per variant (their sensors differ)
            return np.array([e.measure(float(x)) for e, x in zip(enc, theta)])
        return enc.measure(theta)

    def write(self, duty_left, duty_right, fan) -> None:
        if self.quantize:
            duty_left, duty_right = quantize_duty(duty_left, self.levels), quantize_duty(duty_right, self.levels)
        drive = (duty_left, duty_right, fan if isinstance(fan, np.ndarray) else bool(fan))
        if self.delay_steps:  # acts delay_steps into the next wait_until; the telemetry stays the sample's
            self._pending = drive
        else:
            self._apply(drive)

    def _apply(self, drive: tuple) -> None:
        self.fan = drive[2]
        self.joint.set_drive(*drive)

    def wait_until(self, t: float) -> None:
        joint = self.joint
        if self.faults is not None:
            self.faults.apply(joint, self.encoder, joint.time_s)
        if self._pending is not None:  # the previous drive holds while the command travels to the pins
            joint.run(min(self.delay_steps, round((t - joint.time_s) / joint.dt)))
            self._apply(self._pending)
            self._pending = None
        joint.run(round((t - joint.time_s) / joint.dt))
        if self._check is not None:
            self._check(joint)

    def telemetry(self) -> dict:
        if not self.state_telemetry:
            return {}
        joint = self.joint
        out = joint.telemetry()
        out["theta_true_deg"] = self._degrees(joint.theta_rad)
        out["qpos_hinge_rad"], out["qpos_pulley_1_m"], out["qpos_pulley_2_m"] = joint.pose()
        return out

    def close(self) -> None:
        self._pending = None
        self.joint.set_drive(0.0, 0.0, self.fan)


class SimPlant(JointPlant):
    """One simulated joint (floats in and out): the :class:`JointPlant` of one :class:`SimJoint`."""

    def __init__(self, params: JointParams | None = None, joint: SimJoint | None = None,
                 actuation_delay_s: float | None = None) -> None:
        self.params = params or JointParams()
        delay = self.params.control.actuation_delay_s if actuation_delay_s is None else actuation_delay_s
        super().__init__(joint or SimJoint(self.params), Encoder(self.params.sensor), self.params.drive.pwm_levels,
                         delay, check=_check_one)


class BatchPlant(JointPlant):
    """N joint variants at once (arrays of N in and out): the :class:`JointPlant` of one
    :class:`~smajoint_mj.sim.batch.BatchJoint`. Every variant shares ``[sim]`` and ``[control]``
    (they step together); variants whose sensors differ are each measured through their own encoder.
    """

    def __init__(self, variants: list[JointParams], joint: WireDrive | None = None,
                 actuation_delay_s: float | None = None, encoder: Encoder | list[Encoder] | None = None,
                 quantize: bool = True, state_telemetry: bool = True) -> None:
        self.variants = variants
        joint = joint or BatchJoint(variants)
        p = variants[0]
        delay = p.control.actuation_delay_s if actuation_delay_s is None else actuation_delay_s
        super().__init__(joint, encoder if encoder is not None else sensor_of(variants), p.drive.pwm_levels,
                         delay, quantize=quantize, state_telemetry=state_telemetry)
