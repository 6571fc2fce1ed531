"""W&B-format sweep files (as the original LIFT used them) -> the cells of a sweep.

    method: grid
    parameters:
      noise: {values: [0.0, 0.5, 1.0]}
      mi:
        parameters:
          beta_2: {value: 0.5}

Parameter names are liftjax's own (liftjax.sweep.schema.KEYS) or the original's, mapped by
ALIASES; the original's names that mean nothing here are refused with what they meant
(NO_EQUIVALENT). Every problem of a file is reported at once, in one message.

- `method: grid` (every combination, last axis fastest) or `random` (W&B's: each of `run_cap`
  cells draws every parameter independently, from its `values` (with optional `probabilities`)
  or its `distribution` with min/max (uniform, int_uniform, log_uniform_values, q_uniform,
  normal, ...); the draws are seeded by the file's text, so a rerun resumes the same cells).
  `bayes` is refused: it picks each run from the results of the runs before it.
- `run_cap`: a grid runs its first run_cap cells; a random search draws run_cap cells.
- `program:` names the original's script: train_mi.py runs one session (n_sessions 1),
  train_mi_iter.py the iterative sessions; its pre-training-only scripts are refused (a liftjax
  sweep pre-trains once, cached, and fine-tunes); another script is noted and ignored.
- `metric:`, `early_terminate:` and W&B's name/project/entity/command/description are read and
  ignored with a note (every cell runs to its end, and results.csv holds every metric).

liftjax's one extension, `variants:`, runs the whole grid once per variant, each a mapping of
fixed keys (a one-at-a-time ablation, which a grid cannot express):

    variants:
      original: {}
      epochs_schedule: {schedule: epochs}

A variant's keys may not be grid axes; a `key=value` override fixes that key in every variant.
"""

from __future__ import annotations

import hashlib
import itertools
import math
from pathlib import Path

import numpy as np
import yaml

from liftjax.errors import UserError
from liftjax.sweep import programs, schema
from liftjax.sweep.limits import MAX_CELLS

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
# The original's names with no liftjax key that means the same, and what to do instead.
_LOGGING = "logging is a flag here: liftjax sweep FILE --log wandb (or tensorboard)"
_FIXED_NETS = "liftjax's decoder and critic are SiLU MLPs without dropout; their sizes are `hidden`"
NO_EQUIVALENT = {
    "mi.beta_1": "the original's fine-tuning InfoNCE weight: liftjax weighs it 1 (LIFT) or 0 (copy_teacher)",
    "mi.beta_3": "a label-likelihood weight the original's fine-tuning leaves out (pre-training's: pretrain.beta_3)",
    "mi.ft_weight": "the original's fine-tuning loss weight: liftjax's is 1 (lam weighs the pre-training loss)",
    "mi.sl_sd": "the label likelihood's std is fixed at 0.2 (liftjax.lift.losses.LABEL_SIGMA)",
    "mi.random_pertube_prob": "liftjax's users do not perturb their actions at random",
    "mi.action_noise": "liftjax's users add no action noise besides their (k, b) beliefs",
    "mi.activation": _FIXED_NETS,
    "encoder.activation": _FIXED_NETS,
    "encoder.dropout": _FIXED_NETS,
    "encoder.hidden_size": "the layer sizes are one list here: hidden (e.g. hidden: [256, 256, 256])",
    "encoder.n_layers": "the layer sizes are one list here: hidden (e.g. hidden: [256, 256, 256])",
    "encoder.noise": "the original's encoder config has no such field, so its runs kept b at its default (the file's "
    "own FIXME says so); the user's believed bias is `noise`",
    "encoder.noise_slope": "the original's encoder config has no such field, so its runs kept k at its default; the "
    "user's believed slope is `noise_slope`",
    "encoder.alpha": "the original's encoder config has no such field, so its runs kept alpha at its default; the "
    "user's expertise is `alpha`",
    "pretrain.window_increment": "the EMG windows are fixed: 200 samples, hop 50 (docs/data.md)",
    "pretrain.augmentation_distribution": "the pre-training augmentation draws its weights uniformly (fixed)",
    "pretrain.train_ratio": "the pre-training split is by person: validation people (`validation`)",
    "pretrain.train_subset": "the pre-training set is the recordings and their augmentations (fixed)",
    "pretrain.target_std": "only the original's behaviour-cloning trainer reads it; liftjax has none",
    "use_wandb": _LOGGING,
    "wandb_mode": _LOGGING + " (W&B's own WANDB_MODE is respected)",
    "project_name": _LOGGING + " (--wandb-project NAME)",
}
IGNORED = ("program", "metric", "name", "description", "project", "entity", "command", "early_terminate")
TOP_LEVEL = ("method", "parameters", "run_cap", "variants") + IGNORED
VARIANTS = "variants"  # the axes' entry holding the variants (name -> fixed keys), when the file has them
DRAWN = "drawn"  # the axes' entry holding a random search's drawn cells (a list of key -> value)
# the original's scripts: what each runs (keys it fixes), or why liftjax cannot run it
PROGRAMS = {"train_mi_iter.py": {}, "train_mi.py": {"n_sessions": 1}}
PRETRAIN_PROGRAMS = ("pretrain.py", "pretrain_mi.py")
DISTRIBUTIONS = (
    "constant",
    "categorical",
    "uniform",
    "int_uniform",
    "q_uniform",
    "log_uniform_values",
    "q_log_uniform_values",
    "log_uniform",
    "normal",
    "q_normal",
    "log_normal",
)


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
    """liftjax's key for a name of a sweep file (its own or the original's), or UserError with a
    hint that names a key meaning the same, or none."""
    if name in schema.KEYS:
        return name
    if name in ALIASES:
        return ALIASES[name]
    if name in NO_EQUIVALENT:
        raise UserError(f"unknown parameter {name!r}: {NO_EQUIVALENT[name]}")
    raise schema.unknown_key(name, list(schema.KEYS) + list(ALIASES))


