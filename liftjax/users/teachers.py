"""Training teachers into checkpoints, and the b x k evaluation table (paper Fig. 4/5)."""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from liftjax.users import checkpoint
from liftjax.users.evaluate import evaluate
from liftjax.users.policy import UserType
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
