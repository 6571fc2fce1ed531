"""Experiment configuration as plain data: one flat namespace of dotted keys with defaults.

A sweep cell is a dict of these keys. Keys in TRACED become arrays inside one compiled
program (vmapped); every other key is static: cells that differ in one run as separate
programs. `resolve(values)` validates a dict of overrides (unknown keys get the nearest
valid name suggested, wrong types are named) and returns the full cell.
"""

from __future__ import annotations

import difflib
import math
import re
from typing import Any

from liftjax.errors import UserError
from liftjax.lift.finetune import FinetuneConfig
from liftjax.lift.losses import LossConfig
from liftjax.lift.pretrain import PretrainConfig

# key -> (default, type, help). Types: float, int, bool, str, "path" (str or None), "pair", "ints".
SCHEMA: dict[str, tuple[Any, Any, str]] = {
    # traced: one compiled program covers every value
    "seed": (0, int, "fine-tuning seed of the cell (rollouts, negatives, batches)"),
    "noise": (0.0, float, "user's believed decoder noise bias b"),
    "noise_slope": (0.0, float, "user's believed decoder noise slope k"),
    "alpha": (1.0, float, "user expertise: std scale at the far end of alpha_apply_range (1 = teacher-like)"),
    "beta": (0.5, float, "teacher-term weight beta"),
    "lam": (0.5, float, "pre-training loss weight lambda"),
    "copy_teacher": (False, bool, "method: false = LIFT, true = copy-the-teacher baseline"),
    "lr": (1e-3, float, "fine-tuning learning rate"),
    # static: the data, the teacher, pre-training
    "data": (None, "path", "MyoArmbandDataset folder (null: the synthetic stand-in)"),
    "target": (None, "path", "target person, e.g. eval/Female0 (null: first eval person)"),
    "validation": (None, "names", "validation people (null: the last 3 other eval people)"),
    "teacher": (None, "path", "teacher checkpoint dir (null: the shipped one)"),
    "robot": ("gripper", str, "FetchReach robot: gripper or arm"),
    "pretrain_seed": (0, int, "seed of the augmentation and pre-training"),
    "pretrain_epochs": (50, int, "pre-training epochs"),
    "pretrain_lr": (3e-4, float, "pre-training learning rate"),
    "pretrain_batch_size": (128, int, "pre-training batch size"),
    "pretrain_mi_weight": (1.0, float, "weight of the InfoNCE term in the pre-training loss (also inside the lambda term)"),
    "pretrain_kl_weight": (1.0, float, "weight of the label-prior (KL) term in the pre-training loss (also inside the lambda term)"),
    "pretrain_sl_weight": (1.0, float, "weight of the label-likelihood term in the pre-training loss (also inside the lambda term)"),
    "n_augment": (1000, int, "augmentations per person in the pre-training set"),
    # static: networks and losses
    "hidden": ([256, 256, 256], "ints", "hidden sizes of decoder and critic"),
    "n_negatives": (50, int, "InfoNCE negatives per row"),
    "entropy_weight": (0.01, float, "entropy bonus weight in the teacher term"),
    "copy_teacher_entropy": ("fixed", str, "copy-the-teacher's entropy weight: fixed (entropy_weight) or over_beta "
                             "(entropy_weight / beta, the original's; 0 at beta = 0)"),
    "matmul_dtype": ("float32", str, "critic matmul dtype: float32 or bfloat16"),
    "critic_kernel": ("xla", str, "InfoNCE critic: xla, fused (Pallas Triton kernel; interpret mode off the GPU) or mgpu (Pallas Mosaic GPU kernel: GPU only, bfloat16, hidden [256,256,256]; pre-training uses xla)"),
    "kl_approx": ("logp", str, "teacher-term estimator: logp (single-sample -log pi, the paper's)"),
    # static: the interactive sessions
    "n_sessions": (5, int, "interactive sessions"),
    "samples_per_session": (2000, int, "env steps collected per session"),
    "episode_length": (100, int, "FetchReach episode length during sessions"),
    "schedule": ("upsampled", str, "gradient steps per session: upsampled (the original's: the samples upsampled "
                 "to the pre-training set's size, epochs passes over that, capped at max_steps) or epochs "
                 "(epochs passes over the samples' train_ratio share, capped at max_steps)"),
    "epochs": (20, int, "passes per session over the training rows (see schedule)"),
    "max_steps": (2000, int, "cap on gradient steps per session"),
    "train_ratio": (0.8, float, "share of the samples trained on"),
    "batch_size": (256, int, "fine-tuning batch size (and the labelled batch beside it)"),
    "grad_clip": (2.0, float, "global-norm gradient clip"),
    "aggregate": (True, bool, "aggregate sessions (false: keep only the latest)"),
    "sample_intent": (True, bool, "users sample intended actions (false: the policy mode)"),
    "noise_drift": ([0.0, 0.0], "pair", "(offset, std) Gaussian drift of b between sessions"),
    "alpha_drift": ([0.0, 0.0], "pair", "(offset, std) Gaussian drift of alpha between sessions"),
    "noise_range": ([0.0, 1.0], "pair", "bounds b drifts within"),
    "alpha_range": ([1.0, 3.0], "pair", "bounds alpha drifts within"),
    "alpha_apply_range": ([0.0, 0.15], "pair", "distances to the goal (m, per dimension) over which the user's std "
                          "scale rises from 1 to alpha"),
    # one setting for several: the original code's values of the keys above (PRESETS)
    "preset": ("liftjax", str, "liftjax (the paper text's user model) or original (KilianFt/LIFT's values: "
               "intents from the mode, 50-step episodes, ...); keys given beside it win"),
}
TRACED = ("seed", "noise", "noise_slope", "alpha", "beta", "lam", "copy_teacher", "lr")
CHOICES = {"schedule": ("upsampled", "epochs"), "copy_teacher_entropy": ("fixed", "over_beta"),
           "preset": ("liftjax", "original"), "robot": ("gripper", "arm"), "matmul_dtype": ("float32", "bfloat16"), "critic_kernel": ("xla", "fused", "mgpu"), "kl_approx": ("logp",)}


