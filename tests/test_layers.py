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


def test_every_module_reaching_mjx_imports_it_quietly_first():
    """mujoco.mjx prints "Failed to import warp" on stdout at its first import (brax imports it):
    every liftjax module that imports brax or mujoco imports liftjax.envs._mjx (which silences it)
    before them, so no import path of liftjax writes to stdout; and the two that did, do not."""
    import subprocess
    import sys

    late = []
    for name, f in _modules().items():
        first_mjx, first_heavy = None, None
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
                if isinstance(node, ast.ImportFrom) and node.module == "liftjax.envs":
                    names = [f"liftjax.envs.{a.name}" for a in node.names]
                if "liftjax.envs._mjx" in names:
                    first_mjx = min(first_mjx or node.lineno, node.lineno)
                if any(n.split(".")[0] in ("brax", "mujoco") for n in names):
                    first_heavy = min(first_heavy or node.lineno, node.lineno)
        if first_heavy is not None and name != "liftjax.envs._mjx" and not (first_mjx and first_mjx < first_heavy):
            late.append(name)
    assert late == []
    for module in ("liftjax.users.checkpoint", "liftjax.users.sac"):
        r = subprocess.run([sys.executable, "-c", f"import {module}"], capture_output=True, text=True, cwd=ROOT)
        assert r.returncode == 0 and r.stdout == "", (module, r.stdout)


def test_a_sweeps_run_enters_the_planning_modules_at_most_twice_each(tiny_saved):
    """Following a sweep from engine.run (planned by sweepfile.load beforehand): its run, in two
    chunks with decoders saved, enters sweep/programs.py and sweep/schema.py from other modules by at
    most two (caller, callee) pairs each. Everything planning derives is carried by the Program."""
    found = tiny_saved[2]
    for f, pairs in found.items():
        assert len(pairs) <= 2, (f, sorted(pairs))
    assert ("sweep/kinds.py:prepare", "prepare") in found["sweep/programs.py"]  # engine._prepare's, by its kind
