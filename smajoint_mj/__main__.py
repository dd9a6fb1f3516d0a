"""``smajoint`` (and ``python -m smajoint_mj``): the console entry point.

From this module's first lines until the process has exited, SIGINT, SIGTERM and SIGHUP never
meet the default disposition (docs/errors-signals.md has what each moment leaves):

- while the command's modules load (MuJoCo and the command's own: a few tenths of a second), before
  :func:`smajoint_mj.cli.common.run_main` installs the signal policy: one line, exit 130; nothing
  has been opened or written, so there is nothing to flush or to leave at zero duty;
- while the command runs: the policy of :mod:`smajoint_mj.core.signals`;
- once the command has returned its status, through interpreter shutdown: the signal is noted.
  The last exit handler (registered first, so it runs after every other one, when every thread
  has been joined) ignores the three signals from then on, says in one line that the command had
  finished, and ends the process with 130 (a failure's status, 1 or 2, stands). Python itself
  would restore the default dispositions there and could be killed while it tears its modules down.
"""
from __future__ import annotations

import signal
import sys

from smajoint_mj.core import signals

_exit = {"code": None, "late": None, "armed": False, "starting": None}


def _say(line: str) -> None:
    """One line on stderr that cannot fail (a closed terminal) nor re-enter a print in progress."""
    import os

    try:
        os.write(2, (line + "\n").encode())
    except OSError:
        pass


def _outside_command(signum, frame) -> None:
    """Before ``run_main`` installs the policy: quit (nothing written); after it: note the signal."""
    name = signal.Signals(signum).name
    signals.count_signal()
    if not signals.ever_installed():
        if _exit["starting"] is None:
            _exit["starting"] = name
            _say(f"smajoint: interrupted ({name}) while starting; nothing was written")
        raise SystemExit(130)
    _exit["late"] = _exit["late"] or name


def _last_exit_handler() -> None:
    """The process's last step: ignore the signals, say whether one came, exit with the status."""
    import os

    if not _exit["armed"]:
        return
    signals.moment("exit")
    # A signal whose C handler ran but whose Python handler has not yet: it is in the wakeup pipe.
    r, w = os.pipe()
    os.set_blocking(w, False)
    os.set_blocking(r, False)
    previous_fd = signal.set_wakeup_fd(w, warn_on_full_buffer=False)
    for sig in signals.SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
    signal.set_wakeup_fd(previous_fd)
    try:
        woke = os.read(r, 64)
    except BlockingIOError:
        woke = b""
    ours = [signal.Signals(n).name for n in woke if n in set(signals.SIGNALS)]
    late = _exit["late"] or (ours[0] if ours else None)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed terminal: the status stays what the command said
            pass
    try:  # and C's stdio (a library's printf), which os._exit would not flush
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass
    code = _exit["code"]
    if late and code in (0, 130):
        if code == 0:
            _say(f"smajoint: interrupted ({late}) while exiting; the command had finished and its results "
                 "are complete")
        code = 130
    os._exit(code if isinstance(code, int) else 1)


def _install() -> None:
    if _exit["armed"]:
        return
    _exit["armed"] = True
    for sig in signals.SIGNALS:
        signal.signal(sig, _outside_command)
    import atexit

    atexit.register(_last_exit_handler)  # the first registered runs last


def main(argv: list[str] | None = None) -> int:
    """The process entry point (``smajoint``): run the command, return its status (the process's
    exit is :func:`_last_exit_handler`'s). Call it only as a process's entry point."""
    _install()
    try:
        from smajoint_mj.io import figure_process  # os, pickle, signal: nothing heavy

        # a command that draws a figure: matplotlib starts loading in a forked process right now
        figure_process.start_early(sys.argv[1:] if argv is None else list(argv))
        signals.moment("start")
        from smajoint_mj.cli.main import main as cli_main

        code = cli_main(argv)
    except BaseException as err:
        if _exit["starting"]:  # the signal while loading (possibly inside a C extension's import)
            code = 130
        elif isinstance(err, SystemExit):
            code = err.code if isinstance(err.code, int) else (0 if err.code is None else 1)
        else:
            _exit["code"] = 1  # an uncaught error: Python prints its traceback, then the exit handler runs
            raise
    finally:
        if "smajoint_mj.io.figure_process" in sys.modules:  # one a failed command never took
            sys.modules["smajoint_mj.io.figure_process"].discard()
    _exit["code"] = code
    return code


if __name__ == "__main__":
    sys.exit(main())
