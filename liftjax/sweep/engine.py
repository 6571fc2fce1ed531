"""Running a sweep: chunks of cells vmapped and sharded over the local devices, with resume.

Output directory layout:
  sweep.yaml          the sweep file as given          run.json     config, versions, timings
  cells.json          every resolved cell (the sweep's identity; another sweep is refused)
  chunks/pP_cC/       orbax checkpoint of one completed chunk's metrics
  decoders/pP_cC/     its cells' fine-tuned decoders, with --save (liftjax/sweep/decoders.py)
  pretrained/HASH/    cached pre-training          results.csv (+ .parquet)  one row per cell x session
"""

from __future__ import annotations

import dataclasses
import fcntl
import json
import math
import os
import platform
import threading
import time
from concurrent.futures import Future
from pathlib import Path

import jax
import numpy as np
import pandas as pd
from jax.sharding import Mesh, NamedSharding, PartitionSpec
from tqdm import tqdm

from liftjax import checkpoints, compile_cache, determinism
from liftjax.errors import UserError, first_line
from liftjax.lift.finetune import LOSS_KEYS, batch_axes
from liftjax.lift.losses import critic_flops
from liftjax.sweep import decoders, distributed, estimate, programs, progress, schema, sweepfile, tracking

BYTES_PER_FLOAT = 4


def cell_bytes(cell: dict) -> int:
    """Rough peak device memory of one cell: the critic's pair grid activations (kept for
    the backward pass) for the fine-tuning and the labelled batch, plus the sample buffer."""
    h = max(cell["hidden"])
    pairs = 2 * cell["batch_size"] * (cell["n_negatives"] + 1)
    activations = pairs * h * (2 * len(cell["hidden"]) + 2) * BYTES_PER_FLOAT
    buffer = cell["samples_per_session"] * cell["n_sessions"] * 24 * BYTES_PER_FLOAT
    return activations + buffer


def device_bytes() -> int:
    d = jax.local_devices()[0]
    stats = d.memory_stats() if hasattr(d, "memory_stats") else None
    if stats and "bytes_limit" in stats:
        return int(stats["bytes_limit"])
    return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / max(1, jax.local_device_count()))


