"""A run's figure drawn by a process that imported matplotlib while the run went on.

matplotlib's import costs a process ~0.5 s of CPU, as much as drawing the figure, and more than
the physics of a short run; done one after the other they are most of ``smajoint step``'s life.
On a machine with a second core, :func:`start` forks a process at the start of a command (before
the model is built) that imports the figure module and waits; :meth:`FigureProcess.draw` hands it
the finished run and waits for its PNG. Not the study executor's pool (:mod:`smajoint_mj.studies`):
that starts its workers at the first task, this one exists to start before there is one.

The forked process ignores SIGINT, SIGTERM and SIGHUP: the command owns the signal policy and
still wants its figure after a Ctrl-C (the partial run is written whole). It ends when the command
hands it a run or closes the pipe (the command ended, or died), and never runs the command's exit
handlers (``os._exit``). Where it cannot help or cannot run (no ``fork``, one core, other threads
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

    def draw(self, run, path: Path) -> bool:
        """Have the process draw ``run`` into ``path``; True if it did (then it has exited)."""
        if self.pid is None:
            return False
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
        import smajoint_mj.io.figures as figures  # the import this process exists to take off the run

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
