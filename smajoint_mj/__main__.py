"""``smajoint`` (and ``python -m smajoint_mj``): the console entry point.

A signal that arrives while the command's modules are still loading (numba, MuJoCo and matplotlib
take most of a second) would otherwise raise ``KeyboardInterrupt`` inside an import and print a
traceback. Until :func:`smajoint_mj.cli.common.run_main` installs the signal policy, SIGINT,
SIGTERM and SIGHUP end the process quietly with status 130, as Ctrl-C does: nothing has been
opened or written yet, so there is nothing to flush or to leave at zero duty.
"""
from __future__ import annotations

import signal
import sys


def _quit_while_loading(signum, frame) -> None:
    raise SystemExit(130)


def main(argv: list[str] | None = None) -> int:
    for name in ("SIGINT", "SIGTERM", "SIGHUP"):
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), _quit_while_loading)
    from smajoint_mj.cli.main import main as cli_main

    return cli_main(argv)


if __name__ == "__main__":
    sys.exit(main())
