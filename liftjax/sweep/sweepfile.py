"""W&B-format sweep files (as the original LIFT used them) -> a grid over liftjax's config.

    method: grid
    parameters:
      noise: {values: [0.0, 0.5, 1.0]}
      mi:
        parameters:
          beta_2: {value: 0.5}

Top-level `program:`, `metric:` (and W&B's name/project/entity/command/description) are read
and ignored with a note. Parameter names are liftjax's own (see liftjax.schema.KEYS) or the
original's, mapped by ALIASES.

liftjax's one extension, `variants:`, runs the whole grid once per variant, each a mapping of
fixed keys (a one-at-a-time ablation, which a grid cannot express):

    variants:
      original: {}
      epochs_schedule: {schedule: epochs}

A variant's keys may not be grid axes; a `key=value` override fixes that key in every variant.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import yaml

from liftjax.errors import UserError
from liftjax.sweep import schema

# The original LIFT's names -> liftjax's (documented in docs/sweeps.md).
ALIASES = {
    "mi.beta_2": "beta",
    "mi.pt_weight": "lam",
    "mi.only_copy_teacher": "copy_teacher",
    "mi.lr": "lr",
    "mi.num_sessions": "n_sessions",
    "mi.n_steps_rollout": "samples_per_session",
    "mi.max_steps": "max_steps",
    "mi.epochs": "epochs",
    "mi.batch_size": "batch_size",
    "mi.num_neg_samples": "n_negatives",
    "mi.aggregate_data": "aggregate",
    "mi.entropy_beta": "entropy_weight",
    "mi.train_ratio": "train_ratio",
    "mi.kl_approx_method": "kl_approx",
    "pretrain.epochs": "pretrain_epochs",
    "pretrain.lr": "pretrain_lr",
    "pretrain.batch_size": "pretrain_batch_size",
    "pretrain.num_augmentation": "n_augment",
    "pretrain.beta_1": "pretrain_mi_weight",
    "pretrain.beta_2": "pretrain_kl_weight",
    "pretrain.beta_3": "pretrain_sl_weight",
    "gradient_clip_val": "grad_clip",
    "teacher.max_eps_steps": "episode_length",
}
IGNORED = ("program", "metric", "name", "description", "project", "entity", "command")
VARIANTS = "variants"  # the axes' entry holding the variants (name -> fixed keys), when the file has them


class _UniqueKeyLoader(yaml.SafeLoader):
    """YAML's safe loader, refusing a key given twice in one mapping (plain YAML keeps the last)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(None, None, f"key {key!r} given twice", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep)


def canonical(name: str) -> str:
    if name in schema.KEYS:
        return name
    if name in ALIASES:
        return ALIASES[name]
    raise schema.unknown_key(name, list(schema.KEYS) + list(ALIASES))


def _flatten(params: dict, prefix: str, out: dict) -> None:
    if not isinstance(params, dict):
        raise UserError(f"parameters{(' of ' + prefix.rstrip('.')) if prefix else ''}: expected a mapping")
    for name, spec in params.items():
        full = prefix + str(name)
        if not isinstance(spec, dict):
            raise UserError(f"{full}: expected a mapping with 'values', 'value' or 'parameters'")
        if "parameters" in spec:
            _flatten(spec["parameters"], full + ".", out)
        elif "values" in spec:
            values = spec["values"]
            if not isinstance(values, list):
                raise UserError(f"{full}: 'values' must be a list")
            if not values:
                raise UserError(f"{full}: 'values' is empty")
            _put(out, full, values)
        elif "value" in spec:
            _put(out, full, [spec["value"]])
        else:
            keys = ", ".join(spec) or "nothing"
            raise UserError(f"{full}: only grid 'values' / 'value' are supported (got {keys})")


def _put(out: dict, name: str, values: list) -> None:
    key = canonical(name)
    if key in out:
        raise UserError(f"{name}: the parameter {key!r} is given twice (under two of its names)")
    out[key] = values