# What `preset: original` sets: the original code's (KilianFt/LIFT) values where liftjax's defaults
# differ (docs/sweeps.md, "The original's experiment").
PRESETS = {
    "liftjax": {},
    "original": {
        "sample_intent": False,  # rollout(sample_mean=True): the intent is tanh(loc)
        "episode_length": 50,  # gym's FetchReach time limit
        "pretrain_kl_weight": 0.1,  # its pretrain.beta_2; beta_1 = beta_3 = 1
        "copy_teacher_entropy": "over_beta",  # entropy_beta / beta_2 outside the beta-weighted term
        "alpha_apply_range": [0.0, 3.0],  # its alpha_apply_range
        "schedule": "upsampled",  # combine_pt_ft_data
    },
}


# Bounds of numeric keys, inclusive ((low, high); None: unbounded). Checked with the types, so a
# bad size stops a run before anything is written.
RANGES = {
    "seed": (0, 2**32 - 1), "pretrain_seed": (0, 2**32 - 1), "n_sessions": (1, None),
    "samples_per_session": (1, None), "episode_length": (1, None), "epochs": (1, None), "max_steps": (1, None),
    "batch_size": (1, None), "pretrain_batch_size": (1, None), "pretrain_epochs": (1, None), "n_augment": (0, None),
    "n_negatives": (1, None), "train_ratio": (1e-9, 1.0), "lr": (0.0, None), "pretrain_lr": (0.0, None),
    "beta": (0.0, None), "lam": (0.0, None), "alpha": (1e-9, None),
    "grad_clip": (0.0, None), "entropy_weight": (0.0, None),
}
_FLOAT_TEXT = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)$")  # 5e-1: a string to YAML 1.1, a number here


def _check(key: str, value: Any) -> Any:
    default, kind, _ = SCHEMA[key]
    bad = UserError(f"{key}: expected {_kind_name(kind)}, got {value!r}")
    if kind is float and isinstance(value, str) and _FLOAT_TEXT.match(value.strip()):
        value = float(value)
    if kind is bool:
        if not isinstance(value, bool):
            raise bad
    elif kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad
    elif kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        value = float(value)
        if not math.isfinite(value):
            raise UserError(f"{key}: expected a finite number, got {value!r}")
    elif kind is str:
        if not isinstance(value, str):
            raise bad
    elif kind == "path":
        if value is not None and not isinstance(value, str):
            raise bad
    elif kind == "names":
        if value is not None and not (isinstance(value, list) and all(isinstance(v, str) for v in value)):
            raise bad
    elif kind in ("pair", "ints"):
        ok_item = (lambda v: isinstance(v, int) and not isinstance(v, bool) and v > 0) if kind == "ints" else \
                  (lambda v: isinstance(v, (int, float)) and not isinstance(v, bool))
        if not (isinstance(value, (list, tuple)) and all(ok_item(v) for v in value)
                and (kind == "ints" and len(value) > 0 or len(value) == 2)):
            raise bad
        value = [int(v) if kind == "ints" else float(v) for v in value]
        if kind == "pair" and not all(math.isfinite(v) for v in value):
            raise UserError(f"{key}: expected finite numbers, got {value!r}")
    if key in CHOICES and value not in CHOICES[key]:
        raise UserError(f"{key}: {value!r} is not one of {', '.join(CHOICES[key])}")
    if key in RANGES:
        low, high = RANGES[key]
        if (low is not None and value < low) or (high is not None and value > high):
            span = f"at least {low}" if high is None else f"between {low} and {high}"
            raise UserError(f"{key}: {value!r} is out of range (must be {span})")
    return value


