"""The column catalogue: every recorded column once, with its unit, label, panel and colour.

A run's recording is a set of named columns, one row per control tick. The loop writes the
control columns, the plants add their telemetry (the simulated joint's wire state, the serial
link's counters), the controllers their terms. This catalogue is the one description of them
that the CSV writer (column order), the rerun layout (entity paths, legends, colours), the
figures (labels, colours) and the tests read. Columns not listed here (a plant's extra counters)
are still recorded and written; they follow the catalogued ones.
"""
from __future__ import annotations

from dataclasses import dataclass

RGB = tuple[int, int, int]
RED, BLUE, GREEN, GREY = (214, 39, 40), (31, 119, 180), (44, 160, 44), (215, 215, 215)
LIGHT_RED, LIGHT_BLUE, PURPLE, BLACK = (240, 140, 140), (140, 180, 230), (148, 103, 189), (0, 0, 0)
LIGHT_GREEN = (150, 210, 150)


@dataclass(frozen=True)
class Column:
    name: str  # the CSV header and the key in a recording
    unit: str  # "" for a pure number
    label: str  # legend / axis label
    panel: str  # where it is plotted: a rerun entity path under plots/ ("" = not plotted)
    colour: RGB = GREY

    @property
    def matplotlib_colour(self) -> tuple[float, float, float]:
        return tuple(c / 255 for c in self.colour)


def _sides(stem: str, unit: str, label: str, panel: str) -> tuple[Column, Column]:
    """The left (red) and right (blue) bundle's column; ``label`` has a ``{side}`` field."""
    return tuple(Column(f"{stem}_{side}{unit and '_' + unit}", unit, label.format(side=side), f"{panel}/{side}",
                        colour) for side, colour in (("left", RED), ("right", BLUE)))


COLUMNS: tuple[Column, ...] = (
    # the control loop (smajoint_mj/experiments/loop.py)
    Column("time_s", "s", "time", ""),
    Column("theta_deg", "deg", "actual θ, measured (deg)", "angle/theta", GREEN),
    Column("theta_ref_deg", "deg", "desired θ (deg)", "angle/theta_ref", GREY),
    Column("error_deg", "deg", "error (deg)", "error/error", PURPLE),
    Column("duty_left", "", "duty left", "duty/left", RED),
    Column("duty_right", "", "duty right", "duty/right", BLUE),
    # the simulated joint (smajoint_mj/sim/joint.py SimJoint.telemetry)
    *_sides("temp", "c", "T {side} (°C)", "wire/temperature"),
    *_sides("xi", "", "ξ {side}", "wire/martensite"),
    *_sides("stress", "mpa", "σ {side} (MPa)", "wire/stress"),
    *_sides("strain", "", "ε {side}", "wire/strain"),
    *_sides("tension", "n", "tension {side} (N)", "wire/tension"),
    Column("fan", "", "fan", "other/fan", BLACK),
    Column("plant_time_s", "s", "plant_time_s", "other/plant_time_s", GREY),
    Column("theta_true_deg", "deg", "true θ, simulated (deg)", "angle/theta_true", LIGHT_GREEN),
    Column("qpos_hinge_rad", "rad", "hinge qpos", ""),
    Column("qpos_pulley_1_m", "m", "movable pulley 1 qpos", ""),
    Column("qpos_pulley_2_m", "m", "movable pulley 2 qpos", ""),
    # the PI controller's terms (controllers/pi.py AntagonisticPI.terms)
    Column("p_left", "", "P left", "pi/p_left", RED),
    Column("i_left", "", "I left", "pi/i_left", LIGHT_RED),
    Column("p_right", "", "P right", "pi/p_right", BLUE),
    Column("i_right", "", "I right", "pi/i_right", LIGHT_BLUE),
    # the thermal guard under every controller (controllers/guard.py ThermalGuard.terms)
    *_sides("guard_cap", "", "guard's duty cap {side}", "guard/cap"),
    *_sides("guard_cut", "", "duty the guard took off {side}", "guard/cut"),
    Column("guard_active", "", "guard capped a duty", "guard/active", BLACK),
    *_sides("t_guard", "c", "guard's T estimate {side} (°C)", "wire/guard_estimate"),
    *_sides("sigma_guard", "mpa", "guard's σ estimate {side} (MPa)", "guard/stress"),
    # the serial plant (hardware/serial_plant.py): duties the board reports it applied
    Column("duty_left_applied", "", "duty left, applied by the board", "duty/left_applied", LIGHT_RED),
    Column("duty_right_applied", "", "duty right, applied by the board", "duty/right_applied", LIGHT_BLUE),
    # the shadow twin (smajoint_mj/sim/shadow.py): its predicted angle, the residual and its CUSUM
    Column("theta_shadow_deg", "deg", "θ predicted by the shadow twin (deg)", "angle/theta_shadow", BLACK),
    Column("residual_deg", "deg", "measured - shadow twin (deg)", "shadow/residual", PURPLE),
    Column("shadow_cusum", "", "shadow CUSUM (residual levels x ticks)", "shadow/cusum", GREY),
    Column("shadow_gain_cusum", "", "shadow gain CUSUM (nats)", "shadow/gain_cusum", BLACK),
)
CATALOGUE: dict[str, Column] = {c.name: c for c in COLUMNS}
if len(CATALOGUE) != len(COLUMNS):  # a name listed twice would silently hide one entry
    raise RuntimeError("smajoint_mj.core.columns: a column is listed twice")

