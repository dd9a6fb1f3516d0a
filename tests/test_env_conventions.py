"""smajoint/Joint-v0 as learning libraries expect it: dt and render_fps, the registered time limit,
gymnasium's checker without a warning, checked actions, the symmetric action space and its safe
zero, seeds, reset options, a randomised start, and the observation options (observer, history
stride, preview, time left, normalisation) checked against what they claim to be."""
from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import smajoint_mj.envs  # noqa: F401  (registers smajoint/Joint-v0)
from smajoint_mj.core.params import ParamError
from smajoint_mj.envs import ENV_ID, MAX_EPISODE_STEPS
from smajoint_mj.envs.core import OBS_SCALES, safe_duty
from smajoint_mj.envs.env import JointEnv
from smajoint_mj.envs.references import make_reference
from smajoint_mj.envs.vector import JointVectorEnv
from smajoint_mj.experiments.paper import staircase

OPTIONS = {"observer": True, "preview_s": (0.5, 5.0), "history": 3, "history_stride": 5, "time_left": True}


def test_dt_render_fps_and_the_registered_time_limit():
    env = gym.make(ENV_ID)
    assert env.unwrapped.dt == pytest.approx(0.01) and env.metadata["render_fps"] == 100  # a video plays in real time
    slow = JointEnv(params={"control": {"period_s": 0.02}})
    assert slow.dt == pytest.approx(0.02) and slow.metadata["render_fps"] == 50
    assert JointEnv.metadata["render_fps"] == 100  # the instance's own, the class's untouched
    assert gym.spec(ENV_ID).max_episode_steps == MAX_EPISODE_STEPS == 6000  # the 60 s staircase
    env = gym.make(ENV_ID, reference="staircase", random_start=False)
    env.reset(seed=0)
    for k in range(1, 6001):  # the env's own end and the TimeLimit's fall on the same step
        _, _, term, trunc, _ = env.step(-np.ones(2, np.float32))
        assert not term and trunc == (k == 6000)
    vec = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", episode_s=0.5,
                       max_episode_steps=20)  # make_vec's limit reaches the vector env too
    vec.reset(seed=0)
    truncs = [vec.step(np.zeros((2, 2), np.float32))[3].all() for _ in range(20)]
    assert truncs == [False] * 19 + [True]


@pytest.mark.parametrize("kwargs", [{}, OPTIONS, {"normalize": True, "fan_action": True}, {"action": "duty"},
                                    {"residual": "pi", "normalize": True, "observer": True}])
def test_gymnasium_check_env_without_a_warning(kwargs):
    env = gym.make(ENV_ID, episode_s=1.0, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)


@pytest.mark.parametrize("bad, match", [
    (None, "None"), ([0.0], r"shape \(1,\)"), ([0.0, 0.0, 0.0], r"shape \(3,\)"), ([[0.0, 0.0]], r"shape \(1, 2\)"),
    ([np.nan, 0.0], "non-finite"), ([np.inf, 0.0], "non-finite"), ([1.5, 0.0], "outside"), ([0.0, -1.01], "outside"),
    (["a", "b"], "not an array of numbers"),
])
def test_a_bad_action_is_one_line(bad, match):
    env = JointEnv(episode_s=1.0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match) as err:
        env.step(bad)
    assert "\n" not in str(err.value)
    vec = JointVectorEnv(2, episode_s=1.0)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2,\), expected \(2, 2\)"):
        vec.step(np.zeros(2))
    with pytest.raises(ValueError, match="outside"):
        vec.step(np.array([[0.0, 0.0], [0.0, 2.0]]))


def test_the_symmetric_zero_is_a_duty_that_stays_below_a_s():
    """Action 0 applies safe_duty (about 0.2, not 0.5); -1 and 1 are off and full duty. Held for
    60 s on a plant with half the design's convection, the zero keeps both wires below A_s
    (Table 2: 80 degC, plus the pre-stress's shift) and the joint where it was."""
    assert 0.1 < safe_duty(JointEnv().params) < 0.3
    env = JointEnv(reference="staircase", privileged=True, random_start=False,
                   params={"thermal": {"h0_forced_w_m2_c": 40.0}})
    env.reset(seed=0)
    for a, duty in ((-1.0, 0.0), (1.0, 1.0), (0.0, env.zero_duty)):
        env.step(np.full(2, a, np.float32))
        assert env.plant.joint.wires.duty == pytest.approx([duty, duty], abs=1 / 255)
    for _ in range(6000 - 3):
        obs, _, term, _, info = env.step(np.zeros(2, np.float32))
    assert not term and max(info["temp_left_c"], info["temp_right_c"]) < 80.0
    assert abs(info["theta_true_deg"]) < 0.5
    # the inverse map sends a duty to the action that applies it
    for d in (0.0, 0.05, env.zero_duty, 0.6, 1.0):
        a = env.action_for_duties(np.array([d, d]))
        assert np.all(np.abs(a) <= 1.0)
        env.reset(seed=0)
        env.step(a)
        assert env.plant.joint.wires.duty == pytest.approx([d, d], abs=1 / 255)


