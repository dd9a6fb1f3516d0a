"""The build backend: setuptools' own, plus one file at the root of every wheel it builds.

``smajoint_gym_hook.pth`` makes ``gymnasium.make("smajoint/Joint-v0")`` work with nothing
imported first (gymnasium 1.x loads no plugin entry points; see ``smajoint_mj/gym_hook.py``).
setuptools installs no root-level .pth from a package, so :func:`build_wheel` and
:func:`build_editable` (``pip install .`` and ``pip install -e .``) add it to the wheel that
setuptools built, with its line in the wheel's RECORD (so ``pip uninstall`` removes it too).
Everything else is :mod:`setuptools.build_meta` unchanged. pyproject.toml names this module
(``[build-system] backend-path = ["build_backend"]``).
"""
from __future__ import annotations

import base64
import hashlib
import importlib.util
import os
import zipfile
from pathlib import Path

from setuptools import build_meta as _setuptools
from setuptools.build_meta import *  # noqa: F403 (the hooks this module does not change)

PTH_NAME = "smajoint_gym_hook.pth"
ROOT = Path(__file__).resolve().parent.parent
HOOK = ROOT / "smajoint_mj" / "gym_hook.py"


def pth_text() -> str:
    """The .pth line, made by ``smajoint_mj/gym_hook.py`` from its own source (loaded by path:
    the build environment cannot import the package)."""
    spec = importlib.util.spec_from_file_location("_smajoint_gym_hook_build", HOOK)
    hook = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hook)
    return hook.pth_line(HOOK.read_text(encoding="utf-8"))


def _record_hash(data: bytes) -> str:
    """The RECORD form of a file's hash (PEP 376 / the wheel spec: urlsafe base64, no padding)."""
    return "sha256=" + base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()


def add_pth(wheel: Path, name: str = PTH_NAME, text: str | None = None) -> None:
    """Rewrite ``wheel`` with ``name`` at its root and the matching RECORD line."""
    data = (text if text is not None else pth_text()).encode()
    tmp = wheel.with_suffix(".tmp")
    with zipfile.ZipFile(wheel) as src, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
        record = next(i for i in src.infolist() if i.filename.endswith(".dist-info/RECORD"))
        for item in src.infolist():
            if item.filename in (record.filename, name):
                continue
            dst.writestr(item, src.read(item))
        dst.writestr(name, data)
        lines = [line for line in src.read(record).decode().splitlines() if line and not line.startswith(name + ",")]
        lines.insert(len(lines) - 1 if lines and lines[-1].startswith(record.filename + ",") else len(lines),
                     f"{name},{_record_hash(data)},{len(data)}")
        dst.writestr(record, "\n".join(lines) + "\n")
    os.replace(tmp, wheel)


def build_wheel(wheel_directory, config_settings=None, metadata_directory=None):
    name = _setuptools.build_wheel(wheel_directory, config_settings, metadata_directory)
    add_pth(Path(wheel_directory) / name)
    return name


def build_editable(wheel_directory, config_settings=None, metadata_directory=None):
    name = _setuptools.build_editable(wheel_directory, config_settings, metadata_directory)
    add_pth(Path(wheel_directory) / name)
    return name
