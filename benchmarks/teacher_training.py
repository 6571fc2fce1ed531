"""Teacher/user SAC training: wall time and env steps/s, with the teacher quality bar.

    python benchmarks/teacher_training.py --steps 150000 600000 --envs 128 --out runs/teachers

Each run trains pi(a|s,z) on the user-noise FetchReach with `liftjax teacher train`'s code,
saves a checkpoint under --out, and evaluates the teacher (z = 0, alpha = 1) over 1,000
episodes of 50 steps, sampling and with the mode.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import common  # noqa: E402
from liftjax import envs  # noqa: E402
from liftjax.users import checkpoint  # noqa: E402
from liftjax.users.cli import add_sac_arguments, sac_config  # noqa: E402
from liftjax.users.evaluate import evaluate  # noqa: E402
from liftjax.users.policy import Policy, UserType  # noqa: E402
from liftjax.users.teachers import train  # noqa: E402


def teacher_quality(params, meta: dict, episodes: int = 1000) -> dict:
    env = envs.UserNoise(envs.make("FetchReach", robot=meta["robot"], episode_length=50))
    policy = Policy.from_meta(meta)
    teacher = UserType(jnp.zeros(()), jnp.zeros(()), jnp.ones(()))
    out = {}
    for name, sample in (("sample", True), ("mode", False)):
        m = jax.jit(lambda k: evaluate(policy, params, env, k, teacher, jnp.zeros(2), episodes, sample))(
            jax.random.PRNGKey(1)
        )
        out[name] = {n: float(v) for n, v in m.items()}
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--steps", nargs="+", type=int, default=[150_000])
    add_sac_arguments(p, steps=False)
    p.set_defaults(envs=128)
    p.add_argument("--seeds", type=int, default=1, help="seeds trained at once (vmapped)")
    p.add_argument("--out", default="runs/teachers")
    p.add_argument(
        "--record",
        nargs="+",
        default=None,
        metavar="CHECKPOINT",
        help="train nothing: evaluate CHECKPOINTs here and record their training (meta.json)",
    )
    p.add_argument("--trained-by", default=None, help="with --record: the command that trained them")
    p.add_argument("--name", default=None, help="with --record: result file name (default teacher_training_ROBOT)")
    args = p.parse_args()
    if args.record:
        rows = []
        for path in args.record:
            params, meta = checkpoint.load(path)
            rows.append(
                {
                    "checkpoint": path,
                    "trained_by": args.trained_by,
                    "robot": meta["robot"],
                    "config": meta["config"],
                    **meta["training"],
                    "teacher_eval": teacher_quality(params, meta),
                    "evaluated_on": common.device_name(),
                }
            )
            print(json.dumps(rows[-1]), flush=True)
        common.write(args.name or f"teacher_training_{meta['robot']}", {"results": rows})
        return
    rows = []
    for steps in args.steps:
        cfg = sac_config(args, steps)
        path = Path(args.out) / f"teacher_{args.robot}_{steps}"
        for record in train(cfg, path, 0, args.seeds):
            rows.append(
                {
                    "robot": args.robot,
                    "config": dataclasses.asdict(cfg),
                    **record,
                    "teacher_eval": teacher_quality(*checkpoint.load(record["checkpoint"])),
                }
            )
            print(json.dumps(rows[-1]), flush=True)
            common.write(f"teacher_training_{args.robot}", {"results": rows})  # a cut-off run keeps its rows


if __name__ == "__main__":
    main()
