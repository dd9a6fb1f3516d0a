"""Figures with the panels of the paper's figures (matplotlib, headless).

A run's figure is drawn on a bare :class:`matplotlib.figure.Figure` with the Agg canvas, without
pyplot (its import and figure manager cost a run ~0.15 s of CPU), and with fixed margins in
inches instead of ``tight_layout`` (which draws the whole figure once more, ~0.3 s).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from smajoint_mj.core.columns import CATALOGUE
from smajoint_mj.experiments.paper import EXPERIMENTS, RunResult
from smajoint_mj.experiments.spec import RunOptions

# the margins around the panels, inches: room for the tick labels and the axis labels (the wire
# panel's twin axis on the right), the title above, the time axis below
MARGINS_IN = {"left": 0.85, "right": 0.8, "top": 0.4, "bottom": 0.55, "between": 0.3}


def _figure(width_in: float, height_in: float) -> Figure:
    fig = Figure(figsize=(width_in, height_in))
    FigureCanvasAgg(fig)
    return fig


def _fixed_margins(fig: Figure, rows: int) -> None:
    w, h = fig.get_size_inches()
    m = MARGINS_IN
    panel_h = (h - m["top"] - m["bottom"] - m["between"] * (rows - 1)) / rows
    fig.subplots_adjust(left=m["left"] / w, right=1 - m["right"] / w, top=1 - m["top"] / h,
                        bottom=m["bottom"] / h, hspace=m["between"] / panel_h)


def _colour(name: str):
    """A column's colour from the catalogue (the same as in the rerun viewer)."""
    return CATALOGUE[name].matplotlib_colour


def _colour_or(name: str, i: int):
    """The catalogue's colour of a column, else matplotlib's i-th (a mechanism's own bundle names)."""
    return _colour(name) if name in CATALOGUE else f"C{i % 10}"


def _wire_panel(ax, c, bundles=("left", "right")) -> None:
    """Every bundle's temperature and martensite fraction (the paper joint's: left and right)."""
    for i, side in enumerate(bundles):
        if f"temp_{side}_c" in c:
            ax.plot(c["time_s"], c[f"temp_{side}_c"], color=_colour_or(f"temp_{side}_c", i), label=f"T {side}")
    ax.set_ylabel("wire temp (°C)")
    ax2 = ax.twinx()
    for i, side in enumerate(bundles):
        if f"xi_{side}" in c:
            ax2.plot(c["time_s"], c[f"xi_{side}"], color=_colour_or(f"xi_{side}", i), ls=":", label=f"ξ {side}")
    ax2.set_ylabel("martensite fraction ξ")
    ax2.set_ylim(-0.05, 1.05)
    ax.legend(loc="upper left", fontsize=8)
    ax2.legend(loc="upper right", fontsize=8)


def _angle_pulse_panel(ax, c, run: RunResult) -> None:
    """Fig. 8's panel: the angle with the heating pulse shaded (the pulse's length from its duties)."""
    t = c["time_s"]
    on = t[np.asarray(c.get("duty_left", np.zeros_like(t))) + np.asarray(c.get("duty_right", np.zeros_like(t))) > 0]
    t_off = float(on[-1]) + float(run.meta.get("period_s", 0.0)) if on.size else 0.0
    if t_off > 0:
        ax.axvspan(0, t_off, color="orange", alpha=0.15, label="power on")
        ax.axvspan(t_off, t[-1], color="tab:blue", alpha=0.08, label="power off")
    ax.plot(t, c["theta_deg"], color="k", label="simulated angle")
    ax.set_ylabel("θ (deg)")
    ax.legend(fontsize=8)


def _angle_panel(ax, c, run) -> None:
    ax.plot(c["time_s"], c["theta_ref_deg"], "k--", label="desired")
    ax.plot(c["time_s"], c["theta_deg"], color=_colour("theta_deg"), label="actual")
    ax.set_ylabel("θ (deg)")
    ax.legend(fontsize=8)


def _angle_only_panel(ax, c, run) -> None:
    """An open-loop run's angle (no reference to draw)."""
    ax.plot(c["time_s"], c["theta_deg"], color="tab:green", label="measured angle")
    ax.set_ylabel("θ (deg)")
    ax.legend(fontsize=8)


def _error_panel(ax, c, run) -> None:
    ax.plot(c["time_s"], c["error_deg"], color=_colour("error_deg"))
    ax.set_ylabel("error (deg)")


def _duty_panel(ax, c, run) -> None:
    ax.plot(c["time_s"], c["duty_left"], color=_colour("duty_left"), label="left")
    ax.plot(c["time_s"], c["duty_right"], color=_colour("duty_right"), label="right")
    ax.set_ylabel("duty cycle")
    ax.legend(fontsize=8)


# The panels an experiment's registry entry may name, top to bottom.
PANELS = {
    "angle_pulse": _angle_pulse_panel,
    "angle": _angle_panel,
    "angle_only": _angle_only_panel,
    "error": _error_panel,
    "duty": _duty_panel,
    "wire": lambda ax, c, run: _wire_panel(ax, c),
}


