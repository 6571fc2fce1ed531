"""`liftjax teacher train` and `liftjax teacher eval` (JAX loads when one runs, not for --help)."""

from __future__ import annotations

import json

from liftjax.envs.robots import ROBOTS
from liftjax.errors import UserError
from liftjax.users.sac_config import PRESETS, STD_MAPPINGS, SACConfig


def add_sac_arguments(p, steps: bool = True) -> None:
    """The SACConfig flags of `teacher train` (and the training benchmark). A flag left out takes
    the --preset's value, else SACConfig's default (named in its help)."""
    d = SACConfig()
    p.add_argument(
        "--preset",
        choices=sorted(PRESETS),
        default="liftjax",
        help="liftjax (SACConfig's defaults) or original (the original code's user-model settings: "
        + ", ".join(f"{k}={v}" for k, v in PRESETS["original"].items())
        + "); flags given beside it win",
    )
    p.add_argument("--robot", choices=sorted(ROBOTS), default=None, help=f"default {d.robot}")
    if steps:
        p.add_argument("--steps", type=int, default=None, help=f"env steps (frames), default {d.total_env_steps:,}")
    p.add_argument("--envs", type=int, default=None, help=f"parallel envs, default {d.n_envs}")
    p.add_argument("--utd", type=float, default=None, help="gradient steps per env step (frame), default 1")
    p.add_argument("--reward-scaling", type=float, default=None, help=f"default {d.reward_scaling}")
    p.add_argument(
        "--episode-length", type=int, default=None, help=f"training episode length, default {d.episode_length}"
    )
    p.add_argument("--target-entropy", type=float, default=None, help=f"temperature target, default {d.target_entropy}")
    p.add_argument("--min-std", type=float, default=None, help=f"the pre-tanh std's floor, default {d.min_std}")
    p.add_argument(
        "--grad-clip",
        type=float,
        default=None,
        help=f"global-norm clip, actor and critic (0: none), default {d.grad_clip}",
    )
    p.add_argument(
        "--std-mapping", choices=STD_MAPPINGS, default=None, help=f"the pre-tanh std's mapping, default {d.std_mapping}"
    )
    p.add_argument(
        "--normalize-observations",
        choices=("on", "off"),
        default=None,
        help="brax's running observation normaliser (off: the networks read the raw observation), default on",
    )
    p.add_argument(
        "--bootstrap-truncation",
        choices=("on", "off"),
        default=None,
        help="bootstrap the truncated step (on) or leave it out of the critic loss (off), default off",
    )
    p.add_argument(
        "--collect-steps",
        type=int,
        default=None,
        help=f"lockstep env steps collected before each iteration's updates, default {d.collect_steps}",
    )


_FLAGS = {  # flag attribute -> SACConfig field
    "robot": "robot",
    "steps": "total_env_steps",
    "envs": "n_envs",
    "reward_scaling": "reward_scaling",
    "episode_length": "episode_length",
    "target_entropy": "target_entropy",
    "min_std": "min_std",
    "grad_clip": "grad_clip",
    "std_mapping": "std_mapping",
    "normalize_observations": "normalize_observations",
    "bootstrap_truncation": "bootstrap_truncation",
    "collect_steps": "collect_steps",
}


def sac_config(args, steps: int | None = None) -> SACConfig:
    """The SACConfig of parsed `add_sac_arguments` flags: the preset's values over SACConfig's
    defaults, then the flags given (steps overrides --steps)."""
    fields = dict(PRESETS[args.preset])
    utd = args.utd
    for flag, field in _FLAGS.items():
        value = getattr(args, flag, None)
        if value is not None:
            fields[field] = {"on": True, "off": False}.get(value, value)
    if steps is not None:
        fields["total_env_steps"] = steps
    if fields.get("grad_clip", 1.0) == 0:
        fields["grad_clip"] = None
    for field, flag in (("n_envs", "envs"), ("episode_length", "episode-length"), ("collect_steps", "collect-steps")):
        if fields.get(field, 1) < 1:
            raise UserError(f"--{flag} must be at least 1, not {fields[field]}")
    if fields.get("min_std", 1.0) <= 0:
        raise UserError(f"--min-std must be positive, not {fields['min_std']}")
    if utd is not None or "n_envs" in fields:
        n_envs = fields.get("n_envs", SACConfig.n_envs)
        fields["updates_per_step"] = max(1, round((1.0 if utd is None else utd) * n_envs))
    return SACConfig(**fields)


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
    tb = tsub.add_parser(
        "tables",
        help="the user model's target tables: the policy std over believed (b, k) (the original notebook's "
        "protocol) and the Fig. 5 misspecification, as CSVs",
    )
    tb.add_argument("--checkpoint", default=None, help="checkpoint dir, or a shipped teacher's name (brax, original)")
    tb.add_argument("--out", required=True, help="folder for user_policy_std.csv, misspecification.csv, summary.json")
    tb.add_argument(
        "--reference",
        default=None,
        help="a policy-std table with the same columns to compare with (the original's original_policy_std.csv)",
    )
    tb.add_argument("--episodes", type=int, default=30, help="episodes of each rollout (the notebook's 3,000 steps)")
    tb.add_argument("--episode-length", type=int, default=100, help="the notebook's 100-step episodes")
    tb.add_argument("--seed", type=int, default=0)
    tb.set_defaults(func=_tables)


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


def _tables(args) -> int:
    import csv
    import dataclasses
    from pathlib import Path

    if args.episodes < 1 or args.episode_length < 1:
        raise UserError(f"--episodes ({args.episodes}) and --episode-length ({args.episode_length}) must be at least 1")
    reference = None
    if args.reference is not None:
        try:
            with open(args.reference, newline="") as f:
                reference = list(csv.DictReader(f))
        except OSError as e:
            raise UserError(f"--reference {args.reference}: {e.strerror or e}") from None
        need = {"believed_b", "believed_k", "policy_std"}
        if not reference or not need <= set(reference[0]):
            raise UserError(f"--reference {args.reference}: expected the columns {sorted(need)}")
    import jax

    from liftjax.users import Policy, checkpoint
    from liftjax.users.teachers import (
        TableProtocol,
        compare_std,
        make_tables,
        misspecification_summary,
        table_rows,
        write_csv,
    )

    params, meta = checkpoint.load(args.checkpoint)
    protocol = TableProtocol(episodes=args.episodes, episode_length=args.episode_length)
    tables = jax.jit(make_tables(Policy.from_meta(meta), meta["robot"], protocol))(
        params, jax.random.PRNGKey(args.seed)
    )
    std_rows, mis_rows = table_rows(jax.device_get(tables))
    out = Path(args.out)
    write_csv(out / "user_policy_std.csv", std_rows)
    write_csv(out / "misspecification.csv", mis_rows)
    summary = {
        "checkpoint": str(checkpoint.resolve(args.checkpoint)),
        "protocol": dataclasses.asdict(protocol),
        "misspecification": misspecification_summary(mis_rows),
    }
    if reference is not None:
        summary["policy_std_vs_reference"] = compare_std(std_rows, reference)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary))
    return 0
