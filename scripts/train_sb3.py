#!/usr/bin/env python3
"""Train a policy for the SMA joint with stable-baselines3 on the batched vector env, and compare
it with the paper's PI, the CMA-ES example and ``safe-bias-pi`` on plants it was not trained on.

    python scripts/train_sb3.py                                   # PPO, at most 25 min on 2 cores
    python scripts/train_sb3.py --docs docs/results/learning.md   # and the docs' results page
    python scripts/train_sb3.py --ship                            # and the package's policy file
    python scripts/train_sb3.py --quick                           # a smoke test (about a minute)

The policy is residual by default (``--residual pi``, :mod:`smajoint_mj.envs.residual`): its
action is a correction, at most ``--residual-scale`` (0.25) duty per side, added to the duties of
the paper's PI at Section 4.4's tracking gains, which the env (and the policy file's controller)
runs on the measured angle. The actor's last layer starts at zero
(:func:`smajoint_mj.envs.sb3.zero_correction`), so the untrained policy is that PI and PPO
explores around a controller that already tracks. (``--residual none`` learns the whole law
from scratch: 25 M steps of it learned to do nothing, docs/learning.md.)

Training: PPO (or ``--algo sac``) through :class:`smajoint_mj.envs.sb3.JointSB3VecEnv`, ``--envs``
joints in one batched model, on random references (steps, sines, smooth curves; ``--episode-s``
long) with the default domain randomisation (ambient, fan airflow, pre-stress, resistance,
supply, A_s: :data:`smajoint_mj.envs.core.DEFAULT_RANDOMIZATION`) drawn per episode. The policy
observes what a board can know, so that it also runs as a controller: the measured angle, the
reference, 8 past angles and duty pairs 0.1 s apart, the wire-model observer's estimate
(``observer=True``) and the base PI's duties for the step, normalised. Training stops at
``--steps`` or after ``--minutes`` of wall time, whichever comes first.

Evaluation, the same episodes for every policy (:func:`smajoint_mj.envs.policies.evaluate`):
``--held-out`` random references on randomised plants from seeds the training never drew
(scripts/learn_policy.py's held-out seeds), and the paper's references on the nominal twin
(staircase, Fig. 9; sines at 0.05 and 0.1 Hz, Fig. 10-11). The paper's PI runs with the gains the
paper uses for each reference (Section 4.3, 4.4); the CMA-ES example is scripts/learn_policy.py's
result (``--cma-policy FILE``, or its search run here first); ``safe-bias-pi`` is the registry's
model-based controller at its defaults, designed on the nominal model; ``base alone`` is the
residual's base PI without the correction.

Writes ``policy.npz`` (the actor in numpy and the env options it needs, residual included:
:class:`smajoint_mj.envs.learned.LearnedController` runs it on any plant,
``smajoint step --controller policy.npz``), ``model.zip`` (SB3's own), ``train.json`` (the
arguments, the comparison, steps and wall time); with ``--ship`` the policy also becomes the
package's (``controllers/tuned/residual-pi-ppo.npz``), and with ``--docs PAGE.md`` the results
page: the comparison, how the policy fares against the PI and ``safe-bias-pi`` per row, and the
worst-policy table.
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
# the env options a policy file carries that its evaluation env needs (the rest: the training's references)
POLICY_KEYS = ("observer", "history", "history_stride", "normalize", "action", "residual", "residual_gains",
               "residual_scale")
PAPER_REFERENCES = ("staircase", "sine-0.05", "sine-0.1")
# validation references: seeds seed * 1000 + 500 + m, apart from the training streams (seed * 1000 + i, i < --envs)
# and from the held-out ones (learn_policy.HELD_OUT_SEED + ...)
VALIDATION_SEED = 500
COLUMNS = ("paper PI", "CMA-ES example", "safe-bias-pi", "base alone", "SB3")


def parse(argv):
    from smajoint_mj.cli.common import Parser, UserError

    ap = Parser(prog="train_sb3.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--algo", choices=("ppo", "sac"), default="ppo")
    ap.add_argument("--residual", choices=("cma", "pi", "none"), default="cma",
                    help="cma: the action corrects the CMA-ES example's PI (envs/residual.py); pi: the paper's "
                         "tracking PI; none: the policy is the whole law")
    ap.add_argument("--residual-scale", type=float, default=0.25, help="the largest correction, duty")
    ap.add_argument("--gamma", type=float, default=0.99, help="discount per 10 ms step")
    ap.add_argument("--log-std", type=float, default=-1.5, help="initial log standard deviation of PPO's actions")
    ap.add_argument("--steps", type=int, default=30_000_000, help="environment steps at most")
    ap.add_argument("--minutes", type=float, default=25.0, help="training wall time at most")
    ap.add_argument("--envs", type=int, default=64, help="joints in the batched training env")
    ap.add_argument("--episode-s", type=float, default=8.0, help="length of a training episode, s")
    ap.add_argument("--held-out", type=int, default=8, help="random references of the comparison")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (1: the env steps on the other core; more oversubscribe a loaded machine)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--validate", type=int, default=16,
                    help="validation references (training's distribution, own seeds): the best policy on them is kept "
                         "(0: the last)")
    ap.add_argument("--validate-every", type=int, default=10, help="rollouts between two validations")
    ap.add_argument("--critic-warmup", type=int, default=10,
                    help="rollouts at the start that train the critic only (PPO; the actor stays the base)")
    ap.add_argument("--cma-policy", type=Path, metavar="FILE.toml",
                    help="the CMA-ES example's gains (scripts/learn_policy.py's policy.toml; default: run its search)")
    ap.add_argument("--quick", action="store_true", help="a smoke test: 30 k steps, short evaluations")
    ap.add_argument("--out", type=Path, default=None, help="output folder (default runs/train-sb3)")
    ap.add_argument("--docs", type=Path, metavar="PAGE.md", help="also write the results page")
    ap.add_argument("--ship", action="store_true",
                    help="also write the policy to controllers/tuned/residual-pi-ppo.npz (the package's policy)")
    argv = list(argv)
    if "--quick" in argv:  # shorter defaults; flags given explicitly still win
        ap.set_defaults(steps=30_000, minutes=1.0, envs=16, episode_s=3.0, held_out=2, threads=1, validate=2,
                        critic_warmup=2)
    try:
        args = ap.parse_args(argv)
        for name in ("steps", "envs", "held_out", "threads", "validate_every"):
            if getattr(args, name) < 1:
                raise UserError(f"--{name.replace('_', '-')} must be >= 1")
        for name in ("minutes", "episode_s"):
            if not getattr(args, name) > 0:
                raise UserError(f"--{name.replace('_', '-')} must be > 0")
        if args.validate < 0 or args.critic_warmup < 0:
            raise UserError("--validate and --critic-warmup must be >= 0")
        if not 0 < args.residual_scale <= 1:
            raise UserError("--residual-scale must be a duty in (0, 1]")
        if not 0 < args.gamma <= 1:
            raise UserError("--gamma must be in (0, 1]")
        if args.cma_policy is not None:
            from smajoint_mj.cli.env import load_policy_params

            args.cma_gains = load_policy_params(args.cma_policy)
    except UserError as err:
        print(f"train_sb3.py: error: {err}", file=sys.stderr)
        return None
    return args


def policy_env(args, cma: dict | None = None) -> dict:
    """The env options of the policy: what it observes and how it acts (with ``--residual pi``: a
    correction of the tracking PI, whose duties it also observes; ``cma``: of the CMA-ES example's gains)."""
    if args.residual == "none":
        return dict(POLICY_ENV)
    gains = {"residual_gains": dict(cma)} if args.residual == "cma" else {}
    return {**POLICY_ENV, "residual": "pi", **gains, "residual_scale": args.residual_scale}


def make_model(args, venv):
    """PPO (or SAC) with a 64 x 64 actor; with a residual its last layer at zero, so that the untrained
    policy is the base controller (:func:`smajoint_mj.envs.sb3.zero_correction`)."""
    import stable_baselines3 as sb3

    from smajoint_mj.envs.sb3 import zero_correction

    if args.algo == "ppo":
        model = sb3.PPO("MlpPolicy", venv, n_steps=256, batch_size=4096, n_epochs=5, learning_rate=3e-4,
                        gamma=args.gamma, gae_lambda=0.95, clip_range=0.2, ent_coef=0.0, seed=args.seed,
                        device="cpu", policy_kwargs={"net_arch": [64, 64], "log_std_init": args.log_std},
                        verbose=0)
    else:
        model = sb3.SAC("MlpPolicy", venv, buffer_size=1_000_000, batch_size=512, learning_starts=10_000,
                        train_freq=1, gradient_steps=1, gamma=args.gamma, seed=args.seed, device="cpu",
                        policy_kwargs={"net_arch": [64, 64]}, verbose=0)
    if args.residual != "none":
        zero_correction(model)
    return model


def train(args, out: Path, cma: dict) -> tuple[dict, dict]:
    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecMonitor

    from smajoint_mj.envs.sb3 import JointSB3VecEnv, export_policy

    torch.set_num_threads(args.threads)
    env_config = {**policy_env(args, cma), "reference": "random", "episode_s": args.episode_s, "randomize": True}
    venv = VecMonitor(JointSB3VecEnv(args.envs, **env_config))
    venv.seed(args.seed * 1000)  # sub-env streams seed*1000 + i: never learn_policy's held-out ones
    model = make_model(args, venv)
    deadline = time.perf_counter() + 60.0 * args.minutes
    t0 = time.perf_counter()
    seeds = [args.seed * 1000 + VALIDATION_SEED + m for m in range(args.validate)]
    val_env = {**{k: env_config[k] for k in POLICY_KEYS if k in env_config},
               "reference": "random", "episode_s": args.episode_s, "randomize": True}

    class Progress(BaseCallback):
        """Prints the progress, stops at the deadline, and keeps the policy that did best on the validation set."""

        def __init__(self):
            super().__init__()
            self.next_print, self.rollouts, self.history = 0, 0, []
            self.warmup = args.critic_warmup if args.algo == "ppo" else 0
            self.best, self.best_state = -np.inf, None

        def _validate(self) -> None:
            import copy

            from smajoint_mj.envs.policies import evaluate

            def act(obs, dt):
                return self.model.predict(obs, deterministic=True)[0]

            score = float(evaluate(lambda n: act, seeds, val_env)["return"].mean())
            self.history.append([int(self.num_timesteps), score])
            if score > self.best:
                self.best, self.best_state = score, copy.deepcopy(self.model.policy.state_dict())
            print(f"steps {self.num_timesteps:>10,d}  validation return {score:9.2f}  (best {self.best:.2f}; "
                  f"{time.perf_counter() - t0:.0f} s)", flush=True)

        def _actor(self, trainable: bool) -> None:
            """The actor's parameters (its layers and PPO's log std) in or out of the optimiser's steps."""
            policy = self.model.policy
            for part in (policy.mlp_extractor.policy_net, policy.action_net):
                for param in part.parameters():
                    param.requires_grad_(trainable)
            policy.log_std.requires_grad_(trainable)

        def _on_training_start(self) -> None:
            if seeds:
                self._validate()  # the untrained policy (with a residual: its base controller)
            if self.warmup:
                self._actor(False)  # a critic of the base's returns first: its advantages are not noise

        def _on_rollout_end(self) -> None:
            self.rollouts += 1
            if self.warmup and self.rollouts == self.warmup:
                self._actor(True)
                print(f"steps {self.num_timesteps:>10,d}  the critic warmed up: the actor learns from here", flush=True)
            if (seeds and self.rollouts > self.warmup and (self.rollouts - self.warmup) % args.validate_every == 0
                    and time.perf_counter() < deadline):
                self._validate()

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next_print:
                self.next_print += max(args.steps // 20, 1)
                rets = [e["r"] for e in self.model.ep_info_buffer]
                mean = f"{np.mean(rets):9.2f}" if rets else "        -"
                print(f"steps {self.num_timesteps:>10,d}  episode return (last 100) {mean}  "
                      f"({time.perf_counter() - t0:.0f} s)", flush=True)
            return time.perf_counter() < deadline

    progress = Progress()
    model.learn(total_timesteps=args.steps, callback=progress)
    wall = time.perf_counter() - t0
    kept = None
    if seeds:
        progress._validate()  # the last policy
        best_steps = max(progress.history, key=lambda h: h[1])[0]
        model.policy.load_state_dict(progress.best_state)
        kept = {"steps": best_steps, "validation_return": progress.best, "history": progress.history}
    info = {"algo": args.algo, "residual": args.residual, "steps": int(model.num_timesteps), "train_wall_s": wall,
            "envs": args.envs, "threads": args.threads,
            **({"kept": {"steps": kept["steps"], "validation_return": kept["validation_return"]}} if kept else {})}
    if kept:
        print(f"kept the policy of step {kept['steps']:,d} (validation return {kept['validation_return']:.2f})")
    model.save(out / "model.zip")
    export_policy(model, out / "policy.npz", env_config, info)
    venv.close()
    return env_config, {**info, **({"validation": kept["history"]} if kept else {})}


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
    from smajoint_mj.envs.residual import base_gains

    mlp, sb3_env, _ = load_policy(policy_path)
    sb3_kwargs = {k: sb3_env[k] for k in POLICY_KEYS if k in sb3_env}
    base = base_gains(sb3_kwargs.get("residual_gains")) if sb3_kwargs.get("residual") else None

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
        if base is not None:  # the residual's base controller alone: what the correction adds
            results["base alone"] = evaluate(lambda n: FeedbackPolicy(**base, n=n), seeds, kwargs, duties=True)
        row = {"reference": label}
        for col, r in results.items():
            row[col] = {"return": float(r["return"].mean()), "rmse_deg": float(r["rmse_deg"].mean()),
                        "ended_early": int(r["terminated"].sum())}
        rows.append(row)
        print(f"{label:40s} " + "  ".join(f"{c} {row[c]['return']:9.2f} / {row[c]['rmse_deg']:5.2f} deg"
                                          for c in COLUMNS if c in row), flush=True)
    return rows


def comparison_table(rows: list[dict]) -> str:
    from smajoint_mj.io.results_page import table

    columns = [c for c in COLUMNS if c in rows[0]]
    header = ["reference", *[f"{c}: return / RMSE" for c in columns]]
    body = []
    for row in rows:
        best = max(columns, key=lambda c: row[c]["return"])
        cells = []
        for c in columns:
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
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse(argv)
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
    env_config, info = train(args, out, gains)
    print(f"trained {info['steps']:,d} steps in {info['train_wall_s']:.0f} s; comparing", flush=True)
    rows = compare(args, gains, out / "policy.npz")
    wall = time.perf_counter() - t0
    from smajoint_mj.core.files import write_text_atomic

    write_text_atomic(out / "train.json", json.dumps({
        "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items() if k != "cma_gains"},
        "env": env_config, "cma_gains": gains, **info, "comparison": rows, "wall_s": wall}, indent=2) + "\n")
    if args.ship:
        ship(out / "policy.npz")
    if args.docs is not None:
        write_docs(args, argv, info, gains, rows, wall)
    for line in verdict(rows):
        print(line)
    written = ["policy.npz", "model.zip", "train.json"]
    print(f"\nwrote {out}/ ({', '.join(written)})" + (", controllers/tuned/residual-pi-ppo.npz" if args.ship else "")
          + (f" and {args.docs}" if args.docs else ""))
    return 0


def ship(policy: Path) -> None:
    """The run's policy as the package's (whole or absent)."""
    from smajoint_mj.core.files import atomic_path
    from smajoint_mj.envs.learned import SHIPPED_POLICY

    with atomic_path(SHIPPED_POLICY) as tmp:
        Path(tmp).write_bytes(policy.read_bytes())


def verdict(rows: list[dict]) -> list[str]:
    """One line per row: how the SB3 policy compares with the paper's PI and with safe-bias-pi (return, RMSE)."""
    lines = []
    for row in rows:
        parts = []
        for other in ("paper PI", "safe-bias-pi"):
            a, b = row["SB3"], row[other]
            dr, de = a["return"] - b["return"], a["rmse_deg"] - b["rmse_deg"]
            word = "beats" if dr > 0 and de < 0 else ("loses to" if dr < 0 and de > 0 else "splits with")
            parts.append(f"{word} {other} (return {dr:+.2f}, RMSE {de:+.2f} deg)")
        lines.append(f"{row['reference']}: SB3 " + "; ".join(parts))
    return lines


def docs_command(argv: list[str]) -> str:
    """The command line of the run, without its output folder (a run's own choice, not a result's)."""
    shown, skip = [], False
    for a in argv:
        if skip:
            skip = False
            continue
        if a == "--out":
            skip = True
            continue
        if not a.startswith("--out="):
            shown.append(a)
    return " ".join(["python scripts/train_sb3.py", *shown])


def write_docs(args, argv: list[str], info: dict, gains: dict, rows: list[dict], wall: float) -> None:
    from smajoint_mj.io.results_page import write_page

    gains_text = ", ".join(f"{k} = {v:.4g}" for k, v in gains.items())
    residual = args.residual != "none"
    base = ("the CMA-ES example's PI (the paper's antagonistic PI with a derivative and a bias term, its four "
            "numbers below)" if args.residual == "cma" else
            "the paper's PI at Section 4.4's tracking gains (kP = 0.3, kI = 0.1)")
    how = (f"The SB3 policy is residual: its action is a correction of at most {args.residual_scale:g} duty per "
           f"side added to the duties of {base}, one gain set for every reference, which runs inside the policy "
           "file's controller; its last layer started at zero, so the untrained policy was that base exactly, "
           "and of the policies met in training it keeps the one that did best on "
           f"{args.validate} validation references (the untrained one included)"
           + (f": here the policy of step {info['kept']['steps']:,d}" if info.get("kept") else "")
           + ". `base alone` is the base without the correction. "
           if residual else "The SB3 policy is the whole control law (no base controller). ")
    sb3_vs = "\n".join(f"* {line}" for line in verdict(rows))
    write_page(
        args.docs, "A learned policy against the paper's PI", docs_command(argv),
        f"{info['algo'].upper()} trained {info['steps']:,d} environment steps in {info['train_wall_s'] / 60:.1f} min "
        f"on {info['envs']} batched joints ({info['threads']} torch thread(s); the whole run with the evaluations "
        f"{wall / 60:.1f} min), on random references of {args.episode_s:g} s with the default domain randomisation. "
        + how +
        "Each cell is the mean episode return (higher is better) and the mean tracking RMSE over the same "
        "episodes for every policy; the best return of a row is bold. The held-out references run on "
        "randomised plants from seeds the training never drew; the paper's references on the nominal twin. "
        f"The paper's PI has the paper's gains per reference (Section 4.3, 4.4); the CMA-ES example "
        f"(scripts/learn_policy.py) {gains_text}; safe-bias-pi its registry defaults on the nominal design "
        "model. What the policy observes and how it was trained: the script's docstring and "
        "[learning](../learning.md).",
        comparison_table(rows),
        "Per row, the SB3 policy against the paper's PI and against safe-bias-pi (differences SB3 minus the "
        "other: a higher return and a lower RMSE are better):\n\n" + sb3_vs,
        "## The worst policies\n\nEach policy's return on each reference (one episode, seed 100 + its "
        "index; `random` is uniform in the action space). An episode that ends early (a wire above "
        "150 degC) is charged the worst step's cost for each step it had left, so none of them gains "
        "by ending early: every one that did scores below doing nothing.",
        worst_table())


if __name__ == "__main__":
    sys.exit(main())
