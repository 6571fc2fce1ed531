"""The user-model factorial: which of the original's SAC differences give the paper's users.

    python benchmarks/user_model_factorial.py --out runs/user_model --seeds 3 --envs 128

Trains the conditioned user/teacher policy once per variant and seed and measures, for each, the
two target tables before any fine-tuning (liftjax.users.teachers.make_tables: the original
notebook's policy-std protocol, compared with docs/results/original_policy_std.csv, and the
paper's Fig. 5 misspecification) and the teacher's mode success over 200 episodes of 50 steps.

The variants: the observation normaliser (on, or off: raw observations, the original's) x
truncation (masked, or bootstrapped: the original's) in one program per std mapping (brax's
softplus + 0.1, or the original's clamped biased softplus), then `collection`: every setting the
original's, with its batches of 1,000 frames followed by 1,000 updates (--collection-envs envs).
A group whose rows are in OUT/factorial.csv is not trained again (a cut-off call resumes).
OUT/factorial.csv holds a row per run; OUT/tables/VARIANT_seedS_{policy_std,misspecification}.csv
its tables; OUT/checkpoints/VARIANT/seed_S its checkpoint; OUT/pick.json the variant whose
users come closest (the rule in `pick`).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import common  # noqa: E402
from liftjax import envs  # noqa: E402
from liftjax.users import checkpoint  # noqa: E402
from liftjax.users.evaluate import evaluate  # noqa: E402
from liftjax.users.policy import Policy, UserType  # noqa: E402
from liftjax.users.sac_config import PRESETS, SACConfig  # noqa: E402
from liftjax.users.teachers import (  # noqa: E402
    compare_std,
    make_tables,
    misspecification_summary,
    table_rows,
    train,
    write_csv,
)

REFERENCE = Path(__file__).resolve().parents[1] / "docs" / "results" / "original_policy_std.csv"
TRACED_VARIANTS = {
    f"{'norm' if n else 'raw'}_{'boot' if b else 'mask'}": {"normalize_observations": n, "bootstrap_truncation": b}
    for n in (True, False)
    for b in (False, True)
}
FIELDS = (
    "group",
    "variant",
    "seed",
    "std_mapping",
    "normalize_observations",
    "bootstrap_truncation",
    "n_envs",
    "collect_steps",
    "std_mean_abs_diff",
    "std_max_abs_diff",
    "std_b0",
    "std_b1",
    "std_k0",
    "std_k1",
    "std_b0k0",
    "std_b1k0",
    "std_b1k1",
    "std_b0k1",
    "misspecification_max",
    "misspecification_at_b",
    "misspecification_at_k",
    "teacher_success",
    "teacher_final_distance",
    "compile_s",
    "train_s",
    "device",
)


def groups(args) -> dict[str, tuple[SACConfig, dict]]:
    """{group: (static config, {variant: traced fields})}."""
    base = SACConfig(total_env_steps=args.steps, n_envs=args.envs, updates_per_step=args.envs)
    original = {
        k: v for k, v in PRESETS["original"].items() if k not in ("n_envs", "updates_per_step", "collect_steps")
    }
    collection = dataclasses.replace(
        base,
        **original,
        n_envs=args.collection_envs,
        updates_per_step=args.collection_envs,
        collect_steps=max(1, 1000 // args.collection_envs),
    )
    return {
        "softplus": (base, TRACED_VARIANTS),
        "biased_softplus": (dataclasses.replace(base, std_mapping="biased_softplus"), TRACED_VARIANTS),
        "collection": (collection, {"original": {}}),
    }


def measure(loaded: list[tuple], key) -> list[dict]:
    """The tables and the teacher's mode quality of loaded checkpoints ((params, meta) each) of one
    policy shape, vmapped."""
    meta = loaded[0][1]
    policy = Policy.from_meta(meta)
    params = jax.tree_util.tree_map(lambda *v: jnp.stack(v), *[p for p, _ in loaded])
    tables = jax.jit(jax.vmap(make_tables(policy, meta["robot"]), in_axes=(0, None)))(params, key)
    env = envs.UserNoise(envs.make("FetchReach", robot=meta["robot"], episode_length=50))
    teacher = UserType(jnp.zeros(()), jnp.zeros(()), jnp.ones(()))
    quality = jax.jit(jax.vmap(lambda p: evaluate(policy, p, env, key, teacher, jnp.zeros(2), 200, False)))(params)
    tables, quality = jax.device_get((tables, quality))
    out = []
    for i in range(len(loaded)):
        out.append(
            {
                "tables": {k: v[i] for k, v in tables.items()},
                "success": float(quality["success_rate"][i]),
                "final_distance": float(quality["final_distance"][i]),
            }
        )
    return out


def _row(group, variant, seed, cfg: SACConfig, std_rows, mis_rows, m, record, reference) -> dict:
    """factorial.csv's row of one run: its settings, its tables against the reference, its teacher."""
    cmp, mis = compare_std(std_rows, reference), misspecification_summary(mis_rows)
    std = {(x["believed_b"], x["believed_k"]): x["policy_std"] for x in std_rows}
    return {
        "group": group,
        "variant": variant,
        "seed": seed,
        "std_mapping": cfg.std_mapping,
        "normalize_observations": cfg.normalize_observations,
        "bootstrap_truncation": cfg.bootstrap_truncation,
        "n_envs": cfg.n_envs,
        "collect_steps": cfg.collect_steps,
        "std_mean_abs_diff": cmp["mean_abs_diff"],
        "std_max_abs_diff": cmp["max_abs_diff"],
        "std_b0": cmp["by_b"][0],
        "std_b1": cmp["by_b"][-1],
        "std_k0": cmp["by_k"][0],
        "std_k1": cmp["by_k"][-1],
        "std_b0k0": std[(0.0, 0.0)],
        "std_b1k0": std[(1.0, 0.0)],
        "std_b1k1": std[(1.0, 1.0)],
        "std_b0k1": std[(0.0, 1.0)],
        "misspecification_max": mis["max"],
        "misspecification_at_b": mis["at_b"],
        "misspecification_at_k": mis["at_k"],
        "teacher_success": m["success"],
        "teacher_final_distance": m["final_distance"],
        "compile_s": record.get("compile_s"),
        "train_s": record.get("train_s"),
        "device": record.get("device"),
    }


