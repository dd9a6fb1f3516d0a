"""``smajoint env``: episodes of ``smajoint/Joint-v0`` under the paper's PI (or given gains).

    smajoint env --reference staircase
    smajoint env --reference random --episodes 5 --randomize default --randomize wire.prestress_mpa=30:70

Prints each episode's return (the environment's reward, summed), RMSE and energy, and writes
``episodes.csv`` and ``summary.json``: the baseline a learned policy has to beat.
"""
from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

from smajoint_mj.cli.common import UserError, add_param_options, command_group, load_params, number, out_dir

POLICY_KEYS = ("kp", "ki", "kd", "bias")


@command_group(order=30)
def register(sub) -> None:
    p = sub.add_parser("env", help="episodes of the gymnasium environment smajoint/Joint-v0 under the paper's PI")
    p.add_argument("--reference", default="random",
                   help="staircase, sine-<Hz>, random-steps, random-sines, random-smooth or random (default)")
    p.add_argument("--episodes", type=number("--episodes", lo=1, inclusive_lo=True, integer=True), default=3)
    p.add_argument("--seed", type=number("--seed", lo=0, hi=2**32 - 1, inclusive_lo=True, integer=True), default=0)
    p.add_argument("--duration", type=number("--duration"), help="episode length in s (default: the reference's)")
    p.add_argument("--randomize", action="append", default=[], metavar="SECTION.KEY=LO:HI|default",
                   help="randomise a parameter per episode (repeatable); 'default' adds the documented ranges")
    p.add_argument("--policy-params", type=Path, metavar="FILE.toml",
                   help="kp, ki, kd, bias of the feedback policy (as scripts/learn_policy.py writes them)")
    p.add_argument("--rrd", type=Path, metavar="FILE", help="write each episode as a rerun recording")
    p.add_argument("--out", type=Path, help="output folder (default: a new folder under runs/)")
    add_param_options(p)
    p.set_defaults(handler=cmd_env)


def parse_randomize(items: list[str]) -> dict:
    from smajoint_mj.envs.core import DEFAULT_RANDOMIZATION

    out: dict = {}
    for item in items:
        if item == "default":
            out.update(DEFAULT_RANDOMIZATION)
            continue
        key, sep, spec = item.partition("=")
        lo, colon, hi = spec.partition(":")
        try:
            if not (sep and colon):
                raise ValueError
            out[key.strip()] = (float(lo), float(hi))
        except ValueError:
            raise UserError(f"--randomize expects section.key=lo:hi or default, got '{item}'") from None
    return out


def load_policy_params(path: Path | None) -> dict | None:
    if path is None:
        return None
    from smajoint_mj.core.files import read_toml

    data = read_toml(path, "policy parameter file", UserError)
    data = data.get("policy", data)
    if not isinstance(data, dict):
        raise UserError(f"{path}: 'policy' must be a table of {', '.join(POLICY_KEYS)}")
    bad = [k for k in data if k not in POLICY_KEYS or isinstance(data[k], bool) or not isinstance(data[k], (int, float))]
    if bad:
        raise UserError(f"{path}: '{bad[0]}' is not a number among {', '.join(POLICY_KEYS)}")
    return {k: float(v) for k, v in data.items()}


def cmd_env(args) -> int:
    from smajoint_mj.envs.core import check_name
    from smajoint_mj.envs.env import JointEnv
    from smajoint_mj.envs.policies import FeedbackPolicy, rollout

    params = load_params(args)
    try:
        check_name(args.reference)
    except ValueError as err:
        raise UserError(str(err)) from None
    gains = load_policy_params(args.policy_params)
    env = JointEnv(params=params, reference=args.reference, episode_s=args.duration,
                   randomize=parse_randomize(args.randomize), rrd=args.rrd)
    policy = FeedbackPolicy(**gains) if gains else FeedbackPolicy.paper(args.reference)
    rows = []
    try:
        for k in range(args.episodes):
            rows.append({"episode": k, **rollout(env, policy, seed=args.seed + k)})
    finally:
        env.close()
    out = out_dir(args, "env")
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "episodes.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    mean = sum(r["return"] for r in rows) / len(rows)
    (out / "summary.json").write_text(json.dumps({
        "reference": args.reference, "policy": gains or "paper PI", "seed": args.seed, "episodes": rows,
        "mean_return": mean}, indent=2) + "\n")
    print(f"{'episode':>7s}  {'reference':14s} {'return':>10s} {'rmse_deg':>9s} {'energy_j':>9s}  terminated")
    for r in rows:
        print(f"{r['episode']:7d}  {r['reference']:14s} {r['return']:10.2f} {r['rmse_deg']:9.3f} "
              f"{r['energy_j']:9.2f}  {'yes' if r['terminated'] else 'no'}")
    print(f"mean return {mean:.2f} over {len(rows)} episode(s); wrote {out}/", file=sys.stdout)
    return 0
