#!/usr/bin/env python3
"""The operator page's latency: from a tick's row to the plot, and from the stop button to the pins.

    python scripts/operator_latency.py                   # emulated board (simavr) and simulation
    python scripts/operator_latency.py --seconds 30 --docs docs/results/operator-page.md

Each run is a real ``smajoint ... --serve`` process watched by Debian's chromium (playwright, as in
tests/test_operator_page.py, whose helpers it uses). Both clocks are this machine's: the sink
stamps each row with ``time.time()`` when the loop hands it over (after the tick's sample is read
and its duties written), and the page stamps its arrival with ``performance.timeOrigin +
performance.now()``; the page's ping offset to the server is printed as a check. The stop is
timed from the click (page clock) to the moment the run's ``plant.close()`` had returned (the
board answered BYE: both pins at 0), and on the board's own clock from the tick the stop was
applied at to the emulated UNO's time at exit. Needs chromium, the serve and browser extras and,
for the board, the AVR toolchain and simavr.
"""
from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from browser_support import Served, launch  # noqa: E402

from smajoint_mj.io.results_page import table, write_page  # noqa: E402

WAIT_MS = 300_000
RUNS = (("emulated board (simavr)", ("hil", "--emulate", "step")), ("simulation", ("step",)))


def percentile(values, q):
    s = sorted(values)
    return s[min(len(s) - 1, round(q * (len(s) - 1)))]


def measure(browser, args, seconds: float, out: Path) -> dict:
    run = Served(*args, "--duration", str(seconds + 30), "--out", str(out), "--no-figure")
    try:
        page = browser.new_page(viewport={"width": 1100, "height": 900})
        page.set_default_timeout(WAIT_MS)
        page.goto(run.url)
        page.wait_for_function("smajoint.rows > 0")
        start = page.evaluate("smajoint.rows")
        page.wait_for_function(f"smajoint.rows >= {start + round(seconds * 100)}")
        page.click("#take")
        page.wait_for_function("document.querySelector('#role').textContent === 'you control this run'")
        page.click("#stop")
        page.wait_for_function("smajoint.ended")
        s = page.evaluate("({lat: smajoint.latencies, gaps: smajoint.gaps, ooo: smajoint.outOfOrder, "
                          "rows: smajoint.rows, offset: smajoint.offset, rtt: smajoint.rtt, "
                          "stop_ms: smajoint.end.wall_ms - smajoint.stopClickMs})")
        page.close()
        code = run.wait()
    finally:
        run.kill()
    lat = s["lat"]  # the live rows only (the page does not time the history a late tab gets first)
    summary = json.loads((out / "summary.json").read_text())
    stop = next(a for a in summary["meta"]["operator"] if a["action"] == "stop")
    exit_line = next((ln for ln in run.stderr_lines if "emulated UNO at exit" in ln), None)
    board_stop_ms = None
    if exit_line is not None:
        t_exit = float(re.search(r"t = ([0-9.]+) s", exit_line).group(1))
        board_stop_ms = (t_exit - stop["t_s"]) * 1000
    return {"exit": code, "samples": len(lat), "gaps": s["gaps"], "out_of_order": s["ooo"],
            "median": statistics.median(lat), "p95": percentile(lat, 0.95), "p99": percentile(lat, 0.99),
            "max": max(lat), "offset": s["offset"], "rtt": s["rtt"], "stop_ms": s["stop_ms"],
            "board_stop_ms": board_stop_ms, "pins": exit_line.strip() if exit_line else ""}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="seconds of live samples per run (default 20)")
    ap.add_argument("--docs", type=Path, metavar="PAGE.md", help="also write the table as a docs results page")
    args = ap.parse_args(argv)
    from playwright.sync_api import sync_playwright

    results = []
    with sync_playwright() as p, tempfile.TemporaryDirectory() as tmp:
        browser = launch(p)
        for i, (name, cmd) in enumerate(RUNS):
            r = measure(browser, cmd, args.seconds, Path(tmp) / f"run{i}")
            results.append((name, r))
            print(f"{name}: {r['samples']} samples, {r['gaps']} gaps, {r['out_of_order']} out of order; "
                  f"tick -> page median {r['median']:.2f} ms, p95 {r['p95']:.2f}, p99 {r['p99']:.2f}, "
                  f"max {r['max']:.2f} ms (page-server clock offset {r['offset']:.2f} ms, ping {r['rtt']:.2f} ms); "
                  f"stop click -> pins 0 {r['stop_ms']:.1f} ms"
                  + (f", UNO at exit {r['board_stop_ms']:.1f} ms (board clock) after the stop's tick"
                     if r["board_stop_ms"] is not None else "") + f"; exit {r['exit']}")
            if r["pins"]:
                print(f"  {r['pins']}")
        browser.close()
    if args.docs:
        rows = [(name, r["samples"], r["gaps"], f"{r['median']:.2f}", f"{r['p95']:.2f}", f"{r['p99']:.2f}",
                 f"{r['max']:.1f}", f"{r['stop_ms']:.1f}",
                 "" if r["board_stop_ms"] is None else f"{r['board_stop_ms']:.1f}") for name, r in results]
        write_page(args.docs, "The operator page: latency to the plot and from the stop to the pins",
                   f"python scripts/operator_latency.py --seconds {args.seconds:g} --docs {args.docs}",
                   "A `step` run served with `--serve`, watched by one headless chromium tab on this machine "
                   "(both clocks are the machine's: the row's stamp when the loop hands it to the page's sink, "
                   "and the page's receipt). The stop is timed from the click to the end of the run's "
                   "`plant.close()` (the board acknowledged BYE: both pins at 0), which includes the rest of "
                   "the tick the stop arrived in. On the board's clock, from the tick the stop was applied at "
                   "to the emulated UNO's time when its harness stopped: an upper bound, since the BYE's "
                   "acknowledgement (the pins at 0) comes before the harness is told to stop. Target (issue): tick to plot <= 200 ms; the stop within one "
                   "control period (10 ms) plus the link. How it works: [the operator page](../operator-page.md).",
                   table(("run", "samples", "gaps", "tick -> page median, ms", "p95, ms", "p99, ms", "max, ms",
                          "stop click -> pins 0, ms", "stop's tick -> UNO at exit, board clock, ms"), rows))
        print(f"wrote {args.docs}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