class _Problems(list):
    """Every problem of one sweep file, reported together."""

    def check(self, fn, *args):
        try:
            return fn(*args)
        except UserError as e:
            self.append(str(e))
            return None

    def raise_any(self, source: str) -> None:
        if len(self) == 1:
            raise UserError(f"{source}: {self[0]}")
        if self:
            raise UserError(f"{source}: {len(self)} problems:\n" + "\n".join(f"  - {p}" for p in self))


def _flatten(params, prefix: str, out: dict, problems: _Problems) -> None:
    """out[name] = its spec (a mapping with values / value / a distribution), names dotted."""
    if not isinstance(params, dict):
        problems.append(f"parameters{(' of ' + prefix.rstrip('.')) if prefix else ''}: expected a mapping")
        return
    for name, spec in params.items():
        full = prefix + str(name)
        if not isinstance(spec, dict):
            problems.append(f"{full}: expected a mapping with 'values', 'value' or 'parameters'")
        elif "parameters" in spec:
            _flatten(spec["parameters"], full + ".", out, problems)
        else:
            out[full] = spec


def _grid_values(full: str, spec: dict, problems: _Problems):
    if "values" in spec:
        values = spec["values"]
        if not isinstance(values, list):
            return problems.append(f"{full}: 'values' must be a list")
        if not values:
            return problems.append(f"{full}: 'values' is empty")
        return values
    if "value" in spec:
        return [spec["value"]]
    given = ", ".join(spec) or "nothing"
    problems.append(f"{full}: a grid takes 'values' or 'value' (got {given}); distributions need method: random")


def _checked(key: str, values: list, full: str, problems: _Problems) -> None:
    """Each value's type and bounds, the problem named as the file names the parameter."""
    for v in values:
        try:
            schema._check(key, v)
        except UserError as e:
            problems.append(f"{full} ({e})" if full != key else str(e))


MAX_VALUES = 1_000_000  # values a sweep file may hold with its YAML aliases expanded (an alias bomb: billions)


def _too_big(doc, limit: int) -> bool:
    """Whether `doc` holds more than `limit` values once every alias is expanded (a walk that stops there)."""
    stack, seen = [doc], 0
    while stack:
        node = stack.pop()
        seen += 1
        if seen > limit:
            return True
        if isinstance(node, dict):
            stack += list(node.keys()) + list(node.values())
        elif isinstance(node, list):
            stack += node
    return False


def too_many(n: int, max_cells: int, source: str) -> UserError:
    return UserError(
        f"{source}: {n:,} cells, more than the {max_cells:,} a sweep may have: narrow its axes or run_cap, "
        "or raise the cap with --max-cells"
    )


