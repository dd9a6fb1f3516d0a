"""Writers at the edge: a run folder with a CSV, summary.json and the paper's figure panels.

Every file is written under a temporary name in its folder and renamed when complete
(:func:`atomic_path`), inside a block that signals do not cut (:func:`smajoint_mj.core.signals.deferred`):
a file under its final name is always whole. ``summary.json`` is written last and says whether,
and by what, the run was interrupted, and what was cut.
"""
from __future__ import annotations

import csv
import json
import math
import os
from datetime import datetime
from pathlib import Path

import numpy as np

from smajoint_mj.core import signals
from smajoint_mj.core.columns import ordered
from smajoint_mj.core.files import atomic_path, write_text_atomic
from smajoint_mj.experiments.paper import PAPER_VALUES, RunResult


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
    with signals.deferred(), atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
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


def json_safe(v):
    """``v`` (numbers, dicts, lists) as JSON can hold it: NaN (undefined) as null, +-inf (e.g. a
    step that never settled, :mod:`smajoint_mj.core.metrics`) as the strings "inf" / "-inf"."""
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, dict):
        return {k: json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_safe(x) for x in v]
    return v


def interruption(run: RunResult, late_signal: str | None = None) -> dict:
    """What the summary says about how the run ended: ``interrupted``, and if so by what and what was cut."""
    rec = run.recording
    n, planned = len(rec), rec.planned_ticks
    if rec.error:
        cut = f"stopped by an error after {n} of {planned} ticks: {rec.error}" if planned else rec.error
        return {"interrupted": True, "stopped_by": "error", "cut": cut}
    if rec.interrupted:
        t = f" at t = {rec['time_s'][-1]:.2f} s" if n else " before the first tick"
        cut = f"{n} of {planned} ticks recorded{t}" if planned else f"{n} rows recorded"
        return {"interrupted": True, "stopped_by": rec.stopped_by or "SIGINT", "cut": cut}
    if late_signal:
        return {"interrupted": True, "stopped_by": late_signal,
                "cut": "nothing: the signal came after the run, while its results were written; the data is complete"}
    return {"interrupted": False}


def write_summary(run: RunResult, path: Path, extra: dict | None = None) -> None:
    late = signals.pending()
    _write_summary(run, path, extra, late)
    if signals.pending() != late:  # a signal came while it was written: say so
        _write_summary(run, path, extra, signals.pending())


def _write_summary(run: RunResult, path: Path, extra: dict | None, late: str | None) -> None:
    paper = PAPER_VALUES.get(run.paper_key, {})
    summary = {
        "experiment": run.name,
        **interruption(run, late),
        "meta": run.meta,
        "metrics": json_safe(run.metrics),
        "paper": {k: {"value": v, "source": s} for k, (v, s) in paper.items()},
        **(extra or {}),
    }
    write_text_atomic(path, json.dumps(summary, indent=2) + "\n")


def write_run(run: RunResult, out_dir: Path, params=None, figure: bool = True, figures=None) -> Path:
    """Write ``run`` into ``out_dir`` (created); return the folder. A signal meanwhile waits until
    every file is written (and the summary, written last, names it). ``figures``: a
    :class:`~smajoint_mj.io.figure_process.FigureProcess` started with the command, to draw it."""
    with signals.deferred():
        out_dir.mkdir(parents=True, exist_ok=True)
        write_csv(run.recording.columns, out_dir / f"{run.name}.csv")
        if run.recording.traceback:
            write_text_atomic(out_dir / "error.txt", run.recording.traceback)
        if figure and len(run.recording):
            from smajoint_mj.io.figure_process import draw

            with atomic_path(out_dir / f"{run.name}.png") as tmp:
                draw(run, tmp, figures)
        extra = {"params": params.to_dict()} if params is not None else None
        write_summary(run, out_dir / "summary.json", extra)
    return out_dir
