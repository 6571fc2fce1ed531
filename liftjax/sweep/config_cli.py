"""`liftjax config [FILE] [key=value ...]`: the cells a sweep file resolves to, key by key.

Every key of the schema with the value(s) the cells take, its default and its help (keys that
differ from their default are marked), or one cell whole (`--cell N`), or JSON. Without FILE the
one cell that the defaults and the key=value overrides make.
"""

from __future__ import annotations

import json
import shutil
import textwrap

from liftjax.errors import UserError


def configure(p) -> None:
    p.add_argument(
        "items", nargs="*", default=[], metavar="[FILE] key=value", help="a sweep file, then overrides (or only these)"
    )
    p.add_argument("--cell", type=int, default=None, metavar="N", help="print cell N (from 0) whole")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_main)


def resolved(items: list[str]) -> tuple[list[dict], str]:
    """(cells, where they come from) for [FILE] key=value ..."""
    from liftjax.sweep import sweepfile  # JAX loads here, not for --help

    if items and "=" not in items[0]:
        return sweepfile.load(items[0], items[1:]).cells, items[0]
    axes = sweepfile.apply_overrides(sweepfile.Grid(), items)
    return sweepfile.cells(axes), "defaults" + (" and " + " ".join(items) if items else "")


def _values(cells: list[dict], key: str) -> list:
    out = []
    for c in cells:
        if c[key] not in out:
            out.append(c[key])
    return out


def _main(args) -> int:
    from liftjax.sweep import schema

    cells, source = resolved(args.items)
    if args.cell is not None:
        if not 0 <= args.cell < len(cells):
            raise UserError(f"--cell {args.cell}: {source} has cells 0 to {len(cells) - 1}")
        cells = [cells[args.cell]]
    table = {
        k: {
            "values": _values(cells, k),
            "default": spec.default,
            "traced": k in schema.traced_keys(cells[0]),
            "help": spec.help,
        }
        for k, spec in schema.KEYS.items()
    }
    if args.json:
        print(json.dumps({"source": source, "cells": len(cells), "keys": table}))
        return 0
    print(
        f"{source}: {len(cells)} cell{'s' * (len(cells) != 1)}{f' (cell {args.cell})' if args.cell is not None else ''}"
    )
    width = shutil.get_terminal_size((120, 20)).columns
    name_w = max(map(len, table)) + 2
    for k, row in table.items():
        values = row["values"]
        shown = repr(values[0]) if len(values) == 1 else f"{len(values)} values: {values!r}"
        changed = "*" if values != [row["default"]] else " "
        line = f"{changed} {k:<{name_w}}{shown}"
        if changed == "*":
            line += f"   (default {row['default']!r})"
        print(line if len(line) <= max(width, 60) else line[: max(width, 60) - 4] + " ...")
        print(textwrap.indent(textwrap.fill(row["help"], width=max(width - name_w - 4, 40)), " " * (name_w + 2)))
    traced = ", ".join(schema.traced_keys(cells[0]))
    print(f"* differs from the default; traced keys share one compiled program: {traced}")
    return 0
