"""What an identification leaves: fitted.toml, identify.json, identify.png and a table on the terminal."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from smajoint_mj.core.params import JointParams


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, float):
        return repr(v)  # shortest text that reads back as the same float
    return str(v)


def params_toml(params: JointParams, header: list[str]) -> str:
    """A parameter file holding every value of ``params`` that differs from Table 2's defaults."""
    default = JointParams().to_dict()
    lines = [f"# {h}" for h in header]
    for section, values in params.to_dict().items():
        changed = {k: v for k, v in values.items() if v != default[section][k]}
        if changed:
            lines += ["", f"[{section}]"] + [f"{k} = {toml_value(v)}" for k, v in changed.items()]
    return "\n".join(lines) + "\n"


def write_json(data: dict, path: Path) -> None:
    from smajoint_mj.io.output import json_safe

    path.write_text(json.dumps(json_safe(data), indent=2) + "\n")


def print_table(stats: dict, file=None) -> None:
    header = f"{'parameter':38s} {'start':>10s} {'fitted':>10s} {'std err':>9s} {'95 % interval':>23s}  determined"
    print(header, file=file)
    print("-" * len(header), file=file)
    for q in stats["parameters"]:
        lo, hi = q["ci95"]
        ci = f"[{lo:.4g}, {hi:.4g}]" if math.isfinite(lo) and math.isfinite(hi) and abs(hi - lo) < 1e12 else "unbounded"
        print(f"{q['key']:38s} {q['start']:10.4g} {q['fitted']:10.4g} {q['std_error']:9.3g} {ci:>23s}  "
              f"{'yes' if q['determined'] else 'NO'}", file=file)
    for key, why in stats["undetermined"].items():
        print(f"  not determined: {key}: {why}", file=file)


def plot(panels: list[dict], path: Path, title: str) -> None:
    """One pair of axes per log: measured / twin before / twin after, and the residuals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2 * len(panels), 1, figsize=(9, 3.6 * len(panels) + 0.6), sharex=False,
                             squeeze=False, gridspec_kw={"height_ratios": [2, 1] * len(panels)})
    for i, p in enumerate(panels):
        a, b = axes[2 * i, 0], axes[2 * i + 1, 0]
        t = p["time_s"]
        a.plot(t, p["measured"], color="k", lw=1.2, label="measured")
        a.plot(t, p["before"], color="tab:orange", lw=1, label=f"twin before ({p['rms_before']:.2f} deg RMS)")
        a.plot(t, p["after"], color="tab:green", lw=1, ls="--", label=f"twin fitted ({p['rms_after']:.2f} deg RMS)")
        a.set_ylabel("θ (deg)")
        a.set_title(f"{p['role']}: {p['name']}", fontsize=9)
        a.legend(fontsize=7, loc="upper right")
        b.plot(t, np.asarray(p["before"]) - p["measured"], color="tab:orange", lw=0.8, label="before")
        b.plot(t, np.asarray(p["after"]) - p["measured"], color="tab:green", lw=0.8, label="fitted")
        b.axhline(0, color="k", lw=0.5)
        b.set_ylabel("twin - meas. (deg)")
        b.set_xlabel("time (s)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
