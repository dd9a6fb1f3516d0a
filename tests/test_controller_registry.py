"""The controller registry: names, default gains, range checks and the gains file, one line per error."""
from __future__ import annotations

import math

import numpy as np
import pytest

from controllers import AntagonisticPI, OpenLoopPulse
from controllers import registry as R


def test_defaults_of_each_controller():
    pi = R.make_controller("pi")
    assert isinstance(pi, AntagonisticPI)
    assert (pi.left.kp, pi.left.ki) == (0.3, 0.1)  # Section 4.4's tracking gains
    assert pi.left.kc == pytest.approx(0.1 / 0.3) and pi.right.kc == pytest.approx(0.1 / 0.3)  # kC = kI / kP
    assert R.make_controller("pi", {"kc": 0.05}).right.kc == 0.05
    pulse = R.make_controller("pulse")
    assert isinstance(pulse, OpenLoopPulse)
    assert (pulse.on_time_s, pulse.duty, pulse.side) == (2.0, 1.0, "left")  # Section 4.2
    other = R.make_controller("pulse", {"side": 1, "duty": 0.5, "on_time_s": 0.3})
    assert (other.on_time_s, other.duty, other.side) == (0.3, 0.5, "right")


def test_check_fills_defaults_and_converts_to_float():
    got = R.spec("pi").check({"kp": 2})
    assert got["kp"] == 2.0 and isinstance(got["kp"], float) and got["ki"] == 0.1 and math.isnan(got["kc"])
    with pytest.raises(R.ControllerParamError) as err:  # without an origin the line starts at the key
        R.spec("pulse").check({"duty": 2.0})
    assert str(err.value) == "'duty' = 2.0 is outside [0, 1]"


@pytest.mark.parametrize("gains, message", [
    ({"kd": 1.0}, "'kd' is not a parameter of controller 'pi' (known: kp, ki, kc)"),
    ({"kp": True}, "'kp' must be a number, got True"),
    ({"kp": "1"}, "'kp' must be a number, got '1'"),
    ({"kp": -0.1}, "'kp' = -0.1 is outside [0, 100]"),
    ({"ki": 101}, "'ki' = 101 is outside [0, 100]"),
    ({"kp": math.nan}, "'kp' = nan is outside [0, 100]"),
    ({"kp": math.inf}, "'kp' = inf is outside [0, 100]"),
])
def test_bad_gains_give_one_line(gains, message):
    with pytest.raises(R.ControllerParamError) as err:
        R.make_controller("pi", gains)
    assert str(err.value) == message
    with pytest.raises(R.ControllerParamError) as err:
        R.make_controller("pi", gains, origin="gains.toml")
    assert str(err.value) == f"gains.toml: {message}"


def test_range_edges_are_allowed():
    assert R.make_controller("pi", {"kp": 0.0, "ki": 100.0}).left.ki == 100.0
    assert R.make_controller("pulse", {"duty": 1.0, "side": 0.0}).duty == 1.0


def test_unknown_controller_names_the_known_ones():
    with pytest.raises(R.ControllerParamError) as err:
        R.spec("pid")
    assert str(err.value) == f"unknown controller 'pid' (known: {', '.join(R.CONTROLLERS)})"
    assert {"pi", "pulse"} <= set(R.CONTROLLERS)


def test_register_refuses_a_second_entry_of_a_name():
    spec = R.ControllerSpec("test-zero", "always off", lambda params=None: OpenLoopPulse(duty=0.0), {})
    try:
        assert R.register(spec) is spec and R.spec("test-zero") is spec
        assert R.make_controller("test-zero").duty == 0.0
        with pytest.raises(ValueError, match="controller 'test-zero' is already registered"):
            R.register(spec)
    finally:
        R.CONTROLLERS.pop("test-zero", None)
    with pytest.raises(ValueError, match="controller 'pi' is already registered"):
        R.register(R.spec("pi"))


def test_load_gains_flat_table_and_controller_section(tmp_path):
    flat = tmp_path / "flat.toml"
    flat.write_text("kp = 0.6\nki = 0.5\n")
    assert R.load_gains(flat) == {"kp": 0.6, "ki": 0.5}
    tuned = tmp_path / "tuned.toml"  # what `smajoint tune` writes; the BOM some editors add is allowed
    tuned.write_bytes("\ufeff[controller]\nname = 'pi'\nkp = 1.2\n".encode())
    assert R.load_gains(tuned) == {"kp": 1.2}


@pytest.mark.parametrize("content, message", [
    (None, "cannot read controller parameter file (No such file or directory)"),
    ("kp = = 1\n", "not valid TOML"),
    (b"\xff\xfe kp", "the controller parameter file is UTF-16 text"),
])
def test_load_gains_errors_are_one_line(tmp_path, content, message):
    path = tmp_path / "g.toml"
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content)
    with pytest.raises(R.ControllerParamError) as err:
        R.load_gains(path)
    text = str(err.value)
    assert text.startswith(f"{path}: {message}") and "\n" not in text
    if content == "kp = = 1\n":
        assert text == f"{path}: not valid TOML (Invalid value (at line 1, column 6))"  # the parser's words


