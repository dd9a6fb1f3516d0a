"""Visual logging with rerun, at the edge: a sink the CLI feeds with a run's ticks and its result.

    sink = RerunSink(params, name="step", rrd=Path("run.rrd"))   # or spawn=True / connect=URL
    sink.on_tick(k, row)      # after every control tick (cheap; only streams when live)
    sink.finish(run)          # after the run: writes the whole run, in columns, to the .rrd

What is logged (one timeline, ``sim_time``, a duration in seconds from the start of the run):

- ``world/bodies/<body>/<geom>``: every geom of the MJCF model, static, in its body frame;
  ``world/bodies/<body>``: one Transform3D per body per 3D frame (world pose from the
  replayed kinematics); ``world/tendons/<tendon>``: the force wires and SMA bundles as line
  strips along MuJoCo's wrap paths, each SMA bundle coloured (and labelled) by its temperature.
  3D frames are decimated to every ``frame_stride``-th control tick (default 2: 50 frames per
  simulated second at the 10 ms control period); every scalar row is kept.
- ``plots/...``: the angle, reference and error; duties; wire temperature, martensite fraction,
  stress, strain and tension of each side; the PI terms; for hardware and emulated runs the
  frame counters (any ``frames_*`` column and the like); anything else under ``plots/other``.
- ``camera/<name>``: with ``video=True``, JPEG frames from MuJoCo's offscreen renderer
  (headless: EGL, or OSMesa as a fallback), every ``video_stride``-th tick.
- ``info/run``: a text document: what was run, its metrics, and for hardware runs what is
  not measured (only the joint angle is; the scene shows the pulley rotated by it).

The physics and control code never import this module; the CLI imports it only when a rerun
flag is given.
"""
from __future__ import annotations

import io
import math
import os
import re
import sys
import uuid
from pathlib import Path

# Headless rendering: choose EGL before MuJoCo is first imported, unless the user chose.
if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY") and "mujoco" not in sys.modules:
    os.environ["MUJOCO_GL"] = "egl"

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import rerun as rr  # noqa: E402
import rerun.blueprint as rrb  # noqa: E402

from .model import load_model  # noqa: E402
from .params import JointParams  # noqa: E402
from .rerun_scene import MjcfScene, temperature_colours  # noqa: E402

APP_ID = "smajoint"
TIMELINE = "sim_time"
FRAME_STRIDE = 2  # a 3D frame every 2nd control tick (20 ms at the 10 ms period)
VIDEO_STRIDE = 10  # a camera frame every 10th control tick (10 fps of run time)
VIDEO_SIZE = (320, 240)
LIVE_BATCH = 10  # ticks per live column batch (0.1 s of run time)

# Column -> qpos address, by joint name (the simulated plant records these three).
QPOS_COLUMNS = {"qpos_hinge_rad": "pulley_hinge", "qpos_pulley_1_m": "pulley_1_slide",
                "qpos_pulley_2_m": "pulley_2_slide"}

RED, BLUE, GREEN, GREY = (214, 39, 40), (31, 119, 180), (44, 160, 44), (215, 215, 215)
LIGHT_RED, LIGHT_BLUE, PURPLE = (240, 140, 140), (140, 180, 230), (148, 103, 189)

