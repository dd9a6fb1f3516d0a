"""One executor for every command that fans chunks of work out: local processes, or Ray.

``smajoint sweep``, ``tune`` and ``identify`` use it (one contract, below; their ``--ray`` option is
``cli_common.add_ray``). Without
``ray`` the work runs in local worker processes as before; with ``ray`` it runs as Ray tasks on
a local Ray runtime (``ray="local"``) or on a running cluster (``ray="auto"`` or ``"HOST:PORT"``),
so the same chunks give the same numbers on a laptop and on a cluster: a chunk's result depends
only on the chunk, never on where or in which order it ran.
"""
from __future__ import annotations

import logging
import os
import socket
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import contextmanager
from typing import Any

RETRIES = 3  # resubmissions per chunk whose worker died (a bug in fn is never retried)
CONNECT_TIMEOUT_S = 5.0


class ClusterError(RuntimeError):
    """Ray cannot be started or reached (exit status 2: the user's address or setup), or a chunk's
    workers kept dying (``code=1``); the message is one line, printed by ``cli_common.run_main``."""

    def __init__(self, message: str, code: int = 2) -> None:
        super().__init__(message)
        self.code = code


class Results(list):
    """The results in chunk order, plus how they were obtained: ``backend`` and ``retries``
    (chunks resubmitted because their worker died)."""

    backend: str = "local"
    retries: int = 0


def map_chunks(fn: Callable[[Any], Any], chunks: Sequence[Any], jobs: int | None = None, ray: str | None = None,
               progress: Callable[[int], None] | None = None, retries: int = RETRIES) -> Results:
    """``[fn(c) for c in chunks]``, in the order of ``chunks``, computed in parallel.

    Contract (for every caller: sweep, identify, tune):

    - ``fn`` is a module-level function (it is pickled by reference) of one argument; its result
      must depend only on its argument (seeds travel inside the chunk), and it must be cheap to
      pickle both ways. Give each chunk enough work (seconds, e.g. one batched MuJoCo model
      over many variants): a task costs milliseconds of overhead.
    - ``jobs``: worker processes (local: default all cores; ``jobs == 1`` runs in this process).
      With ``ray="local"`` it is the local runtime's CPU count; on a cluster the cluster decides.
    - ``ray``: None (local processes), ``"local"`` (start a local Ray runtime, shut it down after),
      ``"auto"`` (join the running cluster, as ``ray start`` set up) or ``"HOST:PORT"`` (a cluster's
      head). If Ray is already initialised in this process it is used as it is.
    - ``progress(i)`` is called in this process as chunk ``i`` finishes (in completion order).
    - On Ray, a chunk whose worker dies (killed, out of memory, a lost node) is resubmitted, up
      to ``retries`` times per chunk, and counted in ``Results.retries``; each chunk's result is
      kept exactly once. Locally a dead worker process breaks the pool (``BrokenProcessPool``).
      An exception raised by ``fn`` itself is re-raised here, unretried, on either backend.
    - Raises :class:`ClusterError` (one line) when Ray is missing, or the address is unreachable.
    """
    chunks = list(chunks)
    if ray is not None:
        return _map_ray(fn, chunks, jobs, ray, progress, retries)
    out = Results([None] * len(chunks))
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(chunks) or 1))
    if jobs == 1:
        for i, c in enumerate(chunks):
            out[i] = fn(c)
            if progress:
                progress(i)
        return out
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(fn, c): i for i, c in enumerate(chunks)}
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                out[futures[f]] = f.result()
                if progress:
                    progress(futures[f])
    return out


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
            ray.init(address="local", num_cpus=jobs or os.cpu_count() or 1, **quiet)
        else:
            ray.init(address=ray_address, **quiet)
    except (ConnectionError, RuntimeError, ValueError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ClusterError(f"--ray {ray_address}: cannot join the Ray cluster ({first})") from None
    return True


@contextmanager
def ray_session(ray_address: str | None, jobs: int | None = None) -> Iterator[None]:
    """One Ray runtime for a whole command that calls :func:`map_chunks` many times (``tune``: once
    per generation; ``identify``: once per Jacobian). Inside, ``map_chunks(ray=...)`` finds Ray
    initialised and uses it, so a local runtime is started once and its workers (with mujoco and
    numba's compiled kernels loaded) serve every call; it is shut down on leaving if this started
    it. ``ray_address`` None: nothing (the local path). Raises :class:`ClusterError` at once for an
    unreachable address, before any work."""
    if ray_address is None:
        yield
        return
    started = start_ray(ray_address, jobs)
    try:
        yield
    finally:
        if started:
            import ray

            ray.shutdown()


def _map_ray(fn, chunks, jobs, ray_address, progress, retries) -> Results:
    import ray
    from ray.exceptions import RayTaskError

    started = start_ray(ray_address, jobs)
    out = Results([None] * len(chunks))
    out.backend = f"ray ({ray_address})"
    try:
        # Ray's own retries stay off (max_retries=0): a dead worker surfaces here, where the
        # chunk is resubmitted and counted, and its result can only be taken once.
        task = ray.remote(max_retries=0)(fn)
        refs = {task.remote(c): i for i, c in enumerate(chunks)}
        attempts = [0] * len(chunks)
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1)
            ref = done[0]
            i = refs.pop(ref)
            try:
                out[i] = ray.get(ref)
            except RayTaskError as err:  # fn raised: a bug or a bad chunk, not a lost worker
                raise err.as_instanceof_cause() from None
            except ray.exceptions.RayError:  # the worker or its node died: run the chunk again
                attempts[i] += 1
                if attempts[i] > retries:
                    raise ClusterError(f"chunk {i}: its worker died {attempts[i]} times; giving up", code=1) from None
                out.retries += 1
                refs[task.remote(chunks[i])] = i
                continue
            if progress:
                progress(i)
        return out
    finally:
        if started:
            ray.shutdown()