def _write_tables(out: Path, tag: str, std_rows, mis_rows) -> None:
    write_csv(out / "tables" / f"{tag}_policy_std.csv", std_rows)
    write_csv(out / "tables" / f"{tag}_misspecification.csv", mis_rows)


def run_group(name, cfg, variants, args, reference) -> list[dict]:
    out = Path(args.out)
    t0 = time.perf_counter()
    records = train(cfg, out / "checkpoints" / name, args.seed, args.seeds, variants)
    print(f"{name}: trained {len(records)} runs in {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    measured = measure([checkpoint.load(r["checkpoint"]) for r in records], jax.random.PRNGKey(args.seed))
    rows = []
    for r, m in zip(records, measured):
        std_rows, mis_rows = table_rows(m["tables"])
        _write_tables(out, f"{name}_{r['variant']}_seed{r['seed']}", std_rows, mis_rows)
        run_cfg = dataclasses.replace(cfg, **variants[r["variant"]])
        rows.append(_row(name, r["variant"], r["seed"], run_cfg, std_rows, mis_rows, m, r, reference))
    return rows


def measure_given(paths: list[str], args, reference) -> list[dict]:
    """Rows of checkpoints trained elsewhere (group "measured", variant the folder's name), each
    measured as the factorial's own runs are (a checkpoint from before the user-model keys: the
    defaults, raw observations where its normaliser never left mean 0, std 1)."""
    rows = []
    for path in map(Path, paths):
        params, meta = checkpoint.load(path)
        fields = {f.name for f in dataclasses.fields(SACConfig)}
        config = {k: tuple(v) if isinstance(v, list) else v for k, v in meta["config"].items() if k in fields}
        at_init = bool(np.allclose(params.normalizer.mean, 0) and np.allclose(params.normalizer.std, 1))
        config.setdefault("normalize_observations", not at_init)  # raw where the normaliser never moved
        m = measure([(params, meta)], jax.random.PRNGKey(args.seed))[0]
        std_rows, mis_rows = table_rows(m["tables"])
        _write_tables(Path(args.out), f"measured_{path.name}", std_rows, mis_rows)
        record, cfg = meta.get("training", {}), SACConfig(**config)
        rows.append(_row("measured", path.name, record.get("seed"), cfg, std_rows, mis_rows, m, record, reference))
        print(f"measured {path}", file=sys.stderr, flush=True)
    return rows


def pick(rows: list[dict], max_misspecification: float = 0.40, min_success: float = 0.9) -> dict:
    """The rule: of the (group, variant)s whose seeds' mean teacher success is at least min_success
    and mean Fig. 5 maximum at most max_misspecification (the users issue's bar), the one of the
    lowest mean policy-std |d| from the original's table (all variants if none qualify); of its
    seeds, the one of the lowest |d|. Returns the variant's means and the seed's checkpoint."""
    by = {}
    for r in rows:
        by.setdefault((r["group"], r["variant"]), []).append(r)
    mean = {k: {f: float(np.mean([float(r[f]) for r in v])) for f in FIELDS[8:23]} for k, v in by.items()}
    ok = [
        k
        for k, m in mean.items()
        if m["teacher_success"] >= min_success and m["misspecification_max"] <= max_misspecification
    ]
    best = min(ok or list(mean), key=lambda k: mean[k]["std_mean_abs_diff"])
    seed_row = min(by[best], key=lambda r: float(r["std_mean_abs_diff"]))
    return {
        "group": best[0],
        "variant": best[1],
        "qualified": bool(ok),
        "means": mean[best],
        "seed": int(seed_row["seed"]),
        "checkpoint": best[1] if best[0] == "measured" else f"checkpoints/{best[0]}/{best[1]}/seed_{seed_row['seed']}",
        "rule": pick.__doc__.split("Returns")[0].strip(),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="runs/user_model")
    p.add_argument("--steps", type=int, default=150_000, help="env steps (frames) per run")
    p.add_argument("--envs", type=int, default=128, help="parallel envs of the softplus/biased_softplus groups")
    p.add_argument("--collection-envs", type=int, default=8, help="envs of the collection group (1: the original's)")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--groups", nargs="+", default=["softplus", "biased_softplus", "collection"])
    p.add_argument("--reference", default=str(REFERENCE), help="the original's policy-std table (CSV)")
    p.add_argument(
        "--measure",
        nargs="+",
        default=None,
        metavar="CHECKPOINT",
        help="train nothing: measure these checkpoints into OUT/factorial.csv (group measured)",
    )
    args = p.parse_args()
    with open(args.reference) as f:
        reference = list(csv.DictReader(f))
    out = Path(args.out)
    table = out / "factorial.csv"
    rows = list(csv.DictReader(open(table))) if table.exists() else []
    done = {r["group"] for r in rows}
    if args.measure:
        again = {Path(p).name for p in args.measure}
        kept = [r for r in rows if not (r["group"] == "measured" and r["variant"] in again)]
        rows = kept + measure_given(args.measure, args, reference)
        write_csv(table, rows, FIELDS)
    for name in [] if args.measure else args.groups:
        cfg, variants = groups(args)[name]
        if name in done:
            print(f"{name}: in {table} already", file=sys.stderr)
            continue
        rows += run_group(name, cfg, variants, args, reference)
        write_csv(table, rows, FIELDS)
        print(f"{name}: {len(rows)} rows in {table}", file=sys.stderr, flush=True)
    choice = pick(rows)
    (out / "pick.json").write_text(json.dumps(choice, indent=1))
    common.write(
        "user_model_factorial",
        {"rows": rows, "pick": choice, "steps": args.steps, "envs": args.envs, "seeds": args.seeds},
        tag="measured" if args.measure else f"{args.steps // 1000}k",
    )
    print(json.dumps(choice))


if __name__ == "__main__":
    main()