def _plot_design_sweep(run: RunResult):
    c = run.recording.columns
    fig = _figure(8, 5)
    ax = fig.subplots()
    for length in np.unique(c["length_mm"]):
        sel = c["length_mm"] == length
        line, = ax.plot(c["dr_mm"][sel], c["angle_model_deg"][sel], label=f"l = {length:g} mm")
        ax.plot(c["dr_mm"][sel], c["angle_eq12_deg"][sel], ls=":", color=line.get_color())
    ax.set_xlabel("r1 - r2 (mm)")
    ax.set_ylabel("rotation θ1 (deg)")
    ax.set_title("Rotation for a 2 % stroke: MJCF model (solid), Eq. 12 (dotted) (cf. Fig. 3)")
    ax.set_ylim(0, 300)
    ax.legend(fontsize=8, ncol=2)
    _fixed_margins(fig, 1)
    return fig


def warm_up() -> None:
    """Draw a small figure with text into memory: matplotlib's first draw in a process loads the
    font and fills its caches (~0.1 s), which a figure process pays before its run arrives."""
    import io

    fig = _figure(2, 1.5)
    ax = fig.subplots()
    ax.plot([0.0, 1.0], [0.0, 1.0], label="warm")
    ax.set_title("warm (°C ξ)")
    ax.legend(fontsize=8)
    fig.savefig(io.BytesIO(), dpi=110, format="png")


def _plot_mechanism(run: RunResult):
    """A run on a mechanism (docs/mechanisms.md): one panel per measured joint (its position, the
    reference of a closed-loop run), the duty of every channel, the state of every bundle."""
    c = run.recording.columns
    joints, units = run.meta["joints"], run.meta["units"]
    rows = len(joints) + 2
    fig = _figure(8, 1.9 * rows + 0.6)
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    for ax, joint, unit in zip(axes, joints, units):
        pos = "position" if unit == "mm" else "theta"
        if run.meta.get("closed_loop") and f"{pos}_ref_{joint}_{unit}" in c:
            ax.plot(c["time_s"], c[f"{pos}_ref_{joint}_{unit}"], "k--", label="desired")
        ax.plot(c["time_s"], c[f"{pos}_{joint}_{unit}"], color=_colour("theta_deg"), label="measured")
        ax.set_ylabel(f"{joint} ({unit})")
        ax.legend(fontsize=8, loc="upper right")
    for i, channel in enumerate(run.meta["channels"]):
        axes[-2].plot(c["time_s"], c[f"duty_{channel}"], color=_colour_or(f"duty_{channel}", i), label=channel)
    axes[-2].set_ylabel("duty cycle")
    axes[-2].legend(fontsize=8, loc="upper right")
    _wire_panel(axes[-1], c, run.meta["bundles"])
    exp = EXPERIMENTS[run.name]
    what = exp.title(exp.resolve(RunOptions(freq_hz=run.meta.get("freq_hz"), seed=run.meta.get("seed"))))
    axes[0].set_title(f"{run.meta['mechanism']}: {what.split(' (cf.')[0]}")
    axes[-1].set_xlabel("time (s)")
    _fixed_margins(fig, rows)
    return fig


def plot_run(run: RunResult, path: Path) -> None:
    """The figure of ``run``: its experiment's panels (registry entry), Fig. 3 for the design sweep,
    or a mechanism's panels (one per joint)."""
    if run.name == "design-sweep":
        fig = _plot_design_sweep(run)
    elif run.meta.get("mechanism"):
        fig = _plot_mechanism(run)
    else:
        exp = EXPERIMENTS[run.name]
        c = run.recording.columns
        panels = exp.panels
        fig = _figure(8, 2.25 * len(panels) + 0.5 * (len(panels) < 3) * 1.5)
        axes = fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
        for ax, panel in zip(axes, panels):
            PANELS[panel](ax, c, run)
        t = c.get("time_s")
        if t is not None and len(t) and t[0] < 0:  # the warm-up: before the reference starts (t < 0)
            for ax in axes:
                ax.axvspan(t[0], 0.0, color="0.9", zorder=0, label="warm-up" if ax is axes[0] else None)
            axes[0].legend(fontsize=8)
        if np.any(np.asarray(c.get("guard_active", ())) > 0):  # when the thermal guard capped a duty
            active = np.asarray(c["guard_active"]) > 0
            for ax in axes:
                ax.fill_between(c["time_s"], 0, 1, where=active, transform=ax.get_xaxis_transform(),
                                color="tab:red", alpha=0.12, lw=0, label="guard capped" if ax is axes[0] else None)
            axes[0].legend(fontsize=8)
        axes[0].set_title(exp.title(exp.resolve(RunOptions(freq_hz=run.meta.get("freq_hz"),
                                                           seed=run.meta.get("seed")))))
        if len(panels) > 2:
            for ax, letter in zip(axes, "abcdefgh"):
                ax.text(-0.08, 1.0, f"({letter})", transform=ax.transAxes, fontsize=10)
        axes[-1].set_xlabel("time (s)")
        _fixed_margins(fig, len(panels))
    fig.savefig(path, dpi=110, format="png")