def _kind_name(kind) -> str:
    return {bool: "true or false", int: "an integer", float: "a number", str: "a string",
            "path": "a path or null", "names": "a list of names or null",
            "pair": "a list of two numbers", "ints": "a list of positive integers"}[kind]


def unknown_key(key: str, known=None) -> UserError:
    known = list(SCHEMA) if known is None else known
    near = difflib.get_close_matches(key, known, n=1, cutoff=0.5)
    hint = f"; did you mean {near[0]!r}?" if near else ""
    return UserError(f"unknown parameter {key!r}{hint}")


def resolve(values: dict) -> dict:
    """The full cell: SCHEMA's defaults, then the preset's values, then `values`."""
    for key in values:
        if key not in SCHEMA:
            raise unknown_key(key)
    preset = _check("preset", values.get("preset", SCHEMA["preset"][0]))
    cell = {k: v[0] for k, v in SCHEMA.items()}
    cell.update({k: _check(k, v) for k, v in PRESETS[preset].items()})
    cell.update({k: _check(k, v) for k, v in values.items()})
    return cell


def loss_config(cell: dict) -> LossConfig:
    try:
        return LossConfig(hidden=tuple(cell["hidden"]), n_negatives=cell["n_negatives"],
                          entropy_weight=cell["entropy_weight"], matmul_dtype=cell["matmul_dtype"],
                          critic_kernel=cell["critic_kernel"],
                          pt_weights=(cell["pretrain_mi_weight"], cell["pretrain_kl_weight"], cell["pretrain_sl_weight"]),
                          copy_teacher_entropy=cell["copy_teacher_entropy"])
    except ValueError as e:
        raise UserError(str(e)) from e


def pretrain_cell(cell: dict) -> dict:
    """The cell as pre-training sees it. Pre-training is one model, not a grid of cells, and the
    Mosaic GPU kernel fills the GPU only across many cells, so `critic_kernel: mgpu` pre-trains with
    XLA (on an H100, 50 epochs with compilation: 43.7 s with the kernel, 20.8 s with XLA;
    benchmarks/results/sweep_throughput_teacher_importance_{mgpu,xla_beside_mgpu}-gpu.json)."""
    return {**cell, "critic_kernel": "xla"} if cell["critic_kernel"] == "mgpu" else cell


def pretrain_config(cell: dict) -> PretrainConfig:
    cell = pretrain_cell(cell)
    return PretrainConfig(epochs=cell["pretrain_epochs"], learning_rate=cell["pretrain_lr"],
                          batch_size=cell["pretrain_batch_size"], loss=loss_config(cell))


def finetune_config(cell: dict) -> FinetuneConfig:
    try:
        return FinetuneConfig(
            robot=cell["robot"], n_sessions=cell["n_sessions"], samples_per_session=cell["samples_per_session"],
            episode_length=cell["episode_length"], schedule=cell["schedule"], epochs=cell["epochs"],
            max_steps=cell["max_steps"],
            train_ratio=cell["train_ratio"], batch_size=cell["batch_size"], grad_clip=cell["grad_clip"],
            aggregate=cell["aggregate"], sample_intent=cell["sample_intent"],
            noise_drift=tuple(cell["noise_drift"]), alpha_drift=tuple(cell["alpha_drift"]),
            noise_range=tuple(cell["noise_range"]), alpha_range=tuple(cell["alpha_range"]),
            alpha_apply_range=tuple(cell["alpha_apply_range"]), loss=loss_config(cell))
    except ValueError as e:
        raise UserError(str(e)) from e


def static_key(cell: dict) -> tuple:
    """What must match for two cells to share a compiled program."""
    return tuple((k, repr(cell[k])) for k in SCHEMA if k not in TRACED)


PRETRAIN_KEYS = ("data", "target", "validation", "pretrain_seed", "pretrain_epochs", "pretrain_lr",
                 "pretrain_batch_size", "n_augment", "hidden", "n_negatives", "entropy_weight", "matmul_dtype",
                 "critic_kernel", "pretrain_mi_weight", "pretrain_kl_weight", "pretrain_sl_weight")
