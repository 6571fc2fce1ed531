"""One compiled program of a sweep: everything its cells share, and its batched finetune.

Cells that agree on every static key (liftjax.config) form one program. Preparing it loads
the EMG data and the teacher, pre-trains the decoder (or loads the pre-training cached in
the output directory under a hash of the pre-training keys), and builds
`batched(keys, users, hparams)`: finetune vmapped over cells.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from liftjax import checkpoints, config, emg, users
from liftjax.emg import pretraining_set
from liftjax.lift import pretrained
from liftjax.lift.finetune import SimUser, hparams, make_finetune


@dataclasses.dataclass
class Program:
    index: int
    cells: list[int]  # indices into the sweep's cell list
    static: dict  # one representative cell (its static keys are the program's)

    def describe(self, all_cells: list[dict]) -> dict:
        swept = {k for k in config.TRACED if len({repr(all_cells[i][k]) for i in self.cells}) > 1}
        return {"program": self.index, "cells": len(self.cells), "vmapped_axes": sorted(swept),
                "sessions": self.static["n_sessions"], "samples_per_session": self.static["samples_per_session"],
                "steps_per_session": config.finetune_config(self.static).session_steps(),
                "hidden": self.static["hidden"], "robot": self.static["robot"],
                "data": self.static["data"] or "synthetic"}


def plan(cells: list[dict]) -> list[Program]:
    groups: dict[tuple, list[int]] = {}
    for i, c in enumerate(cells):
        groups.setdefault(config.static_key(c), []).append(i)
    return [Program(p, idx, cells[idx[0]]) for p, idx in enumerate(groups.values())]


def pretrain_hash(cell: dict) -> str:
    blob = json.dumps({k: cell[k] for k in config.PRETRAIN_KEYS}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def validate(static: dict) -> None:
    """Fails (UserError) before anything is written if the config, data or teacher is bad."""
    config.finetune_config(static)
    if static["data"] is not None:
        emg.dataset.check(static["data"])
    path = Path(static["teacher"]) if static["teacher"] else users.checkpoint.DEFAULT
    checkpoints.read_meta(path.expanduser().resolve(), "teacher", ("robot",))


@dataclasses.dataclass
class Prepared:
    batched: callable
    bank: emg.FeatureBank
    pretrained_meta: dict
    teacher_meta: dict


def prepare(static: dict, out_dir: Path, log=print, reuse: Path | None = None) -> Prepared:
    """Everything a program's cells share. The pre-trained decoder is cached in
    out_dir/pretrained/HASH; `reuse` names another sweep directory whose cache is tried first."""
    data = emg.load(static["data"])
    validation = static["validation"]
    name = pretrain_hash(static)
    cache = out_dir / "pretrained" / name
    if reuse is not None and (Path(reuse) / "pretrained" / name / "meta.json").is_file():
        cache = Path(reuse) / "pretrained" / name
    loss = config.loss_config(static)
    split = pretraining_set.default_split(data, static["target"], validation)
    if (cache / "meta.json").is_file():
        pre = pretrained.load(cache, loss)
        ps = pretrained.training_set(data, split, static["pretrain_seed"], static["n_augment"])
        log(f"pre-trained decoder loaded from {cache} (val MAE {pre.meta['best_val_mae']:.4f})")
    else:
        log(f"pre-training on {data.source} ({static['pretrain_epochs']} epochs)...")
        pre, ps = pretrained.run(data, config.pretrain_config(static), static["pretrain_seed"],
                                 static["target"], validation, static["n_augment"])
        pretrained.save(cache, pre)
        log(f"pre-trained in {pre.meta['seconds']:.1f} s, val MAE {pre.meta['best_val_mae']:.4f} -> {cache}")
    teacher_params, teacher_meta = users.load(static["teacher"], robot=static["robot"])
    policy = users.Policy(users.make_networks(teacher_meta["obs_size"], teacher_meta["hidden"]))
    norm = pre.normalizer
    finetune = make_finetune(config.finetune_config(static), (policy, teacher_params), pre.params,
                             (norm(ps.train_x), ps.train_y))
    bank = emg.feature_bank(data.people[split.target], normalize=norm)
    user_axes = SimUser(0, 0, 0, None)
    batched = jax.vmap(finetune, in_axes=(0, user_axes, 0))
    return Prepared(batched, bank, {**pre.meta, "cache": str(cache)}, teacher_meta)


def cell_inputs(cells: list[dict], bank: emg.FeatureBank):
    """(keys, users, hparams) arrays for a list of cells (leading axis = cell)."""
    col = lambda k, dtype=np.float32: jnp.asarray(np.array([c[k] for c in cells], dtype))  # noqa: E731
    keys = jax.vmap(jax.random.PRNGKey)(col("seed", np.uint32))
    user = SimUser(col("noise_slope"), col("noise"), col("alpha"), bank)
    hp = hparams(col("beta"), col("lam"), col("copy_teacher"), col("lr"))
    return keys, user, hp
