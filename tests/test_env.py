"""smajoint/Joint-v0: the gymnasium API, determinism, domain randomisation, reward, safety, and
the vector env against N single envs."""
from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import smajoint_mj.envs  # noqa: F401  (registers smajoint/Joint-v0)
from controllers.pi import AntagonisticPI
from smajoint_mj.cli.main import main
from smajoint_mj.core.params import JointParams, ParamError
from smajoint_mj.envs import ENV_ID
from smajoint_mj.envs.core import DEFAULT_RANDOMIZATION, RewardWeights, reward, violation
from smajoint_mj.envs.env import JointEnv
from smajoint_mj.envs.policies import FeedbackPolicy
from smajoint_mj.envs.vector import JointVectorEnv
from smajoint_mj.experiments.paper import run_experiment
from smajoint_mj.sim.plant import SimPlant

ROOT = Path(__file__).resolve().parent.parent


def test_check_env_and_spaces():
    env = gym.make(ENV_ID, episode_s=0.5)
    check_env(env.unwrapped)
    assert env.observation_space.dtype == np.float32 and env.observation_space.shape == (14,)  # 2 + 3 x history 4
    assert env.action_space.dtype == np.float32 and env.action_space.shape == (2,)
    assert (env.action_space.low == -1).all() and (env.action_space.high == 1).all()  # symmetric (SB3's advice)
    names = env.unwrapped.observation_names
    assert names[:2] == ["theta_deg", "theta_ref_deg"] and names[-1] == "duty_right_prev4"
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    priv = gym.make(ENV_ID, privileged=True, fan_action=True, history=2).unwrapped  # a spec: render modes checked too
    assert priv.observation_space.shape == (2 + 3 * 2 + 7,) and priv.action_space.shape == (3,)
    assert priv.observation_names[-7:] == ["temp_left_c", "temp_right_c", "xi_left", "xi_right",
                                           "stress_left_mpa", "stress_right_mpa", "theta_true_deg"]
    check_env(priv)
    o, _ = JointEnv(privileged=True, random_start=False).reset(seed=1)
    assert o[-7] == pytest.approx(20.0, abs=1e-4) and o[-5] == 1.0  # a cold start is at T_0 (Table 2), martensite


def _episode(env, seed, steps=120):
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [obs]
    for _ in range(steps):
        obs, r, term, trunc, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        out.append(np.append(obs, r))
        if term or trunc:
            break
    return info, out


def test_fixed_seed_gives_the_same_episode():
    env = JointEnv(reference="random", randomize=True, episode_s=2.0)
    info_a, a = _episode(env, 7)
    info_b, b = _episode(env, 7)
    assert info_a == info_b and len(a) == len(b)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    info_c, c = _episode(env, 8)
    assert info_c["randomized"] != info_a["randomized"]  # another seed, another plant


def test_domain_randomisation_changes_the_plant_in_range():
    ranges = {"drive.supply_voltage_v": (4.0, 5.0), "wire.prestress_mpa": (30.0, 70.0)}
    env = JointEnv(reference="sine-0.1", randomize=ranges, privileged=True, action="duty", random_start=False)
    heat = []
    for seed in range(5):
        _, info = env.reset(seed=seed)
        drawn = info["randomized"]
        for key, (lo, hi) in ranges.items():
            assert lo <= drawn[key] <= hi
        assert env.params.drive.supply_voltage_v == drawn["drive.supply_voltage_v"]
        assert env.plant.joint.state.stress[0] == pytest.approx(drawn["wire.prestress_mpa"] * 1e6)
        for _ in range(30):
            obs, *_ = env.step(np.array([0.6, 0.0], np.float32))
        heat.append((drawn["drive.supply_voltage_v"], obs[-7]))  # left wire temperature after 0.3 s
    heat.sort()
    temps = [t for _, t in heat]
    assert temps == sorted(temps) and temps[-1] > temps[0] + 1.0  # a higher supply heats faster (Eq. 9, 19)
    # the defaults are documented and valid
    env = JointEnv(randomize=True)
    _, info = env.reset(seed=3)
    assert set(info["randomized"]) == set(DEFAULT_RANDOMIZATION)


