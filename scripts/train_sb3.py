#!/usr/bin/env python3
"""Train a policy for the SMA joint with stable-baselines3 on the batched vector env, and compare
it with the paper's PI, the CMA-ES example and ``safe-bias-pi`` on plants it was not trained on.

    python scripts/train_sb3.py                                   # PPO, at most 25 min on 2 cores
    python scripts/train_sb3.py --docs docs/results/learning.md   # and the docs' results page
    python scripts/train_sb3.py --quick                           # a smoke test (about a minute)

Training: PPO (or ``--algo sac``) through :class:`smajoint_mj.envs.sb3.JointSB3VecEnv`, ``--envs``
joints in one batched model, on random references (steps, sines, smooth curves; ``--episode-s``
long) with the default domain randomisation (ambient, fan airflow, pre-stress, resistance,
supply, A_s: :data:`smajoint_mj.envs.core.DEFAULT_RANDOMIZATION`) drawn per episode. The policy
observes what a board can know, so that it also runs as a controller: the measured angle, the
reference, 8 past angles and duty pairs 0.1 s apart, and the wire-model observer's estimate
(``observer=True``), normalised; its action is the symmetric one (0 = the safe duty). Training
stops at ``--steps`` or after ``--minutes`` of wall time, whichever comes first.

Evaluation, the same episodes for every policy (:func:`smajoint_mj.envs.policies.evaluate`):
``--held-out`` random references on randomised plants from seeds the training never drew
(scripts/learn_policy.py's held-out seeds), and the paper's references on the nominal twin
(staircase, Fig. 9; sines at 0.05 and 0.1 Hz, Fig. 10-11). The paper's PI runs with the gains the
paper uses for each reference (Section 4.3, 4.4); the CMA-ES example is scripts/learn_policy.py's
result (``--cma-policy FILE``, or its search run here first); ``safe-bias-pi`` is the registry's
model-based controller at its defaults, designed on the nominal model.

Writes ``policy.npz`` (the actor in numpy, :class:`smajoint_mj.envs.learned.LearnedController`
runs it on any plant: ``run_experiment(..., controller=LearnedController("policy.npz"))``),
``model.zip`` (SB3's own), ``train.json`` (the arguments, the comparison, steps and wall time)
and, with ``--docs PAGE.md``, the results page: the comparison and the worst-policy table.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

import learn_policy  # noqa: E402  (its held-out seeds, the paper's gains per reference, its search)

# What the policy observes and how it acts: what a controller on the board can compute too.
POLICY_ENV = {"observer": True, "history": 8, "history_stride": 10, "normalize": True, "action": "symmetric"}
PAPER_REFERENCES = ("staircase", "sine-0.05", "sine-0.1")
COLUMNS = ("paper PI", "CMA-ES example", "safe-bias-pi", "SB3")


def parse(argv):
    from smajoint_mj.cli.common import Parser, UserError

    ap = Parser(prog="train_sb3.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--algo", choices=("ppo", "sac"), default="ppo")
    ap.add_argument("--steps", type=int, default=30_000_000, help="environment steps at most")
    ap.add_argument("--minutes", type=float, default=25.0, help="training wall time at most")
    ap.add_argument("--envs", type=int, default=64, help="joints in the batched training env")
    ap.add_argument("--episode-s", type=float, default=8.0, help="length of a training episode, s")
    ap.add_argument("--held-out", type=int, default=8, help="random references of the comparison")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (1: the env steps on the other core; more oversubscribe a loaded machine)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cma-policy", type=Path, metavar="FILE.toml",
                    help="the CMA-ES example's gains (scripts/learn_policy.py's policy.toml; default: run its search)")
    ap.add_argument("--quick", action="store_true", help="a smoke test: 30 k steps, short evaluations")
    ap.add_argument("--out", type=Path, default=None, help="output folder (default runs/train-sb3)")
    ap.add_argument("--docs", type=Path, metavar="PAGE.md", help="also write the results page")
    argv = list(argv)
    if "--quick" in argv:  # shorter defaults; flags given explicitly still win
        ap.set_defaults(steps=30_000, minutes=1.0, envs=16, episode_s=3.0, held_out=2, threads=1)
    try:
        args = ap.parse_args(argv)
        for name in ("steps", "envs", "held_out", "threads"):
            if getattr(args, name) < 1:
                raise UserError(f"--{name.replace('_', '-')} must be >= 1")
        for name in ("minutes", "episode_s"):
            if not getattr(args, name) > 0:
                raise UserError(f"--{name.replace('_', '-')} must be > 0")
        if args.cma_policy is not None:
            from smajoint_mj.cli.env import load_policy_params

            args.cma_gains = load_policy_params(args.cma_policy)
    except UserError as err:
        print(f"train_sb3.py: error: {err}", file=sys.stderr)
        return None
    return args


def make_model(algo: str, venv, seed: int):
    import stable_baselines3 as sb3

    if algo == "ppo":
        return sb3.PPO("MlpPolicy", venv, n_steps=256, batch_size=4096, n_epochs=5, learning_rate=3e-4,
                       gamma=0.99, gae_lambda=0.95, clip_range=0.2, ent_coef=0.0, seed=seed, device="cpu",
                       policy_kwargs={"net_arch": [64, 64], "log_std_init": -1.0}, verbose=0)
    return sb3.SAC("MlpPolicy", venv, buffer_size=1_000_000, batch_size=512, learning_starts=10_000,
                   train_freq=1, gradient_steps=1, gamma=0.99, seed=seed, device="cpu",
                   policy_kwargs={"net_arch": [64, 64]}, verbose=0)


def train(args, out: Path) -> tuple[dict, dict]:
    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecMonitor

    from smajoint_mj.envs.sb3 import JointSB3VecEnv, export_policy

    torch.set_num_threads(args.threads)
    env_config = {**POLICY_ENV, "reference": "random", "episode_s": args.episode_s, "randomize": True}
    venv = VecMonitor(JointSB3VecEnv(args.envs, **env_config))
    venv.seed(args.seed * 1000)  # sub-env streams seed*1000 + i: never learn_policy's held-out ones
    model = make_model(args.algo, venv, args.seed)
    deadline = time.perf_counter() + 60.0 * args.minutes
    t0 = time.perf_counter()

    class Progress(BaseCallback):
        def __init__(self):
            super().__init__()
            self.next_print = 0

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next_print:
                self.next_print += max(args.steps // 20, 1)
                rets = [e["r"] for e in self.model.ep_info_buffer]
                mean = f"{np.mean(rets):9.2f}" if rets else "        -"
                print(f"steps {self.num_timesteps:>10,d}  episode return (last 100) {mean}  "
                      f"({time.perf_counter() - t0:.0f} s)", flush=True)
            return time.perf_counter() < deadline

    model.learn(total_timesteps=args.steps, callback=Progress())
    wall = time.perf_counter() - t0
    info = {"algo": args.algo, "steps": int(model.num_timesteps), "train_wall_s": wall, "envs": args.envs,
            "threads": args.threads}
    model.save(out / "model.zip")
    export_policy(model, out / "policy.npz", env_config, info)
    venv.close()
    return env_config, info


def cma_gains(args, out: Path) -> dict:
    if getattr(args, "cma_gains", None):
        return args.cma_gains
    print("the CMA-ES example: scripts/learn_policy.py's search", flush=True)
    argv = ["--out", str(out / "cma"), "--jobs", "1" if args.quick else "2", "--skip-paper"]
    if learn_policy.main(argv + (["--quick"] if args.quick else [])) != 0:
        raise RuntimeError("scripts/learn_policy.py failed")
    return json.loads((out / "cma" / "learn.json").read_text())["learned"]


def compare(args, gains: dict, policy_path: Path) -> list[dict]:
    """One row per reference set: each policy's mean return and mean RMSE over its episodes."""
    from controllers.registry import make_controller
    from smajoint_mj.envs.learned import load_policy
    from smajoint_mj.envs.policies import FeedbackPolicy, evaluate

    mlp, sb3_env, _ = load_policy(policy_path)
    obs_keys = ("observer", "history", "history_stride", "normalize", "action")
    sb3_kwargs = {k: sb3_env[k] for k in obs_keys if k in sb3_env}

    def safe_bias(n):  # one controller per episode: its static model takes one reference at a time
        ctrls = [make_controller("safe-bias-pi") for _ in range(n)]  # designed on the nominal model

        def act(obs, dt):
            return np.array([c.update(float(o[1]), float(o[0]), dt) for c, o in zip(ctrls, obs)])
        return act

    sets = [(f"random x{args.held_out} (held out, randomised)",
             [learn_policy.HELD_OUT_SEED + args.seed * 1000 + m for m in range(args.held_out)],
             {"reference": "random", "episode_s": args.episode_s, "randomize": True}, "random")]
    sets += [(ref, [0], {"reference": ref, **({"episode_s": 10.0} if args.quick else {})}, ref)
             for ref in PAPER_REFERENCES]
    rows = []
    for label, seeds, kwargs, ref in sets:
        pi = learn_policy.paper_gains(ref)
        results = {
            "paper PI": evaluate(lambda n, g=pi: FeedbackPolicy(*g, n=n), seeds, kwargs, duties=True),
            "CMA-ES example": evaluate(lambda n: FeedbackPolicy(**gains, n=n), seeds, kwargs, duties=True),
            "safe-bias-pi": evaluate(safe_bias, seeds, kwargs, duties=True),
            "SB3": evaluate(lambda n: (lambda obs, dt: mlp(obs)), seeds, {**kwargs, **sb3_kwargs}),
        }
        row = {"reference": label}
        for col, r in results.items():
            row[col] = {"return": float(r["return"].mean()), "rmse_deg": float(r["rmse_deg"].mean()),
                        "ended_early": int(r["terminated"].sum())}
        rows.append(row)
        print(f"{label:40s} " + "  ".join(f"{c} {row[c]['return']:9.2f} / {row[c]['rmse_deg']:5.2f} deg"
                                          for c in COLUMNS), flush=True)
    return rows


