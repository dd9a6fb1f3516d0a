"""A learned policy file (smajoint_mj/envs/learned.py) runs as a controller on the experiments'
plant exactly as it acts in the env, and a policy that needs what a board cannot know is refused."""
from __future__ import annotations

import csv
import fnmatch
import tomllib
from pathlib import Path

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


def _policy_file(tmp_path):
    env = JointEnv(reference="staircase", episode_s=2.0, random_start=False, **CONFIG)
    policy = random_policy(env.observation_space.shape[0], seed=3)
    policy.biases[-1][:] = (1.0, -1.0)  # the left wire driven hard, the right one off: the joint moves
    return save_policy(tmp_path / "policy.npz", policy, CONFIG)


def _theta(folder):
    with open(folder / "step.csv", newline="") as f:
        return np.array([float(r["theta_deg"]) for r in csv.DictReader(f)])


def test_controller_takes_a_policy_file_on_the_twin_and_bad_files_are_one_line(tmp_path, capsys):
    from smajoint_mj.cli.main import main

    path = _policy_file(tmp_path)
    assert main(["step", "--duration", "2", "--no-figure", "--controller", str(path), "--out",
                 str(tmp_path / "twin")]) == 0
    theta = _theta(tmp_path / "twin")
    assert len(theta) == 201 and np.ptp(theta) > 0.5  # it ran the policy, which moves the joint
    capsys.readouterr()
    (tmp_path / "junk.npz").write_bytes(b"junk")
    for bad, needle in ((tmp_path / "none.npz", "no policy file"), (tmp_path / "junk.npz", "not a policy file")):
        assert main(["step", "--duration", "1", "--controller", str(bad), "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err
        assert needle in err and err.count("\n") == 1


@pytest.mark.avr
def test_controller_takes_a_policy_file_on_the_emulated_board(tmp_path):
    """The same policy through the real firmware in simavr (PC-side control): the board reads the
    same angle as the twin, tick for tick (hil's lockstep agreement)."""
    from smajoint_mj.cli.main import main

    path = _policy_file(tmp_path)
    for where, argv in (("twin", ["step"]), ("board", ["hil", "--emulate", "step"])):
        assert main([*argv, "--duration", "2", "--no-figure", "--controller", str(path), "--out",
                     str(tmp_path / where)]) == 0
    twin, board = _theta(tmp_path / "twin"), _theta(tmp_path / "board")
    n = min(len(twin), len(board))
    assert n > 150 and np.ptp(board) > 0.5
    assert np.sqrt(np.mean((twin[:n] - board[:n]) ** 2)) < 0.36  # within one encoder count, RMS


# --- the shipped policy: controllers/tuned/residual-pi-ppo.npz (scripts/train_sb3.py --ship) -------------
def test_the_shipped_policy_is_packaged_and_is_the_residual_of_the_pi():
    from smajoint_mj.envs.learned import SHIPPED_POLICY

    root = Path(__file__).resolve().parent.parent
    globs = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["controllers"]
    assert any(fnmatch.fnmatch(SHIPPED_POLICY.relative_to(root / "controllers").as_posix(), g) for g in globs)
    _, env, meta = load_policy(SHIPPED_POLICY)
    assert env["residual"] == "pi" and env["randomize"] is True  # trained with domain randomisation
    assert meta["steps"] > 1_000_000 and 0 < meta["train_wall_s"] < 30 * 60  # the documented run's budget


def _shipped_run(tmp_path, argv, where, duration="3", columns=("theta_deg", "theta_ref_deg")):
    from smajoint_mj.cli.main import main
    from smajoint_mj.envs.learned import SHIPPED_POLICY

    out = tmp_path / where
    assert main([*argv, "--freq", "0.1", "--duration", duration, "--no-figure", "--controller",
                 str(SHIPPED_POLICY), "--out", str(out)]) == 0
    with open(out / "sine.csv", newline="") as f:
        return {k: np.array([float(r[k]) for r in rows]) for rows in [list(csv.DictReader(f))]
                for k in columns}


def test_the_shipped_policy_runs_through_controller_on_the_twin(tmp_path):
    """`smajoint sine --controller controllers/tuned/residual-pi-ppo.npz`: it tracks the 0.1 Hz sine, and
    its correction is not zero (the trained part acts: the duties differ from the base PI's)."""
    run = _shipped_run(tmp_path, ["sine"], "twin", columns=("theta_deg", "theta_ref_deg", "duty_left", "duty_base_left"))
    assert len(run["theta_deg"]) == 301
    assert np.sqrt(np.mean((run["theta_ref_deg"] - run["theta_deg"]) ** 2)) < 5.0  # deg, a cold start included
    assert np.max(np.abs(run["duty_left"] - run["duty_base_left"])) > 0.01


@pytest.mark.avr
def test_the_shipped_policy_runs_on_the_emulated_board(tmp_path):
    """The same through the real firmware in simavr (`hil --emulate`, PC-side control): the board reads
    the twin's angle, tick for tick, within one encoder count RMS."""
    twin = _shipped_run(tmp_path, ["sine"], "twin", duration="2")
    board = _shipped_run(tmp_path, ["hil", "--emulate", "sine"], "board", duration="2")
    n = min(len(twin["theta_deg"]), len(board["theta_deg"]))
    assert n > 150 and np.ptp(board["theta_deg"]) > 0.5
    assert np.sqrt(np.mean((twin["theta_deg"][:n] - board["theta_deg"][:n]) ** 2)) < 0.36
