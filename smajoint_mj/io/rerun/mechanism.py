"""A run on any mechanism in rerun (docs/mechanisms.md): the joint's sink (:mod:`.log`) with the
mechanism's own scene and names.

What changes against the paper joint's recording, and nothing else:

- the scene is the mechanism's MJCF (:func:`smajoint_mj.sim.mechanism.load_model`: its geoms, its
  tendons' wrap paths), replayed from every measured joint's simulated position
  (``theta_true_<joint>_deg`` / ``position_true_<joint>_mm``; on a board, the measured one); the
  model's joints that are not measured stay at their initial pose;
- every SMA bundle is its tendon, coloured by its own temperature on its own wire's A_s and A_f;
- the plots are named after the mechanism's parts: ``plots/angle/<joint>/{measured,desired,true}``
  (one panel per joint), ``plots/error/<joint>``, ``plots/duty/<channel>``,
  ``plots/wire/{temperature,martensite,stress,strain,tension}/<bundle>``, the PI's terms under
  ``plots/pi`` and the thermal guard's under ``plots/guard`` (and ``plots/wire/guard_estimate``).
"""
from __future__ import annotations

import math

import numpy as np

from smajoint_mj.core.columns import BLUE, CATALOGUE, GREEN, GREY, LIGHT_GREEN, PURPLE, RED, RGB, label
from smajoint_mj.core.mechanism import Mechanism
from smajoint_mj.io.render import CameraFrames
from smajoint_mj.io.rerun.layout import LINK_COLOURS, Mode, make_blueprint, series_path
from smajoint_mj.io.rerun.log import RerunSink

PALETTE: tuple[RGB, ...] = (RED, BLUE, GREEN, *LINK_COLOURS[1:])  # the parts' colours, in their order
WIRE_PLOTS = (("temp_{}_c", "temperature"), ("xi_{}", "martensite"), ("stress_{}_mpa", "stress"),
              ("strain_{}", "strain"), ("tension_{}_n", "tension"), ("t_guard_{}_c", "guard_estimate"),
              ("sigma_guard_{}_mpa", "guard/stress"))
SIDE_TERMS = ("p_left", "i_left", "p_right", "i_right")  # the PI's terms (controllers/pi.py)


def mechanism_series(mech: Mechanism, joints: list[str] | None = None) -> dict[str, tuple[str, str, RGB]]:
    """column -> (entity path, legend name, colour) of every column a run on ``mech`` records with
    ``joints`` measured (default all), named as :func:`~smajoint_mj.experiments.mechanism.joint_columns`
    names them. A column not here is plotted as on the joint (:func:`~.layout.series_path`)."""
    chosen = [j for j in mech.joints if joints is None or j.name in joints]
    several = len(chosen) > 1
    out: dict[str, tuple[str, str, RGB]] = {}
    for j in chosen:
        pos, unit = ("position", "mm") if j.slide else ("theta", "deg")
        for col, leaf, colour in ((f"{pos}_{j.name}_{unit}", "measured", GREEN),
                                  (f"{pos}_ref_{j.name}_{unit}", "desired", GREY),
                                  (f"{pos}_true_{j.name}_{unit}", "true", LIGHT_GREEN)):
            out[col] = (f"plots/angle/{j.name}/{leaf}", label(col) or col, colour)
        out[f"error_{j.name}_{unit}"] = (f"plots/error/{j.name}", f"error {j.name} ({unit})", PURPLE)
        for term in SIDE_TERMS:
            col = f"{term}_{j.name}" if several else term
            out[col] = (f"plots/pi/{j.name}/{term}", f"{term.replace('_', ' ')} {j.name}", CATALOGUE[term].colour)
        active = f"guard_active_{j.name}" if several else "guard_active"
        out[active] = (f"plots/guard/active/{j.name}", f"guard capped a duty of {j.name}", (0, 0, 0))
    for i, ch in enumerate(mech.channels):
        colour = PALETTE[i % len(PALETTE)]
        out[f"duty_{ch}"] = (f"plots/duty/{ch}", f"duty {ch}", colour)
        out[f"guard_cap_{ch}"] = (f"plots/guard/cap/{ch}", f"guard's duty cap {ch}", colour)
        out[f"guard_cut_{ch}"] = (f"plots/guard/cut/{ch}", f"duty the guard took off {ch}", colour)
    for i, b in enumerate(mech.bundles):
        colour = PALETTE[i % len(PALETTE)]
        for pattern, plot in WIRE_PLOTS:
            col = pattern.format(b.name)
            out[col] = (f"plots/wire/{plot}/{b.name}" if "/" not in plot else f"plots/{plot}/{b.name}",
                        label(col) or col.replace("_", " "), colour)
    return out