def chunk_size(cells: list[dict], n_devices: int, forced: int | None) -> int:
    per_cell = max(cell_bytes(c) for c in cells)
    budget = device_bytes() // 2
    if per_cell > budget:
        raise UserError(
            f"one cell needs about {per_cell / 2**30:.1f} GiB, more than half of a device's "
            f"{budget * 2 / 2**30:.1f} GiB even at chunk 1: lower batch_size, n_negatives or hidden"
        )
    if forced:
        size = forced
    else:  # as few chunks as fit, of equal size, so the last one is not mostly padding
        fit = max(1, budget // per_cell) * n_devices
        size = math.ceil(len(cells) / math.ceil(len(cells) / fit))
    return max(n_devices, math.ceil(size / n_devices) * n_devices)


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


@dataclasses.dataclass
class Sweep:
    cells: list[dict]
    axes: dict
    notes: list[str]
    text: str
    source: str

    def programs(self):
        return programs.plan(self.cells)

    def dry_run(self) -> dict:
        """The plan, after every check the run makes before its first write (config, data, teacher,
        drift ranges, memory), so a dry run that passes promises a run that starts."""
        progs = self.programs()
        costs = []
        for p in progs:
            programs.validate(p.static)
            cells = [self.cells[i] for i in p.cells]
            costs.append(
                {
                    "program": p.index,
                    "bytes_per_cell": max(cell_bytes(c) for c in cells),
                    "chunk": chunk_size(cells, jax.device_count(), None),  # refuses a cell too large
                }
            )
        programs.validate_cells(self.cells)
        flops = sum(
            critic_flops(
                schema.loss_config(self.cells[p.cells[0]]),
                self.cells[p.cells[0]]["batch_size"],
                1 if p.method == "copy_teacher" else 2,
            )
            * sum(p.round_steps())
            * len(p.cells)
            for p in progs
        )
        return {
            "cells": len(self.cells),
            "axes": {k: v for k, v in self.axes.items()},
            "programs": [{**p.describe(self.cells), **c} for p, c in zip(progs, costs)],
            "cell_steps": sum(len(p.cells) * sum(p.round_steps()) for p in progs),
            "critic_flops": flops,
            "estimates": estimate.estimates(flops, estimate.measured_rates()),
            "notes": self.notes,
            "devices": [str(d) for d in jax.devices()],
        }


def _identity(sweep: Sweep) -> str:
    return json.dumps(sweep.cells, sort_keys=True)


def _lock(out: Path):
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


def _claim(out: Path, sweep: Sweep) -> None:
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


def _same_cells(ident: Path, sweep: Sweep) -> bool:
    """Whether cells.json lists this sweep's cells: its content, however it is formatted."""
    try:
        return json.loads(ident.read_text()) == json.loads(_identity(sweep))
    except (ValueError, UnicodeDecodeError):
        return False


def _check_claim(out: Path, sweep: Sweep) -> None:
    """A process other than the primary: the folder the primary claimed holds this sweep."""
    ident = out / "cells.json"
    if not ident.is_file() or not _same_cells(ident, sweep):
        raise UserError(
            f"{out}: the primary process (0) did not claim it for this sweep: is --out on a file "
            "system every process shares, and the same sweep file and overrides given to each?"
        )


def _rows(sweep: Sweep, cell_ids: list[int], metrics: dict) -> list[dict]:
    swept = [k for k in sweep.axes]
    rows = []
    n_sess = next(iter(metrics.values())).shape[1]
    for j, ci in enumerate(cell_ids):
        cell = sweep.cells[ci]
        base = {
            "cell": ci,
            "method": "copy_teacher" if cell["copy_teacher"] else "lift",
            **{k: cell[k] for k in schema.TRACED},
            **{
                k: json.dumps(cell[k]) if isinstance(cell[k], list) else cell[k]
                for k in swept
                if k not in schema.TRACED
            },
            "data": cell["data"] or "synthetic",  # every row says whether the EMG was the stand-in
        }
        for s in range(n_sess):
            val = s == n_sess - 1
            row = dict(base, session="val" if val else s)
            for name, v in metrics.items():
                row[name if name not in ("b", "alpha") else f"{name}_actual"] = _value(name, v[j, s], val)
            rows.append(row)
    return rows


def _value(name: str, v, validation: bool):
    """A metric as results.csv holds it: diverged a bool, steps an int, the losses empty in the
    validation row (nothing trains after that rollout), the rest floats."""
    if name == "diverged":
        return bool(v)
    if name == "steps":
        return int(v)
    return None if validation and name in LOSS_KEYS else float(v)


def _track(trackers, sweep: Sweep, ids: list[int], rows: list[dict], metric_names: list[str], log) -> None:
    """Each of the chunk's cells, its rows in session order, to the trackers."""
    names = [f"{n}_actual" if n in ("b", "alpha") else n for n in metric_names]
    per_cell = len(rows) // len(ids)
    for j, ci in enumerate(ids):
        cell_rows = rows[j * per_cell : (j + 1) * per_cell]
        trackers.log(ci, sweep.cells[ci], cell_rows[0]["method"], cell_rows, names, warn=log)


def _write_results(out: Path, rows: list[dict]) -> None:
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


def _background(fn, *args) -> Future:
    """fn(*args) in a daemon thread (XLA compiles without holding the GIL)."""
    fut: Future = Future()

    def work():
        try:
            fut.set_result(fn(*args))
        except BaseException as e:  # re-raised by fut.result() in the caller
            fut.set_exception(e)

    threading.Thread(target=work, daemon=True).start()
    return fut


def sharded(prepared: programs.Prepared, shardings):
    """The batched finetune, jitted over the mesh of `shardings` with each device running its own
    cells and no communication (shard_map over the cells axis): a loop whose trip count differs
    between cells (MJX's solver, the schedule) never waits on another device's."""
    per_device = jax.shard_map(
        prepared.batched,
        mesh=shardings[0].mesh,
        in_specs=jax.tree_util.tree_map(lambda s: s.spec, shardings),
        out_specs=PartitionSpec("cells"),
        check_vma=False,
    )
    return jax.jit(per_device, in_shardings=shardings)


def input_shapes(prepared: programs.Prepared, static: dict, size: int):
    """(keys, users, hparams, start) of a chunk of `size` cells, as shapes."""
    inputs = programs.cell_inputs([static] * size, prepared)
    return (*jax.tree_util.tree_map(lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype), inputs), prepared.start_shape)


