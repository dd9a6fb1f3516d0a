"""One executor for every command that fans work out: local worker processes, or Ray.

``smajoint sweep``, ``tune``, ``compare-controllers``, ``identify`` and ``paper`` each open one
:class:`Executor` for the whole command and hand it to the library functions, which call
:meth:`Executor.map` as often as they need (``tune``: once per generation; ``identify``: once per
Jacobian). The local pool is started at the first map and serves every later one, so the workers
fork, import mujoco and load numba's compiled kernels once per command, not once per call. With
``ray`` the tasks run on a local Ray runtime (``ray="local"``) or on a running cluster (``"auto"``
or ``"HOST:PORT"``). A task's result depends only on the task, never on where or in which order it
ran, so the same tasks give the same numbers on one core, on a pool and on a cluster.

Signals (:mod:`smajoint_mj.core.signals` is the policy): on SIGINT, SIGTERM or SIGHUP the workers
end their runs at the next tick (:func:`~smajoint_mj.core.signals.check_stop`), tasks not begun are
dropped, and :meth:`Executor.map` either keeps what is done (``keep=True``: ``None`` for the tasks
not done, ``Results.stopped_by`` names the signal) or raises ``KeyboardInterrupt`` (the default:
a result that needs every task). The same on local processes and on Ray.
"""
from __future__ import annotations

import logging
import os
import signal
import socket
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import contextmanager
from typing import Any

from smajoint_mj.core import signals

RETRIES = 3  # resubmissions per task whose Ray worker died (a bug in fn is never retried)
CONNECT_TIMEOUT_S = 5.0
RAY_POLL_S = 0.1  # ray.wait in slices, so that a signal reaches this process's handler at once


class ClusterError(RuntimeError):
    """Ray cannot be started or reached (exit status 2: the user's address or setup), or a task's
    workers kept dying (``code=1``); the message is one line, printed by ``cli.common.run_main``."""

    def __init__(self, message: str, code: int = 2) -> None:
        super().__init__(message)
        self.code = code


class Results(list):
    """The results in task order (``None`` for a task a signal left undone, with ``keep=True``),
    plus how they were obtained: ``backend``, ``retries`` (tasks resubmitted because their Ray
    worker died, over the whole command) and ``stopped_by`` ("" or the signal's name)."""

    backend: str = "local"
    retries: int = 0
    stopped_by: str = ""


class _NotDone:
    """What a worker returns for a task that the pool's stop ended before its result."""


def default_jobs() -> int:
    return max(1, os.cpu_count() or 1)


def _signal_name(err: BaseException) -> str:
    return str(err) if str(err).startswith("SIG") else "SIGINT"


def _call(fn: Callable, task: Any) -> Any:
    """A task in a worker: a run ended by the pool's stop (``KeyboardInterrupt`` from
    :func:`~smajoint_mj.core.signals.check_stop`) is reported as not done, never as a dead worker."""
    try:
        return fn(task)
    except KeyboardInterrupt:
        return _NotDone()


