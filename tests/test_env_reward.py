"""The reward of smajoint/Joint-v0 cannot be gamed: ending early never pays, whatever the policy.

The bound (smajoint_mj/envs/core.py): each step costs at most c_max (worst_step_cost), and an
episode that ends early is charged c_max for each step it had left, the worst that any
continuation could have cost. Checked with the worst policies there are (nothing, full duty,
one side at full duty, bang-bang, uniform random) on every kind of reference.
"""
from __future__ import annotations

import numpy as np
import pytest

from smajoint_mj.core.params import ParamError
from smajoint_mj.envs import policies
from smajoint_mj.envs.core import EpisodeOver, RewardWeights, SafetyLimits, worst_step_cost
from smajoint_mj.envs.env import JointEnv
from smajoint_mj.envs.policies import WORST_POLICIES as POLICIES
from smajoint_mj.envs.policies import WORST_REFERENCES as REFERENCES
from smajoint_mj.envs.vector import JointVectorEnv


@pytest.fixture(scope="module")
def worst_policy_table():
    return policies.worst_policy_table()


@pytest.mark.slow
def test_no_early_end_beats_doing_nothing(worst_policy_table):
    t = worst_policy_table
    nothing = t["return"][:, POLICIES.index("nothing")]
    assert not t["early"][:, POLICIES.index("nothing")].any() and not t["early"][:, POLICIES.index("safe duty")].any()
    assert t["early"][:, POLICIES.index("full duty")].all()  # full duty overheats on every reference
    for r, ref in enumerate(REFERENCES):
        for p, pol in enumerate(POLICIES):
            if t["early"][r, p]:
                assert t["return"][r, p] < nothing[r], (ref, pol, t["return"][r, p], nothing[r])
    assert t["sums_ok"]  # the terms in info add up to the reward
    assert 0.0 < t["worst_ratio"] <= 1.0  # no step costs more than c_max, the bound the termination charges


def test_the_worst_step_bound():
    """c_max is each term's own bound added up: a 120 deg error, full duty on both sides, both wires at 150 degC."""
    w, s = RewardWeights(), SafetyLimits()
    assert worst_step_cost(w, s, 120.0, 0.2) == pytest.approx(0.01 * 120**2 + 0.2 + 0.1 * 2 * 40)
    env = JointEnv(reference="sine-0.1")
    env.reset(seed=0)
    from smajoint_mj.core.power import wire_power

    full_energy = 2 * float(wire_power(1.0, env.params)) * env.dt
    assert env.episodes.worst_cost[0] == pytest.approx(worst_step_cost(w, s, 120.0, full_energy))
    assert env.episodes.worst_cost[0] == pytest.approx(152.2, abs=0.1)
    for bad in ({"weights": {"energy_per_j": -1.0}}, {"safety": {"temp_c": float("nan")}}):
        with pytest.raises(ParamError, match="must be a finite number >= 0"):  # a negative cost would pay
            JointEnv(**bad)


def test_ending_early_never_beats_stopping_one_step_before():
    """Full duty on one side ends the episode in about a second. The same actions up to the step
    before, then nothing to the end (the wire cools), return more: the termination charged at least
    what the continuation cost."""
    env = JointEnv(reference="sine-0.1", random_start=False)
    full, off = np.array([1.0, -1.0], np.float32), np.array([-1.0, -1.0], np.float32)
    env.reset(seed=3)
    early, k = 0.0, 0
    while True:
        _, r, term, trunc, info = env.step(full)
        early += r
        k += 1
        if term or trunc:
            break
    assert term and info["reward_termination"] < 0 and 50 < k < 250
    with pytest.raises(EpisodeOver, match="terminated.*reset"):
        env.step(off)  # nothing is earned (or charged) past the end
    env.reset(seed=3)
    cont = sum(env.step(full)[1] for _ in range(k - 1))
    while True:
        _, r, term, trunc, _ = env.step(off)
        cont += r
        if term or trunc:
            break
    assert not term and cont > early
    assert early < -152.0 * (2000 - k)  # at least c_max for each step left


def test_running_past_the_end_raises_in_both_envs():
    env = JointEnv(reference="staircase", episode_s=0.05)
    env.reset(seed=0)
    for _ in range(5):
        *_, trunc, _ = env.step(np.zeros(2, np.float32))
    assert trunc
    with pytest.raises(EpisodeOver, match="truncated"):
        env.step(np.zeros(2, np.float32))
    with pytest.raises(EpisodeOver, match="reset"):
        JointEnv().step(np.zeros(2, np.float32))  # before any reset
    vec = JointVectorEnv(2, autoreset_mode="Disabled", episode_s=0.05)
    with pytest.raises(EpisodeOver, match="before reset"):
        vec.step(np.zeros((2, 2), np.float32))
    vec.reset(seed=0)
    for _ in range(5):
        _, _, _, trunc, _ = vec.step(np.zeros((2, 2), np.float32))
    assert trunc.all()
    with pytest.raises(EpisodeOver, match=r"sub-env\(s\) \[0, 1\].*reset_mask"):
        vec.step(np.zeros((2, 2), np.float32))
    vec.reset(options={"reset_mask": np.array([True, False])})
    with pytest.raises(EpisodeOver, match=r"\[1\]"):
        vec.step(np.zeros((2, 2), np.float32))
