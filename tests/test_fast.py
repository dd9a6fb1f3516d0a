"""The compiled stepping path gives exactly the trajectory of the one-call-per-step Python path,
on both stepping schemes (the slaved default and the full 3-DOF reference)."""
from __future__ import annotations

import numpy as np
import pytest

from smajoint_mj.core.params import JointParams
from smajoint_mj.sim import fast
from smajoint_mj.sim.joint import SimJoint

SCHEMES = {"slaved": {"scheme": "slaved"}, "full": {"scheme": "full", "timestep_s": 2e-4}}


@pytest.mark.parametrize("scheme", SCHEMES)
def test_compiled_path_is_bit_identical_to_python_path(scheme):
    if scheme == "full" and not fast.AVAILABLE:
        pytest.skip("numba or libmujoco not found")
    joints = {}
    for mode in ("compiled", "python"):
        j = SimJoint(JointParams().with_overrides({"sim": {"stepping": mode, **SCHEMES[scheme]}}))
        assert j.compiled == (mode == "compiled")
        for duty_left, duty_right, seconds in [(1.0, 0.0, 0.6), (0.0, 0.4, 0.3), (0.2, 0.0, 0.3)]:
            j.advance(seconds, duty_left, duty_right, fan=seconds != 0.3)
        joints[mode] = j
    a, b = joints["compiled"], joints["python"]
    assert a.time_s == pytest.approx(1.2)
    assert abs(a.theta_rad) > 0.3  # it really moved
    np.testing.assert_array_equal(a.data.qpos, b.data.qpos)
    np.testing.assert_array_equal(a.data.qvel, b.data.qvel)
    np.testing.assert_array_equal(a.state.array, b.state.array)
