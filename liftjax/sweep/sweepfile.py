"""W&B-format sweep files (as the original LIFT used them) -> a planned `Sweep`.

`load(path, overrides)` is the one way a Sweep is made: the file read (liftjax/sweep/sweep_yaml.py),
parsed and checked into a `Grid` (`parse`; every problem reported at once: its axes, and apart
from them its control entries: mode, variants, a random search's draws, a Bayesian search's
space, a grid's run_cap), `key=value` overrides applied, the cells built (`cells`) and their
programs planned (liftjax.sweep.programs). Parameter names are liftjax's own (schema.KEYS) or
the original's, translated by liftjax/sweep/original.py. The format, methods, distributions and
`variants:`: docs/sweeps.md.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import math
from pathlib import Path

import numpy as np
import yaml

from liftjax.errors import UserError
from liftjax.sweep import kinds, programs, schema, search_space, sweep_yaml
from liftjax.sweep.limits import MAX_CELLS
from liftjax.sweep.original import canonical, parameter_keys, program_mode, script

IGNORED = ("program", "metric", "name", "description", "project", "entity", "command", "early_terminate")
TOP_LEVEL = ("method", "parameters", "run_cap", "variants", "mode") + IGNORED
MODES = ("finetune", "pretrain")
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
        elif "value" in spec and "values" in spec:
            problems.append(f"{full}: both 'value' and 'values' given (W&B would use one): keep the one you mean")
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
            schema.check(key, v)
        except UserError as e:
            problems.append(f"{full} ({e})" if full != key else str(e))


def too_many(n: int, max_cells: int, source: str) -> UserError:
    return UserError(
        f"{source}: {n:,} cells, more than the {max_cells:,} a sweep may have: narrow its axes or run_cap, "
        "or raise the cap with --max-cells"
    )


def _control(doc: dict, run_cap: int | None, problems) -> tuple[str, int | None, list[str]]:
    """The file's control entries, apart from its parameters: (method, run_cap: the file's or the
    one given beside it, notes on the entries read and ignored); problems with them appended."""
    used = ("program", "metric") if doc.get("method") == "bayes" else ("program",)
    notes = [f"{k}: read and ignored ({doc[k]!r})" for k in IGNORED if k in doc and k not in used]
    for k in doc:
        if k not in TOP_LEVEL:
            problems.append(f"unknown top-level key {k!r} (expected {', '.join(TOP_LEVEL)})")
    method = doc.get("method", "grid")
    if method not in ("grid", "random", "bayes"):
        problems.append(f"method {method!r} is not supported (grid, random or bayes)")
    given = "run_cap" in doc or run_cap is not None
    run_cap = run_cap if run_cap is not None else doc.get("run_cap")  # beside the file: W&B's agent --count
    if run_cap is not None and (isinstance(run_cap, bool) or not isinstance(run_cap, int) or run_cap < 1):
        problems.append(f"run_cap: expected a positive integer, got {run_cap!r}")
        run_cap = None
    if method in ("random", "bayes") and run_cap is None and not given:
        problems.append(
            f"method {method!r} needs run_cap (how many cells to run; the file's, or --run-cap N): "
            "W&B's agent runs forever"
        )
    return method, run_cap, notes


def _mode(doc: dict, mode: str, problems) -> str:
    """The sweep's mode: the file's `mode` where it names one (checked against its program), else
    what its program implies."""
    if "mode" not in doc:
        return mode
    if doc["mode"] not in MODES:
        problems.append(f"mode {doc['mode']!r}: expected one of {', '.join(MODES)}")
    elif program_mode(doc.get("program")) not in (None, doc["mode"]):
        problems.append(f"mode {doc['mode']!r} contradicts program {doc['program']!r}")
    return doc["mode"]


@dataclasses.dataclass(frozen=True)
class Grid:
    """A parsed sweep file: its grid axes, and apart from them its control entries."""

    axes: dict = dataclasses.field(default_factory=dict)  # canonical key -> its values (a grid axis each)
    mode: str = "finetune"  # what the cells run: finetune or pretrain
    variants: dict | None = None  # name -> the keys it fixes: the grid once per variant
    drawn: list | None = None  # a random search's (or a search round's) cells: key -> value each
    search: dict | None = None  # a Bayesian search's space, metric and seed (search_space.py)
    run_cap: int | None = None  # a grid's: its first run_cap cells only

    def without(self, key: str) -> "Grid":
        """The grid with `key` left out of its control entries (an override sets it as an axis)."""
        return dataclasses.replace(
            self,
            drawn=None if self.drawn is None else [{k: x for k, x in row.items() if k != key} for row in self.drawn],
            search=None if not self.search else search_space.without(self.search, key),
            variants=None
            if self.variants is None
            else {v: {k: x for k, x in fixed.items() if k != key} for v, fixed in self.variants.items()},
        )


def parse(
    text: str, source: str = "sweep file", max_cells: int = MAX_CELLS, run_cap: int | None = None
) -> tuple[Grid, list[str]]:
    """(the file's Grid, notes); UserError listing every problem. A file of more than
    sweep_yaml.MAX_VALUES values with its aliases expanded, nested past Python's recursion limit,
    or drawing more than `max_cells` random cells is refused before it is expanded."""
    doc = sweep_yaml.read(text, source)
    problems = _Problems()
    method, run_cap, notes = _control(doc, run_cap, problems)
    specs: dict = {}
    _flatten(doc.get("parameters") or {}, "", specs, problems)
    keys = parameter_keys(specs, notes, problems)
    fixed, mode = script(doc.get("program"), keys, specs, notes, problems)
    mode = _mode(doc, mode, problems)
    axes: dict = {}
    drawn = search = variants = cap = None
    if method == "random" and run_cap is not None:
        if run_cap > max_cells:
            raise too_many(run_cap, max_cells, source)
        drawn = _draw(specs, keys, run_cap, text, problems)
    elif method == "bayes" and run_cap is not None:
        search = search_space.space_of({**doc, "run_cap": run_cap}, specs, keys, text, run_cap, problems)
        for full, key in keys.items():
            if set(specs[full]) == {"value"}:  # fixed: a one-valued axis
                _checked(key, [specs[full]["value"]], full, problems)
                axes[key] = [specs[full]["value"]]
    elif method == "grid":
        for full, key in keys.items():
            values = _grid_values(full, specs[full], problems)
            if values is not None:
                _checked(key, values, full, problems)
                axes[key] = values
    for key, value in fixed.items():
        axes.setdefault(key, [value])
    if "variants" in doc:
        variants = problems.check(_variants, doc["variants"], axes, source)
    if method == "grid" and run_cap is not None:
        n = math.prod(len(v) for v in axes.values()) * len(variants or {"": 0})
        if run_cap < n:
            cap = run_cap
            notes.append(f"run_cap: the grid's first {run_cap} of its {n} cells")
    problems.raise_any(source)
    return Grid(axes, mode, variants, drawn, search, cap), notes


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
    dist = search_space.distribution_of(full, spec)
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


def apply_overrides(grid: Grid, overrides: list[str]) -> Grid:
    """key=value strings (YAML values) replace an axis with that value; key=v1,v2,... (commas
    outside brackets, Hydra's multirun syntax) with those values, as a grid axis."""
    axes = dict(grid.axes)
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
        grid = grid.without(name)
    return dataclasses.replace(grid, axes=axes)


def count(grid: Grid) -> int:
    """How many cells `cells(grid)` builds (before `target: all` expands), counted without building them."""
    n = math.prod(len(v) for v in grid.axes.values()) * len(grid.variants or {"": 0}) * len(grid.drawn or [None])
    return min(n, grid.run_cap or n)


def cells(grid: Grid, max_cells: int = MAX_CELLS, backend: str | None = None) -> list[dict]:
    """Every cell of the grid (last axis fastest; a random search's drawn cells in order; per
    variant, in the file's order), each resolved to the full config; a run_cap keeps the first.
    A cell of `target: all` then stands for one cell per person (`programs.expand_targets`, which
    also refuses a target the cell's split does not allow). More than `max_cells` is refused
    before any is built. `backend`: the one whose "auto" values the cells take (default: JAX's)."""
    if count(grid) > max_cells:
        raise too_many(count(grid), max_cells, "the sweep")
    keys = list(grid.axes)
    combos = (
        {**dict(zip(keys, combo)), **row, **fixed}
        for fixed in (grid.variants or {"": {}}).values()
        for row in (grid.drawn or [{}])
        for combo in itertools.product(*(grid.axes[k] for k in keys))
    )
    out = [schema.resolve(c, backend) for c in itertools.islice(combos, grid.run_cap)]
    return programs.expand_targets(out)


def labels(grid: Grid) -> dict:
    """The axes a sweep's results are labelled by: the grid's, and each key a variant or a draw fixes."""
    axes = {k: list(v) for k, v in grid.axes.items()}
    for fixed in list((grid.variants or {}).values()) + list(grid.drawn or []):
        for k, v in fixed.items():
            axes.setdefault(k, [])
            if v not in axes[k]:
                axes[k].append(v)
    return axes


@dataclasses.dataclass(frozen=True)
class Sweep:
    """A sweep's cells and their programs, planned once (made by `load`)."""

    cells: list[dict]  # every resolved cell, in the file's order (`target: all` expanded)
    axes: dict  # the axes its results are labelled by (`labels`)
    notes: list[str]  # what the file holds that was read and ignored, or fixed by its script
    text: str  # the file as given
    source: str  # its path
    programs: list  # of programs.Program, planned and checked
    mode: str = "finetune"  # what its cells run: finetune or pretrain (liftjax/sweep/pretraining_program.py)
    search: dict | None = None  # a Bayesian search's space (liftjax.sweep.bayes); its cells come by rounds
    overrides: tuple = ()  # the key=value overrides it was loaded with
    run_cap: int | None = None  # the run_cap given beside the file, if any


def load(
    path: str | Path,
    overrides: list[str] = (),
    max_cells: int = MAX_CELLS,
    backend: str | None = None,
    first: int | None = None,
    proposals: list[dict] | None = None,
    run_cap: int | None = None,
) -> Sweep:
    """The sweep of a file with `key=value` overrides, planned; UserError naming every problem of
    the file, and any bad config, data, teacher or drift range, before anything is written.
    `backend`: the one whose "auto" values the cells take (default: JAX's; "gpu" plans a GPU run
    on any machine). `first`: only the first cells (a benchmark's serial baseline). A Bayesian
    search's file gives a Sweep without cells unless `proposals` (a round's: key -> value each,
    liftjax.sweep.bayes) are given. `run_cap`: in place of the file's (W&B's agent --count)."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"sweep file not found: {path}")
    try:
        text = path.read_text()
    except UnicodeDecodeError as e:
        raise UserError(f"{path}: not a text file (a sweep file is YAML)") from e
    grid, notes = parse(text, str(path), max_cells, run_cap)
    grid = apply_overrides(grid, list(overrides))
    mode, search = grid.mode, grid.search
    if search is not None and proposals is None:
        return Sweep([], labels(grid), notes, text, str(path), [], mode, search, tuple(overrides), run_cap)
    if proposals is not None:
        grid = dataclasses.replace(grid, drawn=list(proposals))
    resolved = cells(grid, max_cells, backend)[:first]
    planned = kinds.plan(resolved, mode)
    return Sweep(resolved, labels(grid), notes, text, str(path), planned, mode, search, tuple(overrides), run_cap)