def parse(text: str, source: str = "sweep file") -> tuple[dict, list[str]]:
    """(axes: canonical key -> list of values, notes)."""
    try:
        doc = yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.YAMLError as e:
        raise UserError(f"{source}: not valid YAML ({e})") from e
    if not isinstance(doc, dict):
        raise UserError(f"{source}: expected a mapping at the top level")
    notes = [f"{k}: read and ignored ({doc[k]!r})" for k in IGNORED if k in doc]
    unknown = [k for k in doc if k not in IGNORED + ("method", "parameters", VARIANTS)]
    if unknown:
        raise UserError(
            f"{source}: unknown top-level key {unknown[0]!r} (expected method, parameters, {', '.join(IGNORED)})"
        )
    if doc.get("method", "grid") != "grid":
        raise UserError(f"{source}: method {doc['method']!r} is not supported; only 'grid'")
    axes: dict = {}
    _flatten(doc.get("parameters") or {}, "", axes)
    if VARIANTS in doc:
        axes[VARIANTS] = _variants(doc[VARIANTS], axes, source)
    return axes, notes


def _variants(spec, axes: dict, source: str) -> dict:
    if not isinstance(spec, dict) or not spec:
        raise UserError(f"{source}: variants: expected a mapping of names to mappings of fixed keys")
    out = {}
    for name, fixed in spec.items():
        if not isinstance(fixed, dict):
            raise UserError(f"{source}: variants.{name}: expected a mapping of keys to values (or {{}})")
        keys = {canonical(str(k)): v for k, v in fixed.items()}
        clash = [k for k in keys if k in axes]
        if clash:
            raise UserError(f"{source}: variants.{name}: {clash[0]!r} is also a grid parameter; fix it in one place")
        out[str(name)] = keys
    return out


def apply_overrides(axes: dict, overrides: list[str]) -> dict:
    """key=value strings (YAML values) replace an axis with that single value."""
    axes = dict(axes)
    given: dict[str, str] = {}
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise UserError(f"override {item!r}: expected key=value")
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError as e:
            raise UserError(f"override {item!r}: bad value ({e})") from e
        name = canonical(key.strip())
        if name in given:
            raise UserError(f"override {item!r}: {name!r} is already set by {given[name]!r}; give it once")
        given[name] = item
        axes[name] = [value]
        if VARIANTS in axes:
            axes[VARIANTS] = {v: {k: x for k, x in fixed.items() if k != name} for v, fixed in axes[VARIANTS].items()}
    return axes


def cells(axes: dict) -> list[dict]:
    """Every cell of the grid (last axis fastest; per variant, in the file's order), each resolved
    to the full config."""
    grid = {k: v for k, v in axes.items() if k != VARIANTS}
    keys = list(grid)
    return [
        schema.resolve({**dict(zip(keys, combo)), **fixed})
        for fixed in (axes.get(VARIANTS) or {"": {}}).values()
        for combo in itertools.product(*(grid[k] for k in keys))
    ]


def labels(axes: dict) -> dict:
    """The axes a sweep's results are labelled by: the grid's, and each key a variant fixes."""
    grid = {k: v for k, v in axes.items() if k != VARIANTS}
    for fixed in (axes.get(VARIANTS) or {}).values():
        for k, v in fixed.items():
            grid.setdefault(k, [])
            if v not in grid[k]:
                grid[k].append(v)
    return grid


def load(path: str | Path, overrides: list[str] = ()) -> tuple[dict, list[str], str]:
    path = Path(path)
    if not path.is_file():
        raise UserError(f"sweep file not found: {path}")
    try:
        text = path.read_text()
    except UnicodeDecodeError as e:
        raise UserError(f"{path}: not a text file (a sweep file is YAML)") from e
    axes, notes = parse(text, str(path))
    return apply_overrides(axes, list(overrides)), notes, text
