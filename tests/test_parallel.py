"""map_chunks and `--ray` on sweep, tune and identify: a local Ray runtime gives the local path's
sweep.csv, history.csv and fitted parameters; a worker killed mid-sweep has its chunk retried without
losing or duplicating a variant; an unreachable address is one line, exit 2, on every command."""
from __future__ import annotations

import json
import logging
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from smajoint_mj.cli.main import main
from smajoint_mj.studies.executor import ClusterError, map_chunks

SWEEP = ["sweep", "open-loop", "--vary", "wire.length_mm=70,80,90", "--vary", "joint.r2_mm=10.2,11.2",
         "--duration", "4", "--jobs", "2"]


def _square(x):
    return x * x


def _fails(x):
    raise ValueError(f"bad chunk {x}")


def test_local_map_keeps_order_and_reports_progress():
    seen = []
    assert map_chunks(_square, [3, 1, 2], jobs=2, progress=seen.append) == [9, 1, 4]
    assert sorted(seen) == [0, 1, 2]
    assert map_chunks(_square, [5], jobs=1) == [25]
    with pytest.raises(ValueError, match="bad chunk"):
        map_chunks(_fails, [1, 2], jobs=2)


TUNE = ["tune", "sine", "--freq", "0.1", "--duration", "2", "--generations", "2", "--population", "4",
        "--jobs", "2"]


def _a_log(tmp_path: Path) -> Path:
    """A short log identify accepts: a 0.5 s pulse on the left wire, 2 s at 10 ms."""
    rows = ["time_s,theta_deg,duty_left,duty_right,fan"]
    rows += [f"{k * 0.01:.2f},{10.0 if k < 50 else 0.0:.3f},{1.0 if k < 50 else 0.0:.3f},0,1" for k in range(200)]
    path = tmp_path / "log.csv"
    path.write_text("\n".join(rows) + "\n")
    return path


@pytest.mark.parametrize("command", ["sweep", "tune", "identify", "identify-paper"])
def test_unreachable_ray_address_is_one_line(command, tmp_path, capsys):
    argv = {"sweep": SWEEP, "tune": TUNE, "identify": ["identify", str(_a_log(tmp_path))],
            "identify-paper": ["identify", "--targets", "paper"]}[command]
    t0 = time.perf_counter()
    assert main([*argv, "--out", str(tmp_path / "out"), "--ray", "127.0.0.1:1"]) == 2  # nothing listens on port 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("smajoint: error: --ray 127.0.0.1:1: no Ray cluster reachable"), err
    assert len([line for line in err if line.startswith("smajoint: error")]) == 1
    assert not (tmp_path / "out").exists()  # refused before any work or folder
    assert time.perf_counter() - t0 < 60
    with pytest.raises(ClusterError, match="HOST:PORT"):
        map_chunks(_square, [1], ray="nonsense")


def _descendants(root: int) -> set[int]:
    """Processes below ``root`` (from /proc): the Ray workers this test's runtime started."""
    parent = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                parent[int(d.name)] = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                pass
    out, frontier = set(), {root}
    while frontier:
        frontier = {p for p, pp in parent.items() if pp in frontier} - out
        out |= frontier
    return out


def _kill_first_chunk_worker(stop: threading.Event, killed: list) -> None:
    """Kill (SIGKILL, by pid) the first of our Ray workers seen running a sweep chunk."""
    while not stop.is_set() and not killed:
        for pid in _descendants(os.getpid()):
            try:
                title = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0]
            except OSError:
                continue
            if title.startswith(b"ray::_run_chunk"):  # the title is set as the task starts: kill mid-chunk
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
                return
        stop.wait(0.01)  # look at the process table again (or end as soon as the sweep is done)


@pytest.mark.slow
def test_ray_sweep_equals_local_and_survives_a_killed_worker(tmp_path, capsys):
    import ray

    assert main([*SWEEP, "--out", str(tmp_path / "local")]) == 0
    local = (tmp_path / "local" / "sweep.csv").read_text()
    assert len(local.splitlines()) == 7  # header + 3 x 2 variants
    ray.init(address="local", num_cpus=2, logging_level=logging.ERROR, log_to_driver=False, include_dashboard=False)
    try:
        assert main([*SWEEP, "--out", str(tmp_path / "ray"), "--ray"]) == 0
        assert (tmp_path / "ray" / "sweep.csv").read_text() == local
        assert "on ray (local)" in capsys.readouterr().out

        stop, killed = threading.Event(), []
        killer = threading.Thread(target=_kill_first_chunk_worker, args=(stop, killed), daemon=True)
        killer.start()
        try:
            assert main([*SWEEP, "--out", str(tmp_path / "killed"), "--ray"]) == 0
        finally:
            stop.set()
            killer.join()
        assert killed, "no Ray worker was seen running a chunk"
        out = capsys.readouterr().out
        assert "1 chunk(s) retried after a worker died" in out
        assert (tmp_path / "killed" / "sweep.csv").read_text() == local  # complete, nothing twice
        import json
        assert json.loads((tmp_path / "killed" / "summary.json").read_text())["retries"] == 1
    finally:
        ray.shutdown()