class MechanismSink(RerunSink):
    """:class:`~.log.RerunSink` for a run on ``mechanism`` (its ``joints``, default all measured)."""

    def __init__(self, mechanism: Mechanism, joints: list[str] | None = None, **kwargs) -> None:
        self.mechanism = mechanism
        self.joint_names = [j.name for j in mechanism.joints if joints is None or j.name in joints]
        self._series = mechanism_series(mechanism, self.joint_names)
        super().__init__(mechanism.joint_params(), **kwargs)
        m, mech = self.model, mechanism
        tendons = {b.tendon: b.name for b in mech.bundles}
        self._sma = {t: tendons[m.tendon(t).name] for t in self.scene.tendon_paths if m.tendon(t).name in tendons}
        self._limits = {b.name: (b.params.thermal.ambient_c, b.params.wire.austenite_start_c,
                                 b.params.wire.austenite_finish_c) for b in mech.bundles}
        # every measured joint's qpos address and the columns it is replayed from (simulated, else measured)
        self._replay = []
        for j in mech.joints:
            adr = int(m.jnt_qposadr[m.joint(j.mjcf_joint).id])
            pos, unit, scale = ("position", "mm", 1e-3) if j.slide else ("theta", "deg", math.pi / 180.0)
            self._replay.append(((f"{pos}_true_{j.name}_{unit}", f"{pos}_{j.name}_{unit}"), adr, scale))
        replayed = {adr for _, adr, _ in self._replay}
        self._whole = all(int(m.jnt_qposadr[i]) in replayed for i in range(m.njnt))

    def _scene_model(self):
        from smajoint_mj.sim.mechanism import load_model

        return load_model(self.mechanism)

    def _qpos_addresses(self) -> dict[str, int]:
        return {}  # replayed from the measured joints' columns instead (_qpos)

    def _camera(self, size) -> CameraFrames:
        """The MJCF's first camera, else a free one framing the model."""
        model = self._scene_model()
        if model.ncam:
            return CameraFrames(model, size, camera=model.camera(0).name)
        frames = CameraFrames(model, size)
        frames.camera.lookat[:] = model.stat.center
        frames.camera.distance = 2.0 * model.stat.extent
        return frames

    def _blueprint(self, wire_state: bool, link: bool):
        units = {j.name: j.unit for j in self.mechanism.joints}
        centre, extent = self.model.stat.center, float(self.model.stat.extent)
        eye = (tuple(centre + extent * np.array([0.6, -1.2, 0.9])), tuple(centre))
        return make_blueprint(wire_state, self.video, self._camera_name, link=link,
                              joints=[(j, units[j]) for j in self.joint_names], eye=eye,
                              scene_name=f"{self.mechanism.name} (MJCF model)")

    def _mode(self, cols) -> Mode:
        base = Mode.of(cols, self.hardware)
        kinematic = all(any(c in cols for c in names) for names, _, _ in self._replay
                        if names[1] in self._series)
        return Mode(kinematic=kinematic, wire_state=base.wire_state, link=base.link, hardware=base.hardware)

    def _path(self, column: str) -> str:
        entry = self._series.get(column)
        return entry[0] if entry else series_path(column)

    def _style(self, column: str, i: int):
        entry = self._series.get(column)
        return (entry[1], entry[2]) if entry else super()._style(column, i)

    def _sma_limits(self, bundle: str) -> tuple[float, float, float]:
        return self._limits[bundle]

    def _qpos(self, cols: dict, mode: Mode) -> np.ndarray:
        n = len(cols["time_s"])
        q = np.tile(self.model.qpos0, (n, 1))
        for names, adr, scale in self._replay:
            col = next((c for c in names if c in cols), None)
            if col is not None:
                q[:, adr] = np.asarray(cols[col], float) * scale
        return q

    def _scene_note(self, mode: Mode) -> str:
        what = "the simulated position of every measured joint" if not mode.hardware else \
            "every measured joint's position"
        rest = "" if self._whole else " The model's joints that are not measured are drawn at their initial pose."
        return f"The scene replays {what} through the mechanism's MJCF ({self.mechanism.mjcf.name}).{rest}"
