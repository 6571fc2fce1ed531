"""The pre-training program: each cell pre-trains a decoder and evaluates it as the original's scripts do.

A sweep of `mode: pretrain` (or `program:` pretrain.py / pretrain_mi.py, the original's) runs
through the one engine (liftjax/sweep/engine.py) like any sweep, with this program in place of the
fine-tuning one: one decoder per cell, trained on the labelled pre-training set, then measured:
`val_mae`, the kept decoder's MAE on the validation people's labelled set (the original's
val/act_mae), and a rollout of `pretrain_eval_samples` env steps with the teacher as the user
(b = k = 0, alpha = 1, no dropout: the original's validate()): `encoder_mae` (intent MAE) and
`encoder_reward` (mean reward per step). Cells that differ only in TRACED keys are one vmapped
program; every other difference (hidden, batch size, epochs, n_augment, ...) a program of its own.
Its metrics have one round, the validation (results.csv's session "val"); `--save` keeps each
cell's pre-trained decoder as its session 0.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from liftjax import emg, users
from liftjax.emg import pretraining_set
from liftjax.errors import UserError
from liftjax.lift import finetune, pretraining
from liftjax.lift.losses import critic_flops
from liftjax.sweep import programs, schema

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


class Labelled(NamedTuple):
    """A cell's labelled sets (normalised) and its target's feature bank, normalised alike."""

    train_x: jax.Array
    train_y: jax.Array
    val_x: jax.Array
    val_y: jax.Array
    bank: emg.FeatureBank


def plan(cells: list[dict]) -> list[programs.Program]:
    """The pre-training programs of a sweep's cells, checked (config, data, teacher)."""
    groups: dict[tuple, list[int]] = {}
    for i, c in enumerate(cells):
        groups.setdefault(tuple((k, repr(c[k])) for k in schema.KEYS if k not in TRACED), []).append(i)
    return [program(p, ids, cells) for p, ids in enumerate(groups.values())]


