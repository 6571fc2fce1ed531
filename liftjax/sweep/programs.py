"""The compiled programs of a sweep: cells grouped by their static keys, planned once.

`plan(cells)` groups the cells that agree on every static key (liftjax.sweep.schema) into
`Program`s, each carrying what is derived from its keys (configs, pre-training rows, steps per
session, its description) and checked before anything is written (config, data, teacher, drift
ranges). Copy-the-teacher cells get a program of their own, without the fine-tuning InfoNCE
that method weighs by 0, where they would spend at least SPLIT_FLOPS on it. `prepare(program)`
does its host-side work (EMG data, labelled set, teacher, every cell's inputs) and builds the
batched finetune, whose shapes are known before any pre-training has run.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json

import jax
import jax.numpy as jnp
import numpy as np

from liftjax import emg, users
from liftjax.emg import pretraining_set
from liftjax.errors import UserError
from liftjax.lift import pretraining
from liftjax.lift.finetune import FinetuneConfig, HParams, SimUser, Start, batch_axes, make_finetune
from liftjax.lift.losses import critic_flops
from liftjax.lift.networks import init_params
from liftjax.lift.pretraining import PretrainConfig
from liftjax.sweep import schema

# Critic FLOPs copy-the-teacher cells must save before they get their own program: about what a
# 2-core CPU computes in the time a second compile of a sweep program costs there (docs/performance.md);
# on a GPU host that compile overlaps the first program's run, and any grid this large gains.
SPLIT_FLOPS = 1e12


@dataclasses.dataclass(frozen=True)
class Program:
    """One compiled group of cells and what its static keys determine: a fine-tuning program
    (this module's) or a pre-training one (liftjax/sweep/pretraining_program.py: method
    "pretrain", no shared pre-training, so pretrain_hash None, one step count, its evaluation
    rollout's config as `finetune`)."""

    index: int
    cells: list[int]  # indices into the sweep's cell list
    static: dict  # one representative cell (its static keys are the program's)
    method: str  # "lift", "copy_teacher" (the fine-tuning InfoNCE left out) or "both"
    people: list[str]  # its cells' target people, in order of first appearance
    finetune: FinetuneConfig  # finetune_infonce set by the method
    pretrain: PretrainConfig
    pretrain_hash: str  # names its pre-training's cache (OUT/pretrained/HASH)
    pretraining_rows: int  # rows of the labelled pre-training set (what `upsampled` upsamples to)
    steps: list[int]  # Adam steps after each session's rollout (the validation trains none)
    description: dict  # what --dry-run and run.json say of it
    row_keys: tuple = schema.TRACED  # the traced keys every results.csv row of its cells names
    headline: str = "mae"  # the metric whose validation mean a finished chunk's line gives


def plan(cells: list[dict]) -> list[Program]:
    """The fine-tuning programs of a sweep's cells; UserError, before anything is written, for a
    cell whose config, data or teacher is bad or whose drifting b or alpha starts outside its range."""
    _check_drift(cells)
    groups: dict[tuple, list[int]] = {}
    for i, c in enumerate(cells):
        groups.setdefault(schema.static_key(c), []).append(i)
    progs: list[tuple[list[int], str]] = []
    for idx in groups.values():
        by_method = {
            m: [i for i in idx if cells[i]["copy_teacher"] == (m == "copy_teacher")] for m in ("lift", "copy_teacher")
        }
        if all(by_method.values()) and _saved_flops(cells[idx[0]], len(by_method["copy_teacher"])) < SPLIT_FLOPS:
            progs.append((idx, "both"))
        else:
            progs += [(ids, m) for m, ids in by_method.items() if ids]
    return [program(p, idx, cells, m) for p, (idx, m) in enumerate(progs)]


def program(index: int, ids: list[int], cells: list[dict], method: str = "both") -> Program:
    """The program of cells[i] for i in `ids` (cells that share their static keys), checked."""
    static = cells[ids[0]]
    finetune = dataclasses.replace(schema.finetune_config(static), finetune_infonce=method != "copy_teacher")
    rows, steps = _schedule(static)
    if sum(steps) > schema.INT32_MAX:
        raise UserError(
            f"a cell would train {sum(steps):,} Adam steps over its {len(steps)} sessions, past the "
            f"{schema.INT32_MAX:,} a program counts: lower n_sessions, epochs or max_steps"
        )
    check_sources(static)
    people = target_people([cells[i] for i in ids])
    swept = {k for k in schema.traced_keys(static) if len({repr(cells[i][k]) for i in ids}) > 1}
    note = None
    if static["schedule"] == "upsampled" and min(steps) < static["max_steps"]:
        note = (
            f"sessions train {steps} steps, below max_steps {static['max_steps']}: {static['epochs']} "
            f"epochs over the pre-training set's {rows:,} rows ({static['data'] or 'the synthetic stand-in'}) "
            "reach no further (the real Myo Armband data's pre-training set is larger: docs/sweeps.md)"
        )
    description = {
        "note": note,
        "cell_steps": len(ids) * sum(steps),
        "program": index,
        "cells": len(ids),
        "vmapped_axes": sorted(swept),
        "method": method,
        "sessions": static["n_sessions"],
        "samples_per_session": static["samples_per_session"],
        "steps_per_session": steps,
        "pretraining_rows": rows,
        "schedule": static["schedule"],
        "hidden": static["hidden"],
        "critic_kernel": static["critic_kernel"],
        "matmul_dtype": static["matmul_dtype"],
        "robot": static["robot"],
        "data": static["data"] or "synthetic",
        "split": static["split"],
        "targets": people,
        "summary": (
            f"{len(ids)} cells, vmapped over {sorted(swept)}, {static['n_sessions']} sessions x "
            f"{static['samples_per_session']} samples, steps {steps}, critic {static['critic_kernel']} "
            f"({static['matmul_dtype']})"
        ),
    }
    return Program(
        index,
        list(ids),
        static,
        method,
        people,
        finetune,
        schema.pretrain_config(static),
        pretrain_hash(static),
        rows,
        steps,
        description,
    )


def _schedule(static: dict) -> tuple[int, list[int]]:
    """(rows of the labelled pre-training set, counted; the Adam steps after each session's rollout)."""
    data, split = split_of(static)
    rows = pretraining_set.train_rows(data, split, static["n_augment"])
    return rows, schema.finetune_config(static).session_steps(rows)


def _saved_flops(static: dict, n_copy: int) -> float:
    """Critic FLOPs `n_copy` copy-the-teacher cells of these static keys spend on the fine-tuning InfoNCE."""
    return critic_flops(schema.loss_config(static), static["batch_size"], 1) * sum(_schedule(static)[1]) * n_copy


def critic_work(prog: Program) -> float:
    """The program's critic FLOPs: its cells' InfoNCE over every step (twice where it fine-tunes with one)."""
    per_step = critic_flops(prog.finetune.loss, prog.finetune.batch_size, 1 if prog.method == "copy_teacher" else 2)
    return per_step * sum(prog.steps) * len(prog.cells)


def target_people(cells: list[dict]) -> list[str]:
    """The cells' target people in order of first appearance (null: the cells' default person)."""
    out = []
    for t in map(target_of, cells):
        if t not in out:
            out.append(t)
    return out


def pretrain_hash(cell: dict) -> str:
    """A hash of what the pre-training depends on: the pre-training keys (schema.PRETRAIN_KEYS),
    those declared off_default only where the cell sets them off their defaults (at its default
    such a key leaves the hash as it is without it); under split: shared without the target (one
    pre-training serves every target) and with the split, which split: target leaves out."""
    cell = schema.pretrain_cell(cell)
    keys = {
        k: cell[k]
        for k in schema.PRETRAIN_KEYS
        if k not in schema.PRETRAIN_KEYS_OFF_DEFAULT or cell[k] != schema.KEYS[k].default
    }
    if cell["split"] != "target":
        keys = {**{k: v for k, v in keys.items() if k != "target"}, "split": cell["split"]}
    blob = json.dumps(keys, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def check_sources(static: dict) -> None:
    """The data and the teacher (its meta, arrays' shapes and finiteness, robot) are readable."""
    if static["data"] is not None:
        emg.dataset.check(static["data"])
    users.load(static["teacher"], robot=static["robot"])


def _check_drift(cells: list[dict]) -> None:
    """UserError for a cell whose drifting b or alpha starts outside the range it drifts within
    (it would be clipped there, silently)."""
    for i, c in enumerate(cells):
        for value, drift, bounds in (("noise", "noise_drift", "noise_range"), ("alpha", "alpha_drift", "alpha_range")):
            lo, hi = c[bounds]
            if any(c[drift]) and not lo <= c[value] <= hi:
                raise UserError(
                    f"cell {i}: {value} = {c[value]} lies outside {bounds} [{lo}, {hi}], within which "
                    f"{drift} {c[drift]} keeps it; widen {bounds} or set {value} inside it"
                )


@dataclasses.dataclass
class Prepared:
    """A program's host-side part: the batched finetune and the inputs of every one of its cells."""

    program: Program  # what it was prepared for (the critic kernel it compiles with)
    batched: callable  # (keys, users, hparams, start) -> metrics, each with a leading cell axis
    inputs: tuple  # (keys, users, hparams) of the program's cells, a leading axis in prog.cells' order
    bank: emg.FeatureBank  # the target's; under split: shared, the program's targets' stacked
    people: list[str]  # the target people the bank holds, in its order
    start_shape: Start  # of jax.ShapeDtypeStruct: what the pre-trained start will be
    labelled: tuple  # (EMG data, split, PretrainingSet): what its pre-training trains on
    teacher_meta: dict
    teacher: tuple  # (Policy, its params): what the program's users act with
    progress: callable = None  # the host callback it was built with (make_finetune's), or None
    save: str | None = None  # the parameters its metrics hold (make_finetune's save), or None
    axes: callable = batch_axes  # (cell, shared) -> its argument tree with those leaves (batch_axes's contract)
    normalizers: dict | None = None  # cell -> the normaliser its decoder reads with; None: the start's
    # what `batched` computes, hashable (its kind, configs, teacher, what it returns): two Prepared
    # of one identity compile to one program (compiling.compile_program); None: never reused
    identity: tuple | None = None


@functools.lru_cache(maxsize=4)
def _data(data_path, people="recordings"):
    """The EMG data with its people grouped by the `people` rule (emg.dataset.people)."""
    return emg.dataset.people(emg.load(data_path), people)


def _split_keys(static: dict) -> tuple:
    """What the cell's split depends on, hashable: (data, people, target, validation, split rule)."""
    validation = None if static["validation"] is None else tuple(static["validation"])
    target = static["target"] if static["split"] == "target" else None
    return static["data"], static["people"], target, validation, static["split"]


def _split(data_path, people, target, validation, rule):
    data = _data(data_path, people)
    return data, pretraining_set.default_split(data, target, None if validation is None else list(validation), rule)


def split_of(static: dict):
    """(EMG data, split) the cell pre-trains with."""
    return _split(*_split_keys(static))


@functools.lru_cache(maxsize=8)  # a pre-training sweep's seeds, or a fine-tuning sweep's pre-trainings
def _pretraining_set(split_keys: tuple, seed, n_augment, distribution):
    data, split = _split(*split_keys)
    return data, split, pretraining.training_set(data, split, seed, n_augment, distribution)


def _training_data(static: dict):
    """(EMG data, split, PretrainingSet): built once for the programs of a sweep that share it."""
    keys = (static["pretrain_seed"], static["n_augment"], static["augment_distribution"])
    return _pretraining_set(_split_keys(static), *keys)


def _valid_targets(cell: dict) -> list[str]:
    return pretraining_set.targets(_data(cell["data"], cell["people"]), cell["split"], cell["validation"])


def target_of(cell: dict) -> str:
    """The cell's target person; `target: null` names the split's target under "target", the first
    valid one under "shared"."""
    if cell["target"] is not None:
        return cell["target"]
    if cell["split"] == "target":
        return pretraining_set.default_split(_data(cell["data"], cell["people"]), None, cell["validation"]).target
    return _valid_targets(cell)[0]


def expand_targets(cells: list[dict]) -> list[dict]:
    """The cells with `target: all` replaced by one cell per person it stands for (in the dataset's
    order, next to each other); fails (UserError, listing the valid people) on a target the cell's
    split does not allow: unknown, or one that pre-trains or validates."""
    out = []
    for c in cells:
        if c["target"] is None:
            out.append(c)
            continue
        valid = _valid_targets(c)
        if c["target"] == "all":
            out += [{**c, "target": t} for t in valid]
            continue
        if c["target"] not in valid:
            source = c["data"] or "the synthetic stand-in"
            raise UserError(
                f"target {c['target']!r} is not a person the {c['split']} split lets {source} evaluate on "
                f"(an evaluation person that neither pre-trains nor validates); valid: {', '.join(valid)} (or all)"
            )
        out.append(c)
    return out


def labelled_set(static: dict) -> emg.PretrainingSet:
    """The labelled pre-training set the cell pre-trained on (built as its sweep built it)."""
    return _training_data(static)[2]


def prepare(prog: Program, cells: list[dict], progress=None, save: str | None = None) -> Prepared:
    """The host-side part of `prog` (no pre-training) for the sweep's `cells`: data, teacher, the
    batched function and its cells' inputs. `progress`, `save`: make_finetune's (a host callback;
    the parameters to return), or None."""
    static = prog.static
    data, split, ps = _training_data(static)
    teacher_params, teacher_meta = users.load(static["teacher"], robot=static["robot"])
    policy = users.Policy.from_meta(teacher_meta)
    finetune = make_finetune(prog.finetune, (policy, teacher_params), progress, save)
    people = prog.people  # one under split: target
    # several: padded to one shape and stacked; a bank's padding rows are never drawn, so the draws are its own
    n_max = max(max(data.people[n].windows_per_class()) for n in people)
    banks = [emg.feature_bank(data.people[n], n_max, normalize=ps.normalizer) for n in people]
    bank = banks[0] if len(banks) == 1 else emg.stack_banks(banks)
    batched = jax.vmap(finetune, in_axes=batch_axes(0, None))
    params = jax.eval_shape(lambda: init_params(jax.random.PRNGKey(0), prog.finetune.loss))
    f32 = lambda n: jax.ShapeDtypeStruct((ps.train_x.shape[0], n), jnp.float32)  # noqa: E731
    start = Start(params, f32(ps.train_x.shape[1]), f32(ps.train_y.shape[1]))
    inputs = cell_inputs([cells[i] for i in prog.cells], bank, people)
    labelled, teacher = (data, split, ps), (policy, teacher_params)
    identity = None
    if progress is None:
        identity = ("finetune", repr(prog.finetune), teacher_digest(teacher_meta, teacher_params), save)
    return Prepared(
        prog, batched, inputs, bank, people, start, labelled, teacher_meta, teacher, progress, save, identity=identity
    )


def teacher_digest(meta: dict, params) -> str:
    """A hash of a teacher: its checkpoint's meta (the policy's settings) and every parameter's bytes."""
    h = hashlib.sha256(json.dumps(meta, sort_keys=True, default=str).encode())
    for leaf in jax.tree_util.tree_leaves(params):
        h.update(np.asarray(leaf).tobytes())
    return h.hexdigest()


def cell_inputs(cells: list[dict], bank: emg.FeatureBank, people: list[str]):
    """(keys, users, hparams) arrays for cells of one program (leading axis = cell), whose targets
    are among `people`, the people `bank` holds in its order."""
    keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray(np.array([c["seed"] for c in cells], np.uint32)))
    person = jnp.asarray([people.index(target_of(c)) for c in cells], jnp.int32)
    return keys, schema.traced(SimUser, cells, bank=bank, person=person), schema.traced(HParams, cells)
