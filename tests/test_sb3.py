"""Stable-baselines3 through the adapter (smajoint_mj/envs/sb3.py): SB3's own checks, its VecEnv
conventions against SB3's DummyVecEnv of single envs, and a short PPO training on the batched env.

The tests need stable-baselines3 and torch (``pip install -e '.[rl]'``). Where they are missing
they skip with one reason; with ``SMAJOINT_REQUIRE_SB3=1`` (CI installs them) they fail instead,
so that they cannot skip unnoticed.
"""
from __future__ import annotations

import importlib.util
import os
import warnings

import gymnasium as gym
import numpy as np
import pytest

import smajoint_mj.envs  # noqa: F401  (registers smajoint/Joint-v0)
from smajoint_mj.envs import ENV_ID
from smajoint_mj.envs.env import JointEnv

SB3_REASON = "needs stable-baselines3 and torch (pip install torch==2.13.0, then pip install -e '.[rl]')"


def require_sb3() -> None:
    """Skip (one reason) where stable-baselines3 or torch is missing; fail under SMAJOINT_REQUIRE_SB3=1."""
    missing = [m for m in ("stable_baselines3", "torch") if importlib.util.find_spec(m) is None]
    if not missing:
        return
    if os.environ.get("SMAJOINT_REQUIRE_SB3") == "1":
        pytest.fail(f"SMAJOINT_REQUIRE_SB3=1 but {SB3_REASON}; missing: {', '.join(missing)}", pytrace=False)
    pytest.skip(SB3_REASON)


@pytest.fixture(autouse=True)
def _needs_sb3():
    require_sb3()


def test_sb3_check_env_passes_without_warnings():
    from stable_baselines3.common.env_checker import check_env

    for kwargs in ({}, {"observer": True, "preview_s": (0.5, 1.0), "history": 8, "history_stride": 25,
                        "time_left": True, "normalize": True}, {"residual": "pi", "normalize": True}):
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # any warning fails the test
            check_env(gym.make(ENV_ID, **kwargs))