def parse(text: str, source: str = "sweep file", max_cells: int = MAX_CELLS) -> tuple[dict, list[str]]:
    """(axes: canonical key -> list of values, notes); UserError listing every problem. A file of
    more than MAX_VALUES values with its aliases expanded, nested past Python's recursion limit, or
    drawing more than `max_cells` random cells is refused before it is expanded."""
    try:
        doc = yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.YAMLError as e:
        raise UserError(f"{source}: not valid YAML ({e})") from e
    except RecursionError:
        raise UserError(f"{source}: nested too deeply to be a sweep file") from None
    if _too_big(doc, MAX_VALUES):
        raise UserError(
            f"{source}: more than {MAX_VALUES:,} values once its YAML aliases (*name) are expanded: write them out"
        )
    if not isinstance(doc, dict):
        raise UserError(f"{source}: expected a mapping at the top level")
    problems = _Problems()
    notes = [f"{k}: read and ignored ({doc[k]!r})" for k in IGNORED if k in doc and k != "program"]
    for k in doc:
        if k not in TOP_LEVEL:
            problems.append(f"unknown top-level key {k!r} (expected {', '.join(TOP_LEVEL)})")
    method = doc.get("method", "grid")
    if method == "bayes":
        problems.append(
            "method 'bayes': W&B's Bayesian search picks each run from the results of the runs before it, "
            "which cells computed together cannot; use method: random with run_cap (cells drawn at once) or grid"
        )
    elif method not in ("grid", "random"):
        problems.append(f"method {method!r} is not supported (grid or random)")
    run_cap = doc.get("run_cap")
    if run_cap is not None and (isinstance(run_cap, bool) or not isinstance(run_cap, int) or run_cap < 1):
        problems.append(f"run_cap: expected a positive integer, got {run_cap!r}")
        run_cap = None
    if method == "random" and run_cap is None and "run_cap" not in doc:
        problems.append("method 'random' needs run_cap (how many cells to draw): W&B's agent draws forever")
    specs: dict = {}
    _flatten(doc.get("parameters") or {}, "", specs, problems)
    keys = {}
    for full in specs:
        key = problems.check(canonical, full)
        if key is None:
            continue
        if key in keys.values():
            problems.append(f"{full}: the parameter {key!r} is given twice (under two of its names)")
        keys[full] = key
    fixed = _program(doc.get("program"), keys, specs, notes, problems)
    axes: dict = {}
    if method == "random" and run_cap is not None:
        if run_cap > max_cells:
            raise too_many(run_cap, max_cells, source)
        axes[DRAWN] = _draw(specs, keys, run_cap, text, problems)
    elif method == "grid":
        for full, key in keys.items():
            values = _grid_values(full, specs[full], problems)
            if values is not None:
                _checked(key, values, full, problems)
                axes[key] = values
    for key, value in fixed.items():
        axes.setdefault(key, [value])
    if VARIANTS in doc:
        axes[VARIANTS] = problems.check(_variants, doc[VARIANTS], axes, source)
    if method == "grid" and run_cap is not None:
        n = math.prod(len(v) for k, v in axes.items() if k != VARIANTS) * len(axes.get(VARIANTS) or {"": 0})
        if run_cap < n:
            axes["run_cap"] = run_cap
            notes.append(f"run_cap: the grid's first {run_cap} of its {n} cells")
    problems.raise_any(source)
    return axes, notes


def _program(program, keys: dict, specs: dict, notes: list, problems: _Problems) -> dict:
    """The keys the original's script fixes (train_mi.py: one session), or a problem."""
    if program is None:
        return {}
    name = Path(str(program)).name
    if name in PRETRAIN_PROGRAMS:
        problems.append(
            f"program {program!r}: the original's pre-training-only script; a liftjax sweep pre-trains once "
            "(cached, keys pretrain_*) and fine-tunes: sweep the pre-training keys in a fine-tuning file instead"
        )
        return {}
    if name not in PROGRAMS:
        notes.append(
            f"program: {program!r} read and ignored (the original's scripts liftjax runs: {', '.join(PROGRAMS)})"
        )
        return {}
    fixed = PROGRAMS[name]
    for key, value in fixed.items():
        given = [full for full, k in keys.items() if k == key]
        values = specs[given[0]].get("values", [specs[given[0]].get("value")]) if given else [value]
        if values != [value]:
            problems.append(f"program {program!r} runs {key} = {value}; the file asks {given[0]}: {values}")
    notes.append(f"program: {program!r}" + (f" ({', '.join(f'{k} = {v}' for k, v in fixed.items())})" if fixed else ""))
    return fixed