class Executor:
    """``with Executor(jobs, ray) as ex: ex.map(fn, tasks)``: one pool for a whole command.

    - ``jobs``: worker processes (default: all cores); 1 runs every task in this process. With
      ``ray="local"`` it is the local runtime's CPU count; on a cluster the cluster decides, and
      ``jobs`` only says how many chunks the callers cut their work into (:attr:`jobs`).
    - ``ray``: None (local processes), ``"local"`` (a new local Ray runtime, shut down on leaving),
      ``"auto"`` (the running cluster ``ray start`` set up) or ``"HOST:PORT"``. If Ray is already
      initialised in this process it is used as it is (and left running). An unreachable address
      raises :class:`ClusterError` (one line) on entering, before any work.
    - On Ray, a task whose worker died (killed, out of memory, a lost node) is resubmitted, up to
      ``retries`` times per task, and counted in ``Results.retries``; each task's result is kept
      exactly once. Locally a dead worker process breaks the pool (``BrokenProcessPool``). An
      exception raised by ``fn`` itself is re-raised in this process, unretried, on either backend.
    """

    def __init__(self, jobs: int | None = None, ray: str | None = None, retries: int = RETRIES) -> None:
        self.requested_jobs = jobs
        self.jobs = max(1, jobs or default_jobs())
        self.ray = ray
        self.max_retries = retries
        self.retries = 0
        self._pool: ProcessPoolExecutor | None = None
        self._stop = None
        self._ray_started = False
        self.pools_started = 0  # local pools this executor started (one per command: the point of it)

    @property
    def backend(self) -> str:
        return "local" if self.ray is None else f"ray ({self.ray})"

    def __enter__(self) -> Executor:
        if self.ray is not None:
            self._ray_started = start_ray(self.ray, self.requested_jobs)
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Stop the local pool (idle by now) and the Ray runtime this executor started."""
        if self._pool is not None:
            pool, self._pool = self._pool, None
            with signals.deferred():
                pool.shutdown(wait=True, cancel_futures=True)
        if self._ray_started:
            import ray

            self._ray_started = False
            ray.shutdown()

    def map(self, fn: Callable[[Any], Any], tasks: Sequence[Any], progress: Callable[[int], None] | None = None,
            keep: bool = False) -> Results:
        """``[fn(t) for t in tasks]``, in the order of ``tasks``, computed in parallel.

        ``fn`` is a module-level function (pickled by reference) of one argument whose result
        depends only on it (seeds travel inside the task) and is cheap to pickle both ways; give
        each task seconds of work (e.g. one batched MuJoCo model over many variants). A task that
        runs a loop should call :func:`~smajoint_mj.core.signals.check_stop` at every tick (the
        run loops' ``on_tick``) so that a signal ends it at once. ``progress(i)`` is called here
        as task ``i`` finishes (in completion order). On a signal: see the module docstring.
        """
        tasks = list(tasks)
        out = Results([None] * len(tasks))
        out.backend = self.backend
        retries_before = self.retries
        if self.ray is not None:
            self._map_ray(fn, tasks, progress, out)
        elif self.jobs == 1 or len(tasks) <= 1:
            self._map_here(fn, tasks, progress, out)
        else:
            self._map_pool(fn, tasks, progress, out)
        out.retries = self.retries - retries_before
        if out.stopped_by and not keep:
            raise KeyboardInterrupt(out.stopped_by)
        return out

    # --- in this process ----------------------------------------------------------------------
    def _map_here(self, fn, tasks, progress, out: Results) -> None:
        try:
            for i, t in enumerate(tasks):
                out[i] = fn(t)
                signals.release()  # a signal noted while that task wrote its results: stop here
                if progress:
                    progress(i)
        except KeyboardInterrupt as err:  # this process's own signal (no worker between)
            out.stopped_by = _signal_name(err)

    # --- local worker processes ---------------------------------------------------------------
    def _start_pool(self) -> ProcessPoolExecutor:
        if self._pool is None:
            self._stop = signals.make_stop()
            self._pool = ProcessPoolExecutor(max_workers=self.jobs, initializer=signals.install_worker,
                                             initargs=(self._stop,))
            self.pools_started += 1
        return self._pool

    def _map_pool(self, fn, tasks, progress, out: Results) -> None:
        pool = self._start_pool()
        if self._stop.value:  # an earlier map of this command was stopped: nothing more runs
            out.stopped_by = signal.Signals(self._stop.value).name
            return
        futures: dict = {}
        remaining: set = set()  # submitted, not yet taken into ``out``
        try:
            for i, t in enumerate(tasks):
                f = pool.submit(_call, fn, t)
                futures[f] = i
                remaining.add(f)
            while remaining:
                done, _ = wait(remaining, return_when=FIRST_COMPLETED)
                for f in done:
                    self._take(f, futures[f], out, progress, remaining)
        except KeyboardInterrupt as err:
            out.stopped_by = _signal_name(err)
            signals.stop_workers(self._stop, out.stopped_by)  # every running task ends at its next tick
            with signals.deferred():  # a second signal does not cut the wait for what is kept
                for f in remaining:
                    f.cancel()
                wait(remaining)
                for f in list(remaining):
                    if not f.cancelled() and f.exception() is None:
                        self._take(f, futures[f], out, None, remaining)
        except BaseException:
            for f in remaining:
                f.cancel()
            raise
        if self._stop.value and not out.stopped_by:  # a worker was signalled on its own
            out.stopped_by = signal.Signals(self._stop.value).name

    @staticmethod
    def _take(f, i: int, out: Results, progress, remaining: set) -> None:
        r = f.result()  # fn's own exception is raised here
        remaining.discard(f)
        if isinstance(r, _NotDone):
            return
        out[i] = r
        if progress:
            progress(i)

    # --- Ray ------------------------------------------------------------------------------------
    def _map_ray(self, fn, tasks, progress, out: Results) -> None:
        import ray
        from ray.exceptions import RayTaskError

        # Ray's own retries stay off (max_retries=0): a dead worker surfaces here, where the task
        # is resubmitted and counted, and its result can only be taken once.
        remote = ray.remote(max_retries=0)(fn)
        refs: dict = {}
        attempts = [0] * len(tasks)
        try:
            for i, t in enumerate(tasks):
                refs[remote.remote(t)] = i
            while refs:
                done, _ = ray.wait(list(refs), num_returns=1, timeout=RAY_POLL_S)
                for ref in done:
                    i = refs.pop(ref)
                    try:
                        out[i] = ray.get(ref)
                    except RayTaskError as err:  # fn raised: a bug or a bad task, not a lost worker
                        raise err.as_instanceof_cause() from None
                    except ray.exceptions.RayError:  # the worker or its node died: run the task again
                        attempts[i] += 1
                        if attempts[i] > self.max_retries:
                            raise ClusterError(f"task {i}: its worker died {attempts[i]} times; giving up",
                                               code=1) from None
                        self.retries += 1
                        refs[remote.remote(tasks[i])] = i
                        continue
                    if progress:
                        progress(i)
        except KeyboardInterrupt as err:
            out.stopped_by = _signal_name(err)
            with signals.deferred():
                ready, _ = ray.wait(list(refs), num_returns=len(refs), timeout=0) if refs else ([], [])
                for ref in ready:  # finished meanwhile: kept too
                    try:
                        out[refs.pop(ref)] = ray.get(ref, timeout=0)
                    except ray.exceptions.RayError:
                        pass
                for ref in refs:  # the tasks not done: interrupted on their workers, their results dropped
                    ray.cancel(ref, force=False)
        except BaseException:
            for ref in refs:
                ray.cancel(ref, force=False)
            raise


@contextmanager
def using(executor: Executor | None, jobs: int | None = None, ray: str | None = None) -> Iterator[Executor]:
    """``executor`` if given (the command's, left open), else a new one for this call only."""
    if executor is not None:
        yield executor
        return
    with Executor(jobs, ray) as ex:
        yield ex


def map_chunks(fn: Callable[[Any], Any], chunks: Sequence[Any], jobs: int | None = None, ray: str | None = None,
               progress: Callable[[int], None] | None = None, retries: int = RETRIES) -> Results:
    """One :meth:`Executor.map` on an executor of its own (started and stopped here)."""
    with Executor(jobs, ray, retries) as ex:
        return ex.map(fn, chunks, progress)


# --- Ray ------------------------------------------------------------------------------------
def _check_reachable(address: str) -> None:
    """A quick TCP check of HOST:PORT (ray.init would wait much longer before failing)."""
    host, _, port = address.rpartition(":")
    host = host.removeprefix("ray://") or "127.0.0.1"
    try:
        port_n = int(port)
    except ValueError:
        raise ClusterError(f"--ray {address}: expected HOST:PORT (e.g. 10.0.0.1:6379) or auto") from None
    try:
        socket.create_connection((host, port_n), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as err:
        raise ClusterError(f"--ray {address}: no Ray cluster reachable there ({err.strerror or err})") from None


def start_ray(ray_address: str, jobs: int | None = None) -> bool:
    """Initialise Ray for ``ray_address``; True if this call started it (the caller shuts it down)."""
    try:
        import ray
    except ImportError:
        raise ClusterError("--ray needs the ray package: pip install 'smajoint[ray]'") from None
    if ray_address not in ("local", "auto"):
        _check_reachable(ray_address)
    if ray.is_initialized():
        return False
    quiet = dict(logging_level=logging.ERROR, log_to_driver=False, include_dashboard=False)
    os.environ.setdefault("RAY_ACCEL_ENV_VAR_OVERRIDE_ON_ZERO", "0")  # no GPU-env warning
    try:
        if ray_address == "local":
            # address="local": always a new runtime, never a cluster that `ray start` left on this machine
            ray.init(address="local", num_cpus=jobs or default_jobs(), **quiet)
        else:
            ray.init(address=ray_address, **quiet)
    except (ConnectionError, RuntimeError, ValueError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ClusterError(f"--ray {ray_address}: cannot join the Ray cluster ({first})") from None
    return True
