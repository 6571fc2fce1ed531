"""`liftjax demo`: a batch of FetchReach episodes driven by a proportional reaching controller
(liftjax/envs/reaching.py), with no dataset or teacher; JAX loads when it runs, not for --help."""

from __future__ import annotations

import json

from liftjax.envs.robots import ROBOTS


def configure(p) -> None:
    p.add_argument("--robot", choices=sorted(ROBOTS), default="gripper")
    p.add_argument("--envs", type=int, default=256, help="parallel environments")
    p.add_argument("--episode-length", type=int, default=50)
    p.add_argument("--k", type=float, default=0.0, help="decoder noise slope")
    p.add_argument("--b", type=float, default=0.0, help="decoder noise bias (std)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print JSON only")
    p.set_defaults(func=_main)


def _main(args) -> int:
    from liftjax.envs.reaching import run

    out = run(args)
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:>18}: {v}")
    return 0