# (entity, column, legend name, colour), grouped as the paper's figure panels.
SERIES: tuple[tuple[str, str, str, tuple[int, int, int]], ...] = (
    ("plots/angle/theta_ref", "theta_ref_deg", "desired θ (deg)", GREY),
    ("plots/angle/theta", "theta_deg", "actual θ, measured (deg)", GREEN),
    ("plots/angle/theta_true", "theta_true_deg", "true θ, simulated (deg)", (150, 210, 150)),
    ("plots/error/error", "error_deg", "error (deg)", PURPLE),
    ("plots/duty/left", "duty_left", "duty left", RED),
    ("plots/duty/right", "duty_right", "duty right", BLUE),
    ("plots/wire/temperature/left", "temp_left_c", "T left (°C)", RED),
    ("plots/wire/temperature/right", "temp_right_c", "T right (°C)", BLUE),
    ("plots/wire/martensite/left", "xi_left", "ξ left", RED),
    ("plots/wire/martensite/right", "xi_right", "ξ right", BLUE),
    ("plots/wire/stress/left", "stress_left_mpa", "σ left (MPa)", RED),
    ("plots/wire/stress/right", "stress_right_mpa", "σ right (MPa)", BLUE),
    ("plots/wire/strain/left", "strain_left", "ε left", RED),
    ("plots/wire/strain/right", "strain_right", "ε right", BLUE),
    ("plots/wire/tension/left", "tension_left_n", "tension left (N)", RED),
    ("plots/wire/tension/right", "tension_right_n", "tension right (N)", BLUE),
    ("plots/pi/p_left", "p_left", "P left", RED),
    ("plots/pi/i_left", "i_left", "I left", LIGHT_RED),
    ("plots/pi/p_right", "p_right", "P right", BLUE),
    ("plots/pi/i_right", "i_right", "I right", LIGHT_BLUE),
)
_KNOWN = {c for _, c, _, _ in SERIES}
NOT_PLOTTED = {"time_s", *QPOS_COLUMNS}
# Link-quality counters of hardware / emulated runs (names from hardware/serial_plant.py).
LINK_PATTERN = re.compile(r"^frames?_|lost|corrupt|late|crc|resync|dropped|rejected|timeout", re.I)
LINK_COLOURS = [RED, (255, 127, 14), PURPLE, (140, 86, 75), (227, 119, 194), (127, 127, 127)]

HARDWARE_NOTE = (
    "**Hardware / emulated run: only the joint angle is measured.** The 3D scene shows the fixed "
    "pulley rotated by the measured angle θ; the movable pulleys, the force wires and the SMA "
    "bundles are drawn at their rest positions and the SMA colour (temperature) is *not measured* "
    "(drawn grey). Wire temperature, martensite fraction and stress exist only for simulated runs."
)


def series_path(column: str) -> str:
    """The entity path a column is plotted under (every column has one, except time and qpos)."""
    for path, col, _, _ in SERIES:
        if col == column:
            return path
    if LINK_PATTERN.search(column):
        return f"plots/link/{column}"
    return f"plots/other/{re.sub(r'[^A-Za-z0-9_.-]', '_', column)}"


def series_style(column: str, i: int = 0) -> tuple[str, tuple[int, int, int]]:
    for _, col, name, colour in SERIES:
        if col == column:
            return name, colour
    return column, LINK_COLOURS[i % len(LINK_COLOURS)]