def test_seeds_reset_options_and_the_random_start():
    env = JointEnv(privileged=True)
    o1, _ = env.reset(seed=np.int64(3))
    o2, _ = env.reset(seed=3)
    np.testing.assert_array_equal(o1, o2)
    vec = JointVectorEnv(2)
    np.testing.assert_array_equal(vec.reset(seed=np.int64(3))[0], vec.reset(seed=3)[0])
    for bad in (0, -1.0, float("nan"), "x", True):
        with pytest.raises(ParamError, match="episode_s must be a positive number"):
            env.reset(seed=0, options={"episode_s": bad})
    with pytest.raises(ParamError, match="unknown"):
        env.reset(options={"episode": 3})
    firsts = []
    for seed in range(20):
        obs, _ = env.reset(seed=seed)
        assert np.any(obs[:-7] != 0.0)  # not all zeros (the duty history holds the start's duties)
        held = obs[env.observation_names.index("duty_left_prev1")]
        temp = obs[env.observation_names.index("temp_left_c")]
        assert 0.0 <= held <= env.zero_duty and 20.0 <= temp < 60.0  # warm, well below A_s
        firsts.append(obs)
    assert len({o.tobytes() for o in firsts}) == 20
    cold, _ = JointEnv(random_start=False).reset(seed=0)
    assert not cold.any()  # the paper's cold start, on request


def test_is_success_is_the_episodes_rmse_under_the_threshold():
    """Doing nothing on the staircase's first level (10 deg, Fig. 9) misses by 10 deg RMSE: a
    success under a 15 deg threshold, not under 5 deg; the RMSE in info is the episode's so far."""
    for threshold, success in ((15.0, True), (5.0, False)):
        env = JointEnv(reference="staircase", episode_s=2.0, success_rmse_deg=threshold)
        env.reset(seed=0)
        sq = []
        for _ in range(200):
            *_, info = env.step(-np.ones(2, np.float32))
            sq.append(info["error_deg"] ** 2)
            assert info["rmse_deg"] == pytest.approx(np.sqrt(np.mean(sq)))
            assert info["is_success"] == (info["rmse_deg"] <= threshold)
        assert info["rmse_deg"] == pytest.approx(10.0, abs=0.1) and info["is_success"] == success
    with pytest.raises(ParamError, match="success_rmse_deg"):
        JointEnv(success_rmse_deg=0.0)


def test_observation_options_hold_what_they_name():
    env = JointEnv(reference="staircase", privileged=True, random_start=False, action="duty", **OPTIONS)
    names = env.observation_names
    assert names[2:4] == ["theta_ref_deg_in_500ms", "theta_ref_deg_in_5000ms"]
    obs, _ = env.reset(seed=0)
    assert obs[3] == pytest.approx(staircase(5.0)) and obs[3] != obs[1]  # the preview sees the first step
    rng = np.random.default_rng(1)
    thetas, gaps = [obs[0]], []
    for k in range(1, 301):
        obs, *_ = env.step(rng.uniform(0, 0.7, 2).astype(np.float32))
        thetas.append(obs[0])
        v = dict(zip(names, obs))
        for j in (1, 2, 3):  # prev<j> is j * stride steps back
            assert v[f"theta_deg_prev{j}"] == pytest.approx(thetas[max(k - 5 * j, 0)])
        assert v["time_left"] == pytest.approx((6000 - k) / 6000)
        gaps.append([v["temp_est_left_c"] - v["temp_left_c"], v["temp_est_right_c"] - v["temp_right_c"]])
    # the observer (the nominal model on the sent duties and the measured angle) follows the true
    # wires of the nominal plant through 3 s of random heating (measured: within ~1 K)
    assert np.abs(gaps).max() < 3.0 and max(v["temp_left_c"], v["temp_right_c"]) > 60.0
    # the normalised observation is the raw one, shifted and scaled as OBS_SCALES says
    raw_env, norm_env = (JointEnv(reference="random", normalize=z, **OPTIONS) for z in (False, True))
    raw, _ = raw_env.reset(seed=4)
    norm, _ = norm_env.reset(seed=4)
    for name, x, y in zip(raw_env.observation_names, raw, norm):
        offset, scale = OBS_SCALES[name.split("_", 1)[0]]
        assert y == pytest.approx((x - offset) / scale, abs=1e-5), name
    assert norm_env.observation_space.contains(norm)
    _, ref = make_reference("staircase", np.random.default_rng(0), 60.0)
    assert ref(5.0) == staircase(5.0)