def _compile(prepared: programs.Prepared, static: dict, size: int, shardings):
    """(compiled batched finetune for chunks of `size` cells, its compile seconds)."""
    t0 = time.perf_counter()
    compiled = sharded(prepared, shardings).lower(*input_shapes(prepared, static, size)).compile()
    return compiled, time.perf_counter() - t0


def run(
    sweep: Sweep,
    out: Path,
    chunk: int | None = None,
    serial: bool = False,
    log=None,
    reuse_pretrained: Path | None = None,
    track: tuple[str, ...] = (),
    project: str = "liftjax",
    progress_mode: str = "chunks",
    save: str | None = None,
) -> dict:
    """Runs (or resumes) a sweep into `out`. Every program with chunks left is compiled in the
    background from the start, while the pre-training and the earlier programs run. `track`:
    "wandb" and/or "tensorboard", each cell logged as a run (liftjax/sweep/tracking.py; W&B
    `project`). progress_mode: "chunks" or "steps" (liftjax/sweep/progress.py). save: None,
    "decoders" (every cell's decoder after every session) or "last-decoders" (after the last),
    into out/decoders (liftjax/sweep/decoders.py)."""
    out = Path(out)
    if save is not None and save not in decoders.SAVE:
        raise UserError(f"--save {save!r}: expected one of {', '.join(decoders.SAVE)}")
    progs = sweep.programs()
    if serial and distributed.multi():
        raise UserError("--serial runs the cells one at a time in one process; start one process for it")
    n_dev = jax.device_count()  # every process's devices: one global mesh
    sizes = {p.index: 1 if serial else chunk_size([sweep.cells[i] for i in p.cells], n_dev, chunk) for p in progs}
    for p in progs:
        programs.validate(p.static)
    programs.validate_cells(sweep.cells)
    primary = distributed.primary()
    trackers = (
        tracking.Trackers(list(track), out, out.resolve().name, project, _varying(sweep)) if track and primary else None
    )
    if primary:
        _claim(out, sweep)
        lock = _lock(out)
    distributed.barrier("liftjax-claimed")
    if not primary:
        _check_claim(out, sweep)
        lock = None
    try:
        keep = decoders.SAVE.get(save)
        return _execute(sweep, out, progs, sizes, serial, log, reuse_pretrained, trackers, progress_mode, keep)
    finally:
        if lock is not None:
            lock.close()


