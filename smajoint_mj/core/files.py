"""Files: reading one the user names (one line for what is wrong), and writing one whole or not at all.

Every file a user hands in (parameters, controller gains, a calibration, the env's policy
parameters, a run's CSV) is read here. It must be a regular file (a FIFO would block, /dev/zero
never ends), at most :data:`MAX_BYTES` (:data:`MAX_LOG_BYTES` for a run's CSV), and UTF-8 text (a
UTF-8 byte-order mark is accepted: editors on Windows write one). :func:`read_toml`,
:func:`read_json` and :func:`read_csv` parse it, and every failure of the parser (bad syntax,
nesting that would exhaust the stack, a number too long to convert) is one line naming the file:
the ``error`` the caller gives (its command turns it into exit status 2).
"""
from __future__ import annotations

import codecs
import contextlib
import os
import stat
import sys
from pathlib import Path
from typing import Any

from smajoint_mj.core import signals

MAX_BYTES = 1_000_000  # a parameter or calibration file is a few hundred bytes
MAX_LOG_BYTES = 100_000_000  # a run's CSV: ~1.5 MB per minute at 10 ms, so about an hour of a run
MAX_REASON_CHARS = 120  # of a parser's own message, in the one line

_UTF16_32 = {codecs.BOM_UTF32_LE: "UTF-32", codecs.BOM_UTF32_BE: "UTF-32",
             codecs.BOM_UTF16_LE: "UTF-16", codecs.BOM_UTF16_BE: "UTF-16"}


def read_text(path: str | Path, what: str, error: type[Exception] = ValueError, max_bytes: int = MAX_BYTES) -> str:
    """The text of ``path`` (a ``what``, e.g. "parameter file"), or ``error`` with one line."""
    path = Path(path)
    try:
        st = path.stat()  # never blocks, unlike opening a FIFO
    except OSError as err:
        raise error(f"{path}: cannot read {what} ({err.strerror})") from None
    except ValueError:  # an embedded NUL in the name
        raise error(f"{_short(path)}: cannot read {what} (not a file name)") from None
    if stat.S_ISDIR(st.st_mode):
        raise error(f"{path}: cannot read {what} (Is a directory)")
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{path}: not a regular file (a FIFO, a device or a socket); give a {what} on disk")
    if st.st_size > max_bytes:
        raise error(f"{path}: {st.st_size} bytes is too big for a {what} (at most {max_bytes} bytes)")
    try:
        with open(path, "rb") as f:
            data = f.read(max_bytes + 1)
    except OSError as err:
        raise error(f"{path}: cannot read {what} ({err.strerror})") from None
    if len(data) > max_bytes:  # it grew since the stat
        raise error(f"{path}: more than {max_bytes} bytes is too big for a {what}")
    for bom, name in _UTF16_32.items():  # UTF-32-LE's mark starts like UTF-16-LE's: longest first
        if data.startswith(bom):
            raise error(f"{path}: the {what} is {name} text; save it as UTF-8")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise error(f"{path}: not UTF-8 text (byte 0x{data[err.start]:02x} at offset {err.start}); "
                    f"is it a {what}?") from None


def unreadable(err: BaseException) -> str:
    """Why a parser gave up on a value, in a few words: nested too deeply (the stack), a number
    too long to convert (Python's limit on integer digits), or the parser's own first line."""
    if isinstance(err, RecursionError):
        return "nested too deeply"
    if isinstance(err, MemoryError):
        return "too large to hold"
    text = str(err).strip()
    if "integer string conversion" in text:
        return f"a number of more than {sys.get_int_max_str_digits()} digits"
    first = text.splitlines()[0] if text else type(err).__name__
    return first if len(first) <= MAX_REASON_CHARS else first[:MAX_REASON_CHARS] + "..."


def parse_toml(text: str, where: str, what: str, error: type[Exception] = ValueError) -> dict[str, Any]:
    """``tomllib.loads(text)``, its failures as one line starting with ``where``."""
    import tomllib

    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise error(f"{where}: not valid TOML ({unreadable(err)})") from None
    except (RecursionError, ValueError, MemoryError) as err:
        raise error(f"{where}: not a {what} ({unreadable(err)})") from None


def read_toml(path: str | Path, what: str, error: type[Exception] = ValueError) -> dict[str, Any]:
    """The TOML file ``path`` as a dict (:func:`read_text`'s guards), or ``error`` with one line."""
    return parse_toml(read_text(path, what, error), str(path), what, error)


def read_json(path: str | Path, what: str, error: type[Exception] = ValueError) -> Any:
    """The JSON file ``path`` (:func:`read_text`'s guards), or ``error`` with one line."""
    import json

    text = read_text(path, what, error)
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        raise error(f"{path}: not valid JSON ({err.msg}, line {err.lineno})") from None
    except (RecursionError, ValueError, MemoryError) as err:
        raise error(f"{path}: not a {what} ({unreadable(err)})") from None


def read_csv(path: str | Path, what: str, error: type[Exception] = ValueError,
             max_bytes: int = MAX_LOG_BYTES) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of the CSV file ``path`` (:func:`read_text`'s guards; the header's names
    stripped), or ``error`` with one line. An empty file is refused; rows are as the file has them."""
    import csv
    import io

    text = read_text(path, what, error, max_bytes)
    try:
        reader = csv.reader(io.StringIO(text, newline=""))
        header = next(reader, None)
        rows = list(reader)
    except (csv.Error, MemoryError) as err:
        raise error(f"{path}: not a CSV file ({unreadable(err)})") from None
    if not header:
        raise error(f"{path}: empty file, not a {what}")
    return [h.strip() for h in header], rows


def _short(path) -> str:
    text = repr(str(path))
    return text if len(text) <= MAX_REASON_CHARS else text[:MAX_REASON_CHARS] + "..."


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
