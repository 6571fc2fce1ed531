"""A sweep's output folder: claimed for one sweep, locked while it runs, its chunks and tables.

sweep.yaml          the sweep file as given          run.json     config, versions, timings
cells.json          every resolved cell (the sweep's identity; another sweep is refused)
chunks/pP_cC/       orbax checkpoint of one completed chunk's metrics
decoders/pP_cC/     its cells' fine-tuned decoders, with --save (liftjax/sweep/decoders.py)
pretrained/HASH/    cached pre-training (liftjax/sweep/pretrained.py)
results.csv (+ .parquet)  one row per cell x session
"""

from __future__ import annotations

import fcntl
import json
import os
import platform
import subprocess
from pathlib import Path

import jax
import numpy as np
import pandas as pd

from liftjax import checkpoints, compile_cache, determinism
from liftjax.checkpoints import atomic_write
from liftjax.errors import UserError, first_line
from liftjax.lift.finetune import LOSS_KEYS, is_curve
from liftjax.sweep.columns import column

CELL_IDS = "cell_ids"  # the chunk's cell indices, stored beside its metrics: the arrays name their own cells


def _identity(sweep) -> str:
    return json.dumps(sweep.cells, sort_keys=True)


def lock(out: Path):
    """An exclusive lock on out/.lock for this process's life (released when it exits, however it
    exits): a second sweep into the same folder is refused instead of duplicating the work."""
    handle = open(out / ".lock", "a+")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        raise UserError(
            f"{out}: another liftjax sweep is running into this folder; wait for it to finish "
            "(or stop it), then rerun to resume"
        ) from None
    return handle


