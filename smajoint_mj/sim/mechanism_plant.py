"""A mechanism seen joint by joint: the plant tick of :class:`~smajoint_mj.sim.plant.JointPlant`
over a :class:`~smajoint_mj.sim.mechanism.MechanismSim` with any number of channels.

The generalisation of the joint's two sides: every measured joint has a flexor channel (a
controller's ``duty_left``, driving it positive) and optionally an extensor channel
(``duty_right``; none where a spring returns it). ``write(duty_flex, duty_ext, fan)`` takes one
duty per measured joint, maps them onto the channel vector and holds it for the actuation delay,
as the joint's plant does. One measured joint reads and writes floats (every experiment, writer and
figure of the joint works unchanged); several read and write arrays of one per joint, as a batch of
joint variants does, so the existing controllers run one controller per joint
(:func:`~smajoint_mj.experiments.loop.run_loop` records columns of (ticks, joints);
``Recording.variant(j)`` is joint ``j``'s).

A slide's position enters the loop in millimetres where a hinge's angle enters in degrees (its
``theta_deg`` columns hold mm; its sensor's range is ``encoder_range_mm``).
"""
from __future__ import annotations

import math

import numpy as np

from smajoint_mj.core.plant import Sample, quantize_duty
from smajoint_mj.core.sensor import Encoder
from smajoint_mj.sim.mechanism import MechanismSim
from smajoint_mj.sim.plant import _BAD_PHYSICS, JointPlant, check_physics

SLIDE_SCALE = math.radians(1e3)  # m -> the "rad" whose degrees are mm


_ALARMS = [int(w) for w in _BAD_PHYSICS]


def _check(sim) -> None:
    """:func:`~smajoint_mj.sim.plant.check_physics`, with one read of MuJoCo's counters a tick."""
    counts = sim.data.warning.number
    if counts[_ALARMS].any():
        check_physics(sim.data)


class MechanismPlant(JointPlant):
    """The measured joints ``joints`` (names; default all) of ``sim``, each with its flexor and
    extensor channel (``drives``: one (flexor, extensor) pair of channel names per joint, "" for
    none; default the description's).

    On a :class:`~smajoint_mj.sim.mechanism.MechanismSim` of N variants the arrays are variant by
    variant, joint by joint (N x the joints): a controller per joint of every variant."""

    def __init__(self, sim: MechanismSim, joints: list[str] | None = None,
                 drives: list[tuple[str, str]] | None = None, actuation_delay_s: float | None = None) -> None:
        mech = sim.mechanism
        names = [j.name for j in mech.joints]
        chosen = [mech.joints[names.index(n)] for n in joints] if joints else list(mech.joints)
        drives = drives or [(j.flexor, j.extensor) for j in chosen]
        self.sim = sim
        self.joint_names = [j.name for j in chosen]
        nv, nj, nc = sim.n_variants, len(names), len(mech.channels)
        self.single = nv == 1 and len(chosen) == 1
        self._qpos = np.array([sim.joint_qpos[v * nj + names.index(j.name)] for v in range(nv) for j in chosen])
        self._scale = np.array([SLIDE_SCALE if j.slide else 1.0 for _ in range(nv) for j in chosen])

        def channels(k: int) -> np.ndarray:
            return np.array([v * nc + mech.channel_index(d[k]) if d[k] else -1 for v in range(nv) for d in drives])

        self._flex, self._ext = channels(0), channels(1)

        def levels(idx):
            return np.array([mech.bundles[i % nc].params.drive.pwm_levels if i >= 0 else 1 for i in idx])

        self._levels_flex, self._levels_ext = levels(self._flex), levels(self._ext)
        # where each joint's duty goes: the channels it has (a joint without an extensor has none)
        self._targets = [(idx[idx >= 0], idx >= 0) for idx in (self._flex, self._ext)]
        self._channels = np.zeros(nv * nc)
        sensors = [v.joints[names.index(j.name)].sensor for v in sim.variants for j in chosen]
        encoders = Encoder(sensors[0]) if all(sp == sensors[0] for sp in sensors) else [Encoder(sp) for sp in sensors]
        delay = mech.control.actuation_delay_s if actuation_delay_s is None else actuation_delay_s
        if self.single and isinstance(encoders, Encoder):
            encoders = [encoders]
        super().__init__(sim, encoders[0] if self.single else encoders, int(self._levels_flex[0]), delay,
                         check=_check)
        self._degrees = math.degrees if self.single else np.degrees  # floats stay floats
        self.n = len(self._qpos)
        self._true_at, self._true_value = math.nan, None

    def _true(self):
        data = self.sim.data
        if data.time != self._true_at:  # read and telemetry of one tick share it
            x = data.qpos[self._qpos] * self._scale
            self._true_value = float(x[0]) if self.single else x
            self._true_at = data.time
        return self._true_value

    def read(self) -> Sample:
        return Sample(self.sim.data.time, self._measure(self._true()))

    def write(self, duty_flex, duty_ext, fan) -> None:
        if self.quantize:
            if self.single:
                duty_flex = quantize_duty(duty_flex, int(self._levels_flex[0]))
                duty_ext = quantize_duty(duty_ext, int(self._levels_ext[0]))
            else:
                zeros = np.zeros(self.n)
                duty_flex = quantize_duty(zeros + duty_flex, self._levels_flex)
                duty_ext = quantize_duty(zeros + duty_ext, self._levels_ext)
        drive = (duty_flex, duty_ext, fan if isinstance(fan, np.ndarray) else bool(fan))
        if self.delay_steps:
            self._pending = drive
        else:
            self._apply(drive)

    def _apply(self, drive: tuple) -> None:
        flex, ext, fan = drive
        ch = self._channels
        for (target, sel), duty in zip(self._targets, (flex, ext)):
            if target.size:
                ch[target] = duty if np.ndim(duty) == 0 else np.asarray(duty, float)[sel]
        self.fan = fan
        self.sim.set_channels(ch, fan)

    def telemetry(self) -> dict:
        if not self.state_telemetry:
            return {}
        out = self.sim.telemetry()
        out["theta_true_deg"] = self._degrees(self._true())
        return out

    def close(self) -> None:
        self._pending = None
        self._channels[:] = 0.0
        self.sim.set_channels(self._channels, self.fan)


