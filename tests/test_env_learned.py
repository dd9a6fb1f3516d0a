"""A learned policy file (smajoint_mj/envs/learned.py) runs as a controller on the experiments'
plant exactly as it acts in the env, and a policy that needs what a board cannot know is refused."""
from __future__ import annotations

import numpy as np
import pytest

from smajoint_mj.core.params import JointParams, ParamError
from smajoint_mj.envs.env import JointEnv
from smajoint_mj.envs.learned import LearnedController, MlpPolicy, load_policy, save_policy
from smajoint_mj.experiments.paper import run_experiment
from smajoint_mj.sim.plant import SimPlant

CONFIG = {"observer": True, "history": 4, "history_stride": 5, "normalize": True}


def random_policy(dim: int, seed: int = 0) -> MlpPolicy:
    rng = np.random.default_rng(seed)
    sizes = [dim, 16, 16, 2]
    w = [rng.normal(0, 1 / np.sqrt(a), (b, a)) for a, b in zip(sizes, sizes[1:])]
    b = [rng.normal(0, 0.1, n) for n in sizes[1:]]
    return MlpPolicy(w, b, ["Tanh", "Tanh", "Identity"])


def test_the_controller_moves_the_plant_as_the_policy_moves_the_env(tmp_path):
    env = JointEnv(reference="staircase", episode_s=6.0, random_start=False, **CONFIG)
    policy = random_policy(env.observation_space.shape[0])
    path = save_policy(tmp_path / "policy.npz", policy, CONFIG, {"algo": "test"})
    loaded, cfg, meta = load_policy(path)
    assert cfg == CONFIG and meta == {"algo": "test"}
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(loaded(obs), policy(obs))
    theta = [obs[0] * 90.0]  # normalised: angles / 90 deg
    for _ in range(600):
        obs, *_ = env.step(policy(obs)[0])  # float64, as the controller sends it
        theta.append(obs[0] * 90.0)
    p = JointParams().with_overrides({"control": {"actuation_delay_s": 0.0}})  # the env acts at once
    rec = run_experiment("step", SimPlant(p), p, duration=6.0, controller=LearnedController(path)).recording
    assert np.ptp(rec["theta_deg"]) > 1.0  # the policy does move the joint
    np.testing.assert_allclose(theta, rec["theta_deg"], atol=1e-3)  # float32 observations


def test_a_policy_a_board_cannot_run_is_refused(tmp_path):
    path = save_policy(tmp_path / "p.npz", random_policy(30), {**CONFIG, "preview_s": [0.5]})
    with pytest.raises(ParamError, match="preview_s.*cannot know"):
        LearnedController(path)
    (tmp_path / "bad.npz").write_bytes(b"not a policy")
    with pytest.raises(ParamError, match="not a policy file") as err:
        LearnedController(tmp_path / "bad.npz")
    assert "\n" not in str(err.value)