def claim(out: Path, sweep) -> None:
    """Creates the output dir for this sweep, or checks an existing one holds the same sweep."""
    ident = out / "cells.json"
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out} is a file, not a folder; choose another --out (nothing was written)")
    if ident.is_file():
        if not _same_cells(ident, sweep):
            raise UserError(
                f"{out} holds results of a different sweep (its cells.json lists other cells); choose another --out "
                "(nothing was written)"
            )
        return
    if out.exists() and any(out.iterdir()):
        if (out / "chunks").is_dir() or (out / "results.csv").is_file():
            raise UserError(
                f"{out} holds a sweep's results but no cells.json (deleted?), so which cells they are cannot be "
                f"checked: restore cells.json (the run's run.json lists them under resolved_cells), or choose another "
                "--out (nothing was written)"
            )
        raise UserError(f"{out} exists and is not a liftjax sweep directory; choose another --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"cannot create the output folder {out}: {e.strerror or e}") from e
    atomic_write(out / "sweep.yaml", lambda p: p.write_text(sweep.text))
    atomic_write(ident, lambda p: p.write_text(_identity(sweep)))


def _same_cells(ident: Path, sweep) -> bool:
    """Whether cells.json lists this sweep's cells: its content, however it is formatted."""
    try:
        return json.loads(ident.read_text()) == json.loads(_identity(sweep))
    except (ValueError, UnicodeDecodeError):
        return False


def check_claim(out: Path, sweep) -> None:
    """A process other than the primary: the folder the primary claimed holds this sweep."""
    ident = out / "cells.json"
    if not ident.is_file() or not _same_cells(ident, sweep):
        raise UserError(
            f"{out}: the primary process (0) did not claim it for this sweep: is --out on a file "
            "system every process shares, and the same sweep file and overrides given to each?"
        )


def chunk_path(out: Path, prog: int, chunk: int) -> Path:
    return out / "chunks" / f"p{prog}_c{chunk}"


def save_chunk(path: Path, ids: list[int], metrics: dict) -> None:
    """The chunk's metrics (float32) and cell ids; meta.json names the arrays and their shapes
    (the template they are restored into)."""
    tree = {**{k: v.astype(np.float32) for k, v in metrics.items()}, CELL_IDS: np.asarray(ids, np.int64)}
    shapes = {k: [list(v.shape), str(v.dtype)] for k, v in tree.items()}
    checkpoints.write(path, tree, {"cells": ids, "arrays": shapes})


def saved_chunk(path: Path, ids: list[int], echo) -> dict | None:
    """A completed chunk's metrics, or None where there is none to resume: never written, or
    written only in part or damaged (it is then computed again, and says so). A chunk of other
    cells (another --chunk) is the user's to resolve."""
    if not (path / checkpoints.META).is_file():
        return None
    try:
        meta = checkpoints.read_meta(path, "sweep chunk", ("cells",))
    except UserError as e:
        echo(f"{e}: computing it again")
        return None
    if meta["cells"] != ids:
        raise UserError(
            f"{path}: chunk holds cells {meta['cells'][:3]}..., expected {ids[:3]}...; "
            "rerun with the same --chunk as before, or another --out"
        )
    # restored into numpy arrays of the shapes meta.json names (without one, orbax 0.12.4 under JAX
    # 0.11 on a GPU refused every chunk with a ValueError); chunks written before it named them: none
    arrays = meta.get("arrays")
    template = None if arrays is None else {k: np.zeros(s, d) for k, (s, d) in arrays.items()}
    try:
        with checkpoints.checkpointer() as ckpt:
            tree = ckpt.restore(path / checkpoints.PARAMS, template)
        tree = {k: np.asarray(v) for k, v in tree.items()}
        if any(v.shape[0] != len(ids) for v in tree.values()):
            raise ValueError(f"arrays of {len(ids)} cells expected")
    except Exception as e:  # orbax raises many types for a damaged directory
        echo(f"sweep chunk {path} is damaged ({type(e).__name__}: {first_line(e)[:200]}): computing it again")
        return None
    held = tree.pop(CELL_IDS, None)  # chunks written before the arrays named their cells have none
    if held is not None and held.tolist() != ids:
        echo(f"sweep chunk {path} holds the arrays of cells {held.tolist()[:3]}..., not its own: computing it again")
        return None
    return {k: v if k != "diverged" else v > 0.5 for k, v in tree.items()}


def rows(sweep, prog, cell_ids: list[int], metrics: dict) -> list[dict]:
    """results.csv's rows of a chunk of program `prog`: one per cell and session, then its
    validation (session "val"); a pre-training program's cells have the validation only."""
    out = []
    metrics = {k: v if v.ndim > 1 else v[:, None] for k, v in metrics.items()}  # chunks saved with no round axis
    n_sess = next(iter(metrics.values())).shape[1]
    for j, ci in enumerate(cell_ids):
        cell = sweep.cells[ci]
        method = prog.method if prog.method == "pretrain" else "copy_teacher" if cell["copy_teacher"] else "lift"
        base = {
            "cell": ci,
            "method": method,
            **{k: cell[k] for k in prog.row_keys},
            **{
                k: json.dumps(cell[k]) if isinstance(cell[k], list) else cell[k]
                for k in sweep.axes
                if k not in prog.row_keys
            },
            "data": cell["data"] or "synthetic",  # every row says whether the EMG was the stand-in
        }
        for s in range(n_sess):
            val = s == n_sess - 1
            row = dict(base, session="val" if val else s)
            for name, v in metrics.items():
                if not is_curve(name):  # the curves go to the trackers (tracking.py), not to the rows
                    row[column(name)] = _value(name, v[j, s], val)
            out.append(row)
    return out


def _value(name: str, v, validation: bool):
    """A metric as results.csv holds it: diverged a bool, steps an int, the losses empty in the
    validation row (nothing trains after that rollout), the rest floats."""
    if name == "diverged":
        return bool(v)
    if name == "steps":
        return int(v)
    return None if validation and name in LOSS_KEYS else float(v)


def write_results(out: Path, rows: list[dict]) -> None:
    df = pd.DataFrame(rows).sort_values(
        ["cell", "session"],
        key=lambda s: s.map(lambda v: 10**6 if v == "val" else v) if s.name == "session" else s,
        kind="stable",
    )
    atomic_write(out / "results.csv", lambda p: df.to_csv(p, index=False))
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return
    atomic_write(out / "results.parquet", lambda p: df.astype({"session": str}).to_parquet(p, index=False))


def run_info(sweep, cells: list[dict], programs: list, serial: bool, timings: dict) -> dict:
    """run.json's content: the sweep, its cells and programs as run, the machine and versions, the timings."""
    return {
        "source": sweep.source,
        "cells": len(sweep.cells),
        "axes": sweep.axes,
        "notes": sweep.notes,
        "resolved_cells": cells,
        "programs": [p.description for p in programs],
        "serial": serial,
        "versions": checkpoints.versions(),
        "commit": _commit(),
        "data": sorted({str(c["data"] or "synthetic") for c in sweep.cells}),
        "python": platform.python_version(),
        "devices": [str(d) for d in jax.devices()],
        "device_kind": jax.devices()[0].device_kind,
        "compile_cache": compile_cache.in_use(),
        "deterministic": determinism.in_use(),
        "timings": timings,
    }


def write_run_info(out: Path, info: dict) -> None:
    atomic_write(out / "run.json", lambda p: p.write_text(json.dumps(info, indent=2, default=str) + "\n"))


def earlier_seconds(out: Path) -> float:
    """The wall time of the runs into `out` before this one (0 for a new folder or an unreadable run.json)."""
    try:
        t = json.loads((out / "run.json").read_text())["timings"]
        return float(t.get("all_invocations_s", t["total_s"]))
    except (OSError, ValueError, KeyError, TypeError):
        return 0.0


def _commit() -> str | None:
    """The liftjax checkout's git commit (with "+changes" if its tree differs), or None outside one;
    $LIFTJAX_COMMIT where set (a copied tree whose .git is not its own, as a device machine's)."""
    if os.environ.get("LIFTJAX_COMMIT"):
        return os.environ["LIFTJAX_COMMIT"]
    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short=12", "HEAD"], capture_output=True, text=True
        )
        if head.returncode != 0:
            return None
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--", "liftjax"], capture_output=True, text=True
        )
        return head.stdout.strip() + ("+changes" if dirty.stdout.strip() else "")
    except OSError:
        return None