def _execute(
    sweep: Sweep,
    out: Path,
    progs: list,
    sizes: dict,
    serial: bool,
    log,
    reuse_pretrained,
    trackers,
    progress_mode,
    keep,
) -> dict:
    """run's work once the folder is claimed and locked, in named steps: place the cells on the
    devices, find the saved chunks (with their decoders where `keep` asks for them), compile in
    the background, then each chunk (pre-training first where its program needs it),
    results.csv after each, run.json at the end."""
    shardings = _shardings(serial)
    chunks = {p.index: [p.cells[i : i + sizes[p.index]] for i in range(0, len(p.cells), sizes[p.index])] for p in progs}
    log = log or (lambda msg: tqdm.write(msg))
    if not distributed.primary():
        log = lambda msg: None  # noqa: E731  (the primary speaks for all)
    saved = {
        (p.index, c): _saved_chunk(_chunk_path(out, p.index, c), ids, log)
        for p in progs
        for c, ids in enumerate(chunks[p.index])
    }
    if keep is not None:
        for (p, c), m in saved.items():
            path = decoders.chunk_path(out, p, c)
            n_sessions = sweep.cells[chunks[p][c][0]]["n_sessions"]
            if m is not None and not decoders.has_chunk(path, chunks[p][c], decoders.sessions_kept(keep, n_sessions)):
                log(f"program {p} chunk {c + 1}: no saved decoders in {path}: computing it again to save them")
                saved[p, c] = None
    prog_ts = {
        p.index: {"program": p.index, "method": p.method, "cells": len(p.cells), "chunk": sizes[p.index], "chunks": []}
        for p in progs
    }
    timings = {"programs": list(prog_ts.values()), "started": time.time()}
    t_start = time.perf_counter()
    todo = [p for p in progs if any(saved[p.index, c] is None for c in range(len(chunks[p.index])))]
    round_steps = {p.index: p.round_steps() for p in progs}
    per_cell = {p.index: sum(round_steps[p.index]) for p in progs}
    bar = progress.Progress(
        sum(len(p.cells) * per_cell[p.index] for p in progs),
        sum(len(ids) * per_cell[p] for (p, c), m in saved.items() if m is not None for ids in [chunks[p][c]]),
        quiet=not distributed.primary(),
    )
    on_steps = bar.steps if progress_mode == "steps" else None
    for p in todo:
        log(
            f"program {p.index} ({p.method}, {len(p.cells)} cells): critic {p.static['critic_kernel']}, "
            f"{p.static['matmul_dtype']} matmuls"
        )
    prepared, compiles = _start_compiles(todo, sizes, shardings, prog_ts, on_steps, keep)
    starts: dict[str, tuple] = {}  # pre-training hash -> (Start on the devices, meta)
    # rows by chunk, the saved ones from the start: results.csv never holds fewer cells than before
    rows = {key: _rows(sweep, chunks[key[0]][key[1]], m) for key, m in saved.items() if m is not None}
    for prog in progs:
        prog_t = prog_ts[prog.index]
        for c, ids in enumerate(chunks[prog.index]):
            if saved[prog.index, c] is not None:
                metrics = saved[prog.index, c]
                prog_t["chunks"].append({"chunk": c, "resumed": True})
            else:
                start, normalizer = _pretrained(prog, out, log, reuse_pretrained, starts, shardings[-1], prog_t)
                compiled = _compiled(sweep, prog, prepared, compiles, sizes[prog.index], shardings, prog_t, log)
                bar.chunk_started(len(ids), round_steps[prog.index])
                metrics = _run_chunk(
                    sweep,
                    prog,
                    c,
                    ids,
                    sizes[prog.index],
                    compiled,
                    prepared[prog.index],
                    start,
                    shardings,
                    out,
                    log,
                    len(chunks[prog.index]),
                    prog_t,
                    normalizer,
                )
                bar.chunk_done(len(ids), len(ids) * per_cell[prog.index])
            rows[prog.index, c] = _rows(sweep, ids, metrics)
            if distributed.primary():
                _write_results(out, [r for key in sorted(rows) for r in rows[key]])
            if trackers is not None:
                _track(trackers, sweep, ids, rows[prog.index, c], list(metrics), log)
    bar.close()
    timings["total_s"] = time.perf_counter() - t_start
    # every invocation's wall time, the earlier ones' from the run.json they left (a resume adds to it)
    timings["all_invocations_s"] = _earlier_seconds(out) + timings["total_s"]
    info = _run_info(sweep, serial, timings)
    if distributed.primary():
        atomic_write(out / "run.json", lambda p: p.write_text(json.dumps(info, indent=2, default=str) + "\n"))
    distributed.barrier("liftjax-done")
    return info


def _shardings(serial: bool) -> tuple:
    """The batched finetune's argument shardings: cells split over the local devices (one device
    when serial), the feature bank and the start replicated."""
    devices = np.array(jax.local_devices()[:1] if serial else jax.devices())
    mesh = Mesh(devices, ("cells",))
    return batch_axes(NamedSharding(mesh, PartitionSpec("cells")), NamedSharding(mesh, PartitionSpec()))


def _chunk_path(out: Path, prog: int, chunk: int) -> Path:
    return out / "chunks" / f"p{prog}_c{chunk}"


def _start_compiles(todo: list, sizes: dict, shardings, prog_ts: dict, on_steps, keep) -> tuple[dict, dict]:
    """Each program's host-side preparation, then its compile in the background."""
    prepared, compiles = {}, {}
    for p in todo:
        t0 = time.perf_counter()
        prepared[p.index] = programs.prepare(p, on_steps, keep)
        compiles[p.index] = _background(_compile, prepared[p.index], p.static, sizes[p.index], shardings)
        prog_ts[p.index]["prepare_s"] = time.perf_counter() - t0
    return prepared, compiles


