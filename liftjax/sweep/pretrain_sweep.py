"""Pre-training sweeps: each cell pre-trains a decoder and evaluates it as the original's scripts do.

A sweep of `mode: pretrain` (or `program:` pretrain.py / pretrain_mi.py, the original's) trains
one decoder per cell on the labelled pre-training set and measures it: `val_mae`, the kept
decoder's MAE on the validation people's labelled set (the original's val/act_mae), and a rollout
of `pretrain_eval_samples` env steps with the teacher as the user (b = k = 0, alpha = 1, no
dropout: the original's validate()): `encoder_mae` (intent MAE) and `encoder_reward` (mean
reward per step). Cells that differ only in TRACED keys run as one vmapped program; every other
difference (hidden, batch size, epochs, n_augment, ...) is a program of its own. results.csv has
one row per cell (session "val"); chunks are checkpointed, so a run resumes.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from liftjax import emg, users
from liftjax.emg import pretraining_set
from liftjax.errors import UserError
from liftjax.lift import finetune, pretraining
from liftjax.lift.pretraining import PretrainConfig, PretrainHParams
from liftjax.sweep import compiling, distributed, outdir, programs, schema
from liftjax.sweep.columns import PRETRAIN_METRICS as METRICS

# what one compiled pre-training program vmaps over (the rest of a cell is its program's)
TRACED = (
    "seed",
    "pretrain_seed",
    "pretrain_lr",
    "dropout",
    "pretrain_mi_weight",
    "pretrain_kl_weight",
    "pretrain_sl_weight",
)


@dataclasses.dataclass(frozen=True)
class Program:
    """One compiled group of pre-training cells."""

    index: int
    cells: list[int]
    static: dict  # a representative cell
    pretrain: PretrainConfig
    evaluation: finetune.FinetuneConfig  # the evaluation rollout's (pretrain_eval_samples steps)
    description: dict


def plan(cells: list[dict]) -> list[Program]:
    """The pre-training programs of a sweep's cells, checked (config, data, teacher)."""
    groups: dict[tuple, list[int]] = {}
    for i, c in enumerate(cells):
        groups.setdefault(tuple((k, repr(c[k])) for k in schema.KEYS if k not in TRACED), []).append(i)
    out = []
    for p, ids in enumerate(groups.values()):
        static = cells[ids[0]]
        try:
            evaluation = dataclasses.replace(
                schema.finetune_config(static),
                samples_per_session=static["pretrain_eval_samples"],
                rollout_dropout=False,
            )
        except ValueError as e:
            raise UserError(f"pretrain_eval_samples: {e}") from None
        programs.check_sources(static)
        data, split = programs.split_of(static)
        swept = [k for k in TRACED if len({repr(cells[i][k]) for i in ids}) > 1]
        description = {
            "program": p,
            "cells": len(ids),
            "vmapped_axes": swept,
            "mode": "pretrain",
            "objective": static["pretrain_loss"],
            "pretraining_rows": pretraining_set.train_rows(data, split, static["n_augment"]),
            "epochs": static["pretrain_epochs"],
            "batch_size": static["pretrain_batch_size"],
            "hidden": static["hidden"],
            "data": static["data"] or "synthetic",
            "target": programs.target_of(static),
            "evaluation_samples": static["pretrain_eval_samples"],
        }
        out.append(Program(p, ids, static, schema.pretrain_config(static), evaluation, description))
    return out


def dry_run(sweep) -> dict:
    """The plan of a pre-training sweep (--dry-run): its programs, after the checks `plan` makes."""
    return {
        "cells": len(sweep.cells),
        "mode": "pretrain",
        "axes": dict(sweep.axes),
        "programs": [p.description for p in sweep.programs],
        "notes": sweep.notes,
        "devices": [str(d) for d in jax.devices()],
    }


def _function(prog: Program):
    """The program's (train key, eval key, train x, y, val x, y, hparams, bank) -> metrics, vmapped
    over the cells and split over the local devices (a chunk: a multiple of their count)."""
    teacher_params, meta = users.load(prog.static["teacher"], robot=prog.static["robot"])
    pretrain = pretraining.make_pretrain(prog.pretrain)
    rollout = finetune.make_rollout(prog.evaluation, (users.Policy.from_meta(meta), teacher_params))

    def one(k_train, k_eval, train_x, train_y, val_x, val_y, hp, bank):
        params, history = pretrain(k_train, train_x, train_y, val_x, val_y, hp)
        zero = jnp.zeros((), jnp.float32)
        _, stats = rollout(k_eval, params, finetune.SimUser(bank=bank, b=zero, k=zero, alpha=zero + 1.0))
        return {"val_mae": history["best_val_mae"], "encoder_mae": stats["mae"], "encoder_reward": stats["reward"]}

    # every argument on the cells axis, each device running its own cells (the engine's shard_map)
    cells = compiling.shardings(False)[0]
    return compiling.sharded(jax.vmap(one), (cells,) * 8)


