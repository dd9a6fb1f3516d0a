"""Helpers for the operator page's browser tests (and scripts/operator_latency.py).

:class:`Served` runs one ``smajoint ... --serve 127.0.0.1:0`` command as a real process and
reads its stderr as it comes: the page's address is the line the command says before the run.
:func:`launch` starts Debian's chromium through playwright, with every host name but 127.0.0.1
unresolvable (the page must need nothing from the internet).
"""
from __future__ import annotations

import re
import subprocess
import sys
import threading
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
URL_LINE = re.compile(r"operator page at (http://\S+)")
# host-resolver rules: a request to any other host fails at once (as on CI, which has no internet)
LOOPBACK_ONLY = "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1"


def chromium_path() -> str:
    import shutil

    return shutil.which("chromium") or "/usr/lib/chromium/chromium"


def launch(playwright):
    return playwright.chromium.launch(executable_path=chromium_path(), args=[LOOPBACK_ONLY])


class Served:
    """``smajoint ARGS --serve 127.0.0.1:0`` running; ``url`` once it has said it (or an error
    with its stderr if it exited first)."""

    def __init__(self, *args: str, timeout_s: float = 120.0) -> None:
        code = "import sys; from smajoint_mj.cli.main import main; sys.exit(main(sys.argv[1:]))"
        self.proc = subprocess.Popen([sys.executable, "-c", code, *args, "--serve", "127.0.0.1:0"], cwd=ROOT,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.stderr_lines: list[str] = []
        self._url_said = threading.Event()
        self.url: str | None = None
        self._stdout: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self._out_reader = threading.Thread(target=lambda: self._stdout.extend(self.proc.stdout), daemon=True)
        self._out_reader.start()
        if not self._url_said.wait(timeout_s) or self.url is None:
            self.proc.kill()
            raise AssertionError("the command said no page address:\n" + "".join(self.stderr_lines))

    def _read(self) -> None:
        for line in self.proc.stderr:
            self.stderr_lines.append(line)
            m = URL_LINE.search(line)
            if m and self.url is None:
                self.url = m.group(1)
                self._url_said.set()
        self._url_said.set()  # the process ended (without saying it, if url is None)

    def wait(self, timeout_s: float = 300.0) -> int:
        """The exit status, once the process has ended and its stderr is read."""
        self.proc.wait(timeout=timeout_s)
        self._reader.join(timeout=10)
        self._out_reader.join(timeout=10)
        return self.proc.returncode

    @property
    def stdout(self) -> str:
        return "".join(self._stdout)

    @property
    def stderr(self) -> str:
        return "".join(self.stderr_lines)

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=30)
