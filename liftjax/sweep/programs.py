"""One compiled program of a sweep: everything its cells share, and its batched finetune.

Cells that agree on every static key (liftjax.sweep.schema) form one program. Where that program's
copy-the-teacher cells would spend at least SPLIT_FLOPS on the fine-tuning InfoNCE, which that
method weighs by 0, they get a program of their own that leaves it out (same numbers, half the
critic work per step); below that, a second compile costs more than it saves.

`prepare` does the host-side work (EMG data, pre-training set, teacher) and builds
`batched(keys, users, hparams, start)`: finetune vmapped over cells, whose shapes are known
before any pre-training has run, so the engine compiles it while `pretrained_start` pre-trains
the decoder (or loads the pre-training cached in the output directory under a hash of the
pre-training keys).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from liftjax import emg, users
from liftjax.emg import pretraining_set
from liftjax.errors import UserError
from liftjax.lift import pretrained
from liftjax.lift.finetune import HParams, SimUser, Start, batch_axes, make_finetune
from liftjax.lift.losses import critic_flops
from liftjax.lift.pretrain import init_params
from liftjax.sweep import schema

# Critic FLOPs copy-the-teacher cells must save before they get their own program: about what a
# 2-core CPU computes in the time a second compile of a sweep program costs there (docs/performance.md);
# on a GPU host that compile overlaps the first program's run, and any grid this large gains.
SPLIT_FLOPS = 1e12


@dataclasses.dataclass
class Program:
    index: int
    cells: list[int]  # indices into the sweep's cell list
    static: dict  # one representative cell (its static keys are the program's)
    method: str  # "lift", "copy_teacher" (the fine-tuning InfoNCE left out) or "both"
    people: list[str] | None = None  # its cells' target people (None: the representative cell's)

    def round_steps(self) -> list[int]:
        """Adam steps after each round's rollout: the sessions', then 0 for the validation."""
        return schema.finetune_config(self.static).session_steps(pretrain_rows(self.static)) + [0]

    def describe(self, all_cells: list[dict]) -> dict:
        swept = {k for k in schema.traced_keys(self.static) if len({repr(all_cells[i][k]) for i in self.cells}) > 1}
        rows = pretrain_rows(self.static)
        steps = schema.finetune_config(self.static).session_steps(rows)
        note = None
        if self.static["schedule"] == "upsampled" and min(steps) < self.static["max_steps"]:
            note = (
                f"sessions train {steps} steps, below max_steps {self.static['max_steps']}: {self.static['epochs']} "
                f"epochs over the pre-training set's {rows:,} rows ({self.static['data'] or 'the synthetic stand-in'}) "
                "reach no further (the real Myo Armband data's pre-training set is larger: docs/sweeps.md)"
            )
        return {
            "note": note,
            "cell_steps": len(self.cells) * sum(steps),
            "program": self.index,
            "cells": len(self.cells),
            "vmapped_axes": sorted(swept),
            "method": self.method,
            "sessions": self.static["n_sessions"],
            "samples_per_session": self.static["samples_per_session"],
            "steps_per_session": steps,
            "pretraining_rows": rows,
            "schedule": self.static["schedule"],
            "hidden": self.static["hidden"],
            "critic_kernel": self.static["critic_kernel"],
            "matmul_dtype": self.static["matmul_dtype"],
            "robot": self.static["robot"],
            "data": self.static["data"] or "synthetic",
            "split": self.static["split"],
            "targets": self.targets(),
        }

    def targets(self) -> list[str]:
        """The target people of its cells, in order of first appearance (null: the default person)."""
        return self.people or target_people([self.static])


def _saved_flops(cells: list[dict]) -> float:
    """Critic FLOPs the copy-the-teacher cells spend on the fine-tuning InfoNCE."""
    return sum(
        critic_flops(schema.loss_config(c), c["batch_size"], 1)
        * sum(schema.finetune_config(c).session_steps(pretrain_rows(c)))
        for c in cells
        if c["copy_teacher"]
    )


def plan(cells: list[dict]) -> list[Program]:
    groups: dict[tuple, list[int]] = {}
    for i, c in enumerate(cells):
        groups.setdefault(schema.static_key(c), []).append(i)
    progs: list[tuple[list[int], str]] = []
    for idx in groups.values():
        by_method = {
            m: [i for i in idx if cells[i]["copy_teacher"] == (m == "copy_teacher")] for m in ("lift", "copy_teacher")
        }
        if all(by_method.values()) and _saved_flops([cells[i] for i in idx]) < SPLIT_FLOPS:
            progs.append((idx, "both"))
        else:
            progs += [(ids, m) for m, ids in by_method.items() if ids]
    return [
        Program(p, idx, cells[idx[0]], m, target_people([cells[i] for i in idx])) for p, (idx, m) in enumerate(progs)
    ]


def target_people(cells: list[dict]) -> list[str]:
    """The cells' target people in order of first appearance (null: the cells' default person)."""
    out = []
    for t in map(_target, cells):
        if t not in out:
            out.append(t)
    return out


# The pre-training keys hashed whatever their value; the later ones enter the hash only off their
# defaults, so a cell that leaves them there hashes as before they existed (its cache is reused).
_FIRST_HASHED = set(schema.PRETRAIN_KEYS) - {"people", "pretrain_select", "dropout"}


def pretrain_hash(cell: dict) -> str:
    """A hash of what the pre-training depends on: PRETRAIN_KEYS, where split: shared drops the
    target and adds the split (a split: target cell hashes as before the split key existed)."""
    cell = schema.pretrain_cell(cell)
    keys = {k: cell[k] for k in schema.PRETRAIN_KEYS if k in _FIRST_HASHED or cell[k] != schema.KEYS[k].default}
    if cell["split"] != "target":
        keys = {**{k: v for k, v in keys.items() if k != "target"}, "split": cell["split"]}
    blob = json.dumps(keys, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def validate(static: dict) -> None:
    """Fails (UserError) before anything is written if the config, data or teacher is bad."""
    schema.finetune_config(static)
    if static["data"] is not None:
        emg.dataset.check(static["data"])
    users.load(static["teacher"], robot=static["robot"])  # meta, arrays (their shapes and finiteness), robot


def validate_cells(cells: list[dict]) -> None:
    """Fails (UserError) before anything is written for a cell whose drifting b or alpha starts
    outside the range it drifts within (it would be clipped there, silently)."""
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
    batched: callable  # (keys, users, hparams, start) -> metrics, each with a leading cell axis
    bank: emg.FeatureBank  # the target's; under split: shared, the program's targets' stacked
    people: list[str]  # the target people the bank holds, in its order
    start_shape: Start  # of jax.ShapeDtypeStruct: what `pretrained_start` returns
    teacher_meta: dict
    teacher: tuple  # (Policy, its params): what the program's users act with
    progress: callable = None  # the host callback it was built with (make_finetune's), or None
    keep: str | None = None  # the parameters its metrics hold (make_finetune's keep), or None


@functools.lru_cache(maxsize=4)
def _data(data_path, people="recordings"):
    """The EMG data with its people grouped by the `people` rule (emg.dataset.people)."""
    return emg.dataset.people(emg.load(data_path), people)


@functools.lru_cache(maxsize=2)
def _pretraining_set(data_path, people, target, validation, rule, seed, n_augment):
    """(EMG data, split, PretrainingSet): shared by the programs of one sweep."""
    data = _data(data_path, people)
    split = pretraining_set.default_split(data, target, None if validation is None else list(validation), rule)
    return data, split, pretrained.training_set(data, split, seed, n_augment)


def _training_data(static: dict):
    validation = None if static["validation"] is None else tuple(static["validation"])
    target = static["target"] if static["split"] == "target" else None
    return _pretraining_set(
        static["data"],
        static["people"],
        target,
        validation,
        static["split"],
        static["pretrain_seed"],
        static["n_augment"],
    )


def _valid_targets(cell: dict) -> list[str]:
    return pretraining_set.targets(_data(cell["data"], cell["people"]), cell["split"], cell["validation"])


def _target(cell: dict) -> str:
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


def pretrain_rows(static: dict) -> int:
    """Rows of the labelled pre-training set (its training people's): what the `upsampled`
    schedule upsamples each session's samples to."""
    return len(_training_data(static)[2].train_x)


def prepare(prog: Program, progress=None, keep: str | None = None) -> Prepared:
    """The host-side part of a program (no pre-training): data, teacher and the batched function;
    `progress`, `keep`: make_finetune's (a host callback; the parameters to return), or None."""
    static = prog.static
    data, _, ps = _training_data(static)
    teacher_params, teacher_meta = users.load(static["teacher"], robot=static["robot"])
    policy = users.Policy.from_meta(teacher_meta)
    cfg = dataclasses.replace(schema.finetune_config(static), finetune_infonce=prog.method != "copy_teacher")
    finetune = make_finetune(cfg, (policy, teacher_params), progress, keep)
    people = prog.targets()  # one under split: target
    # several: padded to one shape and stacked; a bank's padding rows are never drawn, so the draws are its own
    n_max = max(max(data.people[n].windows_per_class()) for n in people)
    banks = [emg.feature_bank(data.people[n], n_max, normalize=ps.normalizer) for n in people]
    bank = banks[0] if len(banks) == 1 else emg.stack_banks(banks)
    batched = jax.vmap(finetune, in_axes=batch_axes(0, None))
    params = jax.eval_shape(lambda: init_params(jax.random.PRNGKey(0), schema.loss_config(static)))
    f32 = lambda n: jax.ShapeDtypeStruct((ps.train_x.shape[0], n), jnp.float32)  # noqa: E731
    start = Start(params, f32(ps.train_x.shape[1]), f32(ps.train_y.shape[1]))
    return Prepared(batched, bank, people, start, teacher_meta, (policy, teacher_params), progress, keep)


def pretrained_start(
    static: dict, out_dir: Path, log=print, reuse: Path | None = None
) -> tuple[Start, pretrained.Pretrained]:
    """(Start, the pre-trained decoder with its normaliser; its meta names the cache). The
    pre-trained decoder is cached in out_dir/pretrained/HASH; `reuse` names another sweep
    directory whose cache is tried first."""
    data, split, ps = _training_data(static)
    name = pretrain_hash(static)
    cache = out_dir / "pretrained" / name
    if reuse is not None and (Path(reuse) / "pretrained" / name / "meta.json").is_file():
        cache = Path(reuse) / "pretrained" / name
    if (cache / "meta.json").is_file():
        pre = pretrained.load(cache, schema.loss_config(static))
        log(f"pre-trained decoder loaded from {cache} (val MAE {pre.meta['best_val_mae']:.4f})")
    else:
        log(f"pre-training on {data.source} ({static['pretrain_epochs']} epochs)...")
        pre = pretrained.run(
            data, split, ps, schema.pretrain_config(static), static["pretrain_seed"], static["n_augment"]
        )
        pretrained.save(cache, pre)
        log(f"pre-trained in {pre.meta['seconds']:.1f} s, val MAE {pre.meta['best_val_mae']:.4f} -> {cache}")
    norm = pre.normalizer
    start = Start(pre.params, jnp.asarray(norm(ps.train_x), jnp.float32), jnp.asarray(ps.train_y, jnp.float32))
    return start, dataclasses.replace(pre, meta={**pre.meta, "cache": str(cache)})


def cell_inputs(cells: list[dict], prepared: Prepared):
    """(keys, users, hparams) arrays for a list of cells of the prepared program (leading axis = cell)."""
    keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray(np.array([c["seed"] for c in cells], np.uint32)))
    person = jnp.asarray([prepared.people.index(_target(c)) for c in cells], jnp.int32)
    return keys, schema.traced(SimUser, cells, bank=prepared.bank, person=person), schema.traced(HParams, cells)
