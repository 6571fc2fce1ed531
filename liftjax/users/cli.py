"""`liftjax teacher train` and `liftjax teacher eval` (JAX loads when one runs, not for --help)."""

from __future__ import annotations

import json

from liftjax.envs.robots import ROBOTS
from liftjax.errors import UserError
from liftjax.users.sac_config import SACConfig


def add_sac_arguments(p, steps: bool = True) -> None:
    """The SACConfig flags of `teacher train` (and the training benchmark); defaults are SACConfig's."""
    d = SACConfig()
    p.add_argument("--robot", choices=sorted(ROBOTS), default=d.robot)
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
    e.add_argument("--robot", choices=sorted(ROBOTS), default=None, help="robot (default: the checkpoint's)")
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
    from liftjax.users.teachers import train

    cfg = sac_config(args)
    for record in train(cfg, args.out, args.seed, args.seeds):
        print(json.dumps(record))
    return 0


def _eval(args) -> int:
    if args.episodes < 1 or args.episode_length < 1:
        raise UserError(f"--episodes ({args.episodes}) and --episode-length ({args.episode_length}) must be at least 1")
    import jax
    import jax.numpy as jnp

    from liftjax import envs
    from liftjax.users import Policy, UserType, checkpoint
    from liftjax.users.evaluate import evaluate
    from liftjax.users.teachers import eval_table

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