def _draw(specs: dict, keys: dict, n: int, text: str, problems: _Problems) -> list[dict]:
    """n cells of a random search, each parameter drawn independently; seeded by the file's text."""
    rng = np.random.default_rng(int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little"))
    draws = {}
    for full, key in keys.items():
        draw = problems.check(_sampler, full, specs[full])
        if draw is not None:
            draws[key] = [draw(rng) for _ in range(n)]
            _checked(key, draws[key], full, problems)
    return [{k: v[i] for k, v in draws.items()} for i in range(n)]


def _number(full: str, name: str, value, integer: bool = False):
    """A distribution parameter checked: a finite number (an integer within int64 where `integer`)."""
    kind = int if integer else (int, float)
    if isinstance(value, bool) or not isinstance(value, kind) or not math.isfinite(value):
        raise UserError(f"{full}: {name} must be a finite {'integer' if integer else 'number'}, got {value!r}")
    if integer and not -(2**62) <= value <= 2**62:
        raise UserError(f"{full}: {name} {value} is out of range (|{name}| <= 2**62)")
    return value


def _sampler(full: str, spec: dict):
    """rng -> one value of the parameter, as W&B's random search draws it; parameters of the wrong
    type or out of range (a negative sigma or q, a non-finite bound, an integer beyond int64) are
    UserErrors naming the parameter."""
    if "q" in spec and _number(full, "q", spec["q"]) <= 0:
        raise UserError(f"{full}: q must be > 0, got {spec['q']!r}")
    if "value" in spec:
        return lambda rng: spec["value"]
    if "values" in spec:
        values, probs = spec["values"], spec.get("probabilities")
        if not isinstance(values, list) or not values:
            raise UserError(f"{full}: 'values' must be a non-empty list")
        if probs is not None and (len(probs) != len(values) or abs(sum(probs) - 1) > 1e-6):
            raise UserError(f"{full}: 'probabilities' must match 'values' and sum to 1")
        return lambda rng: values[rng.choice(len(values), p=probs)]
    lo, hi = spec.get("min"), spec.get("max")
    dist = spec.get("distribution")
    if dist is None:
        if lo is None or hi is None:
            raise UserError(f"{full}: expected 'values', 'value', or min and max (with or without a distribution)")
        dist = "int_uniform" if isinstance(lo, int) and isinstance(hi, int) else "uniform"
    if dist not in DISTRIBUTIONS:
        raise UserError(f"{full}: distribution {dist!r} is not one of {', '.join(DISTRIBUTIONS)}")
    if dist == "constant":
        return lambda rng: spec["value"]
    if dist == "categorical":
        return _sampler(full, {"values": spec.get("values")})
    if dist in ("normal", "q_normal", "log_normal"):
        mu, sigma = _number(full, "mu", spec.get("mu", 0.0)), _number(full, "sigma", spec.get("sigma", 1.0))
        if sigma < 0:
            raise UserError(f"{full}: sigma must be >= 0, got {sigma!r}")
        base = (
            (lambda rng: float(np.exp(rng.normal(mu, sigma))))
            if dist == "log_normal"
            else (lambda rng: float(rng.normal(mu, sigma)))
        )
        return _quantised(base, spec) if dist == "q_normal" else base
    if lo is None or hi is None:
        raise UserError(f"{full}: distribution {dist!r} needs min <= max (got min {lo!r}, max {hi!r})")
    lo, hi = (_number(full, n, v, dist == "int_uniform") for n, v in (("min", lo), ("max", hi)))
    if not lo <= hi:
        raise UserError(f"{full}: distribution {dist!r} needs min <= max (got min {lo!r}, max {hi!r})")
    if dist == "int_uniform":
        return lambda rng: int(rng.integers(int(lo), int(hi) + 1))
    if dist in ("log_uniform_values", "q_log_uniform_values"):
        if lo <= 0:
            raise UserError(f"{full}: {dist} needs min > 0")
        base = lambda rng: float(np.exp(rng.uniform(np.log(lo), np.log(hi))))  # noqa: E731
        return _quantised(base, spec) if dist.startswith("q_") else base
    if dist == "log_uniform":  # min and max are the exponents
        return lambda rng: float(np.exp(rng.uniform(lo, hi)))
    base = lambda rng: float(rng.uniform(lo, hi))  # noqa: E731
    return _quantised(base, spec) if dist == "q_uniform" else base


def _quantised(draw, spec: dict):
    q = spec.get("q", 1)
    return lambda rng: float(np.round(draw(rng) / q) * q)


def _variants(spec, axes: dict, source: str) -> dict:
    if not isinstance(spec, dict) or not spec:
        raise UserError("variants: expected a mapping of names to mappings of fixed keys")
    out = {}
    for name, fixed in spec.items():
        if not isinstance(fixed, dict):
            raise UserError(f"variants.{name}: expected a mapping of keys to values (or {{}})")
        keys = {canonical(str(k)): v for k, v in fixed.items()}
        clash = [k for k in keys if k in axes]
        if clash:
            raise UserError(f"variants.{name}: {clash[0]!r} is also a grid parameter; fix it in one place")
        out[str(name)] = keys
    return out


def _top_level_parts(raw: str) -> list[str]:
    """raw split at the commas outside brackets and quotes ("0,0.5,1" -> 3 parts; "[256,256]" -> 1)."""
    parts, depth, quote, start = [], 0, None, 0
    for i, ch in enumerate(raw):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(raw[start:i])
            start = i + 1
    return parts + [raw[start:]]


def apply_overrides(axes: dict, overrides: list[str]) -> dict:
    """key=value strings (YAML values) replace an axis with that value; key=v1,v2,... (commas
    outside brackets, Hydra's multirun syntax) with those values, as a grid axis."""
    axes = dict(axes)
    given: dict[str, str] = {}
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise UserError(f"override {item!r}: expected key=value")
        try:
            values = [yaml.safe_load(part) for part in _top_level_parts(raw)]
        except yaml.YAMLError as e:
            raise UserError(f"override {item!r}: bad value ({e})") from e
        if len(values) > 1 and any(v is None for v in values):
            raise UserError(f"override {item!r}: an empty value between commas")
        name = canonical(key.strip())
        if name in given:
            raise UserError(f"override {item!r}: {name!r} is already set by {given[name]!r}; give it once")
        given[name] = item
        axes[name] = values
        if axes.get(DRAWN):
            axes[DRAWN] = [{k: x for k, x in row.items() if k != name} for row in axes[DRAWN]]
        if VARIANTS in axes:
            axes[VARIANTS] = {v: {k: x for k, x in fixed.items() if k != name} for v, fixed in axes[VARIANTS].items()}
    return axes


def count(axes: dict) -> int:
    """How many cells `cells(axes)` builds (before `target: all` expands), counted without building them."""
    grid = [len(v) for k, v in axes.items() if k not in (VARIANTS, DRAWN, "run_cap")]
    n = math.prod(grid) * len(axes.get(VARIANTS) or {"": 0}) * len(axes.get(DRAWN) or [None])
    return min(n, axes.get("run_cap") or n)


def cells(axes: dict, max_cells: int = MAX_CELLS) -> list[dict]:
    """Every cell of the grid (last axis fastest; a random search's drawn cells in order; per
    variant, in the file's order), each resolved to the full config; a run_cap keeps the first.
    A cell of `target: all` then stands for one cell per person (`programs.expand_targets`, which
    also refuses a target the cell's split does not allow). More than `max_cells` is refused
    before any is built."""
    if count(axes) > max_cells:
        raise too_many(count(axes), max_cells, "the sweep")
    grid = {k: v for k, v in axes.items() if k not in (VARIANTS, DRAWN, "run_cap")}
    keys = list(grid)
    combos = (
        {**dict(zip(keys, combo)), **row, **fixed}
        for fixed in (axes.get(VARIANTS) or {"": {}}).values()
        for row in (axes.get(DRAWN) or [{}])
        for combo in itertools.product(*(grid[k] for k in keys))
    )
    out = [schema.resolve(c) for c in itertools.islice(combos, axes.get("run_cap"))]
    return programs.expand_targets(out)


def labels(axes: dict) -> dict:
    """The axes a sweep's results are labelled by: the grid's, and each key a variant fixes."""
    grid = {k: v for k, v in axes.items() if k not in (VARIANTS, DRAWN, "run_cap")}
    for fixed in list((axes.get(VARIANTS) or {}).values()) + list(axes.get(DRAWN) or []):
        for k, v in fixed.items():
            grid.setdefault(k, [])
            if v not in grid[k]:
                grid[k].append(v)
    return grid


def load(path: str | Path, overrides: list[str] = (), max_cells: int = MAX_CELLS) -> tuple[dict, list[str], str]:
    path = Path(path)
    if not path.is_file():
        raise UserError(f"sweep file not found: {path}")
    try:
        text = path.read_text()
    except UnicodeDecodeError as e:
        raise UserError(f"{path}: not a text file (a sweep file is YAML)") from e
    axes, notes = parse(text, str(path), max_cells)
    return apply_overrides(axes, list(overrides)), notes, text
