"""Figures with the panels of the paper's figures (matplotlib, headless)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .experiments import OPEN_LOOP_ON_S, RunResult  # noqa: E402


def _wire_panel(ax, c) -> None:
    for side, colour in (("left", "tab:red"), ("right", "tab:blue")):
        if f"temp_{side}_c" in c:
            ax.plot(c["time_s"], c[f"temp_{side}_c"], color=colour, label=f"T {side}")
    ax.set_ylabel("wire temp (°C)")
    ax2 = ax.twinx()
    for side, colour in (("left", "tab:red"), ("right", "tab:blue")):
        if f"xi_{side}" in c:
            ax2.plot(c["time_s"], c[f"xi_{side}"], color=colour, ls=":", label=f"ξ {side}")
    ax2.set_ylabel("martensite fraction ξ")
    ax2.set_ylim(-0.05, 1.05)
    ax.legend(loc="upper left", fontsize=8)
    ax2.legend(loc="upper right", fontsize=8)


def plot_run(run: RunResult, path: Path) -> None:
    c = run.recording.columns
    t = c["time_s"]
    if run.name == "open-loop":
        fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        ax = axes[0]
        ax.axvspan(0, OPEN_LOOP_ON_S, color="orange", alpha=0.15, label="power on")
        ax.axvspan(OPEN_LOOP_ON_S, t[-1], color="tab:blue", alpha=0.08, label="power off")
        ax.plot(t, c["theta_deg"], color="k", label="simulated angle")
        ax.set_ylabel("θ (deg)")
        ax.set_title("Open loop, left wires at 4.5 V for 2 s (cf. Fig. 8)")
        ax.legend(fontsize=8)
        _wire_panel(axes[1], c)
    elif run.name == "design-sweep":
        fig, ax = plt.subplots(figsize=(8, 5))
        for length in np.unique(c["length_mm"]):
            sel = c["length_mm"] == length
            line, = ax.plot(c["dr_mm"][sel], c["angle_model_deg"][sel], label=f"l = {length:g} mm")
            ax.plot(c["dr_mm"][sel], c["angle_eq12_deg"][sel], ls=":", color=line.get_color())
        ax.set_xlabel("r1 - r2 (mm)")
        ax.set_ylabel("rotation θ1 (deg)")
        ax.set_title("Rotation for a 2 % stroke: MJCF model (solid), Eq. 12 (dotted) (cf. Fig. 3)")
        ax.set_ylim(0, 300)
        ax.legend(fontsize=8, ncol=2)
    else:
        fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
        axes[0].plot(t, c["theta_ref_deg"], "k--", label="desired")
        axes[0].plot(t, c["theta_deg"], color="tab:green", label="actual")
        axes[0].set_ylabel("θ (deg)")
        axes[0].legend(fontsize=8)
        title = "Step response (cf. Fig. 9)" if run.name == "step" else (
            f"Tracking, {run.meta.get('freq_hz', 0):g} Hz (cf. Fig. 10-11)")
        axes[0].set_title(title)
        axes[1].plot(t, c["error_deg"], color="tab:purple")
        axes[1].set_ylabel("error (deg)")
        axes[2].plot(t, c["duty_left"], color="tab:red", label="left")
        axes[2].plot(t, c["duty_right"], color="tab:blue", label="right")
        axes[2].set_ylabel("duty cycle")
        axes[2].legend(fontsize=8)
        _wire_panel(axes[3], c)
        for ax, letter in zip(axes, "abcd"):
            ax.text(-0.08, 1.0, f"({letter})", transform=ax.transAxes, fontsize=10)
    fig.axes[-1].set_xlabel("time (s)") if run.name != "design-sweep" else None
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
