"""Residual control (smajoint_mj/envs/residual.py): the action corrects the paper's tracking PI.

A zero correction is the base controller exactly, in the env and through a policy file on the
twin; a correction adds ``residual_scale * a`` to the base's duty; the vector env keeps each
sub-env's base through resets; a bad configuration is one line."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import smajoint_mj.envs  # noqa: F401  (registers smajoint/Joint-v0)
from controllers.pi import AntagonisticPI
from controllers.thermal import HeatLaw
from smajoint_mj.core.params import JointParams, ParamError
from smajoint_mj.envs import ENV_ID
from smajoint_mj.envs.env import JointEnv
from smajoint_mj.envs.learned import LearnedController, MlpPolicy, save_policy
from smajoint_mj.envs.vector import JointVectorEnv
from smajoint_mj.experiments.paper import run_experiment
from smajoint_mj.sim.plant import SimPlant

RESIDUAL = {"residual": "pi", "observer": True, "history": 4, "history_stride": 5, "normalize": True}


def untrained(dim: int, seed: int = 0) -> MlpPolicy:
    """A random network whose last layer is zero, as zero_correction leaves SB3's: its output is 0."""
    rng = np.random.default_rng(seed)
    sizes = [dim, 16, 16, 2]
    w = [rng.normal(0, 1 / np.sqrt(a), (b, a)) for a, b in zip(sizes, sizes[1:])]
    b = [rng.normal(0, 0.1, n) for n in sizes[1:]]
    w[-1][:], b[-1][:] = 0.0, 0.0
    return MlpPolicy(w, b, ["Tanh", "Tanh", "Identity"])


def test_the_untrained_residual_policy_is_the_base_pi_exactly_on_the_twin(tmp_path):
    """Through a policy file on the experiments' plant: the same duties as Section 4.4's PI, bit
    for bit, so the same angle trace (guard off: the duties as the controllers gave them)."""
    dim = JointEnv(**RESIDUAL).observation_space.shape[0]
    path = save_policy(tmp_path / "policy.npz", untrained(dim), RESIDUAL)
    p = JointParams()
    runs = {}
    for name, ctrl in (("pi", AntagonisticPI.preset("tracking")), ("residual", LearnedController(path))):
        runs[name] = run_experiment("step", SimPlant(p), p, duration=8.0, controller=ctrl, guard=False).recording
    pi, res = runs["pi"], runs["residual"]
    assert np.ptp(pi["theta_deg"]) > 10.0  # the staircase's first levels: the PI moves the joint
    np.testing.assert_array_equal(res["duty_base_left"], pi["duty_left"])
    np.testing.assert_array_equal(res["duty_base_right"], pi["duty_right"])
    quantize = HeatLaw.from_params(p).quantize
    np.testing.assert_array_equal(res["duty_left"], quantize(np.asarray(pi["duty_left"])))  # + 0, on 8 bits
    np.testing.assert_array_equal(res["theta_deg"], pi["theta_deg"])


def test_a_zero_correction_in_the_env_is_the_pi_and_a_correction_adds_its_scale():
    p = JointParams().with_overrides({"control": {"actuation_delay_s": 0.0}})  # the env acts at once
    rec = run_experiment("step", SimPlant(p), p, duration=6.0, controller=AntagonisticPI.preset("tracking")).recording
    env = JointEnv(reference="staircase", episode_s=6.0, residual="pi", random_start=False)
    names = env.observation_names
    assert names[-2:] == ["duty_base_left", "duty_base_right"]
    obs, _ = env.reset(seed=0)
    theta = [obs[0]]
    for _ in range(600):
        obs, *_ = env.step(np.zeros(2, np.float32))
        theta.append(obs[0])
    np.testing.assert_allclose(theta, rec["theta_deg"], atol=1e-4)  # float32 observations
    # a correction: +a * residual_scale on the base's duty of that step, clipped to [0, 1], then 8 bits
    quantize = HeatLaw.from_params(env.params).quantize
    left, right = names.index("duty_left_prev1"), names.index("duty_base_left")
    obs, _ = env.reset(seed=0)
    for a in ([0.4, -0.2], [1.0, 1.0], [-1.0, 0.3], [0.0, -1.0]):
        base = env.episodes.base.duty[0].copy()
        obs, *_ = env.step(np.array(a, np.float32))
        want = quantize(np.clip(base + 0.25 * np.array(a, np.float32), 0.0, 1.0))
        np.testing.assert_allclose(obs[left:left + 2], want, atol=1e-7)
        assert obs[right:right + 2] == pytest.approx(env.episodes.base.duty[0], abs=1e-7)  # the next step's base
    # action_for_duties is the inverse where the correction is within its bound
    duties = np.clip(env.episodes.base.duty[0] + [0.1, -0.05], 0.0, 1.0)
    a = env.action_for_duties(duties)
    np.testing.assert_allclose(env.episodes.duties(a[None, :])[0][0], duties, atol=1e-7)


def test_the_vector_env_keeps_each_sub_envs_base_through_resets():
    """Random corrections, 30-step episodes on randomised plants: the vector env's observations
    (the base's duties among them) are a SyncVectorEnv of single envs', through autoresets."""
    n = 3
    kw = dict(reference="random", episode_s=0.3, randomize=True, residual="pi", residual_scale=0.5)
    vec = JointVectorEnv(n, **kw)
    singles = gym.vector.SyncVectorEnv([lambda: JointEnv(**kw) for _ in range(n)])
    ov, _ = vec.reset(seed=3)
    os_, _ = singles.reset(seed=3)
    np.testing.assert_array_equal(ov, os_)
    rng = np.random.default_rng(1)
    base_moved = 0.0
    for _ in range(75):
        a = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        ov, rv, *_ = vec.step(a)
        os_, rs, *_ = singles.step(a)
        np.testing.assert_allclose(ov, os_, atol=1e-6)
        np.testing.assert_allclose(rv, rs, atol=1e-9)
        base_moved = max(base_moved, float(np.abs(ov[:, -2:]).max()))
    assert base_moved > 0.05  # the base does act (its duties are in the observation)


@pytest.mark.parametrize("kwargs, match", [
    ({"residual": "pid"}, "residual must be one of pi"),
    ({"residual_gains": {"kp": 0.5}}, "residual_gains needs residual"),
    ({"residual": "pi", "residual_gains": {"kq": 0.5}}, "unknown kq"),
    ({"residual": "pi", "residual_gains": {"kp": -1.0}}, "kp must be a finite number >= 0"),
    ({"residual": "pi", "residual_scale": 0.0}, "residual_scale must be a duty"),
    ({"residual": "pi", "residual_scale": 1.5}, "residual_scale must be a duty"),
    ({"residual": "pi", "action": "duty"}, "the action is a correction"),
])
def test_a_bad_residual_configuration_is_one_line(kwargs, match):
    with pytest.raises(ParamError, match=match) as err:
        gym.make(ENV_ID, **kwargs)
    assert "\n" not in str(err.value)


def test_the_base_gains_come_from_the_configuration():
    """residual_gains replaces the tracking PI's: kp = 0 and ki = 0 with a bias is a constant duty."""
    env = JointEnv(reference="sine-0.1", episode_s=0.2, residual="pi",
                   residual_gains={"kp": 0.0, "ki": 0.0, "bias": 0.3})
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.zeros(2, np.float32))
        np.testing.assert_array_equal(env.episodes.base.duty, [[0.3, 0.3]])
