"""The build backend: setuptools' own, plus two files at the root of every wheel it builds.

``smajoint_gym_hook.pth`` and the module it imports, ``smajoint_gym_hook.py`` (a copy of
``smajoint_mj/gym_hook.py``), make ``gymnasium.make("smajoint/Joint-v0")`` work with nothing
imported first (gymnasium 1.x loads no plugin entry points; see that module). setuptools installs
nothing at the root of site-packages from a package, so :func:`build_wheel` and
:func:`build_editable` (``pip install .`` and ``pip install -e .``) add both files to the wheel
that setuptools built, with their lines in the wheel's RECORD (so ``pip uninstall`` removes them).
:func:`build_wheel` also copies the MJCF model (the top-level ``models/``) into the wheel as
``smajoint_mj/models/`` (an editable install reads the checkout's). Everything else is
:mod:`setuptools.build_meta` unchanged. pyproject.toml names this module
(``[build-system] backend-path = ["build_backend"]``).
"""
from __future__ import annotations

import base64
import hashlib
import os
import zipfile
from pathlib import Path

from setuptools import build_meta as _setuptools
from setuptools.build_meta import *  # noqa: F403 (the hooks this module does not change)

MODULE = "smajoint_gym_hook"
PTH_NAME = f"{MODULE}.pth"
ROOT = Path(__file__).resolve().parent.parent
HOOK = ROOT / "smajoint_mj" / "gym_hook.py"
# site.py runs a .pth line that starts with "import"; the rest is plain code. A missing or broken
# module must not even print site's "Error processing line" at every start: hence the try.
PTH_LINE = (f'import sys; exec("try:\\n import {MODULE}\\nexcept Exception:\\n pass\\n'
            f'else:\\n {MODULE}.install()")\n')


def hook_files() -> dict[str, bytes]:
    """The files the wheel gets at its root: the .pth line, and the hook module it imports."""
    header = (b"# A copy of smajoint_mj/gym_hook.py, installed by build_backend/smajoint_build.py:"
              b" edit that file, then reinstall.\n")
    return {PTH_NAME: PTH_LINE.encode(), f"{MODULE}.py": header + HOOK.read_bytes()}


def _record_hash(data: bytes) -> str:
    """The RECORD form of a file's hash (PEP 376 / the wheel spec: urlsafe base64, no padding)."""
    return "sha256=" + base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()


def add_files(wheel: Path, files: dict[str, bytes] | None = None) -> None:
    """Rewrite ``wheel`` with ``files`` (default: :func:`hook_files`) and their RECORD lines."""
    files = hook_files() if files is None else files
    tmp = wheel.with_suffix(".tmp")
    with zipfile.ZipFile(wheel) as src, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
        record = next(i for i in src.infolist() if i.filename.endswith(".dist-info/RECORD"))
        for item in src.infolist():
            if item.filename != record.filename and item.filename not in files:
                dst.writestr(item, src.read(item))
        lines = [line for line in src.read(record).decode().splitlines()
                 if line and line.split(",", 1)[0] not in files]
        at = len(lines) - 1 if lines and lines[-1].startswith(record.filename + ",") else len(lines)
        for name, data in files.items():
            dst.writestr(name, data)
            lines.insert(at, f"{name},{_record_hash(data)},{len(data)}")
            at += 1
        dst.writestr(record, "\n".join(lines) + "\n")
    os.replace(tmp, wheel)


def model_files() -> dict[str, bytes]:
    """The MJCF model (``models/``, a top-level folder, not a package) as ``smajoint_mj/models/``
    in a wheel: an installed package finds it there (``smajoint_mj.sim.model.models_dir``)."""
    return {f"smajoint_mj/models/{f.name}": f.read_bytes() for f in sorted((ROOT / "models").iterdir())
            if f.is_file() and f.suffix in (".xml", ".md")}


def build_wheel(wheel_directory, config_settings=None, metadata_directory=None):
    name = _setuptools.build_wheel(wheel_directory, config_settings, metadata_directory)
    add_files(Path(wheel_directory) / name, {**hook_files(), **model_files()})
    return name


def build_editable(wheel_directory, config_settings=None, metadata_directory=None):
    name = _setuptools.build_editable(wheel_directory, config_settings, metadata_directory)
    add_files(Path(wheel_directory) / name)
    return name