def test_the_adapter_is_a_dummy_vec_env_of_single_envs():
    """Same seed, same actions: the same observations, rewards, dones and infos as SB3's own
    DummyVecEnv of N JointEnv, through autoresets (30-step episodes, randomised plants)."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from smajoint_mj.envs.sb3 import JointSB3VecEnv

    n, kw = 4, dict(reference="random", episode_s=0.3, randomize=True)
    ours, theirs = JointSB3VecEnv(n, **kw), DummyVecEnv([lambda: JointEnv(**kw) for _ in range(n)])
    _same_transitions(ours, theirs, n)
    # full duty ends episodes early (a wire above 150 degC): done, but not a time limit
    kw = dict(reference="sine-0.1", episode_s=3.0, random_start=False)  # cold: the first end at ~0.9 s
    ours, theirs = JointSB3VecEnv(2, **kw), DummyVecEnv([lambda: JointEnv(**kw) for _ in range(2)])
    ours.seed(0)
    theirs.seed(0)
    np.testing.assert_array_equal(ours.reset(), theirs.reset())
    ended = 0
    for _ in range(150):
        full = np.ones((2, 2), np.float32)
        ours.step_async(full)
        theirs.step_async(full)
        (o1, r1, d1, i1), (o2, r2, d2, i2) = ours.step_wait(), theirs.step_wait()
        np.testing.assert_allclose(o1, o2, atol=1e-5)
        np.testing.assert_allclose(r1, r2, rtol=1e-6)
        np.testing.assert_array_equal(d1, d2)
        for a, b, done in zip(i1, i2, d1):
            assert a["TimeLimit.truncated"] is False and b["TimeLimit.truncated"] is False
            assert ("terminal_observation" in a) == bool(done)
            if done:
                np.testing.assert_allclose(a["terminal_observation"], b["terminal_observation"], atol=1e-5)
                assert a["reward_termination"] < -1e4  # charged for the steps left
        ended += int(d1.sum())
    assert ended == 2  # once each: the second episode is still warming up at step 150


def _same_transitions(ours, theirs, n):
    from stable_baselines3.common.vec_env import VecEnv

    assert isinstance(ours, VecEnv) and ours.num_envs == n
    assert ours.observation_space == theirs.observation_space and ours.action_space == theirs.action_space
    ours.seed(5)
    theirs.seed(5)
    oa, ob = ours.reset(), theirs.reset()
    assert oa.shape == (n, 14) and oa.dtype == np.float32
    np.testing.assert_array_equal(oa, ob)
    rng = np.random.default_rng(0)
    dones_seen = 0
    for _ in range(100):
        act = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        ours.step_async(act)
        theirs.step_async(act)
        (o1, r1, d1, i1), (o2, r2, d2, i2) = ours.step_wait(), theirs.step_wait()
        assert o1.shape == (n, 14) and r1.shape == (n,) and d1.dtype == bool and len(i1) == n
        np.testing.assert_allclose(o1, o2, atol=1e-5)
        np.testing.assert_allclose(r1, r2, atol=1e-6)
        np.testing.assert_array_equal(d1, d2)
        for a, b in zip(i1, i2):
            assert a["TimeLimit.truncated"] == b["TimeLimit.truncated"]
            assert ("terminal_observation" in a) == ("terminal_observation" in b)
            if "terminal_observation" in b:
                np.testing.assert_allclose(a["terminal_observation"], b["terminal_observation"], atol=1e-5)
            assert {k: v for k, v in a.items() if k not in ("terminal_observation",)}.keys() >= \
                set(b) - {"terminal_observation"}
        dones_seen += int(d1.sum())
    assert dones_seen == 3 * n  # 100 steps of 30-step episodes: three ends each, all truncations
    ours.close()


@pytest.mark.slow
def test_ppo_trains_through_the_adapter(tmp_path):
    """A few thousand steps of PPO (a small net) on 16 batched joints: rollouts collected, the
    policy updated, episodes counted by SB3's monitor, a policy that acts in the action space."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    from smajoint_mj.envs.sb3 import JointSB3VecEnv

    torch.set_num_threads(1)
    venv = VecMonitor(JointSB3VecEnv(16, reference="random", episode_s=1.0, randomize=True))
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=256, n_epochs=2, seed=0, device="cpu",
                policy_kwargs={"net_arch": [16, 16]})
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=3072)
    assert model.num_timesteps == 3072
    assert any(not torch.equal(a, b) for a, b in zip(before, model.policy.parameters()))  # trained
    assert len(model.ep_info_buffer) >= 16  # 100-step episodes, 192 steps per joint: every joint ended one
    assert all(np.isfinite(e["r"]) and e["l"] == 100 for e in model.ep_info_buffer)
    obs = venv.reset()
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (16, 2) and np.all(np.abs(action) <= 1.0)
    model.save(tmp_path / "ppo")
    assert (tmp_path / "ppo.zip").stat().st_size > 1000
    venv.close()


@pytest.mark.parametrize("algo", ["PPO", "SAC"])
def test_the_exported_policy_acts_as_sb3_predicts(tmp_path, algo):
    """policy.npz (numpy only) gives model.predict(obs, deterministic=True)'s actions."""
    import stable_baselines3

    from smajoint_mj.envs.learned import load_policy
    from smajoint_mj.envs.sb3 import JointSB3VecEnv, export_policy

    cfg = {"observer": True, "history": 4, "history_stride": 5, "normalize": True, "episode_s": 1.0}
    venv = JointSB3VecEnv(8, **cfg)
    model = getattr(stable_baselines3, algo)("MlpPolicy", venv, seed=0, device="cpu",
                                             policy_kwargs={"net_arch": [16, 16]})
    policy, env_config, meta = load_policy(export_policy(model, tmp_path / "policy.npz", cfg, {"algo": algo}))
    assert env_config == cfg and meta == {"algo": algo}
    venv.seed(1)
    obs = venv.reset()
    for _ in range(20):
        expected, _ = model.predict(obs, deterministic=True)
        np.testing.assert_allclose(policy(obs), expected, atol=1e-5)  # float32 torch against float64 numpy
        venv.step_async(venv.action_space.sample()[None].repeat(8, axis=0))
        obs = venv.step_wait()[0]
