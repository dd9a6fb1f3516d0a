"""One signal policy for every ``smajoint`` command: SIGINT, SIGTERM and SIGHUP all end a run the
same way (as Ctrl-C does), and never while its results are being written.

- While a run is going (and before it), a signal raises ``KeyboardInterrupt``: the run loop catches
  it, zeroes the duties and returns what it recorded so far (``Recording.stopped_by`` names the signal).
- From the moment a run loop ends until its results are written (:func:`hold`, called by the loop;
  :func:`deferred` around a writer), a signal is only noted: the writers finish, every file goes
  under its final name whole, the summary says the run was interrupted, and the command exits 130.
  :func:`release` (after the write) raises the noted signal as ``KeyboardInterrupt``, so a command
  that runs several experiments in a row stops at the next one.

The policy is active only while :func:`installed` (``run_main`` installs it; worker processes
through ``install`` as their pool initializer); elsewhere (a test calling ``run_loop``) the
functions are harmless no-ops apart from their bookkeeping. Before ``run_main`` and after it, the
entry point (``smajoint_mj/__main__.py``) has its own handlers, to the process's last step.

:func:`moment` names the moments of a run's life (``SMAJOINT_MOMENTS``: a marker line on stderr at
each; ``SMAJOINT_PAUSE_AT``: wait there for a signal), so that a test can signal a process at a
named moment instead of after a guessed delay (docs/errors-signals.md).
"""
from __future__ import annotations

import contextlib
import os
import signal
import time

SIGNALS = tuple(s for s in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)) if s is not None)

_state = {"hold": False, "depth": 0, "pending": None, "previous": None}


def _handler(signum, frame) -> None:
    name = signal.Signals(signum).name
    _life["signals"] += 1
    if _state["hold"] or _state["depth"] > 0:
        _state["pending"] = _state["pending"] or name  # the first one is what the summary names
        return
    raise KeyboardInterrupt(name)


def install() -> None:
    """SIGINT, SIGTERM and SIGHUP -> the policy above (call from the main thread)."""
    previous = {}
    for sig in SIGNALS:
        previous[sig] = signal.signal(sig, _handler)
    if _state["previous"] is None:
        _state["previous"] = previous
    _state.update(hold=False, depth=0, pending=None)
    _life["installs"] += 1


def uninstall() -> None:
    """The handlers from before :func:`install` (``run_main`` called in-process, e.g. by a test)."""
    previous = _state["previous"] or {}
    _state["hold"] = True  # a signal from now until the old handlers are back is only noted
    for sig, handler in previous.items():
        signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
    _state.update(hold=False, depth=0, pending=None, previous=None)


def caused_by_signal(err: BaseException) -> str | None:
    """The signal behind ``err`` if a ``KeyboardInterrupt`` is in its chain (a signal inside a C
    extension's import comes back as ``ImportError: initialization failed``), else None."""
    seen = set()
    while err is not None and id(err) not in seen:
        seen.add(id(err))
        if isinstance(err, KeyboardInterrupt):
            return str(err) if str(err).startswith("SIG") else "SIGINT"
        err = err.__cause__ or err.__context__
    return None


def installed() -> bool:
    return _state["previous"] is not None


def hold() -> None:
    """From now until :func:`release`, a signal is noted, not raised (a run's results are pending)."""
    _state["hold"] = True


@contextlib.contextmanager
def deferred():
    """A block that a signal does not cut (a writer); a signal inside it is noted."""
    _state["depth"] += 1
    _life["wrote"] = True
    try:
        yield
    finally:
        _state["depth"] -= 1


def pending() -> str | None:
    """The name of the signal noted while holding (``"SIGTERM"``), or None."""
    return _state["pending"]


def release() -> None:
    """End :func:`hold`; raise the noted signal, if any, as ``KeyboardInterrupt``."""
    _state["hold"] = False
    name, _state["pending"] = _state["pending"], None
    if name and installed():
        raise KeyboardInterrupt(name)


def take_pending() -> str | None:
    """End :func:`hold` and return (and forget) the noted signal, without raising."""
    _state["hold"] = False
    name, _state["pending"] = _state["pending"], None
    return name


# --- worker processes (paper, sweep) -------------------------------------------------------
# A worker never raises from a signal handler (an idle worker that did would die and break the
# pool, losing the runs of the others): every signal, in the main process or in any worker, sets
# one shared stop flag, and each run checks it once per tick (:func:`check_stop`) and ends as
# Ctrl-C would, keeping its data.
_stop = None  # a shared RawValue("i"): the number of the signal that stopped the pool (0: none)


def make_stop():
    import multiprocessing

    return multiprocessing.RawValue("i", 0)


def install_worker(stop) -> None:
    """A pool initializer: this worker's signals set ``stop`` (see above)."""
    global _stop
    _stop = stop

    def handler(signum, frame):
        if _stop.value == 0:
            _stop.value = signum
    for sig in SIGNALS:
        signal.signal(sig, handler)


def stop_workers(stop, name: str = "SIGINT") -> None:
    """Ask every worker sharing ``stop`` to end its run (kept) at its next tick."""
    if stop.value == 0:
        stop.value = int(getattr(signal, name, signal.SIGINT))


def in_worker() -> bool:
    return _stop is not None


def check_stop() -> None:
    """In a worker: end the run (``KeyboardInterrupt``) if the pool was asked to stop."""
    if _stop is not None and _stop.value:
        raise KeyboardInterrupt(signal.Signals(_stop.value).name)


# --- the moments of a run's life, and what the entry point needs to know ---------------------
MOMENTS_ENV = "SMAJOINT_MOMENTS"  # set (to anything): a line "smajoint: moment NAME" on stderr at each
PAUSE_ENV = "SMAJOINT_PAUSE_AT"  # NAME[,NAME]: at that moment, also wait until a signal arrives
PAUSE_LIMIT_S = 120.0  # a pause nobody ends (a test that failed to signal) lets the run go on
MOMENTS = ("start", "command", "run", "written", "exit")  # in the order a run passes them

_life = {"installs": 0, "signals": 0, "wrote": False}


def moment(name: str) -> None:
    """The run has reached moment ``name`` (one of :data:`MOMENTS`); nothing unless asked by the
    environment. A pause ends when any handler of this module has seen a signal: one that
    raises, raises here, so the signal lands exactly at that moment."""
    if not os.environ.get(MOMENTS_ENV) and not os.environ.get(PAUSE_ENV):
        return
    seen = _life["signals"]  # before the marker: a signal sent on seeing it is always counted after
    with contextlib.suppress(OSError):
        os.write(2, f"smajoint: moment {name}\n".encode())
    if name in os.environ.get(PAUSE_ENV, "").split(",") and not in_worker():  # a worker only marks it
        until = time.monotonic() + PAUSE_LIMIT_S
        while _life["signals"] == seen and time.monotonic() < until:
            time.sleep(0.002)


def count_signal() -> None:
    """A handler outside this module (the entry point's) saw a signal: it ends a :func:`moment`'s pause."""
    _life["signals"] += 1


def ever_installed() -> bool:
    """Whether :func:`install` has run in this process (the command has begun)."""
    return _life["installs"] > 0


def wrote_anything() -> bool:
    """Whether any writer (a :func:`deferred` block) has begun in this process."""
    return _life["wrote"]