def test_load_gains_of_a_folder(tmp_path):
    with pytest.raises(R.ControllerParamError) as err:
        R.load_gains(tmp_path)
    assert str(err.value) == f"{tmp_path}: cannot read controller parameter file (Is a directory)"


def test_the_pi_with_one_gain_set_per_batched_variant_equals_one_pi_per_variant():
    # smajoint tune passes arrays of gains: kc defaults to kI / kP per variant, 0 where kP = 0,
    # and an explicit kc is kept; a scalar gain is broadcast over the variants
    kp, ki = np.array([0.3, 1.2, 0.0, 0.6]), 0.5
    kc = np.array([np.nan, np.nan, np.nan, 4.0])
    batched = R.CONTROLLERS["pi"].make(None, kp=kp, ki=ki, kc=kc)
    np.testing.assert_array_equal(batched.left.kc, [0.5 / 0.3, 0.5 / 1.2, 0.0, 4.0])
    np.testing.assert_array_equal(batched.left.kp, kp)
    np.testing.assert_array_equal(batched.right.ki, [0.5] * 4)
    singles = [R.CONTROLLERS["pi"].make(None, kp=float(p), ki=ki, kc=float(c)) for p, c in zip(kp, kc)]
    assert singles[0].left.kc == pytest.approx(0.5 / 0.3) and singles[3].left.kc == 4.0
    errors = [12.0, 3.0, -4.0, 0.5, -20.0, 8.0]
    for e in errors:  # the same law, saturation and back-calculation on every variant
        left, right = batched.update(e, 0.0, 0.01)
        for i, s in enumerate(singles):
            l1, r1 = s.update(e, 0.0, 0.01)
            assert left[i] == pytest.approx(l1, abs=1e-12) and right[i] == pytest.approx(r1, abs=1e-12)
    scalar = R.CONTROLLERS["pi"].make(None, kp=0.3, ki=0.1)
    assert not isinstance(scalar.left.kp, np.ndarray) and scalar.left.kc == pytest.approx(0.1 / 0.3)


def test_the_model_based_controllers_get_the_design_model_and_their_gains():
    from smajoint_mj.core.params import JointParams

    design = JointParams().with_overrides({"wire.length_mm": 100.0})
    c = R.make_controller("cascade", {"kp": 3.0}, params=design)
    assert c.si.length == pytest.approx(0.1) and float(c.kp) == 3.0
    b = R.make_controller("bias-pi", {"kp": 0.6, "ki": 0.2}, params=design)
    assert b.si.length == pytest.approx(0.1) and (b.pi.left.kp, b.pi.left.ki) == (0.6, 0.2)
    assert R.make_controller("bias-pi").si.length == pytest.approx(JointParams().si().length)
    sb = R.make_controller("safe-bias-pi", {"kp": 1.5, "ki": 0.3, "conv_margin": 0.7}, params=design)
    assert sb.si.length == pytest.approx(0.1) and (sb.pi.kp, sb.pi.ki) == (1.5, 0.3)
    assert float(sb.conv_margin) == 0.7


def test_a_nan_gain_means_not_set_and_the_later_gains_still_count():
    s = R.spec("pi")
    assert math.isnan(s.check({"kc": math.nan, "kp": 0.7})["kc"]) and s.check({"kc": math.nan, "kp": 0.7})["kp"] == 0.7


def test_controller_files_name_their_controller_or_are_a_flat_table(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[controller]\nname = 'pi'\nkp = 0.6\n")
    assert R.load_controller_file(f) == ("pi", {"kp": 0.6})
    f.write_text("[controller]\nkp = 0.6\n")
    assert R.load_controller_file(f) == (None, {"kp": 0.6})
    f.write_text("kp = 0.6\nki = 0.2\n")
    assert R.load_controller_file(f) == (None, {"kp": 0.6, "ki": 0.2})
    f.write_text("[controller]\nname = 3\n")
    with pytest.raises(R.ControllerParamError, match=r"c.toml: 'name' must be a controller name, got 3"):
        R.load_controller_file(f)
    f.write_text("a = " + "[" * 2000 + "]" * 2000 + "\n")
    with pytest.raises(R.ControllerParamError, match="c.toml: not a controller parameter file \\(nested too deeply\\)"):
        R.load_controller_file(f)


@pytest.mark.parametrize("gains", [
    {"kp": 0.3, "ki": np.array([0.1, 0.2]), "kc": math.nan},
    {"kp": 0.3, "ki": 0.1, "kc": np.array([1.0, 2.0])},
    {"kp": np.array([0.0, 0.3]), "ki": 0.1, "kc": math.nan},
])
def test_any_one_array_gain_makes_a_batched_pi_without_a_division_warning(gains):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # kP = 0 must not divide by zero on the way to kc = 0
        c = R.CONTROLLERS["pi"].make(None, **gains)
    assert np.shape(c.left.kp) == np.shape(c.left.ki) == np.shape(c.left.kc) == (2,)
    left, _ = c.update(5.0, 0.0, 0.01)
    assert np.shape(left) == (2,)
