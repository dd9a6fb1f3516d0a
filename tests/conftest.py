"""Shared fixtures. Tests run from the repo root; every random seed is fixed."""
from __future__ import annotations

import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture
def params():
    from smajoint_mj.params import JointParams

    return JointParams()
