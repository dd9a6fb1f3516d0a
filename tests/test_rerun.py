"""Visual logging with rerun (smajoint_mj.io.rerun.log, smajoint_mj.io.rerun.scene).

The recordings are read back with rerun's own reader (rerun.chunk.RrdReader) and checked
against the run's CSV and against MuJoCo's own kinematics; ``rerun rrd verify`` checks the file.
No display and no GPU needed.
"""
from __future__ import annotations

import csv
import math
import os
import shutil
import subprocess
import sys
import textwrap
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

rr = pytest.importorskip("rerun")

from smajoint_mj.experiments.loop import Recording  # noqa: E402
from smajoint_mj.experiments.paper import RunResult  # noqa: E402
from smajoint_mj.sim.model import load_model  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
BODIES = ("base", "pcb_2", "pcb_4", "fixed_pulley", "movable_pulley_1", "movable_pulley_2")
TENDONS = ("force_wire_1", "force_wire_2", "force_wire_3", "force_wire_4", "sma_left", "sma_right")


def rerun_cli() -> str:
    exe = Path(sys.executable).parent / "rerun"
    return str(exe) if exe.exists() else (shutil.which("rerun") or "rerun")


def read_rrd(path: Path) -> dict[str, list]:
    """entity path -> record batches, via rerun's own reader."""
    from rerun.chunk import RrdReader

    out: dict[str, list] = defaultdict(list)
    for chunk in RrdReader(path).stream().to_chunks():
        out[str(chunk.entity_path).lstrip("/")].append(chunk.to_record_batch())
    return out


def temporal(batches: list, component: str, timeline: str = "sim_time") -> tuple[np.ndarray, list]:
    """(times in s, values) of a component over all temporal rows of an entity, sorted by time."""
    times, values = [], []
    for rb in batches:
        if timeline not in rb.schema.names or component not in rb.schema.names:
            continue
        times += [t.total_seconds() if t is not None else math.nan for t in rb.column(timeline).to_pylist()]
        values += rb.column(component).to_pylist()
    order = np.argsort(times, kind="stable")
    return np.asarray(times)[order], [values[i] for i in order]


def static_components(batches: list) -> set[str]:
    return {n for rb in batches if "sim_time" not in rb.schema.names for n in rb.schema.names}


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path) as f:
        rows = list(csv.reader(f))
    return {name: np.array([float(r[i]) for r in rows[1:]]) for i, name in enumerate(rows[0])}


@pytest.fixture(scope="module")
def step_run(tmp_path_factory):
    """A 2 s step run with --rrd, through the CLI."""
    from smajoint_mj.cli.main import main

    out = tmp_path_factory.mktemp("rerun_step")
    rrd = out / "run.rrd"
    assert main(["step", "--duration", "2", "--rrd", str(rrd), "--out", str(out), "--no-figure"]) == 0
    return {"rrd": rrd, "csv": read_csv(out / "step.csv"), "entities": read_rrd(rrd)}


