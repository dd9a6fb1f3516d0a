"""The MuJoCo plant: a :class:`~smajoint_mj.sim.joint.SimJoint` seen through the paper's sensor and drive.

The controller reads the angle through the encoder and ADC model
(:class:`~smajoint_mj.core.sensor.Encoder`) and writes duties that are quantised like
the UNO's 8-bit ``analogWrite``. Time only moves when the loop calls ``wait_until``. A written
drive acts ``control.actuation_delay_s`` after the sample (into the next ``wait_until``): the
previous duty holds that long, as on the board, where the new duty reaches the pins 6 ms after
the ADC read it was computed from.
"""
from __future__ import annotations

import math

import mujoco

from smajoint_mj.core.params import JointParams
from smajoint_mj.core.plant import NonFiniteState, Sample, delay_steps, quantize_duty
from smajoint_mj.core.sensor import Encoder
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


class SimPlant:
    def __init__(self, params: JointParams | None = None, joint: SimJoint | None = None,
                 actuation_delay_s: float | None = None) -> None:
        self.params = params or JointParams()
        self.joint = joint or SimJoint(self.params)
        self.encoder = Encoder(self.params.sensor)
        self.levels = self.params.drive.pwm_levels
        self.fan = True
        delay = self.params.control.actuation_delay_s if actuation_delay_s is None else actuation_delay_s
        self.delay_steps = delay_steps(delay, self.joint.dt)
        self._pending: tuple[float, float, bool] | None = None  # a drive on its way to the pins

    def read(self) -> Sample:
        return Sample(self.joint.time_s, self.encoder.measure(self.joint.theta_rad))

    def write(self, duty_left: float, duty_right: float, fan: bool) -> None:
        drive = (quantize_duty(duty_left, self.levels), quantize_duty(duty_right, self.levels), bool(fan))
        if self.delay_steps:  # acts delay_steps into the next wait_until; the telemetry stays the sample's
            self._pending = drive
        else:
            self._apply(drive)

    def _apply(self, drive: tuple[float, float, bool]) -> None:
        self.fan = drive[2]
        self.joint.set_drive(*drive)

    def wait_until(self, t: float) -> None:
        if self._pending is not None:  # the previous drive holds while the command travels to the pins
            self.joint.run(min(self.delay_steps, round((t - self.joint.time_s) / self.joint.dt)))
            self._apply(self._pending)
            self._pending = None
        self.joint.advance_to(t)
        if self.joint.scheme == "slaved":
            check_slaved(self.joint)
        else:
            check_physics(self.joint.data)

    def telemetry(self) -> dict[str, float]:
        out = self.joint.telemetry()
        out["theta_true_deg"] = math.degrees(self.joint.theta_rad)
        out["qpos_hinge_rad"], out["qpos_pulley_1_m"], out["qpos_pulley_2_m"] = self.joint.data.qpos[:3].tolist()
        return out

    def close(self) -> None:
        self._pending = None
        self.joint.set_drive(0.0, 0.0, self.fan)