def make_blueprint(measured_only: bool, video: bool, camera: str = "mujoco",
                   time_panel: rrb.TimePanel | None = None) -> rrb.Blueprint:
    """The 3D view beside the plots; the plots in the panels of the paper's Figs. 8-11."""
    scene = rrb.Spatial3DView(
        origin="world", name="joint (MJCF model)", background=(250, 250, 252), line_grid=False,
        eye_controls=rrb.EyeControls3D(position=(0.10, -0.19, 0.15), look_target=(0.0, 0.0, 0.10),
                                       eye_up=(0.0, 0.0, 1.0)),
    )
    info = rrb.TextDocumentView(origin="info", name="about this run")
    if video:
        render = rrb.Spatial2DView(origin=f"camera/{camera}", name="MuJoCo offscreen render" if camera == "mujoco"
                                   else f"MuJoCo camera '{camera}'")
        left = [scene, rrb.Tabs(render, info)]
        shares = [3, 2]
    else:
        left, shares = [scene, info], [4, 1]
    plots = [
        rrb.TimeSeriesView(origin="plots/angle", name="(a) actual and desired angle (deg)"),
        rrb.TimeSeriesView(origin="plots/error", name="(b) error (deg)"),
        rrb.TimeSeriesView(origin="plots/duty", name="(c) duty cycles"),
    ]
    if measured_only:
        plots.append(rrb.Tabs(
            rrb.TimeSeriesView(origin="plots/link", name="(d) serial link: frame counters"),
            rrb.TimeSeriesView(origin="plots/pi", name="PI terms"),
            rrb.TimeSeriesView(origin="plots/other", name="other"),
        ))
    else:
        plots.append(rrb.Horizontal(
            rrb.TimeSeriesView(origin="plots/wire/temperature", name="(d) wire temperature (°C)"),
            rrb.TimeSeriesView(origin="plots/wire/martensite", name="martensite fraction ξ"),
            rrb.TimeSeriesView(origin="plots/wire/stress", name="stress (MPa)"),
        ))
        plots.append(rrb.Tabs(
            rrb.TimeSeriesView(origin="plots/pi", name="PI terms"),
            rrb.TimeSeriesView(origin="plots/wire/strain", name="strain"),
            rrb.TimeSeriesView(origin="plots/wire/tension", name="tension (N)"),
            rrb.TimeSeriesView(origin="plots/other", name="other"),
        ))
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(*left, row_shares=shares), rrb.Vertical(*plots), column_shares=[5, 6]),
        time_panel or rrb.TimePanel(timeline=TIMELINE),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        collapse_panels=False,
    )


