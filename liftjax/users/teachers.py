"""Training teachers into checkpoints; the b x k evaluation table (paper Fig. 4/5) and the user
model's two target tables (the original's policy std, the paper's Fig. 5 misspecification)."""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from liftjax.errors import UserError
from liftjax.users import checkpoint, sac
from liftjax.users.evaluate import evaluate, rollout
from liftjax.users.policy import UserType
from liftjax.users.sac import SACConfig, make_train

GRID = (0.0, 0.25, 0.5, 0.75, 1.0)
STD_GRID = tuple(float(v) for v in np.linspace(0.0, 1.0, 8))  # the notebook's linspace(0, 1, 8); rows say 2 decimals


@dataclasses.dataclass(frozen=True)
class TableProtocol:
    """How the two user-model tables are measured, after the original's
    notebooks/teacher_meta_analysis.ipynb (cells 5-6, 16 and 20-24).

    policy std: one teacher rollout (z = 0, mode actions) under true noise (k, b) = (0,
    std_noise_b), `episodes` x `episode_length` steps; for each believed (b, k) in STD_GRID^2 the
    conditioned policy's pre-tanh scale (alpha = 1), averaged over those states and the 3 action
    dimensions. misspecification (Fig. 5): for each believed (b, k) in GRID^2, the user's own
    rollout (mode actions) under true noise 0, the same number of steps, and the mean |user mode -
    teacher mode| along it."""

    episodes: int = 30
    episode_length: int = 100
    std_noise_b: float = 0.5


def make_tables(policy, robot: str, protocol: TableProtocol = TableProtocol()):
    """tables(params, key) -> {"policy_std": (8, 8) over (believed b, believed k) in STD_GRID,
    "misspecification": (5, 5) over (b, k) in GRID}: pure, vmap-able over params (same policy)."""
    from liftjax import envs

    env = envs.UserNoise(envs.make("FetchReach", robot=robot, episode_length=protocol.episode_length))
    one = jnp.ones(())

    def tables(params, key):
        k_std, k_mis = jax.random.split(key)
        teacher = UserType(0.0 * one, 0.0 * one, one)
        noise = jnp.array([0.0, protocol.std_noise_b])
        _, traj = rollout(policy, params, env, k_std, teacher, noise, protocol.episodes, sample=False)
        states = traj["obs"].reshape(-1, traj["obs"].shape[-1])
        b, k = (jnp.asarray(v.ravel()) for v in np.meshgrid(STD_GRID, STD_GRID, indexing="ij"))

        def mean_scale(k, b):
            z = jnp.stack([k, b])
            return jax.vmap(lambda o: policy.gaussian(params, o, z)[1])(states).mean()

        std = jax.vmap(mean_scale)(k, b).reshape(len(STD_GRID), len(STD_GRID))
        b, k = (jnp.asarray(v.ravel()) for v in np.meshgrid(GRID, GRID, indexing="ij"))
        users = UserType(k, b, jnp.ones_like(b))

        def mis(user, key):
            _, traj = rollout(policy, params, env, key, user, jnp.zeros(2), protocol.episodes, sample=False)
            return traj["mae"].mean()

        mis = jax.vmap(mis)(users, jax.random.split(k_mis, b.size)).reshape(len(GRID), len(GRID))
        return {"policy_std": std, "misspecification": mis}

    return tables


def table_rows(tables: dict) -> tuple[list[dict], list[dict]]:
    """The two tables as rows: user_policy_std.csv's columns (believed_b, believed_k, alpha,
    policy_std; the original's original_policy_std.csv's) and misspecification.csv's (noise_b,
    slope_k, misspecification)."""
    std = np.asarray(tables["policy_std"])
    mis = np.asarray(tables["misspecification"])
    std_rows = [
        {"believed_b": round(b, 2), "believed_k": round(k, 2), "alpha": 1.0, "policy_std": float(std[i, j])}
        for i, b in reversed(list(enumerate(STD_GRID)))
        for j, k in enumerate(STD_GRID)
    ]
    mis_rows = [
        {"noise_b": b, "slope_k": k, "misspecification": float(mis[i, j])}
        for i, b in enumerate(GRID)
        for j, k in enumerate(GRID)
    ]
    return std_rows, mis_rows