def _pretrained(prog, out: Path, log, reuse, starts: dict, replicated, prog_t: dict):
    """(the program's Start on the devices, its normaliser): pre-trained (or loaded) once per
    pre-training hash."""
    name = programs.pretrain_hash(prog.static)
    if name not in starts:
        t0 = time.perf_counter()
        if distributed.primary():  # pre-trains (or loads) and caches; the others then load its cache
            start, pre = programs.pretrained_start(prog.static, out, log, reuse)
        distributed.barrier(f"liftjax-pretrained-{name}")
        if not distributed.primary():
            start, pre = programs.pretrained_start(prog.static, out, log, reuse)
        starts[name] = (distributed.put(start, replicated), pre.meta, pre.normalizer)
        prog_t["pretrain_s"] = time.perf_counter() - t0
    start, prog_t["pretrained"], normalizer = starts[name]
    return start, normalizer


def _compiled(sweep: Sweep, prog, prepared: dict, compiles: dict, size: int, shardings, prog_t: dict, log):
    """The program's compiled function, waiting for its background compile the first time. A
    Mosaic GPU program that fails to compile runs on XLA where `critic_kernel: auto` picked the
    kernel (one line to the log, `critic_fallback` in run.json's timings), and is a UserError where
    the sweep names the kernel itself."""
    i = prog.index
    if "compile_s" in prog_t:
        return compiles[i].result()[0]
    prog_t["teacher"] = {k: prepared[i].teacher_meta.get(k) for k in ("robot", "hidden", "training")}
    t0 = time.perf_counter()
    try:
        compiled, prog_t["compile_s"] = compiles[i].result()
    except Exception as e:  # XLA and Mosaic GPU raise several types
        if prog.static["critic_kernel"] != "mgpu":
            raise
        reason = first_line(e)[:300]
        if "mgpu" in named_kernels(sweep):
            raise UserError(
                f"program {i}: the Mosaic GPU critic kernel (critic_kernel: mgpu) failed to compile on "
                f"{jax.devices()[0].device_kind}: {reason}; run with critic_kernel=xla (or auto, which falls back)"
            ) from e
        log(f"program {i}: the Mosaic GPU critic kernel failed to compile ({reason}); running it on XLA")
        prog = _on_xla(sweep, prog)
        prepared[i] = programs.prepare(prog, prepared[i].progress, prepared[i].keep)
        compiles[i] = Future()
        compiles[i].set_result(_compile(prepared[i], prog.static, size, shardings))
        compiled, prog_t["compile_s"] = compiles[i].result()
        prog_t["critic_fallback"] = {"from": "mgpu", "to": "xla", "reason": reason}
    prog_t["compile_wait_s"] = time.perf_counter() - t0
    return compiled


def named_kernels(sweep: Sweep) -> set[str]:
    """The critic kernels the sweep names itself (an axis, a variant's or a draw's value), as
    opposed to what `critic_kernel: auto` picked."""
    return {str(v) for v in sweepfile.labels(sweep.axes).get("critic_kernel", [])}


def _on_xla(sweep: Sweep, prog):
    """The program, and its cells in the sweep, with the XLA critic (what it then runs)."""
    for c in prog.cells:
        sweep.cells[c] = {**sweep.cells[c], "critic_kernel": "xla"}
    return dataclasses.replace(prog, static=sweep.cells[prog.cells[0]])


