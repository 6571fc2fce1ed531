"""Checkpoint directories: orbax for the arrays (`params/`), `meta.json` for everything else.

Every loader goes through `read`, which turns a missing, corrupt or mismatched checkpoint, or
one whose arrays hold a NaN or infinity, into a UserError that names the path. `meta.json` is
written last and atomically (a temporary file, then a rename): a directory without it is an
unfinished write.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import shutil
from pathlib import Path
from typing import Any, Callable

import jax
import numpy as np
import orbax.checkpoint as ocp

from liftjax.errors import UserError

META = "meta.json"
PARAMS = "params"


def versions() -> dict:
    out = {}
    for name in (
        "liftjax",
        "jax",
        "jaxlib",
        "mujoco",
        "mujoco-mjx",
        "brax",
        "flax",
        "optax",
        "distrax",
        "orbax-checkpoint",
    ):
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "absent"
    return out


def atomic_write(path: Path, write) -> None:
    """write(tmp) then a rename over `path`: readers see the old file or the new one, never a part.
    A failed write (a full disk) removes its temporary file and names the file it was for."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    except OSError as e:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:  # a read-only file system refuses the cleanup too: there is nothing to clean
            pass
        raise UserError(f"cannot write {path}: {e.strerror or e} (the previous version, if any, is intact)") from e


def checkpointer() -> ocp.StandardCheckpointer:
    """orbax's checkpointer for this process alone: in a multi-process sweep one process writes a
    checkpoint and each reads on its own, with no barrier across processes."""
    me = jax.process_index()
    return ocp.StandardCheckpointer(
        multiprocessing_options=ocp.options.MultiprocessingOptions(primary_host=me, active_processes={me})
    )


def write(path: str | Path, tree: Any, meta: dict) -> Path:
    """Writes the checkpoint; a write that fails (a full disk, a read-only folder) is a UserError
    naming the path, and leaves no orbax temporary folder or partial meta.json behind (the
    directory then reads as an unfinished write, computed again)."""
    path = Path(path).expanduser().resolve()
    tmp = path / (META + ".tmp")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with checkpointer() as ckpt:
            ckpt.save(path / PARAMS, jax.device_get(tree), force=True)
        tmp.write_text(json.dumps({**meta, "versions": versions()}, indent=2) + "\n")
        os.replace(tmp, path / META)
    except Exception as e:  # orbax wraps the OSError of a full disk in several types
        _clean_failed_write(path, tmp)
        cause = next((c for c in _causes(e) if isinstance(c, OSError)), e)
        text = str(cause).strip()
        reason = getattr(cause, "strerror", None) or (text.splitlines()[0] if text else type(cause).__name__)
        raise UserError(f"cannot write the checkpoint {path}: {reason}") from e
    return path


def _causes(e: BaseException):
    while e is not None:
        yield e
        e = e.__cause__ or e.__context__


def _clean_failed_write(path: Path, tmp: Path) -> None:
    tmp.unlink(missing_ok=True)
    (path / META).unlink(missing_ok=True)
    for part in path.glob("*.orbax-checkpoint-tmp*"):
        shutil.rmtree(part, ignore_errors=True)
    shutil.rmtree(path / PARAMS, ignore_errors=True)


def read_meta(path: Path, what: str, required: tuple[str, ...]) -> dict:
    meta_file = path / META
    if not meta_file.is_file():
        raise UserError(f"{what} checkpoint not found: {meta_file} does not exist")
    try:
        meta = json.loads(meta_file.read_text())
        for key in required:
            meta[key]
    except (ValueError, KeyError, TypeError) as e:
        raise UserError(f"{what} checkpoint {path}: corrupt {META} ({type(e).__name__}: {e})") from e
    return meta


def read(
    path: str | Path,
    what: str,
    required: tuple[str, ...],
    template: Callable[[dict], Any],
    check: Callable[[dict], None] = lambda meta: None,
):
    """(tree, meta) from a checkpoint dir; `template(meta)` gives the tree's structure and
    `check(meta)` raises UserError for a checkpoint made for something else; so does an array
    holding a NaN or infinity (damaged weights)."""
    path = Path(path).expanduser().resolve()
    meta = read_meta(path, what, required)
    check(meta)
    expected = template(meta)
    try:
        with checkpointer() as ckpt:
            tree = ckpt.restore(path / PARAMS, expected)
    except Exception as e:  # orbax raises many types for a damaged directory
        first = str(e).splitlines()[0] if str(e) else ""
        raise UserError(f"{what} checkpoint {path}: cannot restore {PARAMS}/ ({type(e).__name__}: {first})") from e
    if expected is not None:  # orbax restores the stored shapes whatever the template's
        for (where, want), got in zip(
            jax.tree_util.tree_leaves_with_path(expected), jax.tree_util.tree_leaves(tree), strict=False
        ):
            if np.shape(want) != np.shape(got):
                raise UserError(
                    f"{what} checkpoint {path}: cannot restore {PARAMS}/: {jax.tree_util.keystr(where)} holds "
                    f"shape {np.shape(got)}, its meta.json's sizes give {np.shape(want)} (a network of another size?)"
                )
    bad = [
        jax.tree_util.keystr(k)
        for k, v in jax.tree_util.tree_leaves_with_path(tree)
        if not np.all(np.isfinite(np.asarray(v)))
    ]
    if bad:
        raise UserError(
            f"{what} checkpoint {path}: {PARAMS}/ holds NaN or infinite values in {bad[0]}"
            f"{f' and {len(bad) - 1} more arrays' if len(bad) > 1 else ''}: damaged; "
            "restore it from a copy or train it again"
        )
    return tree, meta
