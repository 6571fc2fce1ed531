"""The sweep cell's schema: one flat namespace of keys with defaults, from the config dataclasses.

A sweep cell is a dict of these keys. The keys are the fields made with `liftjax.keys.key` of
SimUser and HParams (traced: arrays inside one compiled program, vmapped, with the cell's `seed`),
of FinetuneConfig, PretrainConfig and LossConfig, and of EngineKeys below (what the engine reads
itself: data, teacher, pre-training set); their defaults, help, bounds and choices are written
once, on the fields. Every non-traced key is static: cells that differ in one run as separate
programs. `resolve(values)` validates a dict of overrides (unknown keys get the nearest valid
name suggested, wrong types are named) and returns the full cell; `loss_config`,
`finetune_config` and `pretrain_config` build the dataclasses from a cell.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from liftjax.emg.pretraining_set import ORIGINAL_VALIDATION
from liftjax.errors import UserError
from liftjax.keys import key, specs
from liftjax.lift import critic
from liftjax.lift.finetune import FinetuneConfig, HParams, SimUser
from liftjax.lift.losses import LossConfig
from liftjax.lift.pretraining import PretrainConfig


@dataclasses.dataclass(frozen=True)
class EngineKeys:
    """The keys the sweep engine reads itself (never built: their schema only)."""

    seed: int = key(0, "fine-tuning seed of the cell (rollouts, negatives, batches)", low=0, high=2**32 - 1)
    data: str | None = key(
        None, "MyoArmbandDataset folder (null: the synthetic stand-in)", kind="path", pretrain="always"
    )
    target: str | None = key(
        None,
        "target person, e.g. eval/Female0 (null: the first eval person; all: one cell per person the split "
        "allows); traced under split: shared",
        kind="path",
        pretrain="always",
    )
    split: str = key(
        "target",
        "how people split for pre-training: target (the target held out, the last 3 other eval people "
        "validate, everyone else trains: one pre-training per target) or shared (the last 3 pre-training "
        "people validate, the other pre-training people train: one pre-training for every eval person)",
        choices=("target", "shared"),
    )
    validation: list | None = key(None, "validation people (null: the split's)", kind="names", pretrain="always")
    people: str = key(
        "recordings",
        "who is a person: recordings (each sub-dataset's person is one; the target's bank is its own "
        "recordings) or names (the original's: a name's recordings in both sub-datasets are one person, "
        "eval/Female0 holding pretrain/Female0's too, in the target's bank and in the split)",
        choices=("recordings", "names"),
        pretrain="off_default",
    )
    teacher: str | None = key(
        None,
        "teacher checkpoint dir, or a shipped one by name: brax (brax's SAC settings; null means it), original "
        "(every user-model setting the original code's) or original_e100 (its SAC settings, brax's normaliser, "
        "100-step episodes)",
        kind="path",
    )
    pretrain_seed: int = key(0, "seed of the augmentation and pre-training", low=0, high=2**32 - 1, pretrain="always")
    n_augment: int = key(1000, "augmentations per person in the pre-training set", low=0, pretrain="always")
    augment_distribution: str = key(
        "uniform",
        "the augmentations' actions: uniform in [-1, 1]^3, or normal (N(0, 0.5^2) clipped; the original's option)",
        choices=("uniform", "normal"),
        pretrain="off_default",
    )
    hidden_size: int = key(
        0, "width of every hidden layer (the original's encoder.hidden_size; 0: hidden's own)", low=0, high=65536
    )
    n_layers: int = key(0, "hidden layers (the original's encoder.n_layers; 0: hidden's own)", low=0, high=64)
    pretrain_eval_samples: int = key(
        1000,
        "a pre-training sweep's evaluation rollout: env steps with the teacher as the user (the original's 1000)",
        low=1,
    )
    preset: str = key(
        "liftjax",
        "liftjax (the paper text's user model) or original (KilianFt/LIFT's values: "
        "intents from the mode, 50-step episodes, ...); keys given beside it win",
        choices=("liftjax", "original"),
    )


@dataclasses.dataclass(frozen=True)
class Key:
    default: Any
    kind: Any  # float, int, bool, str, "path" (str or None), "names", "pair", "ints"
    help: str
    bounds: tuple = (None, None)  # inclusive (low, high); None: unbounded
    choices: tuple | None = None
    pretrain: str | None = None  # keys.key's: "always", "off_default" or None (pre-training does not read it)


def _kind(default, spec: dict):
    if spec["kind"] is not None:
        return spec["kind"]
    if isinstance(default, tuple):
        return "ints" if all(isinstance(v, int) for v in default) else "pair"
    return type(default)


def _keys(cls) -> dict[str, Key]:
    out = {}
    for f, spec in specs(cls):
        names = spec["names"] or (spec["name"] or f.name,)
        default = f.default if spec["sweep_default"] is None else spec["sweep_default"]
        defaults = default if spec["names"] else (default,)
        helps = spec["helps"] or (spec["help"],)
        for name, default, text in zip(names, defaults, helps):
            kind = _kind(default, spec)
            value = list(default) if isinstance(default, tuple) else default
            out[name] = Key(value, kind, text, spec["bounds"], spec["choices"], spec["pretrain"])
    return out


_ENGINE = _keys(EngineKeys)
TRACED = ("seed", *_keys(SimUser), *_keys(HParams))
# every key: the traced ones first, then the engine's, the sessions', pre-training's and the losses'
KEYS: dict[str, Key] = {
    "seed": _ENGINE["seed"],
    **_keys(SimUser),
    **_keys(HParams),
    **{k: v for k, v in _ENGINE.items() if k != "seed"},
    **_keys(FinetuneConfig),
    **_keys(PretrainConfig),
    **_keys(LossConfig),
}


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
        "teacher": "original",  # trained with every user-model setting its own (teacher train --preset original)
        "dropout": 0.1,  # EncoderConfig.dropout, after each hidden layer of the encoder
        "rollout_dropout": True,  # its encoder is never put in eval mode, so dropout acts in the rollouts
        "people": "names",  # load_all_mad_datasets: a name's recordings in both sets are one person
        "validation": list(ORIGINAL_VALIDATION),  # BaseConfig.val_people (the target held out too)
        "pretrain_lr": 1e-3,  # PretrainConfig.lr
        "pretrain_batch_size": 512,  # PretrainConfig.batch_size
        "pretrain_select": "last",  # enable_checkpointing=False: the last epoch's encoder is saved
    },
}
INT32_MAX = 2**31 - 1
_FLOAT_TEXT = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)$")  # 5e-1: a string to YAML 1.1, a number here


def check(key: str, value: Any) -> Any:
    """`value` as key `key` holds it (an int given for a float made a float), or UserError naming
    the key: a wrong type, a value out of bounds or not among the choices."""
    kind = KEYS[key].kind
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
        ok_item = (
            (lambda v: isinstance(v, int) and not isinstance(v, bool) and v > 0)
            if kind == "ints"
            else (lambda v: isinstance(v, (int, float)) and not isinstance(v, bool))
        )
        if not (
            isinstance(value, (list, tuple))
            and all(ok_item(v) for v in value)
            and (kind == "ints" and len(value) > 0 or len(value) == 2)
        ):
            raise bad
        value = [int(v) if kind == "ints" else float(v) for v in value]
        if kind == "pair" and not all(math.isfinite(v) for v in value):
            raise UserError(f"{key}: expected finite numbers, got {value!r}")
    choices = KEYS[key].choices
    if choices is not None and value not in choices:
        raise UserError(f"{key}: {value!r} is not one of {', '.join(choices)}")
    low, high = KEYS[key].bounds
    if kind is int and high is None:
        high = INT32_MAX  # the programs count steps, sessions and sizes in int32
    if low is not None or high is not None:
        if (low is not None and value < low) or (high is not None and value > high):
            span = f"at least {low}" if high is None else f"between {low} and {high}"
            raise UserError(f"{key}: {value!r} is out of range (must be {span})")
    return value


def _kind_name(kind) -> str:
    return {
        bool: "true or false",
        int: "an integer",
        float: "a number",
        str: "a string",
        "path": "a path or null",
        "names": "a list of names or null",
        "pair": "a list of two numbers",
        "ints": "a list of positive integers",
    }[kind]


def unknown_key(key: str, known=None) -> UserError:
    """The error for an unknown key, with a hint where a known name is spelled almost the same (a
    typo), except between numbered names (beta_1 is not beta_2: they differ in meaning)."""
    known = list(KEYS) if known is None else known
    near = difflib.get_close_matches(key, known, n=1, cutoff=0.8)
    if near and near[0].rpartition("_")[0] == key.rpartition("_")[0] and key.rpartition("_")[2].isdigit():
        near = []
    hint = f"; did you mean {near[0]!r}?" if near else ""
    return UserError(f"unknown parameter {key!r}{hint}")


def resolve(values: dict, backend: str | None = None) -> dict:
    """The full cell: the keys' defaults, then the preset's values, then `values`, with its "auto"
    values resolved for `backend` (default: JAX's)."""
    for name in values:
        if name not in KEYS:
            raise unknown_key(name)
    preset = check("preset", values.get("preset", KEYS["preset"].default))
    cell = {k: v.default for k, v in KEYS.items()}
    cell.update({k: check(k, v) for k, v in PRESETS[preset].items()})
    cell.update({k: check(k, v) for k, v in values.items()})
    return device_defaults(_layers(cell, values), backend)


def _layers(cell: dict, given: dict) -> dict:
    """The cell with `hidden` from hidden_size x n_layers where either is set (the original's
    encoder sizes), which a given `hidden` may not contradict."""
    if not (cell["hidden_size"] or cell["n_layers"]):
        return cell
    hidden = [cell["hidden_size"] or cell["hidden"][0]] * (cell["n_layers"] or len(cell["hidden"]))
    if "hidden" in given and list(given["hidden"]) != hidden:
        raise UserError(f"hidden {given['hidden']} contradicts hidden_size / n_layers ({hidden}): give one of them")
    return {**cell, "hidden": hidden}


def device_defaults(cell: dict, backend: str | None = None) -> dict:
    """The cell with its "auto" keys resolved for `backend` (default: JAX's): on a GPU bfloat16
    matmuls, elsewhere float32; the critic kernel as liftjax.lift.critic.auto picks it."""
    if "auto" not in (cell["matmul_dtype"], cell["critic_kernel"]):
        return cell
    if backend is None:
        backend = jax.default_backend()
    gpu = backend == "gpu"
    cell = dict(cell)
    if cell["matmul_dtype"] == "auto":
        cell["matmul_dtype"] = "bfloat16" if gpu else "float32"
    if cell["critic_kernel"] == "auto":
        cell["critic_kernel"] = critic.auto(cell["hidden"], cell["n_negatives"], cell["matmul_dtype"], backend)
    return cell


def _build(cls, cell: dict, **given):
    """cls from the cell's keys of its `key` fields (lists as tuples), and `given`."""
    values = {}
    for f, spec in specs(cls):
        if spec["names"]:
            values[f.name] = tuple(cell[n] for n in spec["names"])
        else:
            v = cell[spec["name"] or f.name]
            values[f.name] = tuple(v) if isinstance(v, list) else v
    try:
        return cls(**values, **given)
    except ValueError as e:
        raise UserError(str(e)) from e


def loss_config(cell: dict) -> LossConfig:
    return _build(LossConfig, cell)


def pretrain_cell(cell: dict) -> dict:
    """The cell as pre-training sees it. Pre-training is one model, not a grid of cells, and the
    Mosaic GPU kernel fills the GPU only across many cells, so `critic_kernel: mgpu` pre-trains with
    XLA (the faster there: docs/performance.md)."""
    return {**cell, "critic_kernel": "xla"} if cell["critic_kernel"] == "mgpu" else cell


def pretrain_config(cell: dict) -> PretrainConfig:
    cell = pretrain_cell(cell)
    return _build(PretrainConfig, cell, loss=loss_config(cell))


def finetune_config(cell: dict) -> FinetuneConfig:
    return _build(FinetuneConfig, cell, loss=loss_config(cell))


def traced(cls, cells: list[dict], **given):
    """cls (SimUser or HParams) with one float32 array per traced key, a leading axis over `cells`."""
    values = {
        f.name: jnp.asarray(np.array([c[spec["name"] or f.name] for c in cells], np.float32)) for f, spec in specs(cls)
    }
    return cls(**values, **given)


def traced_keys(cell: dict) -> tuple:
    """The cell's keys that vary inside one compiled program: TRACED, and `target` under split:
    shared (whose pre-training no target enters; the people's feature banks are stacked)."""
    return TRACED + ("target",) if cell["split"] == "shared" else TRACED


def static_key(cell: dict) -> tuple:
    """What must match for two cells to share a compiled program."""
    traced = traced_keys(cell)
    return tuple((k, repr(cell[k])) for k in KEYS if k not in traced)


# what the pre-training depends on (the keys declared with pretrain=), and of those the keys that
# its cache hash holds only off their defaults
PRETRAIN_KEYS = tuple(k for k, v in KEYS.items() if v.pretrain)
PRETRAIN_KEYS_OFF_DEFAULT = tuple(k for k, v in KEYS.items() if v.pretrain == "off_default")
