"""Run the whole test suite N times in a row and list every test that failed at least once.

    python scripts/flake_hunt.py --runs 5                 # quiet: the suite alone
    python scripts/flake_hunt.py --runs 5 --busy 2        # beside 2 busy processes (pure CPU burners)
    python scripts/flake_hunt.py --runs 1 -- -m "not slow" tests/test_signals.py   # other pytest arguments

Each run is ``python -m pytest -n 2 -q`` (the README's command) with a JUnit XML report; a test
counts as failed in a run if it has a ``<failure>`` or an ``<error>`` there. The busy processes
spin in a loop until the last run ends, so that the suite sees a loaded machine (a test whose
outcome depends on the machine's speed shows up here). The result is a table on stdout, and with
``--json FILE`` the same as JSON.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MESSAGE_CHARS = 2000  # of each failure's message and traceback, kept in the JSON report


def _burn(stop) -> None:  # a pure CPU burner
    x = 0
    while not stop.is_set():
        for _ in range(100_000):
            x = (x * 1103515245 + 12345) & 0xFFFFFFFF


def failed_tests(junit: Path) -> tuple[dict[str, str], int, int]:
    """({id: the first lines of its message} of the tests that failed or errored, the number of
    tests, the number skipped) of one JUnit XML report."""
    root = ET.parse(junit).getroot()
    failed, total, skipped = {}, 0, 0
    for case in root.iter("testcase"):
        total += 1
        skipped += case.find("skipped") is not None
        bad = case.find("failure") if case.find("failure") is not None else case.find("error")
        if bad is not None:
            text = (bad.get("message") or "") + "\n" + (bad.text or "")
            failed[f"{case.get('classname', '')}::{case.get('name', '')}"] = text.strip()[:MESSAGE_CHARS]
    return failed, total, skipped


def run_suite(pytest_args: list[str], jobs: int) -> tuple[int, dict[str, str], int, int, float]:
    """One run of the suite: (pytest's status, the failed tests, the number of tests, the number
    skipped, wall s)."""
    with tempfile.TemporaryDirectory() as tmp:
        junit = Path(tmp) / "junit.xml"
        cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"--junitxml={junit}", *pytest_args]
        if jobs > 0:
            cmd[3:3] = ["-n", str(jobs)]
        t0 = time.perf_counter()
        code = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).returncode
        wall = time.perf_counter() - t0
        if not junit.exists():  # pytest did not get as far as a report (a collection error)
            return code, {f"(no report: pytest exit {code})": ""}, 0, 0, wall
        failed, total, skipped = failed_tests(junit)
        return code, failed, total, skipped, wall


def write_json(path: Path, runs: list[dict], busy: int, failures: Counter) -> None:
    tmp = path.with_name(path.name + ".part")  # whole or absent
    tmp.write_text(json.dumps({"runs": runs, "busy": busy, "cpu_count": os.cpu_count(),
                               "failed": dict(failures)}, indent=2) + "\n")
    os.replace(tmp, path)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=5, help="runs of the suite in a row (default 5)")
    ap.add_argument("--busy", type=int, default=0, help="busy processes beside the suite (default 0)")
    ap.add_argument("--jobs", type=int, default=2, help="pytest-xdist workers, 0 for none (default 2)")
    ap.add_argument("--json", type=Path, help="also write the result as JSON to this file")
    ap.add_argument("pytest_args", nargs="*", help="after --: arguments for pytest (default: the whole suite)")
    args = ap.parse_args()
    if args.runs < 1 or args.busy < 0:
        ap.error("--runs must be >= 1 and --busy >= 0")

    stop = multiprocessing.Event()
    burners = [multiprocessing.Process(target=_burn, args=(stop,), daemon=True) for _ in range(args.busy)]
    for b in burners:
        b.start()
    failures: Counter[str] = Counter()
    runs = []
    try:
        for i in range(args.runs):
            code, failed, total, skipped, wall = run_suite(args.pytest_args, args.jobs)
            failures.update(failed.keys())
            runs.append({"run": i + 1, "exit": code, "tests": total, "skipped": skipped, "failed": failed,
                         "wall_s": round(wall, 1)})
            print(f"run {i + 1}/{args.runs}: {total} tests, {skipped} skipped, {len(failed)} failed, exit {code}, "
                  f"{wall:.0f} s"
                  f"{' (busy: ' + str(args.busy) + ')' if args.busy else ''}", flush=True)
            for test, message in failed.items():  # at once: a long hunt is read while it runs
                print(f"  FAILED {test}: {message.splitlines()[0] if message else ''}", flush=True)
            if args.json:  # after every run, so that an interrupted hunt keeps what it found
                write_json(args.json, runs, args.busy, failures)
    finally:
        stop.set()
        for b in burners:
            b.join(timeout=5)
            if b.is_alive():
                b.kill()
    print()
    if failures:
        print(f"{'test':90s} failed in")
        for test, n in failures.most_common():
            print(f"{test:90s} {n} of {args.runs}")
    else:
        print(f"no test failed in {args.runs} run(s) with {args.busy} busy process(es)")
    if args.json:
        write_json(args.json, runs, args.busy, failures)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