def compare_std(std_rows: list[dict], reference_rows: list[dict]) -> dict:
    """Mean and max |d| of policy_std against a table of the same (believed_b, believed_k) cells
    (the original's original_policy_std.csv), and each table's means by b and by k."""

    def cells(rows):
        return {
            (round(float(r["believed_b"]), 2), round(float(r["believed_k"]), 2)): float(r["policy_std"]) for r in rows
        }

    ref, ours = cells(reference_rows), cells(std_rows)
    missing = sorted(set(ref) - set(ours))
    if missing:
        raise UserError(f"the reference policy-std table has cells this protocol does not measure: {missing[:3]}")
    d = np.array([abs(ours[c] - ref[c]) for c in ref])

    def means(table, axis):
        keys = sorted({c[axis] for c in table})
        return [float(np.mean([v for c, v in table.items() if c[axis] == x])) for x in keys]

    return {
        "mean_abs_diff": float(d.mean()),
        "max_abs_diff": float(d.max()),
        "by_b": means(ours, 0),
        "by_k": means(ours, 1),
        "reference_by_b": means(ref, 0),
        "reference_by_k": means(ref, 1),
    }


def write_csv(path, rows: list[dict], fields=None) -> None:
    """rows as a CSV at `path` (its folder made), the columns `fields` or the first row's keys."""
    import csv

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(fields or rows[0]))
        w.writeheader()
        w.writerows(rows)


def misspecification_summary(mis_rows: list[dict]) -> dict:
    """The Fig. 5 table's maximum and where it is (noise_b, slope_k)."""
    top = max(mis_rows, key=lambda r: r["misspecification"])
    return {"max": top["misspecification"], "at_b": top["noise_b"], "at_k": top["slope_k"]}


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


def train(cfg: SACConfig, out, seed: int = 0, n_seeds: int = 1, variants: dict | None = None) -> list[dict]:
    """Trains n_seeds policies at once (vmapped over seeds seed, seed+1, ...), saves each (to `out`,
    or `out`/seed_S when several) and returns their training records.

    variants: None, or {name: {field: value}} of SACConfig's traced fields (sac.TRACED); then every
    variant x seed is one run of the same program, saved to `out`/name/seed_S, and its checkpoint's
    config holds that variant's values."""
    seeds = list(range(seed, seed + n_seeds))
    named = {"": {}} if variants is None else variants
    for name, fields in named.items():
        bad = sorted(set(fields) - set(sac.TRACED))
        if bad:
            raise UserError(
                f"teacher variant {name!r}: {', '.join(bad)} cannot vary in one program (traced: {sac.TRACED})"
            )
    runs = [(name, dataclasses.replace(cfg, **fields), s) for name, fields in named.items() for s in seeds]
    train_fn = make_train(cfg, progress=_Printer(f"teacher train ({len(runs)} run(s))"))[0]
    fn = jax.jit(jax.vmap(train_fn))
    keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray([s for _, _, s in runs]))
    variant = jax.tree_util.tree_map(lambda *v: jnp.stack(v), *[sac.Variant.of(c) for _, c, _ in runs])
    t0 = time.perf_counter()
    compiled = fn.lower(keys, variant).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    ts, metrics = jax.block_until_ready(compiled(keys, variant))
    train_s = time.perf_counter() - t0
    m = jax.tree_util.tree_map(np.asarray, metrics)
    n = max(1, m["reward"].shape[1] // 10)
    frames = (cfg.total_env_steps // cfg.n_envs) * cfg.n_envs
    records = []
    for i, (name, run_cfg, s) in enumerate(runs):
        record = {
            "env_steps": frames,
            "grad_steps": int(m["reward"].shape[1] * cfg.updates_per_iteration),
            "compile_s": compile_s,
            "train_s": train_s,
            "seeds_in_parallel": len(runs),
            "env_steps_per_s": frames * len(runs) / train_s,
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
            "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(run_cfg).items()},
            "training": record,
        }
        path = Path(out) / name if name else Path(out)
        path = path / f"seed_{s}" if n_seeds > 1 or variants is not None else path
        checkpoint.save(path, jax.tree_util.tree_map(lambda v: v[i], ts.policy()), meta)
        records.append({"checkpoint": str(path), "variant": name, **record})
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
