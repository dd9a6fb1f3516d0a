"""Checks of every output path and option, made before any work starts (one line each, exit 2).

A run that would fail to save its results must fail before it runs: ``--out`` must be a folder
that can be made and written (not an existing file, not the empty string), ``--rrd`` a file
whose folder can be written (not a folder), ``--connect`` a URL rerun accepts. These raise
:class:`CheckError` (this module is a leaf: it imports nothing of smajoint).
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from urllib.parse import urlsplit

CONNECT_SCHEMES = ("rerun", "rerun+http", "rerun+https")  # what rerun 0.2x's connect_grpc takes


class CheckError(Exception):
    """An output path or option that cannot work; ``run_main`` prints it as one line, exit status 2."""


def _error(message: str) -> CheckError:
    return CheckError(message)


def path_arg(flag: str):
    """An argparse type: a non-empty path (``--out ''`` would mean the working folder)."""
    def parse(text: str) -> Path:
        if not text.strip():
            raise argparse.ArgumentTypeError(f"{flag} must not be empty")
        if "\0" in text:
            raise argparse.ArgumentTypeError(f"{flag} contains a NUL character")
        return Path(text)
    return parse


def _probe(folder: Path, flag: str) -> None:
    """Say why ``folder`` could not be made and written, if it could not: a file write is tried in
    its nearest existing ancestor (nothing is left behind; the folder is made when results come)."""
    for parent in (folder, *folder.parents):
        if parent.exists():
            if not parent.is_dir():
                raise _error(f"{flag} {folder}: '{parent}' is a file, not a folder")
            try:
                with tempfile.TemporaryFile(dir=parent):
                    pass
            except OSError as err:
                raise _error(f"{flag} {folder}: cannot write in '{parent}' ({err.strerror or err})") from None
            return


def check_out_dir(folder: Path, flag: str = "--out") -> Path:
    """``folder`` is, or can be made as, a folder that can be written."""
    if folder.exists() and not folder.is_dir():
        raise _error(f"{flag} {folder}: is a file, not a folder")
    _probe(folder, flag)
    return folder


def check_out_file(path: Path, flag: str) -> Path:
    """``path`` can be written as a file: not a folder, in a folder that can be made and written."""
    if path.name in ("", ".", ".."):
        raise _error(f"{flag} {path}: not a file name")
    if path.is_dir():
        raise _error(f"{flag} {path}: is a folder, not a file")
    _probe(path.parent if str(path.parent) else Path("."), flag)
    return path


def check_connect(url: str) -> str:
    """``url`` is a rerun gRPC address: ``rerun+http://HOST:PORT/proxy``."""
    want = "e.g. rerun+http://127.0.0.1:9876/proxy"
    try:
        parts = urlsplit(url)
        port = parts.port
    except ValueError:
        raise _error(f"--connect {url}: not a URL ({want})") from None
    if parts.scheme not in CONNECT_SCHEMES:
        raise _error(f"--connect {url}: the scheme must be one of {', '.join(s + '://' for s in CONNECT_SCHEMES)} "
                     f"({want})")
    if not parts.hostname:
        raise _error(f"--connect {url}: no host ({want})")
    if port is not None and not 0 < port < 65536:
        raise _error(f"--connect {url}: port {port} is not in 1..65535")
    if parts.path.rstrip("/") != "/proxy":
        raise _error(f"--connect {url}: the path must be /proxy ({want})")
    return url


def check_viewer(args, rrd: Path | None = None) -> None:
    """The rerun options of ``args`` (``rrd`` overrides ``args.rrd``), before any work."""
    rrd = rrd if rrd is not None else getattr(args, "rrd", None)
    if getattr(args, "spawn", False) and getattr(args, "connect", None):
        raise _error("give --spawn or --connect, not both")
    if rrd is not None:
        check_out_file(rrd, "--rrd")
    if getattr(args, "connect", None) is not None:
        check_connect(args.connect)
    if getattr(args, "video", False) and not (rrd or getattr(args, "spawn", False) or getattr(args, "connect", None)):
        raise _error("--video needs --rrd, --spawn or --connect")