def _excite_log(tmp_path: Path) -> Path:
    assert main(["excite", "--preset", "fast", "--duration", "6", "--no-figure", "--out", str(tmp_path / "excite")]) == 0
    return tmp_path / "excite" / "excite.csv"


@pytest.mark.slow
def test_tune_and_identify_on_ray_equal_the_local_path(tmp_path, capsys):
    """Each command starts its own 2-CPU local Ray runtime (--ray --jobs 2), keeps it for all its
    map_chunks calls (tune: 2 generations; identify: every Jacobian) and shuts it down after; the
    batches depend only on --jobs, so the numbers are the local path's to the last digit."""
    import ray

    assert not ray.is_initialized()
    runs = {}
    for where, extra in (("local", []), ("ray", ["--ray"])):
        assert main([*TUNE, "--out", str(tmp_path / f"tune-{where}"), *extra]) == 0
        out = capsys.readouterr().out
        assert ("on ray (local)" in out) == (where == "ray")
        assert not ray.is_initialized()  # the command's own runtime is gone
        runs[where] = [(tmp_path / f"tune-{where}" / name).read_text() for name in ("history.csv", "pi.toml")]
    assert runs["ray"] == runs["local"]
    assert len(runs["local"][0].splitlines()) == 1 + 2 * 4  # header + generations x population

    log = _excite_log(tmp_path)
    fits = {}
    for where, extra in (("local", []), ("ray", ["--ray"])):
        out = tmp_path / f"identify-{where}"
        code = main(["identify", str(log), "--preset", "fast", "--fit", "thermal.h0_forced_w_m2_c,wire.prestress_mpa",
                     "--max-evals", "2", "--jobs", "2", "--no-figure", "--out", str(out), *extra])
        assert code in (0, 1)  # 2 Jacobians may stop short of convergence: the same on both paths
        assert not ray.is_initialized()
        report = json.loads((out / "identify.json").read_text())
        fitted = [line for line in (out / "fitted.toml").read_text().splitlines() if not line.startswith("#")]
        fits[where] = (code, fitted, [p["fitted"] for p in report["parameters"]], report["model_evals"],
                       [r["rms_after_deg"] for r in report["logs"]])
    assert fits["ray"] == fits["local"]
    assert fits["local"][2] != [80.0, 50.0]  # the fit moved from Table 2's start: the comparison means something


@pytest.mark.slow
def test_a_ray_sweep_cut_by_sigint_keeps_the_chunks_done(tmp_path):
    """`sweep --ray --jobs 1`: four chunks of 64 variants, one after another on a 1-CPU local Ray
    runtime. SIGINT once the bar shows the first chunk done: exit 130, and sweep.csv has every
    variant, those of the chunks done with their metrics ("ok"), the others "not run (interrupted)",
    as a local sweep keeps them."""
    from test_signals import Run, read_csv

    folder = tmp_path / "out"
    run = Run(["sweep", "step", "--duration", "4", "--jobs", "1", "--ray", "--vary", "wire.length_mm=60:100:64",
               "--vary", "joint.r2_mm=9.2,10.2,11.2,12.2", "--out", str(folder)], tmp_path)
    run.wait_for(lambda: run.ticks() >= 64, what="the first chunk done")
    run.proc.send_signal(signal.SIGINT)
    code = run.finish()
    assert code == 130 and "Traceback" not in run.text, run.text[-800:]
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["interrupted"] and summary["stopped_by"] == "SIGINT" and summary["backend"] == "ray (local)"
    rows = read_csv(folder / "sweep.csv")
    assert len(rows) == 256
    status = [r["status"] for r in rows]
    done = status.count("ok")
    assert done == summary["variants_done"] and done % 64 == 0 and 64 <= done < 256, (done, summary)
    assert status.count("not run (interrupted)") == 256 - done
    for r in rows:
        assert (r["status"] == "ok") == (r["rmse_deg"] != "nan"), r


def _pid(_):
    return os.getpid()


def test_the_pool_is_started_once_for_every_map():
    """Two maps of one executor run on the same at most two worker processes (not this one): the
    pool is started once, at the first map, and serves the next (its workers start on demand, so
    the first map may run on one of them only; a pool per map would bring new processes)."""
    from smajoint_mj.studies.executor import Executor

    with Executor(2) as ex:
        first = set(ex.map(_pid, range(8)))
        second = set(ex.map(_pid, range(8)))
        assert ex.pools_started == 1
    assert os.getpid() not in first | second
    assert len(first | second) <= 2, (first, second)


_FORKS: list[int] = []
os.register_at_fork(after_in_parent=lambda: _FORKS.append(1))


@pytest.mark.slow
def test_tune_forks_its_workers_once_for_every_generation(tmp_path):
    """`tune --jobs 2` over 3 generations: 2 worker processes forked in all (one pool for the
    command), not 2 per generation."""
    _FORKS.clear()
    argv = [a if a != "2" or i != TUNE.index("--generations") + 1 else "3" for i, a in enumerate(TUNE)]
    assert main([*argv, "--out", str(tmp_path / "tune")]) == 0
    assert len((tmp_path / "tune" / "history.csv").read_text().splitlines()) == 1 + 3 * 4
    assert len(_FORKS) == 2, _FORKS
