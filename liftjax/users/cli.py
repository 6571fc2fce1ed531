"""`liftjax teacher train` and `liftjax teacher eval`."""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from liftjax import envs
from liftjax.errors import UserError
from liftjax.users import checkpoint
from liftjax.users.evaluate import evaluate
from liftjax.users.policy import Policy, UserType
from liftjax.users.sac import SACConfig, make_train

GRID = (0.0, 0.25, 0.5, 0.75, 1.0)


class _Printer:
    """Plain progress lines on stderr for a compiled loop's host callback: done / total, elapsed
    since the first report, and an ETA from the rate between reports."""

    def __init__(self, what: str):
        self.what, self.first = what, None

    def __call__(self, done, total) -> None:
        done, total, now = int(done), int(total), time.perf_counter()
        self.first = self.first or (now, done)
        (t0, d0), eta = self.first, ""
        if done > d0:
            eta = f", ETA {(now - t0) / (done - d0) * (total - done):.0f} s"
        line = f"{self.what}: iteration {done:,} of {total:,} ({done / total:.0%}), {now - t0:.0f} s{eta}"
        print(line, file=sys.stderr, flush=True)


def train(cfg: SACConfig, out, seed: int = 0, n_seeds: int = 1) -> list[dict]:
    """Trains n_seeds policies at once (vmapped over seeds seed, seed+1, ...), saves each (to
    `out`, or `out`/seed_S when several) and returns their training records."""
    seeds = list(range(seed, seed + n_seeds))
    fn = jax.jit(jax.vmap(make_train(cfg, progress=_Printer(f"teacher train ({n_seeds} seed(s))"))[0]))
    keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray(seeds))
    t0 = time.perf_counter()
    compiled = fn.lower(keys).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    ts, metrics = jax.block_until_ready(compiled(keys))
    train_s = time.perf_counter() - t0
    m = jax.tree_util.tree_map(np.asarray, metrics)
    n = max(1, m["reward"].shape[1] // 10)
    frames = cfg.iterations * cfg.n_envs
    records = []
    for i, s in enumerate(seeds):
        record = {
            "env_steps": frames,
            "grad_steps": int(m["reward"].shape[1] * cfg.updates_per_step),
            "compile_s": compile_s,
            "train_s": train_s,
            "seeds_in_parallel": n_seeds,
            "env_steps_per_s": frames * n_seeds / train_s,
            "device": str(jax.devices()[0].device_kind),
            "seed": s,
            "final_alpha": float(m["alpha"][i, -1]),
            "reward_first_tenth": float(m["reward"][i, :n].mean()),
            "reward_last_tenth": float(m["reward"][i, -n:].mean()),
        }
        meta = {
            "robot": cfg.robot,
            "obs_size": 18,
            "hidden": list(cfg.hidden),
            "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(cfg).items()},
            "training": record,
        }
        path = Path(out) if n_seeds == 1 else Path(out) / f"seed_{s}"
        checkpoint.save(path, jax.tree_util.tree_map(lambda v: v[i], ts.policy()), meta)
        records.append({"checkpoint": str(path), **record})
    return records


def eval_table(policy, params, env, key, episodes, alpha, true_noise, sample):
    """The figure-4/5 table: every (b, k) in GRID^2 as one vmapped program."""
    b, k = np.meshgrid(GRID, GRID, indexing="ij")
    users = UserType(jnp.asarray(k.ravel()), jnp.asarray(b.ravel()), jnp.full(b.size, alpha))
    fn = jax.jit(jax.vmap(lambda u, kk: evaluate(policy, params, env, kk, u, true_noise, episodes, sample)))
    out = jax.device_get(fn(users, jax.random.split(key, b.size)))
    return [
        {"b": float(bb), "k": float(kk), **{m: float(v[i]) for m, v in out.items()}}
        for i, (bb, kk) in enumerate(zip(b.ravel(), k.ravel()))
    ]


def add_sac_arguments(p, steps: bool = True) -> None:
    """The SACConfig flags of `teacher train` (and the training benchmark); defaults are SACConfig's."""
    d = SACConfig()
    p.add_argument("--robot", choices=sorted(envs.fetch_reach.ROBOTS), default=d.robot)
    if steps:
        p.add_argument("--steps", type=int, default=d.total_env_steps, help="env steps (frames)")
    p.add_argument("--envs", type=int, default=d.n_envs, help="parallel envs")
    p.add_argument("--utd", type=float, default=1.0, help="gradient steps per env step")
    p.add_argument("--reward-scaling", type=float, default=d.reward_scaling)
    p.add_argument("--episode-length", type=int, default=d.episode_length, help="training episode length")
    p.add_argument("--target-entropy", type=float, default=d.target_entropy, help="automatic temperature target")
    p.add_argument("--min-std", type=float, default=d.min_std, help="added to the pre-tanh softplus std")
    p.add_argument("--grad-clip", type=float, default=d.grad_clip, help="global-norm clip, actor and critic (0: none)")


def sac_config(args, steps: int | None = None) -> SACConfig:
    """The SACConfig of parsed `add_sac_arguments` flags (steps overrides --steps)."""
    for name in ("envs", "episode_length"):
        if getattr(args, name) < 1:
            raise UserError(f"--{name.replace('_', '-')} must be at least 1, not {getattr(args, name)}")
    if args.min_std <= 0:
        raise UserError(f"--min-std must be positive, not {args.min_std}")
    return SACConfig(
        robot=args.robot,
        total_env_steps=args.steps if steps is None else steps,
        n_envs=args.envs,
        updates_per_step=max(1, round(args.utd * args.envs)),
        reward_scaling=args.reward_scaling,
        episode_length=args.episode_length,
        target_entropy=args.target_entropy,
        min_std=args.min_std,
        grad_clip=args.grad_clip or None,
    )


def configure(p) -> None:
    tsub = p.add_subparsers(dest="teacher_command", metavar="ACTION", required=True)
    t = tsub.add_parser("train", help="train pi(a|s,z) with SAC on the user-noise FetchReach")
    add_sac_arguments(t)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--seeds", type=int, default=1, help="train this many seeds at once (vmapped)")
    t.add_argument("--out", required=True, help="checkpoint directory to write (OUT/seed_S for several)")
    t.set_defaults(func=_train)
    e = tsub.add_parser("eval", help="success, distance, return, action size and teacher MAE of a user")
    e.add_argument(
        "--checkpoint",
        default=None,
        help="checkpoint dir, or a shipped teacher's name: brax (the default) or original (its SAC settings)",
    )
    e.add_argument(
        "--robot", choices=sorted(envs.fetch_reach.ROBOTS), default=None, help="robot (default: the checkpoint's)"
    )
    e.add_argument("--episodes", type=int, default=1000)
    e.add_argument("--episode-length", type=int, default=50)
    e.add_argument("--k", type=float, default=0.0, help="believed noise slope")
    e.add_argument("--b", type=float, default=0.0, help="believed noise bias")
    e.add_argument("--alpha", type=float, default=1.0, help="expertise variance scale")
    e.add_argument("--noise-k", type=float, default=None, help="true noise slope (default: --k)")
    e.add_argument("--noise-b", type=float, default=None, help="true noise bias (default: --b)")
    e.add_argument("--mode", action="store_true", help="act with the policy's mode instead of sampling")
    e.add_argument("--table", action="store_true", help="the b x k grid {0,.25,.5,.75,1}^2 (Fig. 4/5)")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--json", action="store_true")
    e.set_defaults(func=_eval)


def _train(args) -> int:
    cfg = sac_config(args)
    for record in train(cfg, args.out, args.seed, args.seeds):
        print(json.dumps(record))
    return 0


def _eval(args) -> int:
    if args.episodes < 1 or args.episode_length < 1:
        raise UserError(f"--episodes ({args.episodes}) and --episode-length ({args.episode_length}) must be at least 1")
    params, meta = checkpoint.load(args.checkpoint, robot=args.robot)
    env = envs.UserNoise(envs.make("FetchReach", robot=meta["robot"], episode_length=args.episode_length))
    policy = Policy.from_meta(meta)
    key = jax.random.PRNGKey(args.seed)
    sample = not args.mode
    if args.table:
        noise = jnp.array([args.noise_k or 0.0, args.noise_b or 0.0])
        out = {
            "true_noise": noise.tolist(),
            "alpha": args.alpha,
            "rows": eval_table(policy, params, env, key, args.episodes, args.alpha, noise, sample),
        }
    else:
        user = UserType(jnp.asarray(args.k), jnp.asarray(args.b), jnp.asarray(args.alpha))
        noise = jnp.array(
            [args.k if args.noise_k is None else args.noise_k, args.b if args.noise_b is None else args.noise_b]
        )
        m = jax.jit(lambda kk: evaluate(policy, params, env, kk, user, noise, args.episodes, sample))(key)
        out = {
            "k": args.k,
            "b": args.b,
            "alpha": args.alpha,
            "true_noise": noise.tolist(),
            "episodes": args.episodes,
            "episode_length": args.episode_length,
            **{n: float(v) for n, v in m.items()},
        }
    if args.json:
        print(json.dumps(out))
    elif args.table:
        print(f"{'b':>5} {'k':>5} {'return':>8} {'success':>8} {'|a|':>6} {'MAE(user,teacher)':>18}")
        for r in out["rows"]:
            print(
                f"{r['b']:5.2f} {r['k']:5.2f} {r['return']:8.3f} {r['success_rate']:8.3f} "
                f"{r['action_magnitude']:6.3f} {r['teacher_mae']:18.3f}"
            )
    else:
        for n, v in out.items():
            print(f"{n:>16}: {v}")
    return 0