# --- the file -------------------------------------------------------------------------------
def test_rrd_verify_accepts_the_file(step_run):
    proc = subprocess.run([rerun_cli(), "rrd", "verify", str(step_run["rrd"])], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr


def test_rrd_verify_rejects_a_broken_file(step_run, tmp_path):
    """The check above can fail: a truncated file is refused."""
    data = step_run["rrd"].read_bytes()
    bad = tmp_path / "broken.rrd"
    bad.write_bytes(data[: len(data) // 2])
    proc = subprocess.run([rerun_cli(), "rrd", "verify", str(bad)], capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0


def test_expected_entity_paths(step_run):
    ents = step_run["entities"]
    model = load_model()
    expected = {f"world/bodies/{b}" for b in BODIES} | {f"world/tendons/{t}" for t in TENDONS}
    expected |= {f"world/bodies/{model.body(model.geom_bodyid[g]).name}/{model.geom(g).name}"
                 for g in range(model.ngeom)}
    expected |= {f"plots/angle/{s}" for s in ("theta", "theta_ref", "theta_true")} | {"plots/error/error"}
    expected |= {f"plots/duty/{s}" for s in ("left", "right")}
    for side in ("left", "right"):
        expected |= {f"plots/wire/{q}/{side}" for q in ("temperature", "martensite", "stress", "strain", "tension")}
    expected |= {f"plots/pi/{t}_{side}" for t in "pi" for side in ("left", "right")}
    expected |= {"info/run"}
    missing = expected - set(ents)
    assert not missing, sorted(missing)
    # every geom of the model is there, as a static primitive of the right kind
    for g in range(model.ngeom):
        path = f"world/bodies/{model.body(model.geom_bodyid[g]).name}/{model.geom(g).name}"
        arch = {"box": "Boxes3D", "plane": "Boxes3D", "cylinder": "Cylinders3D"}[
            {6: "box", 0: "plane", 5: "cylinder"}[int(model.geom_type[g])]]
        assert any(n.startswith(arch + ":") for n in static_components(ents[path])), path


def test_file_has_a_default_blueprint(step_run):
    from rerun.chunk import RrdReader

    assert RrdReader(step_run["rrd"]).blueprints(), "no blueprint in the file"


def test_angle_series_equals_the_csv(step_run):
    ents, c = step_run["entities"], step_run["csv"]
    for entity, column in (("plots/angle/theta", "theta_deg"), ("plots/angle/theta_ref", "theta_ref_deg"),
                           ("plots/error/error", "error_deg"), ("plots/duty/left", "duty_left")):
        t, v = temporal(ents[entity], "Scalars:scalars")
        values = np.array([x[0] for x in v])
        assert len(values) == len(c[column]) == 201, entity  # every scalar row, none decimated
        np.testing.assert_allclose(t, c["time_s"], atol=1e-9)
        np.testing.assert_allclose(values, c[column], rtol=1e-8, atol=1e-12)  # the CSV has 9 digits


def test_one_transform_per_body_per_logged_frame(step_run):
    from smajoint_mj.io.rerun.log import FRAME_STRIDE

    ents, c = step_run["entities"], step_run["csv"]
    frame_times = c["time_s"][::FRAME_STRIDE]
    for body in BODIES:
        t, trans = temporal(ents[f"world/bodies/{body}"], "Transform3D:translation")
        _, quat = temporal(ents[f"world/bodies/{body}"], "Transform3D:quaternion")
        assert len(trans) == len(quat) == len(frame_times), body
        np.testing.assert_allclose(t, frame_times, atol=1e-9)
    # The fixed pulley turns by the recorded hinge angle (rerun quaternions are xyzw, about +y).
    _, quat = temporal(ents["world/bodies/fixed_pulley"], "Transform3D:quaternion")
    q = np.array([x[0] for x in quat])
    angle = 2 * np.arctan2(q[:, 1], q[:, 3])
    np.testing.assert_allclose(angle, c["qpos_hinge_rad"][::FRAME_STRIDE], atol=1e-6)
    assert np.ptp(angle) > math.radians(5)  # the joint did move
    # The movable pulley drops by the recorded slide coordinate.
    _, trans = temporal(ents["world/bodies/movable_pulley_1"], "Transform3D:translation")
    z = np.array([x[0][2] for x in trans])
    np.testing.assert_allclose(z - z[0], c["qpos_pulley_1_m"][::FRAME_STRIDE] - c["qpos_pulley_1_m"][0], atol=1e-7)


def test_sma_colour_follows_temperature(step_run):
    from smajoint_mj.io.rerun.log import FRAME_STRIDE

    ents, c = step_run["entities"], step_run["csv"]
    # No static colour: static data would shadow the colour logged per frame.
    assert "LineStrips3D:colors" not in static_components(ents["world/tendons/sma_left"])
    _, colours = temporal(ents["world/tendons/sma_left"], "LineStrips3D:colors")
    rgba = np.array([[(x[0] >> s) & 0xFF for s in (24, 16, 8)] for x in colours])
    temp = c["temp_left_c"][::FRAME_STRIDE]
    assert len(rgba) == len(temp)
    hot, cold = temp > 90, temp < 30
    assert hot.any() and cold.any()
    assert (rgba[hot, 0] > rgba[hot, 2] + 100).all()  # red
    assert (rgba[cold, 2] > rgba[cold, 0]).all()  # blue-grey


def test_force_wire_strips_follow_the_wrap_path(step_run):
    _, strips = temporal(step_run["entities"]["world/tendons/force_wire_1"], "LineStrips3D:strips")
    first = np.array(strips[0][0])
    assert len(first) > 20  # the arcs around the grooves and the bearing are resampled


# --- the scene, against MuJoCo ----------------------------------------------------------------
@pytest.mark.parametrize("theta", [0.0, 0.6, -1.0, 1.6])
def test_tendon_path_length_matches_mujoco(theta):
    from smajoint_mj.io.rerun.scene import MjcfScene

    model = load_model()
    scene = MjcfScene(model)
    q = model.qpos0.copy()
    q[0], q[1], q[2] = theta, -0.001 * theta, 0.001 * theta
    scene.set_qpos(q)
    for t in scene.spatial_tendons:
        strips = scene.tendon_strips(t)
        length = sum(np.linalg.norm(np.diff(s, axis=0), axis=1).sum() for s in strips)
        # chords of 6 deg on the arcs fall short by < 5e-4; a wrong way round the groove by far more
        assert length == pytest.approx(scene.data.ten_length[t], rel=1e-3), model.tendon(t).name
        adr = model.tendon_adr[t]
        first_site = model.wrap_objid[adr]
        np.testing.assert_allclose(strips[0][0], scene.data.site_xpos[first_site], atol=1e-12)


def test_quaternion_order():
    from smajoint_mj.io.rerun.scene import xyzw

    np.testing.assert_array_equal(xyzw(np.array([1.0, 2.0, 3.0, 4.0])), [2.0, 3.0, 4.0, 1.0])


# --- runs without joint coordinates (hardware, emulated) ------------------------------------------
def hardware_like_run(n: int = 101) -> RunResult:
    t = np.arange(n) * 0.01
    theta = 20.0 * np.sin(2 * np.pi * 0.5 * t)
    cols = {
        "time_s": t, "plant_time_s": t, "theta_deg": theta, "theta_ref_deg": theta + 1.0, "error_deg": np.ones(n),
        "duty_left": np.full(n, 0.3), "duty_right": np.zeros(n), "fan": np.ones(n),
        "p_left": np.ones(n), "i_left": np.zeros(n), "p_right": -np.ones(n), "i_right": np.zeros(n),
        "frames": np.arange(n, dtype=float), "samples_lost": np.floor(t * 3), "frames_corrupt": np.floor(t * 2),
        "late": np.zeros(n), "adc_counts": 512 + theta,
    }
    return RunResult("step", Recording(cols), {"rmse_deg": 1.0}, {"experiment": "step", "period_s": 0.01})


def test_hardware_run_shows_the_angle_only(tmp_path):
    from smajoint_mj.io.rerun.log import FRAME_STRIDE, RerunSink

    run = hardware_like_run()
    rrd = tmp_path / "sub" / "hw.rrd"
    RerunSink(name="hil-step", rrd=rrd, hardware=True).finish(run)
    ents = read_rrd(rrd)
    _, quat = temporal(ents["world/bodies/fixed_pulley"], "Transform3D:quaternion")
    q = np.array([x[0] for x in quat])
    np.testing.assert_allclose(np.degrees(2 * np.arctan2(q[:, 1], q[:, 3])), run.recording["theta_deg"][::FRAME_STRIDE],
                               atol=1e-5)
    _, trans = temporal(ents["world/bodies/movable_pulley_1"], "Transform3D:translation")
    assert len(trans) == len(q) and np.ptp(np.array([x[0] for x in trans]), axis=0).max() == 0.0  # not measured
    for name in ("samples_lost", "frames_corrupt", "late"):
        t, v = temporal(ents[f"plots/link/errors/{name}"], "Scalars:scalars")
        np.testing.assert_array_equal([x[0] for x in v], run.recording[name])
    assert "plots/link/traffic/frames" in ents
    assert not [e for e in ents if e.startswith("plots/wire/")]
    text = ents["info/run"][0].column("TextDocument:text").to_pylist()[0][0]
    assert "not measured" in text and "hardware" in text
    # SMA bundles grey, statically
    assert "LineStrips3D:colors" in static_components(ents["world/tendons/sma_left"])


def test_missing_and_nan_columns_are_handled(tmp_path):
    """A hardware run cut by lost samples (NaN angle) and without PI terms still logs."""
    from smajoint_mj.io.rerun.log import RerunSink

    run = hardware_like_run(50)
    cols = run.recording.columns
    for k in ("p_left", "i_left", "p_right", "i_right"):
        del cols[k]
    cols["theta_deg"][10:14] = np.nan
    RerunSink(name="x", rrd=tmp_path / "x.rrd", hardware=True).finish(run)
    ents = read_rrd(tmp_path / "x.rrd")
    t, _ = temporal(ents["world/bodies/fixed_pulley"], "Transform3D:quaternion")
    assert len(t) == 25 - 2  # frames at ticks 10 and 12 have no angle
    assert not [e for e in ents if e.startswith("plots/pi/")]


# --- live streaming ---------------------------------------------------------------------------------
def test_live_stream_sends_every_row_once_in_batches(tmp_path, monkeypatch):
    """on_tick batches rows into columns; finish() flushes the rest; nothing is sent twice."""
    from smajoint_mj.cli.main import run_simulated
    from smajoint_mj.core.params import JointParams
    from smajoint_mj.io.rerun import log as rerun_log

    live_file = tmp_path / "live.rrd"

    def open_live(self):
        rec = self._new_stream()
        rec.save(live_file)
        return rec

    monkeypatch.setattr(rerun_log.RerunSink, "_open_live", open_live)
    sink = rerun_log.RerunSink(JointParams(), name="live", spawn=True, live_batch=7)
    run = run_simulated("step", JointParams(), duration=0.5, sink=sink)
    sink.live.flush()
    sink.live.disconnect()
    ents = read_rrd(live_file)
    t, v = temporal(ents["plots/angle/theta"], "Scalars:scalars")
    np.testing.assert_allclose(t, run.recording["time_s"], atol=1e-9)
    np.testing.assert_array_equal([x[0] for x in v], run.recording["theta_deg"])
    t, _ = temporal(ents["world/bodies/fixed_pulley"], "Transform3D:quaternion")
    assert len(t) == len(run.recording["time_s"][::rerun_log.FRAME_STRIDE])
    assert "world/bodies/base/base_plate" in ents and "info/run" in ents


# --- no rerun without the flags ------------------------------------------------------------------------
CHECK_IMPORT = textwrap.dedent("""
    import sys
    from smajoint_mj.cli.main import main
    args = ["step", "--duration", "0.2", "--no-figure", "--out", sys.argv[1]] + sys.argv[2:]
    assert main(args) == 0
    print("rerun" in sys.modules, "smajoint_mj.io.rerun.log" in sys.modules)
""")


@pytest.mark.parametrize("flags, loaded", [([], "False False"), (["--rrd", "RRD"], "True True")])
def test_rerun_is_imported_only_with_a_flag(tmp_path, flags, loaded):
    """Without --rrd/--spawn/--connect, rerun is never imported (the with-flag case shows the check works)."""
    flags = [str(tmp_path / "r.rrd") if f == "RRD" else f for f in flags]
    proc = subprocess.run([sys.executable, "-c", CHECK_IMPORT, str(tmp_path / "out"), *flags], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == loaded


# --- --video ------------------------------------------------------------------------------------------
def _headless_gl_available() -> bool:
    proc = subprocess.run(
        [sys.executable, "-c", "import os; os.environ.setdefault('MUJOCO_GL','egl'); import mujoco; "
         "from smajoint_mj.io.render import make_renderer as _make_renderer; m = mujoco.MjModel.from_xml_string('<mujoco/>'); "
         "_make_renderer(m, 32, 24).close()"],
        cwd=ROOT, capture_output=True, timeout=120)
    return proc.returncode == 0


@pytest.mark.slow
def test_video_frames_are_rendered_headless(tmp_path):
    if not _headless_gl_available():
        pytest.skip("no headless OpenGL (install libegl1 or libosmesa6)")
    import io

    from PIL import Image

    from smajoint_mj.cli.main import main
    from smajoint_mj.io.rerun.log import VIDEO_SIZE, VIDEO_STRIDE

    rrd = tmp_path / "v.rrd"
    assert main(["step", "--duration", "1", "--rrd", str(rrd), "--video", "--out", str(tmp_path), "--no-figure"]) == 0
    ents = read_rrd(rrd)
    t, blobs = temporal(ents["camera/mujoco"], "EncodedImage:blob")
    assert len(blobs) == len(range(0, 101, VIDEO_STRIDE))
    first = Image.open(io.BytesIO(bytes(blobs[0][0])))
    assert first.size == VIDEO_SIZE and first.format == "JPEG"
    assert np.asarray(first.convert("L")).std() > 10  # a picture, not a blank frame
    last = np.asarray(Image.open(io.BytesIO(bytes(blobs[-1][0]))).convert("L"), dtype=float)
    assert np.abs(last - np.asarray(first.convert("L"), dtype=float)).max() > 30  # the joint moved


GENERIC_MJCF = """
<mujoco>
  <asset><mesh name="tet" vertex="0 0 0  0.05 0 0  0 0.05 0  0 0 0.05"/></asset>
  <worldbody>
    <body name="ball" pos="0 0 0.5">
      <joint name="j" type="hinge" axis="0 1 0"/>
      <geom name="sphere" type="sphere" size="0.1"/>
      <geom name="capsule" type="capsule" size="0.02 0.05" pos="0.3 0 0" euler="0 90 0"/>
      <geom name="ellipsoid" type="ellipsoid" size="0.03 0.02 0.01" pos="0 0.3 0"/>
      <geom name="mesh" type="mesh" mesh="tet" pos="0 -0.3 0"/>
      <site name="a" pos="-0.25 0 0.05"/>
      <site name="b" pos="0.25 0 0.05"/>
    </body>
    <site name="under" pos="0 0 0.2"/>
    <body name="drum" pos="0 1 0.5">
      <geom name="cyl" type="cylinder" size="0.05 0.02" euler="90 0 0"/>
      <site name="c" pos="-0.2 0 0.01"/>
      <site name="d" pos="0.2 0 0.01"/>
      <site name="e" pos="0 0 -0.3"/>
    </body>
  </worldbody>
  <tendon>
    <spatial name="under_sphere"><site site="a"/><geom geom="sphere" sidesite="under"/><site site="b"/></spatial>
    <spatial name="over_drum_pulley">
      <site site="c"/><geom geom="cyl"/><site site="d"/>
      <pulley divisor="2"/><site site="d"/><site site="e"/>
    </spatial>
  </tendon>
</mujoco>
"""


@pytest.mark.parametrize("angle", [0.0, 0.4, -0.7])
def test_generic_model_wraps_spheres_and_pulleys(angle):
    """Sphere wraps with a side site, cylinder wraps without one, pulleys: drawn length = MuJoCo's."""
    import mujoco

    from smajoint_mj.io.rerun.scene import MjcfScene

    model = mujoco.MjModel.from_xml_string(GENERIC_MJCF)
    scene = MjcfScene(model)
    q = model.qpos0.copy()
    q[0] = angle
    scene.set_qpos(q)
    t_sphere, t_pulley = 0, 1
    s = scene.tendon_strips(t_sphere)
    assert len(s) == 1 and len(s[0]) > 10
    length = np.linalg.norm(np.diff(s[0], axis=0), axis=1).sum()
    assert length == pytest.approx(scene.data.ten_length[t_sphere], rel=2e-3)
    assert s[0][:, 2].min() < scene.data.xpos[1][2] - 0.09  # under the ball, where the side site is
    strips = scene.tendon_strips(t_pulley)
    assert len(strips) == 2  # a pulley splits the path into two branches
    branch = [np.linalg.norm(np.diff(x, axis=0), axis=1).sum() for x in strips]
    assert branch[0] + branch[1] / 2 == pytest.approx(scene.data.ten_length[t_pulley], rel=2e-3)
    # and the same through the batched path used for a whole run
    fr = scene.frames(np.array([q, q]))
    np.testing.assert_allclose(fr["strips"][t_sphere][1][0], s[0], atol=1e-12)


def test_generic_model_geoms_become_primitives():
    import mujoco

    from smajoint_mj.io.rerun.scene import MjcfScene

    model = mujoco.MjModel.from_xml_string(GENERIC_MJCF)
    scene = MjcfScene(model)
    kinds = {model.geom(g).name: type(scene.geom_archetype(g)).__name__ for g in range(model.ngeom)}
    assert kinds == {"sphere": "Ellipsoids3D", "capsule": "Capsules3D", "ellipsoid": "Ellipsoids3D",
                     "mesh": "Mesh3D", "cyl": "Cylinders3D"}


def _server_running(server: subprocess.Popen, look_again_s: float) -> None:
    """Wait for the server to end, at most ``look_again_s`` (then the caller looks again at what it
    has done); the server must still be running."""
    try:
        server.wait(timeout=look_again_s)
    except subprocess.TimeoutExpired:
        return
    raise AssertionError(f"the rerun server exited (code {server.returncode})")


@pytest.mark.slow
def test_connect_streams_the_run_to_a_rerun_server(tmp_path):
    """--connect, for real: a headless rerun server (``rerun --save``) receives every row live."""
    import signal
    import socket

    from smajoint_mj.cli.main import main

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    saved = tmp_path / "received.rrd"
    server = subprocess.Popen([rerun_cli(), "--port", str(port), "--save", str(saved)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # wait for the gRPC port
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            _server_running(server, 0.2)
        out = tmp_path / "out"
        assert main(["step", "--duration", "1", "--no-figure", "--out", str(out),
                     "--connect", f"rerun+http://127.0.0.1:{port}/proxy"]) == 0
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:  # until the server has written everything
            if saved.exists() and saved.stat().st_size > 0:
                try:
                    rows = temporal(read_rrd(saved)["plots/angle/theta"], "Scalars:scalars")[1]
                    if len(rows) == 101:
                        break
                except (KeyError, OSError, ValueError, RuntimeError):  # a frame the server is still writing
                    pass
            _server_running(server, 0.5)
    finally:
        os.killpg(server.pid, signal.SIGTERM)  # the server's own session: the wrapper and the viewer binary
        server.wait(timeout=30)
    ents = read_rrd(saved)
    csv_cols = read_csv(out / "step.csv")
    t, v = temporal(ents["plots/angle/theta"], "Scalars:scalars")
    np.testing.assert_allclose(t, csv_cols["time_s"], atol=1e-9)
    np.testing.assert_allclose([x[0] for x in v], csv_cols["theta_deg"], rtol=1e-8)
    assert "world/bodies/fixed_pulley" in ents and "world/tendons/sma_left" in ents
