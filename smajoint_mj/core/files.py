"""Files: reading one the user names (one line for what is wrong), and writing one whole or not at all.

A file must be a regular file (a FIFO would block, /dev/zero never ends), at most
:data:`MAX_BYTES`, and UTF-8 text (a UTF-8 byte-order mark is accepted: editors on Windows
write one). Anything else is refused with one line naming the file and the problem.
"""
from __future__ import annotations

import codecs
import contextlib
import os
import stat
from pathlib import Path

from smajoint_mj.core import signals

MAX_BYTES = 1_000_000  # a parameter or calibration file is a few hundred bytes

_UTF16_32 = {codecs.BOM_UTF32_LE: "UTF-32", codecs.BOM_UTF32_BE: "UTF-32",
             codecs.BOM_UTF16_LE: "UTF-16", codecs.BOM_UTF16_BE: "UTF-16"}


def read_text(path: str | Path, what: str, error: type[Exception] = ValueError) -> str:
    """The text of ``path`` (a ``what``, e.g. "parameter file"), or ``error`` with one line."""
    path = Path(path)
    try:
        st = path.stat()  # never blocks, unlike opening a FIFO
    except OSError as err:
        raise error(f"{path}: cannot read {what} ({err.strerror})") from None
    if stat.S_ISDIR(st.st_mode):
        raise error(f"{path}: cannot read {what} (Is a directory)")
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{path}: not a regular file (a FIFO, a device or a socket); give a {what} on disk")
    if st.st_size > MAX_BYTES:
        raise error(f"{path}: {st.st_size} bytes is too big for a {what} (at most {MAX_BYTES} bytes)")
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_BYTES + 1)
    except OSError as err:
        raise error(f"{path}: cannot read {what} ({err.strerror})") from None
    for bom, name in _UTF16_32.items():  # UTF-32-LE's mark starts like UTF-16-LE's: longest first
        if data.startswith(bom):
            raise error(f"{path}: the {what} is {name} text; save it as UTF-8")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise error(f"{path}: not UTF-8 text (byte 0x{data[err.start]:02x} at offset {err.start}); "
                    f"is it a {what}?") from None


@contextlib.contextmanager
def atomic_path(path: Path):
    """A temporary path beside ``path`` (same suffix, so writers that go by it still work); renamed
    to ``path`` when the block ends without an error, removed otherwise."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        yield tmp
        if tmp.exists():
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text_atomic(path: Path, text: str) -> None:
    with signals.deferred(), atomic_path(path) as tmp:
        tmp.write_text(text)
