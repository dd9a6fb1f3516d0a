"""A mechanism's run in rerun (docs/mechanisms.md): ``--rrd`` on the finger, read back with rerun's
own reader: the scene from its MJCF (every body, every tendon), a series per joint, channel and
bundle with every row, and the figure's panel per joint."""
from __future__ import annotations

import csv
import math
import subprocess
import sys
from collections import defaultdict

import numpy as np
import pytest

from smajoint_mj.core.columns import FAMILIES
from smajoint_mj.experiments.mechanism import run_mechanism
from smajoint_mj.sim.mechanism import load_mechanism, load_model

pytest.importorskip("rerun")


def read_rrd(path) -> dict[str, list]:
    """entity path -> record batches (rerun.chunk.RrdReader, rerun-sdk 0.41)."""
    from rerun.chunk import RrdReader

    out: dict[str, list] = defaultdict(list)
    for chunk in RrdReader(path).stream().to_chunks():
        out[str(chunk.entity_path).lstrip("/")].append(chunk.to_record_batch())
    return out


def temporal(batches: list, component: str) -> tuple[np.ndarray, list]:
    """(times in s, values) of a component over an entity's rows on the run's timeline, by time."""
    times, values = [], []
    for rb in batches:
        if "sim_time" not in rb.schema.names or component not in rb.schema.names:
            continue
        times += [t.total_seconds() for t in rb.column("sim_time").to_pylist()]
        values += rb.column(component).to_pylist()
    order = np.argsort(times, kind="stable")
    return np.asarray(times)[order], [values[i] for i in order]


@pytest.fixture(scope="module")
def finger_rrd(tmp_path_factory):
    out = tmp_path_factory.mktemp("finger")
    proc = subprocess.run([sys.executable, "-m", "smajoint_mj", "step", "--mechanism", "finger", "--duration", "1",
                           "--no-figure", "--out", str(out), "--rrd", str(out / "run.rrd")],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    with open(out / "step.csv") as f:
        rows = list(csv.reader(f))
    cols = {name: np.array([float(r[i]) for r in rows[1:]]) for i, name in enumerate(rows[0])}
    return read_rrd(out / "run.rrd"), cols


def test_the_fingers_scene_is_its_mjcf_replayed_from_its_joints(finger_rrd):
    ents, cols = finger_rrd
    model = load_model(load_mechanism("finger"))
    n = len(cols["time_s"])
    assert n == 101
    frames = math.ceil(n / 2)  # a 3D frame every 2nd tick
    for body in ("proximal", "middle", "distal"):  # every moving body of the MJCF, posed every frame
        t, _ = temporal(ents[f"world/bodies/{body}"], "Transform3D:translation")
        assert len(t) == frames, body
    for g in range(model.ngeom):  # every geom, static, under its body
        path = f"world/bodies/{model.body(model.geom_bodyid[g]).name}/{model.geom(g).name}"
        assert path in ents, path
    for bundle, tendon in (("mcp", "flexor_mcp"), ("pip", "flexor_pip"), ("dip", "flexor_dip")):
        t, strips = temporal(ents[f"world/tendons/{tendon}"], "LineStrips3D:strips")
        assert len(t) == frames, tendon
        _, labels = temporal(ents[f"world/tendons/{tendon}"], "LineStrips3D:labels")
        assert all(str(lab[0]).startswith(f"{bundle} ") and str(lab[0]).endswith("°C") for lab in labels)
    # the distal phalanx where the recorded joint angles put it: forward kinematics of the CSV's row
    import mujoco

    data = mujoco.MjData(model)
    k = 2 * (frames - 1)
    data.qpos[:3] = np.radians([cols[f"theta_true_{j}_deg"][k] for j in ("mcp", "pip", "dip")])
    mujoco.mj_kinematics(model, data)
    _, pos = temporal(ents["world/bodies/distal"], "Transform3D:translation")
    np.testing.assert_allclose(np.asarray(pos[-1]).ravel(), data.xpos[model.body("distal").id], atol=1e-6)


def test_every_joints_channels_and_bundles_series_has_every_row(finger_rrd):
    ents, cols = finger_rrd
    n = len(cols["time_s"])
    series = {}
    for j in ("mcp", "pip", "dip"):
        series[f"plots/angle/{j}/measured"] = f"theta_{j}_deg"
        series[f"plots/angle/{j}/desired"] = f"theta_ref_{j}_deg"
        series[f"plots/angle/{j}/true"] = f"theta_true_{j}_deg"
        series[f"plots/error/{j}"] = f"error_{j}_deg"
        series[f"plots/duty/{j}"] = f"duty_{j}"  # the finger's channels and bundles are named after its joints
        series[f"plots/wire/temperature/{j}"] = f"temp_{j}_c"
        series[f"plots/wire/stress/{j}"] = f"stress_{j}_mpa"
        series[f"plots/wire/martensite/{j}"] = f"xi_{j}"
        series[f"plots/guard/cap/{j}"] = f"guard_cap_{j}"
    for entity, column in series.items():
        t, values = temporal(ents[entity], "Scalars:scalars")
        assert len(t) == n, entity
        np.testing.assert_allclose(np.ravel(values), cols[column], rtol=1e-6, atol=1e-9, err_msg=entity)
        np.testing.assert_allclose(t, cols["time_s"], atol=1e-9)
    assert not any(e.startswith("plots/other/theta") or e.startswith("plots/other/temp") for e in ents)


def test_every_column_of_a_mechanism_is_a_family_of_the_catalogue():
    """The names the rerun layout and the figure read are the catalogue's (core/columns.py)."""
    run = run_mechanism("sine", load_mechanism("bias_spring"), duration=1.0, freq=0.5)
    for name in ("position_stroke_mm", "position_ref_stroke_mm", "error_stroke_mm", "duty_pull", "temp_wire_c",
                 "stress_wire_mpa"):
        assert name in run.recording.columns and any(f.match(name) for f in FAMILIES), name


def test_a_one_joint_mechanisms_figure_has_its_panel_in_its_unit():
    from smajoint_mj.io.figures import _plot_mechanism

    run = run_mechanism("step", load_mechanism("bias_spring"), duration=2.0)
    labels = [ax.get_ylabel() for ax in _plot_mechanism(run).axes]
    assert labels[0] == "stroke (mm)" and labels.count("stroke (mm)") == 1 and "duty cycle" in labels
