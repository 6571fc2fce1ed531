"""Config dataclass fields that are also sweep keys: `key(default, help, ...)`.

A field made with `key` carries what the sweep schema (liftjax/sweep/schema.py) needs to offer it
as a key of a sweep cell: its name there (the field's own unless `name` is given), its help, its
kind where the default does not tell it ("path": a str or None, "names": a list of str or None),
its inclusive bounds and its choices. `names` and `helps` spread a tuple field over one scalar key
per element. A field made without `key` is no sweep key.
"""

from __future__ import annotations

import dataclasses
from typing import Any

META = "sweep_key"


OPTIONS = {
    "name": None,
    "kind": None,
    "low": None,
    "high": None,
    "choices": None,
    "names": None,
    "helps": None,
    "sweep_default": None,
    "pretrain": None,
}


def key(default: Any, help: str, **options) -> dataclasses.Field:
    """A dataclass field with default `default` that is the sweep key described by `help` and
    `options` (keyword only, each None unless given): name, kind, low, high (inclusive bounds),
    choices, names and helps (see the module docstring), sweep_default: the key's default in a
    sweep where it differs from the dataclass's (e.g. "auto", resolved per device by the schema),
    and pretrain: whether the pre-training depends on the key ("always": its cache is keyed by the
    value; "off_default": only where it is off its default, for a key added after caches existed)."""
    unknown = set(options) - set(OPTIONS)
    if unknown:
        raise TypeError(f"key(): unknown option(s) {sorted(unknown)}; expected some of {list(OPTIONS)}")
    spec = {"help": help, **OPTIONS, **options}
    spec["bounds"] = (spec.pop("low"), spec.pop("high"))
    return dataclasses.field(default=default, metadata={META: spec})


def specs(cls) -> list[tuple[dataclasses.Field, dict]]:
    """(field, its key spec) of every field of `cls` made with `key`, in declaration order."""
    return [(f, f.metadata[META]) for f in dataclasses.fields(cls) if META in f.metadata]