def _run_chunk(
    sweep: Sweep,
    prog,
    c: int,
    ids: list[int],
    size: int,
    compiled,
    prepared: programs.Prepared,
    start,
    shardings,
    out: Path,
    log,
    n_chunks: int,
    prog_t: dict,
    normalizer,
) -> dict:
    """One chunk's cells (padded to the compiled size with its last cell) on the devices; its
    metrics checkpointed before they are returned, after its decoders where the program keeps them."""
    padded = ids + [ids[-1]] * (size - len(ids))
    inputs = distributed.put(programs.cell_inputs([sweep.cells[i] for i in padded], prepared), shardings[:3])
    t0 = time.perf_counter()
    res = jax.block_until_ready(compiled(*inputs, start))
    seconds = time.perf_counter() - t0
    res = jax.tree_util.tree_map(lambda v: np.asarray(v)[: len(ids)], distributed.gather(res))
    params = res.pop("params", None)
    metrics = res
    if distributed.primary():
        if params is not None:
            decoders.save_chunk(
                decoders.chunk_path(out, prog.index, c),
                ids,
                [sweep.cells[i] for i in ids],
                params,
                normalizer,
                decoders.sessions_kept(prepared.keep, prog.static["n_sessions"]),
                schema.loss_config(prog.static),
            )
        _save_chunk(_chunk_path(out, prog.index, c), ids, metrics)
    prog_t["chunks"].append({"chunk": c, "cells": len(ids), "seconds": seconds})
    log(
        f"program {prog.index} ({prog.method}) chunk {c + 1}/{n_chunks}: {len(ids)} cells in {seconds:.1f} s "
        f"({len(ids) / seconds * 3600:,.0f} cells/h); mean val MAE {metrics['mae'][:, -1].mean():.4f}"
    )
    return metrics


def _run_info(sweep: Sweep, serial: bool, timings: dict) -> dict:
    """run.json: the sweep, the machine and versions, and the timings."""
    return {
        "source": sweep.source,
        "cells": len(sweep.cells),
        "axes": sweep.axes,
        "notes": sweep.notes,
        "resolved_cells": sweep.cells,
        "programs": [p.describe(sweep.cells) for p in sweep.programs()],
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


def _varying(sweep: Sweep) -> tuple[str, ...]:
    """The keys whose value differs between the sweep's cells, in the axes' order."""
    return tuple(k for k in sweep.axes if len({json.dumps(c.get(k), default=str) for c in sweep.cells}) > 1)


def _earlier_seconds(out: Path) -> float:
    """The wall time of the runs into `out` before this one (0 for a new folder or an unreadable run.json)."""
    try:
        t = json.loads((out / "run.json").read_text())["timings"]
        return float(t.get("all_invocations_s", t["total_s"]))
    except (OSError, ValueError, KeyError, TypeError):
        return 0.0


def _commit() -> str | None:
    """The liftjax checkout's git commit (with "+changes" if its tree differs), or None outside one."""
    import subprocess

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


CELL_IDS = "cell_ids"  # the chunk's cell indices, stored beside its metrics: the arrays name their own cells


def _save_chunk(path: Path, ids: list[int], metrics: dict) -> None:
    arrays = {k: v.astype(np.float32) for k, v in metrics.items()}
    checkpoints.write(path, {**arrays, CELL_IDS: np.asarray(ids, np.int64)}, {"cells": ids})


def _saved_chunk(path: Path, ids: list[int], log) -> dict | None:
    """A completed chunk's metrics, or None where there is none to resume: never written, or
    written only in part or damaged (it is then computed again, and says so). A chunk of other
    cells (another --chunk) is the user's to resolve."""
    if not (path / checkpoints.META).is_file():
        return None
    try:
        meta = checkpoints.read_meta(path, "sweep chunk", ("cells",))
    except UserError as e:
        log(f"{e}: computing it again")
        return None
    if meta["cells"] != ids:
        raise UserError(
            f"{path}: chunk holds cells {meta['cells'][:3]}..., expected {ids[:3]}...; "
            "rerun with the same --chunk as before, or another --out"
        )
    try:
        with checkpoints.checkpointer() as ckpt:
            tree = ckpt.restore(path / checkpoints.PARAMS)
        tree = {k: np.asarray(v) for k, v in tree.items()}
        if any(v.shape[0] != len(ids) for v in tree.values()):
            raise ValueError(f"arrays of {len(ids)} cells expected")
    except Exception as e:  # orbax raises many types for a damaged directory
        log(f"sweep chunk {path} is damaged ({type(e).__name__}): computing it again")
        return None
    held = tree.pop(CELL_IDS, None)  # chunks written before the arrays named their cells have none
    if held is not None and held.tolist() != ids:
        log(f"sweep chunk {path} holds the arrays of cells {held.tolist()[:3]}..., not its own: computing it again")
        return None
    return {k: v if k != "diverged" else v > 0.5 for k, v in tree.items()}
