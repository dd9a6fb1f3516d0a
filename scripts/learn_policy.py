#!/usr/bin/env python3
"""Search a feedback policy for the SMA joint through ``smajoint/Joint-v0`` with CMA-ES, and
compare it with the paper's PI on the environment's own reward.

    python scripts/learn_policy.py                 # ~minutes on 2 cores
    python scripts/learn_policy.py --quick         # a smoke test (seconds)

The policy is :class:`smajoint_mj.envs.policies.FeedbackPolicy`: the paper's antagonistic PI
(Section 3.3) plus a derivative gain and a common bias duty, four numbers (kp, ki, kd, bias).
CMA-ES starts from the paper's tracking gains (Section 4.4: kP = 0.3, kI = 0.1, kd = bias = 0),
which are also evaluated in the first generation. The objective is the mean return on a fixed
training set of random references (steps, sines, smooth curves, each with the default domain
randomisation, drawn from ``--seed``), so it is deterministic and the best candidate is never
worse than the paper's PI there. Each generation steps all candidates x references together in
ONE vector env (one batched MuJoCo model), the population split over ``--jobs`` processes. The result is compared, on held-out random references and on the paper's
own references (staircase, 0.05 and 0.1 Hz sines), with the paper's PI under the gains the
paper uses for each (Section 4.3 for the staircase, 4.4 otherwise). Writes ``policy.toml``
(``smajoint env --policy-params policy.toml``) and ``learn.json``.
"""
from __future__ import annotations

import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from controllers import PI_PRESETS  # noqa: E402
from smajoint_mj.envs.policies import FeedbackPolicy  # noqa: E402
from smajoint_mj.envs.vector import JointVectorEnv  # noqa: E402

NAMES = ("kp", "ki", "kd", "bias")
LOW = np.array([0.02, 0.0, 0.0, 0.0])  # kp > 0: back-calculation kC = kI / kP stays stable (dt kC < 1)
HIGH = np.array([2.0, 1.0, 0.05, 0.5])  # kp 1/deg, ki 1/(deg s), kd s/deg, bias duty
HELD_OUT_SEED = 10_000  # training references are seeds seed * 1000 + m (m < 1000), apart from these

_ENVS: dict = {}  # one vector env per worker process and shape, reused across generations


def evaluate(job: tuple) -> np.ndarray:
    """Returns (candidates, references) of the candidates' gains on the seeded references."""
    gains, seeds, env_kwargs = job
    g = np.asarray(gains, float)
    n = len(g) * len(seeds)
    key = (n, tuple(sorted(env_kwargs.items())))
    if key not in _ENVS:
        _ENVS[key] = JointVectorEnv(n, **env_kwargs)
    env = _ENVS[key]
    rep = lambda col: np.repeat(g[:, col], len(seeds))
    policy = FeedbackPolicy(rep(0), rep(1), rep(2), rep(3), n=n)
    obs, _ = env.reset(seed=[int(s) for _ in g for s in seeds])
    dt = float(env.episodes.period[0])
    total, live = np.zeros(n), np.ones(n, bool)
    while live.any():  # every sub-env's first episode (a finished one autoresets; ignored)
        obs, r, term, trunc, _ = env.step(policy(obs, dt).astype(np.float32))
        total += np.where(live, r, 0.0)
        live &= ~(term | trunc)
    return total.reshape(len(g), len(seeds))


def evaluate_all(pool, gains, seeds, env_kwargs, jobs) -> np.ndarray:
    """Split the candidates over the workers; (candidates, references) returns."""
    parts = [p for p in np.array_split(np.asarray(gains), min(jobs, len(gains))) if len(p)]
    jobs_ = [(p.tolist(), list(seeds), env_kwargs) for p in parts]
    results = list(pool.map(evaluate, jobs_)) if pool else [evaluate(j) for j in jobs_]
    return np.concatenate(results, axis=0)


def to_gains(z) -> np.ndarray:
    return LOW + np.clip(z, 0, 1) * (HIGH - LOW)


def paper_gains(reference: str) -> list[float]:
    g = PI_PRESETS["step" if reference == "staircase" else "tracking"]
    return [g.kp, g.ki, 0.0, 0.0]


