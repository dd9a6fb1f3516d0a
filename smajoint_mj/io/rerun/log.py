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
- ``info/run``: a text document: what was run, its metrics, and for runs without joint coordinates what is
  not measured (only the joint angle is; the scene shows the pulley rotated by it).

The layout (paths, styles, blueprint) is in :mod:`smajoint_mj.io.rerun.layout`, the offscreen
renderer in :mod:`smajoint_mj.io.render`. The physics and control code never import this module; the CLI imports it only when a rerun
flag is given.
"""
from __future__ import annotations

import math
import queue
import sys
import threading
import uuid
from pathlib import Path

import numpy as np
import rerun as rr

from smajoint_mj.core.params import JointParams
from smajoint_mj.experiments.paper import run_notes
from smajoint_mj.io.render import VIDEO_SIZE, CameraFrames
from smajoint_mj.io.rerun.layout import (
    ANGLE_ONLY_NOTE,
    APP_ID,
    EMULATED_TEMPERATURE_NOTE,
    NO_TEMPERATURE_NOTE,
    NOT_PLOTTED,
    QPOS_COLUMNS,
    TIMELINE,
    Mode,
    make_blueprint,
    series_path,
    series_style,
)
from smajoint_mj.io.rerun.scene import MjcfScene, temperature_colours
from smajoint_mj.sim.model import load_model

__all__ = ["RerunSink", "APP_ID", "TIMELINE", "FRAME_STRIDE", "VIDEO_STRIDE", "VIDEO_SIZE", "make_blueprint"]

FRAME_STRIDE = 2  # a 3D frame every 2nd control tick (20 ms at the 10 ms control period)
VIDEO_STRIDE = 10  # a camera frame every 10th control tick (10 fps of run time)
LIVE_BATCH = 10  # ticks per live column batch (0.1 s of run time)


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
        self.model = self._scene_model()
        self.scene = MjcfScene(self.model)
        self.camera = self._camera(video_size) if self.video else None
        m = self.model
        self._qpos_adr = self._qpos_addresses()
        # SMA tendon id -> its bundle's name (its temperature is temp_<name>_c)
        self._sma = {t: m.tendon(t).name[4:] for t in self.scene.tendon_paths if m.tendon(t).name.startswith("sma_")}
        self._jpeg_cache: dict[int, bytes] = {}  # tick -> frame, rendered once for live and file
        self._buf: list[tuple[int, dict]] = []
        self._live_styled: set[str] = set()
        self._live_mode: Mode | None = None  # decided on the first batch
        self.live: rr.RecordingStream | None = None
        self.live_error: str = ""
        if self.spawn or self.connect:
            self.live = self._open_live()
            # The live stream is fed by a worker thread so that the control loop (real time on a
            # board) only appends rows; the worker has its own renderer (an EGL context is per thread).
            self._live_camera = self._camera(video_size) if self.video else None
            self._queue: queue.Queue = queue.Queue()
            self._worker = threading.Thread(target=self._live_worker, name="rerun-live", daemon=True)
            self._worker.start()

    # --- streams ---------------------------------------------------------------------
    def _new_stream(self) -> rr.RecordingStream:
        rec = rr.RecordingStream(APP_ID, recording_id=uuid.uuid4())
        rec.send_recording_name(self.name)
        return rec

    def _open_live(self) -> rr.RecordingStream:
        """The live stream; its blueprint is a guess from the flags until the first batch shows the columns."""
        rec = self._new_stream()
        bp = self._blueprint(not self.hardware, self.hardware)
        if self.connect:
            rec.connect_grpc(self.connect, default_blueprint=bp)
        else:
            rec.spawn(default_blueprint=bp)
        return rec

    @property
    def _camera_name(self) -> str:
        return self.camera.name if self.camera is not None else "mujoco"

    # --- what differs between the joint and a mechanism (io/rerun/mechanism.py) ---------------
    def _scene_model(self):
        """The model the scene is drawn from: the joint's (floor, cameras) with this parameter set."""
        return load_model(self.params)

    def _qpos_addresses(self) -> dict[str, int]:
        """The recorded coordinate columns (QPOS_COLUMNS) -> their qpos address in the scene's model."""
        m = self.model
        return {col: int(m.jnt_qposadr[m.joint(j).id]) for col, j in QPOS_COLUMNS.items()}

    def _camera(self, size) -> CameraFrames:
        return CameraFrames(load_model(self.params), size)

    def _blueprint(self, wire_state: bool, link: bool):
        return make_blueprint(wire_state, self.video, self._camera_name, link=link)

    def _mode(self, cols) -> Mode:
        return Mode.of(cols, self.hardware)

    def _path(self, column: str) -> str:
        return series_path(column)

    def _style(self, column: str, i: int):
        return series_style(column, i)

    def _sma_limits(self, bundle: str) -> tuple[float, float, float]:
        """(ambient, A_s, A_f), deg C, of a bundle: its colour scale."""
        p = self.params
        return p.thermal.ambient_c, p.wire.austenite_start_c, p.wire.austenite_finish_c

    def _scene_note(self, mode: Mode) -> str:
        return "The scene replays the recorded joint coordinates through the MJCF model." if mode.kinematic \
            else ANGLE_ONLY_NOTE

    # --- the run, live ------------------------------------------------------------------
    def on_tick(self, k: int, row: dict) -> None:
        """After each control tick: buffered, and sent as a column batch every ``live_batch`` ticks."""
        if self.live is None:
            return
        self._buf.append((k, row))
        if len(self._buf) >= self.live_batch:
            self._queue.put(self._buf)
            self._buf = []

    def _live_worker(self) -> None:
        try:
            while (batch := self._queue.get()) is not None:
                if not self.live_error:
                    try:
                        self._send_live(batch)
                    except Exception as err:  # noqa: BLE001 - a viewer problem must not stop the run
                        self.live_error = f"{type(err).__name__}: {err}"
                        print(f"smajoint: warning: live rerun stream stopped: {self.live_error}", file=sys.stderr)
        finally:
            if self._live_camera is not None:
                self._live_camera.close()

    def _send_live(self, batch: list[tuple[int, dict]]) -> None:
        ks = np.array([k for k, _ in batch])
        names = list(dict.fromkeys(name for _, row in batch for name in row))
        cols = {n: np.array([row.get(n, math.nan) for _, row in batch], dtype=float) for n in names}
        if self._live_mode is None:
            self._live_mode = mode = self._mode(cols)
            self.live.send_blueprint(self._blueprint(mode.wire_state, mode.link))
            self._log_static(self.live, mode)
            self.live.log("info/run", rr.TextDocument(self._info_text(None, mode, None),
                                                      media_type=rr.MediaType.MARKDOWN), static=True)
        new = [c for c in cols if c not in NOT_PLOTTED and c not in self._live_styled]
        if new:
            self._log_styles(self.live, new)
            self._live_styled.update(new)
        self._log_run(self.live, cols, ks, self._live_mode, self._live_camera)

    # --- the run, afterwards -------------------------------------------------------------
    def finish(self, run) -> None:
        """After the run: flush the live stream, and write the whole run (in columns) to ``rrd``."""
        cols = {k: np.asarray(v, dtype=float) for k, v in run.recording.columns.items()}
        n = len(cols.get("time_s", ()))
        mode = self._mode(cols)
        text = self._info_text(run, mode, n)
        try:
            if self.live is not None:
                if self._buf:
                    self._queue.put(self._buf)
                    self._buf = []
                self._queue.put(None)
                self._worker.join()
                self.live.log("info/run", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)
                self.live.flush()
            if self.rrd is not None:
                from smajoint_mj.core import signals
                from smajoint_mj.core.files import atomic_path

                self.rrd.parent.mkdir(parents=True, exist_ok=True)
                # written under a temporary name and renamed when complete; a signal meanwhile waits
                with signals.deferred(), atomic_path(self.rrd) as tmp:
                    rec = self._new_stream()
                    rec.save(tmp, default_blueprint=self._blueprint(mode.wire_state, mode.link))
                    self._log_static(rec, mode)
                    rec.log("info/run", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)
                    if n:
                        self._log_styles(rec, [c for c in cols if c not in NOT_PLOTTED])
                        self._log_run(rec, cols, np.arange(n), mode, self.camera)
                    rec.flush()
                    rec.disconnect()
        finally:
            if self.camera is not None:
                self.camera.close()

    # --- what is logged ------------------------------------------------------------------
    def _log_static(self, rec: rr.RecordingStream, mode: Mode) -> None:
        self.scene.log_static(rec, dynamic_colour=set(self._sma) if mode.wire_state else set())
        if not mode.wire_state:
            for t in self._sma:  # temperature not measured: grey
                rec.log(self.scene.tendon_paths[t], rr.LineStrips3D.from_fields(colors=[(128, 128, 128, 255)]),
                        static=True)

    def _log_styles(self, rec: rr.RecordingStream, columns) -> None:
        for i, col in enumerate(columns):
            name, colour = self._style(col, i)
            rec.log(self._path(col), rr.SeriesLines(colors=[colour], names=[name], widths=[1.5]), static=True)

    def _log_run(self, rec: rr.RecordingStream, cols: dict, ks: np.ndarray, mode: Mode,
                 camera: CameraFrames | None = None) -> None:
        """Rows of a run (``ks`` = their tick numbers): every scalar row, 3D and camera frames decimated."""
        t = cols["time_s"]
        index = [rr.TimeColumn(TIMELINE, duration=t)]
        for col, values in cols.items():
            if col in NOT_PLOTTED:
                continue
            rec.send_columns(self._path(col), indexes=index, columns=rr.Scalars.columns(scalars=values))
        qpos = self._qpos(cols, mode)
        valid = np.isfinite(qpos).all(axis=1)
        sel = np.flatnonzero(valid & (ks % self.frame_stride == 0))
        if len(sel):
            self._log_frames(rec, t[sel], qpos[sel], cols, sel, mode)
        if camera is not None:
            vsel = np.flatnonzero(valid & (ks % self.video_stride == 0))
            if len(vsel):
                colours = self._sma_colours(cols, vsel, mode)
                blobs = []
                for j, i in enumerate(vsel):
                    k = int(ks[i])
                    if k not in self._jpeg_cache:
                        rgba = {tid: c[j] / 255.0 for tid, (c, _) in colours.items()}
                        self._jpeg_cache[k] = camera.jpeg(qpos[i], rgba)
                    blobs.append(self._jpeg_cache[k])
                rec.send_columns(f"camera/{camera.name}", indexes=[rr.TimeColumn(TIMELINE, duration=t[vsel])],
                                 columns=rr.EncodedImage.columns(blob=blobs, media_type=["image/jpeg"] * len(blobs)))

    def _qpos(self, cols: dict, mode: Mode) -> np.ndarray:
        n = len(cols["time_s"])
        q = np.tile(self.model.qpos0, (n, 1))
        if mode.kinematic:
            for col, adr in self._qpos_adr.items():
                q[:, adr] = cols[col]
        else:  # only the angle is known: rotate the fixed pulley, leave the rest at rest
            q[:, self._qpos_adr["qpos_hinge_rad"]] = np.radians(cols.get("theta_deg", np.full(n, math.nan)))
        return q

    def _log_frames(self, rec, t, qpos, cols, sel, mode: Mode) -> None:
        sc = self.scene
        fr = sc.frames(qpos)
        index = [rr.TimeColumn(TIMELINE, duration=t)]
        for b in sc.moving_bodies:
            rec.send_columns(sc.body_paths[b], indexes=index, columns=rr.Transform3D.columns(
                translation=fr["translation"][:, b], quaternion=fr["quaternion"][:, b]))
        colours = self._sma_colours(cols, sel, mode)
        for tid, path in sc.tendon_paths.items():
            per_frame = fr["strips"][tid]
            counts = [len(s) for s in per_frame]
            flat = [s for strips in per_frame for s in strips]
            if not flat:
                continue
            # strips of one length (the usual case: one wrap sequence) take rerun's numpy fast path
            fields: dict = {"strips": np.stack(flat) if len({len(x) for x in flat}) == 1 else flat}
            if tid in colours:
                rgba, labels = colours[tid]
                fields["colors"] = np.repeat(rgba, counts, axis=0)
                fields["labels"] = np.repeat(labels, counts).tolist()
            rec.send_columns(path, indexes=index, columns=rr.LineStrips3D.columns(**fields).partition(counts))

    def _sma_colours(self, cols: dict, sel: np.ndarray, mode: Mode) -> dict:
        """SMA tendon id -> (RGBA uint8 (n, 4), labels) from each bundle's temperature, rows ``sel``."""
        out = {}
        if not mode.wire_state:
            return out
        for tid, side in self._sma.items():
            col = f"temp_{side}_c"
            temp = cols[col][sel] if col in cols else np.full(len(sel), math.nan)
            rgba = temperature_colours(temp, *self._sma_limits(side))
            out[tid] = (rgba, [f"{side} {v:.0f} °C" for v in temp])
        return out

    def _info_text(self, run, mode: Mode, n: int | None) -> str:
        meta = (getattr(run, "meta", None) or {}) if run is not None else {}
        period = float(meta.get("period_s", self.params.control.period_s))
        kind = "hardware / emulated run" if mode.hardware else ("simulated run" if mode.kinematic else "run")
        lines = [f"# {self.name}", "", f"*{kind}*", ""]
        lines.append(f"{n} control ticks at {period * 1e3:g} ms." if n is not None else "running ...")
        notes = run_notes(meta)
        if notes:  # the warm-up (negative time on the timeline) and the thermal guard (the guard_* series)
            lines += ["", *(f"- {line}" for line in notes)]
        lines.append(f"Every scalar row is logged on the `{TIMELINE}` timeline; the 3D scene every "
                     f"{self.frame_stride}. tick ({period * self.frame_stride * 1e3:g} ms).")
        if self.camera is not None:
            lines.append(f"Camera frames: every {self.video_stride}. tick, {self.camera.width}x{self.camera.height} "
                         "JPEG from MuJoCo's offscreen renderer.")
        lines.append("")
        lines.append(self._scene_note(mode))
        if mode.wire_state:
            lines.append("SMA bundles are coloured by temperature: grey-blue cold, yellow at A_s, red at A_f "
                         "and above." + (" " + EMULATED_TEMPERATURE_NOTE if mode.hardware else ""))
        else:
            lines.append(NO_TEMPERATURE_NOTE)
        if meta.get("interrupted"):
            lines += ["", f"**The run stopped early.** {meta.get('error') or 'interrupted'}"]
        metrics = getattr(run, "metrics", None) or {}
        if metrics:
            lines += ["", "| metric | value |", "|---|---|"]
            lines += [f"| {k} | {v:.4g} |" for k, v in metrics.items()]
        return "\n".join(lines)