@pytest.mark.parametrize("ranges, match", [
    ({"wire.prestress_mpa": (-10.0, 50.0)}, "must be >= 0|outside the parameter.s bounds"),
    ({"wire.length_mm": (20.0, 80.0)}, "stable limit"),  # at dt = 2 ms a 20 mm wire needs < 1.8 ms
    ({"wire.nonsense": (0.0, 1.0)}, "unknown key"),
    ({"wire.prestress_mpa": (60.0, 40.0)}, "lo <= hi"),
    ({"wire.wiring": (0.0, 1.0)}, "only numeric"),
])
def test_bad_randomisation_ranges(ranges, match):
    # dt = 2 ms: the slaved default's 0.5 ms is stable for every wire the bounds allow (5 mm: 0.9 ms)
    coarse = JointParams().with_overrides({"sim": {"timestep_s": 2e-3}})
    with pytest.raises(ParamError, match=match):
        JointEnv(params=coarse, randomize=ranges)


def test_range_outside_declared_bounds_is_one_line(tmp_path, capsys):
    """Where params.py declares a parameter's physical bounds (``bounds`` metadata), a range that leaves them
    is refused before anything runs."""
    import dataclasses

    field = {f.name: f for f in dataclasses.fields(JointParams().wire)}["prestress_mpa"]
    bounds = field.metadata.get("bounds")
    if bounds is None:
        pytest.skip("params.py declares no bounds for wire.prestress_mpa on this branch")
    hi = bounds[1] * 2 + 1
    with pytest.raises(ParamError, match="bounds|outside"):
        JointEnv(randomize={"wire.prestress_mpa": (bounds[0], hi)})
    assert main(["env", "--randomize", f"wire.prestress_mpa={bounds[0]}:{hi}", "--out", str(tmp_path)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_vector_env_refuses_shared_parameters():
    with pytest.raises(ParamError, match="shares this parameter"):
        JointVectorEnv(2, randomize={"joint.r2_mm": (10.0, 11.0)})
    JointEnv(randomize={"joint.r2_mm": (10.0, 11.0)}).reset(seed=0)  # the single env rebuilds its model


def test_randomisation_errors_on_the_command_line(tmp_path, capsys):
    assert main(["env", "--randomize", "wire.prestress_mpa=-5:20", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "wire.prestress_mpa" in err
    assert main(["env", "--randomize", "wire.prestress_mpa", "--out", str(tmp_path)]) == 2


def test_reward_falls_as_the_error_grows():
    w = RewardWeights()
    errors = np.array([0.0, 0.5, 2.0, 10.0, -10.0, 30.0])
    r = reward(errors, np.zeros(6), np.full((6, 2), 20.0), w)
    assert r[0] == 0.0 and (np.diff(r[:4]) < 0).all() and r[3] == r[4] == pytest.approx(-1.0)  # 0.01 / deg^2
    assert r[5] < r[3]
    # energy and heat above the limit cost; heat below it does not
    assert reward([0.0], [0.5], [[20.0, 20.0]], w)[0] == pytest.approx(-0.5)
    assert reward([0.0], [0.0], [[105.0, 109.9]], w)[0] == 0.0
    assert reward([0.0], [0.0], [[120.0, 20.0]], w)[0] == pytest.approx(-1.0)  # 10 degC over x 0.1
    assert violation([[151.0, 20.0]], [0.0]).all() and violation([[20.0, 20.0]], [95.0]).all()
    assert not violation([[140.0, 140.0]], [80.0]).any()
    # in the env: at rest at 0 deg, the staircase's 10 deg first level costs more than a sine starting at 0
    far, near = (JointEnv(reference=r, action="duty", random_start=False) for r in ("staircase", "sine-0.05"))
    far.reset(seed=0)
    near.reset(seed=0)
    zero = np.zeros(2, np.float32)
    assert far.step(zero)[1] == pytest.approx(-1.0, abs=1e-9)  # 10 deg error, no energy
    assert near.step(zero)[1] > -0.01


def test_safety_violation_terminates_and_length_truncates():
    env = JointEnv(reference="sine-0.1", privileged=True, random_start=False)
    env.reset(seed=0)
    full = np.array([1.0, -1.0], np.float32)
    steps, term = 0, False
    while not term and steps < 400:
        obs, r, term, trunc, info = env.step(full)
        steps += 1
    assert term and not trunc and info["temp_left_c"] > 150.0  # full duty heats past 150 degC
    assert 0.5 < steps * 0.01 < 2.5  # measured: 0.91 s to 151 degC at full duty
    c_max = 0.01 * 120.0**2 + 0.1 * 2 * 40.0  # + the full-duty energy of a step
    assert info["reward_termination"] < -c_max * (2000 - steps)  # the violation costs c_max per remaining step
    env = JointEnv(reference="staircase", episode_s=0.2)
    env.reset(seed=0)
    flags = [env.step(np.zeros(2, np.float32))[2:4] for _ in range(20)]
    assert flags[-1] == (False, True) and not any(t or u for t, u in flags[:-1])


def test_env_is_the_experiments_plant():
    """The paper's PI through the env moves the joint exactly as `smajoint step` does (10 s), without
    the board's sample-to-pin latency (an env action acts at once)."""
    p = JointParams().with_overrides({"control": {"actuation_delay_s": 0.0}})
    rec = run_experiment("step", SimPlant(p), p, duration=10.0).recording
    env = JointEnv(reference="staircase", episode_s=10.0, action="duty", random_start=False)
    obs, _ = env.reset(seed=0)
    pi = AntagonisticPI(0.125, 0.0004)  # Section 4.3
    theta = [obs[0]]
    for _ in range(1000):
        obs, *_ = env.step(np.array(pi.update(float(obs[1]), float(obs[0]), 0.01), np.float32))
        theta.append(obs[0])
    np.testing.assert_allclose(theta, rec["theta_deg"], atol=1e-4)  # float32 observations
    # and FeedbackPolicy with kd = bias = 0 is that PI
    pol, pi = FeedbackPolicy(0.3, 0.1), AntagonisticPI(0.3, 0.1)
    for ref, th in [(10.0, 0.0), (10.0, 3.0), (-5.0, 8.0), (0.0, 0.0)]:
        np.testing.assert_allclose(pol(np.array([th, ref]), 0.01), pi.update(ref, th, 0.01), atol=1e-12)


def test_vector_env_equals_single_envs():
    n = 4
    kw = dict(reference="random", episode_s=0.5, randomize=True, privileged=True)
    vec = JointVectorEnv(n, **kw)
    singles = gym.vector.SyncVectorEnv([lambda: JointEnv(**kw) for _ in range(n)])
    ov, iv = vec.reset(seed=11)
    os_, is_ = singles.reset(seed=11)
    np.testing.assert_array_equal(ov, os_)
    assert list(iv["reference"]) == list(is_["reference"])
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(130):  # 50-step episodes: two autoresets on the way
        a = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        rv, rs = vec.step(a), singles.step(a)
        worst = max(worst, float(np.abs(rv[0] - rs[0]).max()))
        np.testing.assert_allclose(rv[1], rs[1], atol=1e-6)
        np.testing.assert_array_equal(rv[2], rs[2])
        np.testing.assert_array_equal(rv[3], rs[3])
    assert worst < 1e-6  # measured 4e-11: the batched model's constraint solve differs in the last digits
    # the same through gymnasium's own constructor
    envs = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", episode_s=0.2)
    assert isinstance(envs.unwrapped, JointVectorEnv) and envs.observation_space.shape == (3, 14)
    envs.reset(seed=0)
    assert envs.step(np.zeros((3, 2), np.float32))[1].shape == (3,)


def test_render_rgb_array():
    env = JointEnv(render_mode="rgb_array", reference="staircase")
    env.reset(seed=0)
    try:
        frame = env.render()
    except RuntimeError as err:  # no headless OpenGL on this machine
        pytest.skip(str(err))
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8 and frame.std() > 5
    for _ in range(50):  # 0.5 s of full duty: the joint turns before the wire reaches 150 degC
        env.step(np.array([1.0, -1.0], np.float32))
    assert np.abs(env.render().astype(int) - frame).sum() > 0  # the joint turned
    env.close()


@pytest.mark.slow
def test_rrd_recording(tmp_path):
    env = JointEnv(reference="staircase", episode_s=0.3, rrd=tmp_path / "env.rrd")
    env.reset(seed=0)
    while not env.step(np.array([0.5, -1.0], np.float32))[3]:
        pass
    env.close()
    assert (tmp_path / "env-000.rrd").stat().st_size > 10_000


def test_env_command(tmp_path, capsys):
    assert main(["env", "--reference", "sine-0.1", "--duration", "2", "--episodes", "2", "--out", str(tmp_path)]) == 0
    lines = (tmp_path / "episodes.csv").read_text().splitlines()
    assert len(lines) == 3 and lines[0].startswith("episode,reference,return,rmse_deg")
    ret = float(lines[1].split(",")[2])
    assert -50.0 < ret < 0.0 and math.isfinite(ret)
