"""The rerun layout: which entity path and style each column gets, and the default blueprint.

Read from the column catalogue (:mod:`smajoint_mj.core.columns`): a catalogued column is plotted
under ``plots/<its panel>`` with its label and colour; the serial link's counters go under
``plots/link/errors`` or ``plots/link/traffic``; anything else under ``plots/other``.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import rerun.blueprint as rrb

from smajoint_mj.core.columns import COLUMNS, PURPLE, RED

APP_ID = "smajoint"
TIMELINE = "sim_time"
# Column -> qpos address, by joint name (the simulated plant records these three).
QPOS_COLUMNS = {"qpos_hinge_rad": "pulley_hinge", "qpos_pulley_1_m": "pulley_1_slide",
                "qpos_pulley_2_m": "pulley_2_slide"}


# (entity, column, legend name, colour) of every catalogued column that is plotted.
SERIES: tuple[tuple[str, str, str, tuple[int, int, int]], ...] = tuple(
    (f"plots/{c.panel}", c.name, c.label, c.colour) for c in COLUMNS if c.panel)
NOT_PLOTTED = {c.name for c in COLUMNS if not c.panel}
# Link counters of hardware / emulated runs (hardware/serial_plant.py: LinkStats and frames_corrupt):
# what went wrong, and the traffic totals (plotted apart: they are orders of magnitude larger).
LINK_ERRORS = re.compile(r"lost|corrupt|late|repeated|stale|error|unacked|timeout|trip|reconnect|crc|dropped", re.I)
LINK_TRAFFIC = re.compile(r"^(frames|samples|commands_sent|commands_coalesced)$")
LINK_COLOURS = [RED, (255, 127, 14), PURPLE, (140, 86, 75), (227, 119, 194), (188, 189, 34), (23, 190, 207)]
ANGLE_ONLY_NOTE = (
    "**Only the joint angle is measured in this run.** The 3D scene shows the fixed pulley rotated "
    "by the measured angle θ; the movable pulleys, the force wires and the SMA bundles are drawn at "
    "their rest positions: they are *not measured*."
)
NO_TEMPERATURE_NOTE = "The SMA bundles are grey: their temperature is not measured."
EMULATED_TEMPERATURE_NOTE = ("The SMA colours and the wire plots come from the simulated joint behind the "
                             "emulated board, not from a measurement.")


def series_path(column: str) -> str:
    """The entity path a column is plotted under (every column has one, except time and qpos)."""
    for path, col, _, _ in SERIES:
        if col == column:
            return path
    safe = re.sub(r"[^A-Za-z0-9_.-]", "_", column)
    if LINK_TRAFFIC.search(column):
        return f"plots/link/traffic/{safe}"
    if LINK_ERRORS.search(column):
        return f"plots/link/errors/{safe}"
    return f"plots/other/{safe}"


def series_style(column: str, i: int = 0) -> tuple[str, tuple[int, int, int]]:
    for _, col, name, colour in SERIES:
        if col == column:
            return name, colour
    return column, LINK_COLOURS[i % len(LINK_COLOURS)]


# The 3D view's eye on the paper's joint: front-left of the pulley, looking at its axis.
JOINT_EYE = ((0.10, -0.19, 0.15), (0.0, 0.0, 0.10))


def make_blueprint(wire_state: bool, video: bool, camera: str = "mujoco", link: bool = False,
                   time_panel: rrb.TimePanel | None = None, joints: list[tuple[str, str]] | None = None,
                   eye: tuple = JOINT_EYE, scene_name: str = "joint (MJCF model)") -> rrb.Blueprint:
    """The 3D view beside the plots; the plots in the panels of the paper's Figs. 8-11.

    ``wire_state``: the run has wire temperature etc. (simulated or emulated); ``link``: it has
    the serial link's counters (hardware or emulated). ``joints`` (a mechanism's, (name, unit)
    each): one angle panel per joint (``plots/angle/<joint>``), and the error panel in their units;
    ``eye``: the 3D view's (position, look target).
    """
    scene = rrb.Spatial3DView(
        origin="world", name=scene_name, background=(250, 250, 252), line_grid=False,
        eye_controls=rrb.EyeControls3D(position=eye[0], look_target=eye[1], eye_up=(0.0, 0.0, 1.0)),
    )
    info = rrb.TextDocumentView(origin="info", name="about this run")
    if video:
        render = rrb.Spatial2DView(origin=f"camera/{camera}", name="MuJoCo offscreen render" if camera == "mujoco"
                                   else f"MuJoCo camera '{camera}'")
        left, shares = [scene, rrb.Tabs(render, info)], [3, 2]
    else:
        left, shares = [scene, info], [4, 1]
    if joints:  # a mechanism: a panel per measured joint
        units = sorted({u for _, u in joints})
        plots = [rrb.TimeSeriesView(origin=f"plots/angle/{j}", name=f"{j}: measured and desired ({u})")
                 for j, u in joints]
        plots += [rrb.TimeSeriesView(origin="plots/error", name=f"error ({', '.join(units)})"),
                  rrb.TimeSeriesView(origin="plots/duty", name="duty cycle of each channel")]
    else:
        plots = [
            rrb.TimeSeriesView(origin="plots/angle", name="(a) actual and desired angle (deg)"),
            rrb.TimeSeriesView(origin="plots/error", name="(b) error (deg)"),
            rrb.TimeSeriesView(origin="plots/duty", name="(c) duty cycles"),
        ]
    link_views = [
        rrb.TimeSeriesView(origin="plots/link/errors", name="serial link: lost / corrupt / late frames"),
        rrb.TimeSeriesView(origin="plots/link/traffic", name="serial link: traffic"),
    ]
    if wire_state:
        plots.append(rrb.Horizontal(
            rrb.TimeSeriesView(origin="plots/wire/temperature", name="(d) wire temperature (°C)"),
            rrb.TimeSeriesView(origin="plots/wire/martensite", name="martensite fraction ξ"),
            rrb.TimeSeriesView(origin="plots/wire/stress", name="stress (MPa)"),
        ))
    elif link:
        plots.append(link_views.pop(0))
    tabs = [rrb.TimeSeriesView(origin="plots/pi", name="PI terms")]
    if joints:
        tabs.append(rrb.TimeSeriesView(origin="plots/guard", name="thermal guard"))
    tabs += link_views if link else []
    if wire_state:
        tabs += [rrb.TimeSeriesView(origin="plots/wire/strain", name="strain"),
                 rrb.TimeSeriesView(origin="plots/wire/tension", name="tension (N)")]
    # a run with --shadow: the residual against the fitted twin and its CUSUM (empty otherwise)
    tabs.append(rrb.TimeSeriesView(origin="plots/shadow", name="shadow twin: residual, CUSUM"))
    tabs.append(rrb.TimeSeriesView(origin="plots/other", name="other"))
    plots.append(rrb.Tabs(*tabs))
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(*left, row_shares=shares), rrb.Vertical(*plots), column_shares=[5, 6]),
        time_panel or rrb.TimePanel(timeline=TIMELINE),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )


@dataclass(frozen=True)
class Mode:
    """What a run's columns allow to show."""

    kinematic: bool  # the joint coordinates were recorded: replay the whole scene
    wire_state: bool  # wire temperatures exist (simulated, or the simulated joint behind an emulated board)
    link: bool  # serial link counters exist (hardware or emulated)
    hardware: bool

    @classmethod
    def of(cls, columns, hardware: bool) -> Mode:
        cols = set(columns)
        return cls(kinematic=all(c in cols for c in QPOS_COLUMNS),
                   wire_state=any(c.startswith("temp_") for c in cols),
                   link=hardware or any(series_path(c).startswith("plots/link/") for c in cols),
                   hardware=hardware)