def _inputs(prog: Program, cells: list[dict], sets: dict) -> tuple:
    """The function's arguments for `cells`, each a leading cell axis; `sets` caches each
    pre-training seed's labelled set and target bank."""
    static = prog.static
    data, split = programs.split_of(static)
    target = programs.target_of(static)
    for seed in {c["pretrain_seed"] for c in cells} - set(sets):
        ps = pretraining.training_set(data, split, seed, static["n_augment"], static["augment_distribution"])
        bank = emg.feature_bank(data.people[target], normalize=ps.normalizer)
        sets[seed] = (ps, bank)
    stack = lambda f: jnp.stack([jnp.asarray(f(sets[c["pretrain_seed"]]), jnp.float32) for c in cells])  # noqa: E731
    train_x, val_x = stack(lambda s: s[0].normalizer(s[0].train_x)), stack(lambda s: s[0].normalizer(s[0].val_x))
    train_y, val_y = stack(lambda s: s[0].train_y), stack(lambda s: s[0].val_y)
    bank = jax.tree_util.tree_map(lambda *b: jnp.stack(b), *[sets[c["pretrain_seed"]][1] for c in cells])
    k_train = jnp.stack([pretraining.training_key(c["pretrain_seed"]) for c in cells])
    k_eval = jax.vmap(jax.random.PRNGKey)(jnp.asarray([c["seed"] for c in cells], jnp.uint32))
    f32 = lambda k: jnp.asarray([c[k] for c in cells], jnp.float32)  # noqa: E731
    weights = tuple(f32(k) for k in ("pretrain_mi_weight", "pretrain_kl_weight", "pretrain_sl_weight"))
    hp = PretrainHParams(f32("pretrain_lr"), f32("dropout"), weights)
    return k_train, k_eval, train_x, train_y, val_x, val_y, hp, bank


def _rows(sweep, ids: list[int], metrics: dict) -> list[dict]:
    out = []
    for j, ci in enumerate(ids):
        cell = sweep.cells[ci]
        row = {"cell": ci, "method": "pretrain", **{k: cell[k] for k in TRACED}}
        row.update(
            {k: json.dumps(cell[k]) if isinstance(cell[k], list) else cell[k] for k in sweep.axes if k not in TRACED}
        )
        row.update({"data": cell["data"] or "synthetic", "session": "val"})
        row.update({k: float(metrics[k][j]) for k in METRICS})
        out.append(row)
    return out


def run(sweep, out: Path, chunk: int | None = None, echo=None) -> dict:
    """Runs (or resumes) a pre-training sweep into `out`, each chunk's cells split over the local
    devices (one process); returns run.json's content."""
    if distributed.multi():
        raise UserError("a pre-training sweep runs in one process; start one process for it")
    out = Path(out)
    echo = echo or (lambda msg: tqdm.write(msg))
    outdir.claim(out, sweep)
    handle = outdir.lock(out)
    try:
        t_start = time.perf_counter()
        rows, timings = {}, {"programs": [], "started": time.time()}
        for prog in sweep.programs:
            size = compiling.chunk_size(prog.static, len(prog.cells), jax.device_count(), chunk)
            chunks = [prog.cells[i : i + size] for i in range(0, len(prog.cells), size)]
            t = {"program": prog.index, "cells": len(prog.cells), "chunk": size, "chunks": []}
            timings["programs"].append(t)
            fn, sets = None, {}
            for c, ids in enumerate(chunks):
                path = outdir.chunk_path(out, prog.index, c)
                metrics = outdir.saved_chunk(path, ids, echo)
                if metrics is None:
                    fn = fn or _function(prog)
                    padded = ids + [ids[-1]] * (size - len(ids))
                    inputs = _inputs(prog, [sweep.cells[i] for i in padded], sets)
                    t0 = time.perf_counter()
                    res = jax.block_until_ready(fn(*inputs))
                    seconds = time.perf_counter() - t0
                    metrics = {k: np.asarray(v)[: len(ids)] for k, v in res.items()}
                    outdir.save_chunk(path, ids, metrics)
                    t["chunks"].append({"chunk": c, "cells": len(ids), "seconds": seconds})
                    echo(
                        f"pre-training program {prog.index} chunk {c + 1}/{len(chunks)}: {len(ids)} cells in "
                        f"{seconds:.1f} s (compile included); mean val MAE {metrics['val_mae'].mean():.4f}, "
                        f"encoder MAE {metrics['encoder_mae'].mean():.4f}"
                    )
                else:
                    t["chunks"].append({"chunk": c, "resumed": True})
                rows[prog.index, c] = _rows(sweep, ids, metrics)
                outdir.write_results(out, [r for key in sorted(rows) for r in rows[key]])
        timings["total_s"] = time.perf_counter() - t_start
        timings["all_invocations_s"] = outdir.earlier_seconds(out) + timings["total_s"]
        info = outdir.run_info(sweep, sweep.programs, False, timings)
        outdir.write_run_info(out, info)
        return info
    finally:
        handle.close()