def main(argv=None) -> int:
    from smajoint_mj.cli.common import Parser, UserError

    ap = Parser(prog="learn_policy.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--generations", type=int, default=12)
    ap.add_argument("--popsize", type=int, default=8)
    ap.add_argument("--references", type=int, default=4, help="random references in the training set")
    ap.add_argument("--episode-s", type=float, default=8.0, help="length of a training episode, s")
    ap.add_argument("--held-out", type=int, default=8, help="random references of the final comparison")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="3 generations of short episodes (a smoke test)")
    ap.add_argument("--skip-paper", action="store_true", help="no comparison on the paper's references")
    ap.add_argument("--out", type=Path, default=None, help="output folder (default runs/learn-policy)")
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--quick" in argv:  # shorter defaults; flags given explicitly still win
        ap.set_defaults(generations=3, episode_s=3.0, references=2, held_out=2)
    try:
        args = ap.parse_args(argv)
        for name in ("generations", "popsize", "references", "held_out", "jobs"):
            if getattr(args, name) < 1:
                raise UserError(f"--{name.replace('_', '-')} must be >= 1")
        if not args.episode_s > 0:
            raise UserError("--episode-s must be > 0")
    except UserError as err:
        print(f"learn_policy.py: error: {err}", file=sys.stderr)
        return 2
    import cma

    out = args.out or ROOT / "runs" / "learn-policy"
    out.mkdir(parents=True, exist_ok=True)
    train = {"reference": "random", "episode_s": args.episode_s, "randomize": True, "action": "duty"}
    t0 = time.perf_counter()
    pool = ProcessPoolExecutor(args.jobs) if args.jobs > 1 else None
    try:
        z0 = (np.array(paper_gains("random")) - LOW) / (HIGH - LOW)
        es = cma.CMAEvolutionStrategy(z0.tolist(), 0.2, {"bounds": [0, 1], "popsize": args.popsize,
                                                         "seed": args.seed + 1, "verbose": -9})
        es.inject([z0.tolist()])  # the paper's PI is a candidate of the first generation
        seeds = [args.seed * 1000 + m for m in range(args.references)]
        history = []
        for gen in range(args.generations):
            zs = es.ask()
            returns = evaluate_all(pool, [to_gains(z) for z in zs], seeds, train, args.jobs).mean(axis=1)
            es.tell(zs, (-returns).tolist())  # CMA-ES minimises
            best = to_gains(es.result.xbest)
            history.append({"generation": gen, "best_return": float(returns.max()),
                            "mean_return": float(returns.mean()), "best_gains": best.tolist()})
            print(f"generation {gen:2d}: return best {returns.max():8.2f}  mean {returns.mean():8.2f}  "
                  f"best so far {-es.result.fbest:8.2f} at {', '.join(f'{k}={v:.4g}' for k, v in zip(NAMES, best))}  "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
        learned = to_gains(es.result.xbest)
        train_s = time.perf_counter() - t0

        # The comparison: held-out random references, then the paper's own references.
        rows = []
        r = evaluate_all(pool, [paper_gains("random"), learned], seeds, train, args.jobs)
        rows.append({"reference": f"random x{len(seeds)} (training set)", "paper_pi": float(r[0].mean()),
                     "learned": float(r[1].mean())})
        held = [HELD_OUT_SEED + args.seed * 1000 + m for m in range(args.held_out)]
        r = evaluate_all(pool, [paper_gains("random"), learned], held, train, args.jobs)
        rows.append({"reference": f"random x{len(held)} (held out, randomised)", "paper_pi": float(r[0].mean()),
                     "learned": float(r[1].mean())})
        for ref in () if args.skip_paper else ("staircase", "sine-0.05", "sine-0.1"):
            r = evaluate_all(None, [paper_gains(ref), learned], [0], {"reference": ref, "action": "duty"}, 1)
            rows.append({"reference": ref, "paper_pi": float(r[0, 0]), "learned": float(r[1, 0])})
    finally:
        if pool:
            pool.shutdown()
    wall = time.perf_counter() - t0
    (out / "policy.toml").write_text("# scripts/learn_policy.py: FeedbackPolicy gains (smajoint env --policy-params)\n"
                                     "[policy]\n" + "".join(f"{k} = {v:.6g}\n" for k, v in zip(NAMES, learned)))
    (out / "learn.json").write_text(json.dumps({
        "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "learned": dict(zip(NAMES, learned.tolist())), "comparison": rows, "history": history,
        "train_wall_s": train_s, "wall_s": wall}, indent=2) + "\n")
    print(f"\n{'reference':40s} {'paper PI':>10s} {'learned':>10s}   (episode return, higher is better)")
    for row in rows:
        print(f"{row['reference']:40s} {row['paper_pi']:10.2f} {row['learned']:10.2f}")
    print(f"\nlearned {', '.join(f'{k} = {v:.4g}' for k, v in zip(NAMES, learned))}; "
          f"search {train_s:.0f} s, all {wall:.0f} s on {args.jobs} process(es); wrote {out}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
