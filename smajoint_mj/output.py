"""Writers at the edge: a run folder with a CSV, summary.json and the paper's figure panels."""
from __future__ import annotations

import csv
import json
import math
import os
from datetime import datetime
from pathlib import Path

import numpy as np

from .columns import ordered
from .experiments import PAPER_VALUES, RunResult



def new_run_dir(name: str, root: str | Path = "runs") -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path(root) / f"{stamp}-{name}"
    path, i = base, 1
    while path.exists():
        i += 1
        path = Path(f"{base}-{i}")
    return path


def write_csv(columns: dict[str, np.ndarray], path: Path) -> None:
    names = ordered(columns)
    n = len(columns[names[0]]) if names else 0
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(names)
        data = np.column_stack([columns[c] for c in names]) if n else np.empty((0, len(names)))
        for row in data:
            w.writerow([f"{v:.9g}" for v in row])
        f.flush()
        os.fsync(f.fileno())


class RowStreamer:
    """Rows to a CSV as they come, flushed every ``flush_every`` rows: a hardware run that dies
    (power cut, SIGKILL) still leaves its data on disk. The complete CSV replaces it at the end."""

    def __init__(self, path: Path, flush_every: int = 50) -> None:
        self.path, self.flush_every = Path(path), flush_every
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "w", newline="")
        self._writer = csv.writer(self._file)
        self._names: list[str] | None = None
        self._count = 0

    def on_tick(self, k: int, row: dict) -> None:
        if self._names is None:
            self._names = ordered(row)
            self._writer.writerow(self._names)
        self._writer.writerow([f"{row.get(c, float('nan')):.9g}" for c in self._names])
        self._count += 1
        if self._count % self.flush_every == 0:
            self._file.flush()

    def close(self, keep: bool = False) -> None:
        self._file.close()
        if not keep:
            self.path.unlink(missing_ok=True)


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def write_summary(run: RunResult, path: Path, extra: dict | None = None) -> None:
    paper = PAPER_VALUES.get(run.paper_key, {})
    summary = {
        "experiment": run.name,
        "meta": run.meta,
        "metrics": {k: _clean(v) for k, v in run.metrics.items()},
        "paper": {k: {"value": v, "source": s} for k, (v, s) in paper.items()},
        **(extra or {}),
    }
    path.write_text(json.dumps(summary, indent=2) + "\n")


def write_run(run: RunResult, out_dir: Path, params=None, figure: bool = True) -> Path:
    """Write ``run`` into ``out_dir`` (created); return the folder."""
    out_dir.mkdir(parents=True, exist_ok=True)
    write_csv(run.recording.columns, out_dir / f"{run.name}.csv")
    extra = {"params": params.to_dict()} if params is not None else None
    write_summary(run, out_dir / "summary.json", extra)
    if run.recording.traceback:
        (out_dir / "error.txt").write_text(run.recording.traceback)
    if figure and len(run.recording):
        from .figures import plot_run

        plot_run(run, out_dir / f"{run.name}.png")
    return out_dir