# The UNO firmware (hardware/firmware/): two MOSFET channels (D9, D10) and one encoder input (A0).
BOARD_CHANNELS, BOARD_JOINTS = 2, 1


def check_board_mechanism(mech) -> None:
    """A ValueError of one line if the UNO cannot drive ``mech``: saying what a board for it needs."""
    if len(mech.channels) <= BOARD_CHANNELS and len(mech.joints) <= BOARD_JOINTS:
        return
    raise ValueError(f"{mech.name} has {len(mech.channels)} channels and {len(mech.joints)} measured joints; the UNO "
                     f"firmware drives {BOARD_CHANNELS} (D9, D10) and reads {BOARD_JOINTS} encoder (A0): a board for it "
                     "needs a PWM pin and a MOSFET per channel, an ADC input per joint and the protocol's frames "
                     "widened to carry them (docs/mechanisms.md)")


class BoardMechanism:
    """A mechanism behind the emulated board's pins, with the simulated joint's surface the
    lockstep co-simulation drives (:class:`~hardware.cosim.CoSimClock`: ``theta_rad``,
    ``advance(dt, duty_left, duty_right, fan)``, ``telemetry()``): D9's duty heats the ``flexor``
    channel, D10's the ``extensor`` ("" for none: D10 drives nothing), and the encoder reads the
    measured joint ``joint`` (a slide's position as the "rad" whose degrees are mm, as
    :class:`MechanismPlant` reads it)."""

    def __init__(self, mech, joint: str, flexor: str, extensor: str = "") -> None:
        check_board_mechanism(mech)
        self.sim = MechanismSim(mech)
        self.mechanism = mech
        self.data = self.sim.data
        j = mech.joints[mech.joint_index(joint)]
        self._qpos = int(self.sim.joint_qpos[mech.joint_index(joint)])
        self._scale = SLIDE_SCALE if j.slide else 1.0
        self._pins = [(pin, mech.channel_index(c)) for pin, c in enumerate((flexor, extensor)) if c]
        self._channels = np.zeros(len(mech.channels))

    @property
    def theta_rad(self) -> float:
        return float(self.data.qpos[self._qpos]) * self._scale

    def advance(self, dt: float, duty_left: float, duty_right: float, fan: bool) -> None:
        """``dt`` (whole physics steps) with the pins' duties on their channels."""
        duties = (duty_left, duty_right)
        for pin, channel in self._pins:
            self._channels[channel] = duties[pin]
        self.sim.advance(dt, self._channels, bool(fan))
        _check(self.sim)

    def set_load_torque(self, torque_nm: float) -> None:
        raise ValueError(f"a load disturbance acts on the paper joint's hinge; {self.mechanism.name} has none")

    def telemetry(self) -> dict:
        return self.sim.telemetry()
