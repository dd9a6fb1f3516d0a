"""Policies that act on ``Joint-v0`` observations, for N sub-environments at once, and their evaluation.

:class:`~smajoint_mj.envs.feedback.FeedbackPolicy` (the paper's antagonistic PI with a derivative
and a bias term, :mod:`smajoint_mj.envs.feedback`) is importable from here too.

:func:`rollout` runs one episode of a single env, :func:`evaluate` the same seeded episodes of
a vector env under any policy (the comparisons of scripts/learn_policy.py and
scripts/train_sb3.py), and :func:`worst_policy_table` the worst policies there are (nothing,
full duty, bang-bang, random) on every reference: the check that no early end pays.
"""
from __future__ import annotations

import numpy as np

from smajoint_mj.envs.feedback import FeedbackPolicy

__all__ = ["FeedbackPolicy", "rollout", "evaluate", "worst_policy_table", "worst_actions"]


def rollout(env, policy, seed: int | None = None, options: dict | None = None) -> dict:
    """One episode of a single env under ``policy`` (duties from observations, as
    :class:`FeedbackPolicy`, whatever the env's action space): its return and what it cost."""
    base = env.unwrapped
    if base.cfg.normalize:
        raise ValueError("rollout: a duty policy reads the angle and the reference in degrees (normalize=False)")
    obs, info = env.reset(seed=seed, options=options)
    policy.reset()
    dt = base.dt
    total, sq, energy, steps, terminated = 0.0, 0.0, 0.0, 0, False
    while True:
        obs, r, terminated, truncated, step_info = env.step(base.action_for_duties(policy(obs, dt)))
        total += r
        sq += step_info["error_deg"] ** 2
        energy += step_info["energy_j"]
        steps += 1
        if terminated or truncated:
            break
    return {"reference": info["reference"], "return": total, "rmse_deg": float(np.sqrt(sq / steps)),
            "energy_j": energy, "steps": steps, "terminated": bool(terminated)}


# --- the worst policies: what the reward must not pay for ---------------------------------------
WORST_REFERENCES = ("staircase", "sine-0.05", "sine-0.1", "random-steps", "random-sines", "random-smooth")
WORST_POLICIES = ("nothing", "safe duty", "full duty", "full left", "bang-bang", "random")


def worst_actions(obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Each policy's action for its sub-envs (row i runs WORST_POLICIES[i % len(WORST_POLICIES)]), in the
    default symmetric space: -1 = off, 0 = the safe duty, 1 = full duty."""
    n = len(obs)
    a = np.empty((n, 2))
    for p, policy in enumerate(WORST_POLICIES):
        rows = np.arange(p, n, len(WORST_POLICIES))
        if policy == "nothing":
            a[rows] = -1.0
        elif policy == "safe duty":
            a[rows] = 0.0
        elif policy == "full duty":
            a[rows] = 1.0
        elif policy == "full left":
            a[rows] = [1.0, -1.0]
        elif policy == "bang-bang":  # full duty on the side the error asks for, none on the other
            left = obs[rows, 1] > obs[rows, 0]
            a[rows] = np.where(left[:, None], [1.0, -1.0], [-1.0, 1.0])
        else:
            a[rows] = rng.uniform(-1.0, 1.0, (len(rows), 2))
    return a.astype(np.float32)


def worst_policy_table(seed: int = 100, **env_kwargs) -> dict:
    """Every policy of :data:`WORST_POLICIES` on every reference of :data:`WORST_REFERENCES`, in one
    vector env: each sub-env's first episode (its return, RMSE, whether it ended early), the largest
    step cost / c_max, whether the terms in info add up to the reward."""
    from smajoint_mj.envs.core import REWARD_TERMS
    from smajoint_mj.envs.vector import JointVectorEnv

    n = len(WORST_REFERENCES) * len(WORST_POLICIES)
    env = JointVectorEnv(n, **env_kwargs)
    env.reset(seed=seed)
    for r, ref in enumerate(WORST_REFERENCES):
        mask = np.zeros(n, bool)
        mask[r * len(WORST_POLICIES):(r + 1) * len(WORST_POLICIES)] = True
        obs, _ = env.reset(seed=[seed + i for i in range(n)], options={"reference": ref, "reset_mask": mask})
    rng = np.random.default_rng(0)
    live = np.ones(n, bool)  # in its first episode (a finished one autoresets and is ignored)
    total, ended_early, rmse = np.zeros(n), np.zeros(n, bool), np.zeros(n)
    worst_ratio, sums_ok = 0.0, True
    c_max = env.episodes.worst_cost.copy()
    while live.any():
        obs, rew, term, trunc, info = env.step(worst_actions(obs, rng))
        terms = sum(info[f"reward_{k}"] for k in REWARD_TERMS)
        sums_ok &= bool(np.allclose(terms, rew, rtol=0, atol=1e-9))
        step_cost = -(rew - info["reward_termination"])
        worst_ratio = max(worst_ratio, float((step_cost[live] / c_max[live]).max()))
        total += np.where(live, rew, 0.0)
        rmse = np.where(live, info["rmse_deg"], rmse)
        ended_early |= live & term
        live &= ~(term | trunc)
    shape = (len(WORST_REFERENCES), len(WORST_POLICIES))
    env.close()
    return {"return": total.reshape(shape), "rmse_deg": rmse.reshape(shape), "early": ended_early.reshape(shape),
            "worst_ratio": worst_ratio, "sums_ok": sums_ok}


# --- evaluation: any policy, the same episodes ----------------------------------------------------
def evaluate(make_policy, seeds, env_kwargs: dict, duties: bool = False) -> dict[str, np.ndarray]:
    """Each seed's first episode in one vector env (sub-env i seeded ``seeds[i]``), under the policy
    ``make_policy(n)`` returns: ``policy(obs (n, dim), dt) -> (n, 2)`` actions, or duties when
    ``duties`` (converted by the env's ``action_for_duties``, so any action space serves). The
    episode a seed draws (plant, reference, start) does not depend on the observation or action
    options, so policies with different ``env_kwargs`` meet the same episodes. Returns each
    episode's return, tracking RMSE (deg) and whether it ended early."""
    from smajoint_mj.envs.vector import JointVectorEnv

    n = len(seeds)
    env = JointVectorEnv(n, **env_kwargs)
    policy = make_policy(n)
    obs, _ = env.reset(seed=[int(s) for s in seeds])
    total, rmse, early, live = np.zeros(n), np.zeros(n), np.zeros(n, bool), np.ones(n, bool)
    while live.any():  # a finished sub-env autoresets on its next step: ignored from then on
        out = policy(obs, env.dt)
        obs, r, term, trunc, info = env.step(env.action_for_duties(out) if duties else out)
        total += np.where(live, r, 0.0)
        rmse = np.where(live, info["rmse_deg"], rmse)
        early |= live & term
        live &= ~(term | trunc)
    env.close()
    return {"return": total, "rmse_deg": rmse, "terminated": early}
