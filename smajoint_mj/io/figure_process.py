"""A run's figure drawn by a process that imported matplotlib while the run went on.

matplotlib's import costs a process ~0.5 s of CPU, as much as drawing the figure, and more than
the physics of a short run; done one after the other they are most of ``smajoint step``'s life.
On a machine with a second core, a process is forked at the start of a command that draws one
(:func:`start_early`, from the entry point's first lines, for the shipped experiments; else
:func:`take`, before the model is built): it imports the figure module, draws a small figure once
(matplotlib's first draw loads fonts and caches) and waits; :meth:`FigureProcess.draw` hands it
the finished run and waits for its PNG. Not the study executor's pool (:mod:`smajoint_mj.studies`):
that starts its workers at the first task, this one exists to start before there is one.

The forked process ignores SIGINT, SIGTERM and SIGHUP: the command owns the signal policy and
still wants its figure after a Ctrl-C (the partial run is written whole). It ends when the command
hands it a run or closes the pipe (the command ended, or died; a command that never hands it a
run kills it), and never runs the command's exit handlers (``os._exit``) nor holds the command's
stdout and stderr (a caller reading them to their end does not wait for it). Where it cannot help or cannot run (no ``fork``, one core, other threads
already running, whose locks a fork could copy half-held), or if it died, the figure is drawn in the
command's own process: the same function, the same PNG.
"""
from __future__ import annotations

import os
import pickle
import signal
import sys
import threading
import traceback
from pathlib import Path

_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")
# The shipped commands that draw a simulated run's figure (cmd_experiment, cmd_design_sweep; a test
# keeps this list equal to the parser's): the entry point starts the process for them before it
# imports anything else. A command not listed still gets one, a little later, from take().
EARLY_COMMANDS = frozenset({"open-loop", "step", "sine", "single-step", "disturbance", "bandwidth", "excite",
                            "design-sweep"})
_early: dict[str, FigureProcess | None] = {"process": None}


class FigureProcess:
    """A forked process waiting to draw one run's figure (:func:`start` makes one)."""

    def __init__(self) -> None:
        task_r, self._task_w = os.pipe()
        self._reply_r, reply_w = os.pipe()
        # The three signals are blocked across the fork, so that none reaches the child before it
        # ignores them (a pending one is then discarded); the command gets its own when it unblocks.
        sigs = {getattr(signal, name) for name in _SIGNALS}
        old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
        try:
            pid = os.fork()
            if pid == 0:  # the child: never returns
                os.close(self._task_w)
                os.close(self._reply_r)
                _serve(task_r, reply_w, old_mask)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
        os.close(task_r)
        os.close(reply_w)
        self.pid = pid
        self.failure = ""  # the child's traceback, if it could not draw
        self.handed = False  # a run was handed over: close() waits for the PNG, else kills

    def draw(self, run, path: Path) -> bool:
        """Have the process draw ``run`` into ``path``; True if it did (then it has exited)."""
        if self.pid is None:
            return False
        self.handed = True
        try:
            _write_all(self._task_w, pickle.dumps((run, str(path)), protocol=pickle.HIGHEST_PROTOCOL))
            os.close(self._task_w)
            self._task_w = None
            reply = _read_all(self._reply_r)
        except OSError:  # the process died before or while it was handed the run
            reply = b""
        self.close()
        if reply != b"ok":
            self.failure = reply.decode(errors="replace")
            return False
        return True

    def close(self) -> None:
        """End the process (it sees the pipe close) and reap it; idempotent."""
        for fd in (self._task_w, self._reply_r):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._task_w = self._reply_r = None
        if self.pid is not None:
            try:
                if not self.handed:  # nothing to draw: no need to let it finish its imports
                    os.kill(self.pid, signal.SIGKILL)
                os.waitpid(self.pid, 0)
            except ChildProcessError:
                pass
            self.pid = None


def start() -> FigureProcess | None:
    """A :class:`FigureProcess`, or None where it cannot help (see the module's docstring)."""
    if not hasattr(os, "fork") or sys.platform != "linux" or (os.cpu_count() or 1) < 2:
        return None
    if threading.active_count() > 1:
        return None
    try:
        return FigureProcess()
    except OSError:  # no process or pipe to spare: draw here
        return None


def start_early(argv: list[str]) -> None:
    """From the entry point: start the process now if ``argv`` is a listed command that will draw."""
    if argv and argv[0] in EARLY_COMMANDS and not {"--no-figure", "-h", "--help"} & set(argv):
        _early["process"] = start()


def take() -> FigureProcess | None:
    """The command's figure process: the one started early, else a new one (or None)."""
    process, _early["process"] = _early["process"], None
    return process if process is not None else start()


def discard() -> None:
    """From the entry point, once the command is done: end an early process no command took."""
    process, _early["process"] = _early["process"], None
    if process is not None:
        process.close()


def draw(run, path: Path, process: FigureProcess | None = None) -> None:
    """``run``'s figure into ``path``: by ``process`` if there is one and it could, else here."""
    if process is not None and process.draw(run, path):
        return
    from smajoint_mj.io.figures import plot_run

    plot_run(run, path)


def _serve(task_r: int, reply_w: int, mask) -> None:
    code = 0
    try:
        for name in _SIGNALS:
            signal.signal(getattr(signal, name), signal.SIG_IGN)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        devnull = os.open(os.devnull, os.O_RDWR)
        for fd in (0, 1, 2):  # not the command's terminal or pipes: a reader of them waits for the command only
            os.dup2(devnull, fd)
        import smajoint_mj.io.figures as figures  # the import this process exists to take off the run

        figures.warm_up()

        data = _read_all(task_r)
        if data:
            run, path = pickle.loads(data)
            figures.plot_run(run, Path(path))
            _write_all(reply_w, b"ok")
    except BaseException:  # noqa: BLE001 - anything: the command draws the figure itself
        try:
            _write_all(reply_w, traceback.format_exc().encode())
        except OSError:
            pass
        code = 1
    finally:
        os._exit(code)


def _read_all(fd: int) -> bytes:
    chunks = []
    while True:
        chunk = os.read(fd, 1 << 20)
        if not chunk:
            return b"".join(chunks)
        chunks.append(chunk)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]