def _make_renderer(model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    """mujoco.Renderer, headless: the backend MUJOCO_GL chose, else EGL, else OSMesa."""
    from mujoco.rendering.classic import gl_context

    try:
        return mujoco.Renderer(model, height, width)
    except Exception as first:  # noqa: BLE001 - GLFW without a display raises various errors
        errors = [f"default: {first}"]
    saved = getattr(gl_context, "GLContext", None)
    for backend in ("egl", "osmesa"):
        try:
            gl_context.GLContext = __import__(f"mujoco.{backend}", fromlist=["GLContext"]).GLContext
            return mujoco.Renderer(model, height, width)
        except Exception as err:  # noqa: BLE001
            errors.append(f"{backend}: {err}")
        finally:
            gl_context.GLContext = saved
    raise RuntimeError("no headless OpenGL for --video (" + "; ".join(errors) +
                       "); install libegl1 (EGL) or libosmesa6 (OSMesa)")


class CameraFrames:
    """Small, cheap JPEG frames from MuJoCo's offscreen renderer: shadows, reflections, multisampling off.

    ``camera`` is a model camera's name, or None for a free camera framing the joint from the
    front-left (the hinge axis is y: looking along it shows the pulley turn). The SMA tendons
    are coloured by temperature as in the 3D view.
    """

    FREE_CAMERA = {"lookat": (0.0, 0.0, 0.105), "distance": 0.25, "azimuth": 115.0, "elevation": -12.0}

    def __init__(self, model: mujoco.MjModel, size=VIDEO_SIZE, camera: str | None = None, quality: int = 80):
        self.model = model
        model.vis.quality.offsamples = 0
        self.width, self.height = size
        self.data = mujoco.MjData(model)
        if camera is not None:
            self.camera: int | mujoco.MjvCamera = model.camera(camera).id
            self.name = camera
        else:
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FREE
            cam.lookat[:] = self.FREE_CAMERA["lookat"]
            cam.distance = self.FREE_CAMERA["distance"]
            cam.azimuth, cam.elevation = self.FREE_CAMERA["azimuth"], self.FREE_CAMERA["elevation"]
            self.camera, self.name = cam, "mujoco"
        self.quality = quality
        self._renderer: mujoco.Renderer | None = None

    def jpeg(self, qpos: np.ndarray, tendon_rgba: dict[int, np.ndarray] | None = None) -> bytes:
        from PIL import Image

        if self._renderer is None:
            self._renderer = _make_renderer(self.model, self.width, self.height)
            flags = self._renderer.scene.flags
            flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        for t, rgba in (tendon_rgba or {}).items():
            self.model.tendon_rgba[t] = rgba
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        mujoco.mj_tendon(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        self._renderer.update_scene(self.data, camera=self.camera)
        buf = io.BytesIO()
        Image.fromarray(self._renderer.render()).save(buf, format="JPEG", quality=self.quality)
        return buf.getvalue()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class RerunSink:
    """Sends one run to rerun: live while it runs (``spawn``/``connect``), and/or to an ``.rrd`` file."""

    def __init__(self, params: JointParams | None = None, name: str = "run", rrd: Path | str | None = None,
                 spawn: bool = False, connect: str | None = None, video: bool = False, hardware: bool = False,
                 frame_stride: int = FRAME_STRIDE, video_stride: int = VIDEO_STRIDE,
                 video_size: tuple[int, int] = VIDEO_SIZE, live_batch: int = LIVE_BATCH) -> None:
        self.params = params or JointParams()
        self.name = name
        self.rrd = Path(rrd) if rrd is not None else None
        self.spawn, self.connect = bool(spawn), connect
        self.video, self.hardware = bool(video), bool(hardware)
        self.frame_stride, self.video_stride = max(1, int(frame_stride)), max(1, int(video_stride))
        self.live_batch = max(1, int(live_batch))
        self.model = load_model(self.params)  # the scene (floor, cameras) with this parameter set
        self.scene = MjcfScene(self.model)
        self.camera = CameraFrames(load_model(self.params), video_size) if self.video else None
        self._qpos_adr = {col: int(self.model.jnt_qposadr[self.model.joint(j).id]) for col, j in QPOS_COLUMNS.items()}
        self._jpeg_cache: dict[int, bytes] = {}  # tick -> frame, rendered once for live and file
        self._buf: list[tuple[int, dict]] = []
        self._live_styled: set[str] = set()
        self._live_mode: bool | None = None  # measured_only, decided on the first tick
        self.live: rr.RecordingStream | None = None
        if self.spawn or self.connect:
            self.live = self._open_live()

    # --- streams ---------------------------------------------------------------------
    def _new_stream(self) -> rr.RecordingStream:
        rec = rr.RecordingStream(APP_ID, recording_id=uuid.uuid4())
        rec.send_recording_name(self.name)
        return rec

    def _open_live(self) -> rr.RecordingStream:
        rec = self._new_stream()
        bp = make_blueprint(self.hardware, self.video, self._camera_name)
        if self.connect:
            rec.connect_grpc(self.connect, default_blueprint=bp)
        else:
            rec.spawn(default_blueprint=bp)
        self._log_static(rec, self.hardware, live=True)
        return rec

    @property
    def _camera_name(self) -> str:
        return self.camera.name if self.camera is not None else "mujoco"

    # --- the run, live ------------------------------------------------------------------
    def on_tick(self, k: int, row: dict) -> None:
        """After each control tick: buffered, and sent as a column batch every ``live_batch`` ticks."""
        if self.live is None:
            return
        self._buf.append((k, row))
        if len(self._buf) >= self.live_batch:
            self._flush_live()

    def _flush_live(self) -> None:
        if not self._buf or self.live is None:
            return
        ks = np.array([k for k, _ in self._buf])
        names = list(dict.fromkeys(name for _, row in self._buf for name in row))
        cols = {n: np.array([row.get(n, math.nan) for _, row in self._buf], dtype=float) for n in names}
        self._buf = []
        if self._live_mode is None:
            self._live_mode = self._measured_only(cols)
        new = [c for c in cols if c not in NOT_PLOTTED and c not in self._live_styled]
        if new:
            self._log_styles(self.live, new)
            self._live_styled.update(new)
        self._log_run(self.live, cols, ks, self._live_mode)

    # --- the run, afterwards -------------------------------------------------------------
    def finish(self, run) -> None:
        """After the run: flush the live stream, and write the whole run (in columns) to ``rrd``."""
        cols = {k: np.asarray(v, dtype=float) for k, v in run.recording.columns.items()}
        measured_only = self._measured_only(cols)
        text = self._info_text(run, measured_only, len(cols.get("time_s", ())))
        if self.live is not None:
            self._flush_live()
            self.live.log("info/run", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)
            self.live.flush()
        if self.rrd is not None:
            self.rrd.parent.mkdir(parents=True, exist_ok=True)
            rec = self._new_stream()
            rec.save(self.rrd, default_blueprint=make_blueprint(measured_only, self.video, self._camera_name))
            self._log_static(rec, measured_only)
            rec.log("info/run", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)
            n = len(cols.get("time_s", ()))
            if n:
                self._log_styles(rec, [c for c in cols if c not in NOT_PLOTTED])
                self._log_run(rec, cols, np.arange(n), measured_only)
            rec.flush()
            rec.disconnect()
        if self.camera is not None:
            self.camera.close()

    # --- what is logged ------------------------------------------------------------------
    def _measured_only(self, cols: dict) -> bool:
        return self.hardware or not all(c in cols for c in QPOS_COLUMNS)

    def _log_static(self, rec: rr.RecordingStream, measured_only: bool, live: bool = False) -> None:
        sma = {t for t in self.scene.tendon_paths if self.model.tendon(t).name.startswith("sma_")}
        self.scene.log_static(rec, dynamic_colour=set() if measured_only else sma)
        if measured_only:
            for t in sma:  # temperature not measured: grey
                rec.log(self.scene.tendon_paths[t], rr.LineStrips3D.from_fields(colors=[(128, 128, 128, 255)]),
                        static=True)
        if live:
            rec.log("info/run", rr.TextDocument(f"# {self.name}\n\nrunning ..." +
                                                ("\n\n" + HARDWARE_NOTE if measured_only else ""),
                                                media_type=rr.MediaType.MARKDOWN), static=True)

    def _log_styles(self, rec: rr.RecordingStream, columns) -> None:
        for i, col in enumerate(columns):
            name, colour = series_style(col, i)
            rec.log(series_path(col), rr.SeriesLines(colors=[colour], names=[name], widths=[1.5]), static=True)

    def _log_run(self, rec: rr.RecordingStream, cols: dict, ks: np.ndarray, measured_only: bool) -> None:
        """Rows of a run (``ks`` = their tick numbers): every scalar row, 3D and camera frames decimated."""
        t = cols["time_s"]
        index = [rr.TimeColumn(TIMELINE, duration=t)]
        for col, values in cols.items():
            if col in NOT_PLOTTED:
                continue
            rec.send_columns(series_path(col), indexes=index, columns=rr.Scalars.columns(scalars=values))
        qpos = self._qpos(cols, measured_only)
        valid = np.isfinite(qpos).all(axis=1)
        sel = np.flatnonzero(valid & (ks % self.frame_stride == 0))
        if len(sel):
            self._log_frames(rec, t[sel], qpos[sel], cols, sel, measured_only)
        if self.camera is not None:
            vsel = np.flatnonzero(valid & (ks % self.video_stride == 0))
            if len(vsel):
                colours = self._sma_colours(cols, vsel, measured_only)
                blobs = []
                for j, i in enumerate(vsel):
                    k = int(ks[i])
                    if k not in self._jpeg_cache:
                        rgba = {t: c[j] / 255.0 for t, (c, _) in colours.items()}
                        self._jpeg_cache[k] = self.camera.jpeg(qpos[i], rgba)
                    blobs.append(self._jpeg_cache[k])
                rec.send_columns(f"camera/{self.camera.name}", indexes=[rr.TimeColumn(TIMELINE, duration=t[vsel])],
                                 columns=rr.EncodedImage.columns(blob=blobs, media_type=["image/jpeg"] * len(blobs)))

    def _qpos(self, cols: dict, measured_only: bool) -> np.ndarray:
        n = len(cols["time_s"])
        q = np.tile(self.model.qpos0, (n, 1))
        if measured_only:  # only the angle is known: rotate the fixed pulley, leave the rest at rest
            q[:, self._qpos_adr["qpos_hinge_rad"]] = np.radians(cols.get("theta_deg", np.full(n, math.nan)))
        else:
            for col, adr in self._qpos_adr.items():
                q[:, adr] = cols[col]
        return q

    def _log_frames(self, rec, t, qpos, cols, sel, measured_only) -> None:
        sc = self.scene
        fr = sc.frames(qpos)
        index = [rr.TimeColumn(TIMELINE, duration=t)]
        for b in sc.moving_bodies:
            rec.send_columns(sc.body_paths[b], indexes=index, columns=rr.Transform3D.columns(
                translation=fr["translation"][:, b], quaternion=fr["quaternion"][:, b]))
        colours = self._sma_colours(cols, sel, measured_only)
        for tid, path in sc.tendon_paths.items():
            per_frame = fr["strips"][tid]
            counts = [len(s) for s in per_frame]
            flat = [s for strips in per_frame for s in strips]
            if not flat:
                continue
            fields: dict = {"strips": flat}
            if tid in colours:
                rgba, labels = colours[tid]
                fields["colors"] = np.repeat(rgba, counts, axis=0)
                fields["labels"] = np.repeat(labels, counts).tolist()
            rec.send_columns(path, indexes=index, columns=rr.LineStrips3D.columns(**fields).partition(counts))

    def _sma_colours(self, cols: dict, sel: np.ndarray, measured_only: bool) -> dict:
        """SMA tendon id -> (RGBA uint8 (n, 4), labels) from each bundle's temperature, rows ``sel``."""
        out = {}
        if measured_only:
            return out
        p = self.params
        for tid in self.scene.tendon_paths:
            name = self.model.tendon(tid).name
            side = name[4:] if name.startswith("sma_") else None
            if side and f"temp_{side}_c" in cols:
                temp = cols[f"temp_{side}_c"][sel]
                rgba = temperature_colours(temp, p.thermal.ambient_c, p.wire.austenite_start_c,
                                           p.wire.austenite_finish_c)
                out[tid] = (rgba, [f"{side} {v:.0f} °C" for v in temp])
        return out

    def _info_text(self, run, measured_only: bool, n: int) -> str:
        meta = getattr(run, "meta", {}) or {}
        period = float(meta.get("period_s", self.params.control.period_s))
        lines = [f"# {self.name}", "",
                 f"{n} control ticks at {period * 1e3:g} ms; every scalar row is logged on the "
                 f"`{TIMELINE}` timeline. 3D frames: every {self.frame_stride}. tick "
                 f"({period * self.frame_stride * 1e3:g} ms)."]
        if self.video:
            lines.append(f"Camera frames: every {self.video_stride}. tick, {self.camera.width}x{self.camera.height} JPEG "
                         "(MuJoCo offscreen renderer).")
        if measured_only:
            lines += ["", HARDWARE_NOTE]
        else:
            lines += ["", "Simulated run: the scene replays the recorded joint coordinates; SMA bundles are "
                      "coloured by temperature (grey-blue cold, yellow at A_s, red at A_f and above)."]
        if meta.get("interrupted"):
            lines += ["", f"**The run stopped early.** {meta.get('error') or 'interrupted'}"]
        metrics = getattr(run, "metrics", {}) or {}
        if metrics:
            lines += ["", "| metric | value |", "|---|---|"]
            lines += [f"| {k} | {v:.4g} |" for k, v in metrics.items()]
        return "\n".join(lines)
