"""A sweep's fine-tuned decoders, saved beside its chunks (`liftjax sweep FILE --save decoders`).

Layout: OUT/decoders/pP_cC/, one liftjax.checkpoints directory per chunk of program P: params/
holds "params" (decoder and critic, leading axes (cells, sessions)) and "normalizer" (each
cell's: its program's pre-training's, leading axis cells); meta.json the chunk's cells, the sessions kept (0-based:
every session's, or the last one's), each cell's resolved config and the network sizes. A chunk
is written before its metrics chunk, so a resumed sweep that finds the metrics finds the decoders
(a chunk whose decoders are missing is computed again). `load` gives one cell's decoder after one
session: the one its next rollout used, so after the last session the one the validation used.
"""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np

from liftjax import checkpoints, emg
from liftjax.errors import UserError
from liftjax.lift import checkpoint, pretraining
from liftjax.lift.decoder import Decoder

# `--save` values -> make_finetune's `save`
SAVE_FLAG = {"decoders": "sessions", "last-decoders": "last"}
WHAT = "saved decoders"
PER_CELL = "per_cell"  # meta.json's `normalizers`: one a cell (chunks written without it hold the program's one)


def sessions_saved(save: str, n_sessions: int) -> list[int]:
    """The sessions whose decoders `save` (make_finetune's) saves (0-based)."""
    return list(range(n_sessions)) if save == "sessions" else [n_sessions - 1]


def chunk_path(out: Path, prog: int, chunk: int) -> Path:
    return Path(out) / "decoders" / f"p{prog}_c{chunk}"


def save_chunk(
    path: Path, ids: list[int], cells: list[dict], params: dict, normalizers: list, sessions: list[int], loss
) -> None:
    """One chunk's decoders: params with leading axes (len(ids), len(sessions)), each cell's
    normaliser (the start's, or its own pre-training's), stacked on the cells axis."""
    stacked = emg.Normalizer(np.stack([n.mean for n in normalizers]), np.stack([n.std for n in normalizers]))
    arrays = checkpoint.tree(jax.tree_util.tree_map(lambda a: np.asarray(a, np.float32), params), stacked)
    meta = {
        "cells": ids,
        "sessions": sessions,
        "configs": cells,
        "loss": pretraining.loss_meta(loss),
        "normalizers": PER_CELL,
    }
    checkpoints.write(path, arrays, meta)


def has_chunk(path: Path, ids: list[int], sessions: list[int]) -> bool:
    """Whether `path` holds a finished write of these cells' decoders after these sessions."""
    try:
        meta = checkpoints.read_meta(path, WHAT, ("cells", "sessions"))
    except UserError:
        return False
    return meta["cells"] == ids and meta["sessions"] == sessions


def load(sweep_dir, cell: int, session: int = -1) -> Decoder:
    """Cell `cell`'s decoder after session `session` (0-based; negative counts from the last kept)."""
    root = Path(sweep_dir) / "decoders"
    if not root.is_dir():
        raise UserError(
            f"{sweep_dir} holds no saved decoders ({root} does not exist): run the sweep with --save decoders "
            "(or last-decoders) into it; the chunks without decoders are computed again"
        )
    found = []
    for path in sorted(root.glob("p*_c*")):
        try:
            meta = checkpoints.read_meta(path, WHAT, ("cells", "sessions", "configs", "loss"))
        except UserError:
            continue  # an unfinished write: its cells are computed again when the sweep resumes
        found += meta["cells"]
        if cell in meta["cells"]:
            return _from_chunk(path, meta, cell, session)
    cells = f"cells {min(found)}-{max(found)}" if found else "no finished chunk yet"
    raise UserError(f"cell {cell}: no saved decoder in {root} ({len(found)} cells saved: {cells})")


def _from_chunk(path: Path, meta: dict, cell: int, session: int) -> Decoder:
    sessions = meta["sessions"]
    pick = session if session < 0 else sessions.index(session) if session in sessions else None
    if pick is None or not -len(sessions) <= pick < len(sessions):
        raise UserError(f"cell {cell}: session {session} is not saved in {path} (saved sessions: {sessions})")
    loss = checkpoint.loss_of(meta)
    cells = len(meta["cells"])
    per_cell = meta.get("normalizers") == PER_CELL
    template = lambda m: checkpoint.template(loss, (cells, len(sessions)), (cells,) if per_cell else ())  # noqa: E731
    restored, _ = checkpoints.read(path, WHAT, ("cells",), template)
    j = meta["cells"].index(cell)
    params = jax.tree_util.tree_map(lambda a: np.asarray(a)[j, pick], restored["params"])
    normalizer = checkpoint.normalizer_of(restored)
    if per_cell:
        normalizer = emg.Normalizer(normalizer.mean[j], normalizer.std[j])
    info = {"checkpoint": str(path), "cell": cell, "session": sessions[pick], "config": meta["configs"][j]}
    return Decoder(params, normalizer, loss, info)


def open_decoder(path, cell: int | None = None, session: int = -1) -> Decoder:
    """A decoder from a sweep folder (cell `cell` after `session`) or a pre-training checkpoint folder."""
    root = Path(path)
    if (root / "decoders").is_dir() or (root / "cells.json").is_file():
        if cell is None:
            raise UserError(f"{root} is a sweep folder: name the cell with --cell N (results.csv lists them)")
        return load(root, cell, session)
    if (root / checkpoints.META).is_file():
        if cell is not None:
            raise UserError(f"{root} is a pre-training checkpoint, one decoder: --cell applies to a sweep folder")
        return Decoder.from_pretrained(root)
    raise UserError(f"{root}: neither a sweep folder (decoders/, cells.json) nor a checkpoint (meta.json)")
