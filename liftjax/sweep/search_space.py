"""A Bayesian search's space as a sweep file states it: the searched keys, the metric, the seed.

`space_of` reads a `method: bayes` file's parameters (`values`, `min`/`max`, or a bounded W&B
distribution) into JSON-able parameters (categorical, int or float with log and q), checked
against the keys' types and bounds; liftjax.sweep.bayes runs the search.
"""

from __future__ import annotations

import hashlib
import math

from liftjax.errors import UserError
from liftjax.sweep import schema

GOALS = ("minimize", "maximize")
# W&B distributions a search space takes (a bounded space: the normals have none)
DISTRIBUTIONS = ("uniform", "int_uniform", "q_uniform", "log_uniform_values", "q_log_uniform_values", "log_uniform")


def distribution_of(full: str, spec: dict) -> str:
    """The W&B distribution a parameter names, or the one its min and max imply (int_uniform for
    two integers, else uniform); UserError for a parameter with neither."""
    dist = spec.get("distribution")
    if dist is None:
        lo, hi = spec.get("min"), spec.get("max")
        if lo is None or hi is None:
            raise UserError(f"{full}: expected 'values', 'value', or min and max (with or without a distribution)")
        dist = "int_uniform" if isinstance(lo, int) and isinstance(hi, int) else "uniform"
    return dist


def _param(full: str, key: str, spec: dict) -> dict:
    """One parameter of the space as JSON: categorical (values), int or float (low, high; log, q)."""

    def checked(v):
        try:
            return schema.check(key, v)
        except UserError as e:
            raise UserError(f"{full} ({e})") from None

    if "values" in spec or spec.get("distribution") == "categorical":
        values = spec.get("values")
        if not isinstance(values, list) or not values:
            raise UserError(f"{full}: 'values' must be a non-empty list")
        return {"full": full, "kind": "categorical", "values": [checked(v) for v in values]}
    dist = distribution_of(full, spec)
    lo, hi = spec.get("min"), spec.get("max")
    if dist not in DISTRIBUTIONS:
        raise UserError(f"{full}: distribution {dist!r} cannot be searched (bounded ones: {', '.join(DISTRIBUTIONS)})")
    numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in (lo, hi))
    if not numbers or not lo <= hi:
        raise UserError(f"{full}: distribution {dist!r} needs numbers min <= max (got min {lo!r}, max {hi!r})")
    if dist == "log_uniform":  # min and max are exponents
        dist, lo, hi = "log_uniform_values", math.exp(lo), math.exp(hi)
    if dist in ("log_uniform_values", "q_log_uniform_values") and lo <= 0:
        raise UserError(f"{full}: {dist} needs min > 0")
    q = spec.get("q")
    if dist.startswith("q_") and not (isinstance(q, (int, float)) and q > 0):
        raise UserError(f"{full}: q must be > 0, got {q!r}")
    kind = "int" if dist == "int_uniform" else "float"
    for v in (lo, hi):
        checked(int(v) if kind == "int" else float(v))
    return {
        "full": full,
        "kind": kind,
        "low": lo,
        "high": hi,
        "log": dist.endswith("log_uniform_values"),
        "q": q if dist.startswith("q_") else None,
    }


def space_of(doc: dict, specs: dict, keys: dict, text: str, run_cap: int, problems: list) -> dict | None:
    """The search of a bayes file: its space (searched keys), metric and seed; None where it has
    problems, each appended to `problems`."""
    n = len(problems)
    metric = doc.get("metric")
    if not isinstance(metric, dict) or not isinstance(metric.get("name"), str):
        problems.append("method 'bayes' needs metric: {name: ..., goal: minimize or maximize}")
        metric = {}
    goal = metric.get("goal", "minimize")
    if goal not in GOALS:
        problems.append(f"metric.goal {goal!r}: expected minimize or maximize")
    params = {}
    for full, key in keys.items():
        if set(specs[full]) != {"value"}:
            try:
                params[key] = _param(full, key, specs[full])
            except UserError as e:
                problems.append(str(e))
    if not params and len(problems) == n:
        problems.append("method 'bayes' needs at least one parameter to search (values, min/max or a distribution)")
    if len(problems) > n:
        return None
    seed = int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "little")
    return {"params": params, "metric": metric["name"], "goal": goal, "seed": seed, "run_cap": run_cap}


def without(search: dict, key: str) -> dict:
    """The search with `key` no longer searched (an override fixes it)."""
    return {**search, "params": {k: v for k, v in search["params"].items() if k != key}}
