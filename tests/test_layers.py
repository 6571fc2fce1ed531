"""The package's structure: no import circle, and a sweep's run crossing into the planning
modules (sweep/programs.py, sweep/schema.py) at few places."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "liftjax"


def _modules() -> dict[str, Path]:
    out = {}
    for f in PACKAGE.rglob("*.py"):
        parts = f.relative_to(ROOT).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return out


def import_graph() -> dict[str, set[str]]:
    """module -> the liftjax modules it imports, at its top or inside a function. `from pkg import
    sub` where sub is a module is an import of sub alone (not of pkg's __init__)."""
    mods = _modules()
    graph = {}
    for name, f in mods.items():
        package = name if f.name == "__init__.py" else name.rpartition(".")[0]
        deps = set()
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                deps |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(parts + ([base] if base else []))
                subs = {f"{base}.{a.name}" for a in node.names} & set(mods)
                deps |= subs or {base}
        graph[name] = {d for d in deps if d in mods and d != name}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_no_import_circle():
    assert cycles(import_graph()) == []


def test_a_sweeps_run_enters_the_planning_modules_at_most_twice_each(tiny_saved):
    """Following a sweep from engine.run (planned by sweepfile.load beforehand): its run, in two
    chunks with decoders saved, enters sweep/programs.py and sweep/schema.py from other modules by at
    most two (caller, callee) pairs each. Everything planning derives is carried by the Program."""
    found = tiny_saved[2]
    for f, pairs in found.items():
        assert len(pairs) <= 2, (f, sorted(pairs))
    assert ("sweep/engine.py:_prepare", "prepare") in found["sweep/programs.py"]