def program(index: int, ids: list[int], cells: list[dict]) -> programs.Program:
    static = cells[ids[0]]
    try:
        evaluation = dataclasses.replace(
            schema.finetune_config(static), samples_per_session=static["pretrain_eval_samples"], rollout_dropout=False
        )
    except ValueError as e:
        raise UserError(f"pretrain_eval_samples: {e}") from None
    programs.check_sources(static)
    data, split = programs.split_of(static)
    rows = pretraining_set.train_rows(data, split, static["n_augment"])
    steps = static["pretrain_epochs"] * (rows // static["pretrain_batch_size"])
    swept = [k for k in TRACED if len({repr(cells[i][k]) for i in ids}) > 1]
    target = programs.target_of(static)
    description = {
        "program": index,
        "cells": len(ids),
        "vmapped_axes": swept,
        "method": "pretrain",
        "objective": static["pretrain_loss"],
        "pretraining_rows": rows,
        "epochs": static["pretrain_epochs"],
        "batch_size": static["pretrain_batch_size"],
        "steps_per_session": [steps],
        "hidden": static["hidden"],
        "data": static["data"] or "synthetic",
        "target": target,
        "evaluation_samples": static["pretrain_eval_samples"],
        "summary": (
            f"{len(ids)} cells, vmapped over {swept}, {static['pretrain_loss']} loss, {static['pretrain_epochs']} "
            f"epochs x {rows:,} rows, batch {static['pretrain_batch_size']}, hidden {static['hidden']}"
        ),
    }
    config = schema.pretrain_config(static)
    return programs.Program(
        index,
        list(ids),
        static,
        "pretrain",
        [target],
        evaluation,
        config,
        None,
        rows,
        [steps],
        description,
        row_keys=TRACED,
        headline="val_mae",
    )


def critic_work(prog: programs.Program) -> float:
    """The program's InfoNCE FLOPs over its pre-training steps (none for behaviour cloning)."""
    if prog.pretrain.objective == "bc":
        return 0.0
    return critic_flops(prog.pretrain.loss, prog.pretrain.batch_size, 1) * sum(prog.steps) * len(prog.cells)


def _axes(cell, shared) -> tuple:
    """The batched function's argument tree (keys, labelled, hparams, start): every input per cell."""
    return cell, cell, cell, shared


def prepare(prog: programs.Program, cells: list[dict], progress=None, save=None):
    """The Prepared of a pre-training program (programs.prepare's contract): its function (keys (train, eval), Labelled,
    PretrainHParams, start ()) -> metrics (cells, 1), with "params" (cells, 1, ...) where `save`
    asks for the decoders; `progress` is unused (the pre-training has no host callback)."""
    static = prog.static
    teacher_params, teacher_meta = users.load(static["teacher"], robot=static["robot"])
    policy = users.Policy.from_meta(teacher_meta)
    pretrain = pretraining.make_pretrain(prog.pretrain)
    rollout = finetune.make_rollout(prog.finetune, (policy, teacher_params))

    def one(keys, labelled: Labelled, hp, start):
        params, history = pretrain(keys[0], labelled.train_x, labelled.train_y, labelled.val_x, labelled.val_y, hp)
        zero = jnp.zeros((), jnp.float32)
        _, stats = rollout(keys[1], params, finetune.SimUser(bank=labelled.bank, b=zero, k=zero, alpha=zero + 1.0))
        out = {"val_mae": history["best_val_mae"], "encoder_mae": stats["mae"], "encoder_reward": stats["reward"]}
        out = {k: v[None] for k, v in out.items()}  # one round: the validation
        if save is not None:
            out["params"] = jax.tree_util.tree_map(lambda a: a[None], params)
        return out

    data, split = programs.split_of(static)
    ids = [cells[i] for i in prog.cells]
    sets = {}
    for seed in dict.fromkeys(c["pretrain_seed"] for c in ids):
        ps = programs.labelled_set(dict(static, pretrain_seed=seed))
        sets[seed] = (ps, emg.feature_bank(data.people[prog.people[0]], normalize=ps.normalizer))
    per_cell = [sets[c["pretrain_seed"]] for c in ids]
    stack = lambda *a: jnp.stack([jnp.asarray(x, jnp.float32) for x in a])  # noqa: E731
    labelled = Labelled(
        stack(*(ps.normalizer(ps.train_x) for ps, _ in per_cell)),
        stack(*(ps.train_y for ps, _ in per_cell)),
        stack(*(ps.normalizer(ps.val_x) for ps, _ in per_cell)),
        stack(*(ps.val_y for ps, _ in per_cell)),
        jax.tree_util.tree_map(lambda *b: jnp.stack(b), *[bank for _, bank in per_cell]),
    )
    keys = (
        jnp.stack([pretraining.training_key(c["pretrain_seed"]) for c in ids]),
        jax.vmap(jax.random.PRNGKey)(jnp.asarray([c["seed"] for c in ids], jnp.uint32)),
    )
    f32 = lambda k: jnp.asarray([c[k] for c in ids], jnp.float32)  # noqa: E731
    weights = tuple(f32(k) for k in ("pretrain_mi_weight", "pretrain_kl_weight", "pretrain_sl_weight"))
    hp = pretraining.PretrainHParams(f32("pretrain_lr"), f32("dropout"), weights)
    first_ps, first_bank = per_cell[0]
    return programs.Prepared(
        prog,
        jax.vmap(one, in_axes=_axes(0, None)),
        (keys, labelled, hp),
        first_bank,
        prog.people,
        (),
        (data, split, first_ps),
        teacher_meta,
        (policy, teacher_params),
        progress,
        save,
        _axes,
        {i: ps.normalizer for i, (ps, _) in zip(prog.cells, per_cell)},
        ("pretrain", repr(prog.pretrain), repr(prog.finetune), programs.teacher_digest(teacher_meta, teacher_params))
        + (save,),
    )