def comparison_table(rows: list[dict]) -> str:
    from smajoint_mj.io.results_page import table

    header = ["reference", *[f"{c}: return / RMSE" for c in COLUMNS]]
    body = []
    for row in rows:
        best = max(COLUMNS, key=lambda c: row[c]["return"])
        cells = []
        for c in COLUMNS:
            cell = f"{row[c]['return']:.2f} / {row[c]['rmse_deg']:.2f} deg"
            cell += f" ({row[c]['ended_early']} ended early)" if row[c]["ended_early"] else ""
            cells.append(f"**{cell}**" if c == best else cell)
        body.append([row["reference"], *cells])
    return table(header, body)


def worst_table() -> str:
    from smajoint_mj.envs.policies import WORST_POLICIES, WORST_REFERENCES, worst_policy_table
    from smajoint_mj.io.results_page import table

    t = worst_policy_table()
    body = []
    for r, ref in enumerate(WORST_REFERENCES):
        cells = [f"{t['return'][r, p]:,.0f}" + (" (ended early)" if t["early"][r, p] else "")
                 for p in range(len(WORST_POLICIES))]
        body.append([ref, *cells])
    return table(["reference", *WORST_POLICIES], body)


def main(argv=None) -> int:
    args = parse(sys.argv[1:] if argv is None else argv)
    if args is None:
        return 2
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        print("train_sb3.py: error: needs stable-baselines3 and torch: pip install torch==2.13.0, "
              "then pip install -e '.[rl]'", file=sys.stderr)
        return 2
    out = args.out or ROOT / "runs" / "train-sb3"
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    gains = cma_gains(args, out)
    env_config, info = train(args, out)
    print(f"trained {info['steps']:,d} steps in {info['train_wall_s']:.0f} s; comparing", flush=True)
    rows = compare(args, gains, out / "policy.npz")
    wall = time.perf_counter() - t0
    from smajoint_mj.core.files import write_text_atomic

    write_text_atomic(out / "train.json", json.dumps({
        "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items() if k != "cma_gains"},
        "env": env_config, "cma_gains": gains, **info, "comparison": rows, "wall_s": wall}, indent=2) + "\n")
    if args.docs is not None:
        write_docs(args, info, gains, rows, wall)
    print(f"\nwrote {out}/ (policy.npz, model.zip, train.json){' and ' + str(args.docs) if args.docs else ''}")
    return 0