# The CSV's first columns, in this order (the run's main signals, then the wire state).
CSV_FIRST: tuple[str, ...] = tuple(c.name for c in COLUMNS[:14])


@dataclass(frozen=True)
class Family:
    """Columns named after a mechanism's own parts (docs/mechanisms.md): ``pattern`` has one field,
    ``{joint}``, ``{bundle}`` or ``{channel}``; a hinge's positions are in deg, a slide's in mm."""

    pattern: str
    unit: str
    label: str  # with the same field

    def match(self, name: str) -> str | None:
        """The part's name if ``name`` is of this family, else None."""
        head, _, tail = self.pattern.partition("{")
        tail = tail.partition("}")[2]
        if name.startswith(head) and name.endswith(tail) and len(name) > len(head) + len(tail):
            return name[len(head):len(name) - len(tail)]
        return None


# A mechanism's columns (smajoint_mj/experiments/mechanism.py joint_columns; the bundles' state
# from smajoint_mj/sim/mechanism.py MechanismSim.telemetry): the paper joint's columns, named
# after each joint, channel and bundle. The paper joint as a mechanism has bundles and channels
# named left and right, so its wire and duty columns are the catalogue's own.
FAMILIES: tuple[Family, ...] = (
    Family("theta_{joint}_deg", "deg", "{joint}: measured angle (deg)"),
    Family("theta_ref_{joint}_deg", "deg", "{joint}: desired angle (deg)"),
    Family("theta_true_{joint}_deg", "deg", "{joint}: true angle, simulated (deg)"),
    Family("error_{joint}_deg", "deg", "{joint}: error (deg)"),
    Family("position_{joint}_mm", "mm", "{joint}: measured position (mm)"),
    Family("position_ref_{joint}_mm", "mm", "{joint}: desired position (mm)"),
    Family("position_true_{joint}_mm", "mm", "{joint}: true position, simulated (mm)"),
    Family("error_{joint}_mm", "mm", "{joint}: error (mm)"),
    Family("duty_{channel}", "", "duty {channel}"),
    Family("temp_{bundle}_c", "c", "T {bundle} (°C)"),
    Family("xi_{bundle}", "", "ξ {bundle}"),
    Family("stress_{bundle}_mpa", "mpa", "σ {bundle} (MPa)"),
    Family("strain_{bundle}", "", "ε {bundle}"),
    Family("tension_{bundle}_n", "n", "tension {bundle} (N)"),
    # the thermal guard's terms, per channel and bundle (a joint's flexor and extensor: left, right)
    Family("guard_cap_{channel}", "", "guard's duty cap {channel}"),
    Family("guard_cut_{channel}", "", "duty the guard took off {channel}"),
    Family("guard_active_{joint}", "", "guard capped a duty of {joint}"),
    Family("t_guard_{bundle}_c", "c", "guard's T estimate {bundle} (°C)"),
    Family("sigma_guard_{bundle}_mpa", "mpa", "guard's σ estimate {bundle} (MPa)"),
)


def ordered(names) -> list[str]:
    """``names`` in catalogue order for a CSV: the main signals first, then the rest as given."""
    names = list(names)
    first = [c for c in CSV_FIRST if c in names]
    return first + [c for c in names if c not in CSV_FIRST]


def label(name: str) -> str:
    c = CATALOGUE.get(name)
    if c:
        return c.label
    for family in sorted(FAMILIES, key=lambda f: -len(f.pattern)):  # theta_ref_{joint}_deg before theta_{joint}_deg
        part = family.match(name)
        if part is not None:
            return family.label.format(joint=part, bundle=part, channel=part)
    return name