def write_docs(args, info: dict, gains: dict, rows: list[dict], wall: float) -> None:
    from smajoint_mj.io.results_page import write_page

    flags = [f for f, on in (("--quick", args.quick), (f"--algo {args.algo}", args.algo != "ppo")) if on]
    command = " ".join(["python scripts/train_sb3.py", *flags, f"--docs {args.docs}"])
    gains_text = ", ".join(f"{k} = {v:.4g}" for k, v in gains.items())
    write_page(
        args.docs, "A learned policy against the paper's PI", command,
        f"{info['algo'].upper()} trained {info['steps']:,d} environment steps in {info['train_wall_s'] / 60:.1f} min "
        f"on {info['envs']} batched joints ({info['threads']} torch thread(s); the whole run with the evaluations "
        f"{wall / 60:.1f} min), on random references of {args.episode_s:g} s with the default domain randomisation. "
        "Each cell is the mean episode return (higher is better) and the mean tracking RMSE over the same "
        "episodes for every policy; the best return of a row is bold. The held-out references run on "
        "randomised plants from seeds the training never drew; the paper's references on the nominal twin. "
        f"The paper's PI has the paper's gains per reference (Section 4.3, 4.4); the CMA-ES example "
        f"(scripts/learn_policy.py) {gains_text}; safe-bias-pi its registry defaults on the nominal design "
        "model. What the policy observes and how it was trained: the script's docstring and "
        "[learning](../learning.md).",
        comparison_table(rows),
        "## The worst policies\n\nEach policy's return on each reference (one episode, seed 100 + its "
        "index; `random` is uniform in the action space). An episode that ends early (a wire above "
        "150 degC) is charged the worst step's cost for each step it had left, so none of them gains "
        "by ending early: every one that did scores below doing nothing.",
        worst_table())


if __name__ == "__main__":
    sys.exit(main())
