"""Running a planned sweep: each program's chunks vmapped and sharded over the devices, resumable.

`run(sweep, out)` claims and locks the output folder (liftjax/sweep/outdir.py), finds the saved
chunks, prepares and compiles every program with chunks left in the background
(liftjax/sweep/compiling.py) while the pre-training (liftjax/sweep/pretrained.py) and the earlier
programs run, then runs each chunk, writing results.csv after each and run.json at the end.
`dry_run(sweep)` is the plan after every check the run makes before its first write.
"""

from __future__ import annotations

import dataclasses
import time
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from pathlib import Path

import jax
import numpy as np
from tqdm import tqdm

from liftjax.errors import UserError
from liftjax.lift.finetune import is_curve
from liftjax.sweep import (
    compiling,
    decoders,
    distributed,
    estimate,
    kinds,
    outdir,
    pretrained,
    programs,
    progress,
    tracking,
)
from liftjax.sweep.columns import column

COMPILE_NOTE_EVERY = 10.0  # seconds between the lines that say a program is still compiling


@dataclasses.dataclass
class _ProgramRun:
    """One program's part of a run: its chunks, what of them was saved, its preparation,
    compile and timings (run.json's `timings.programs` entry)."""

    program: programs.Program
    size: int  # cells per chunk (the compiled batch)
    chunks: list[list[int]] = dataclasses.field(default_factory=list)  # its cell ids, chunk by chunk
    saved: list = dataclasses.field(default_factory=list)  # each chunk's saved metrics, or None: to compute
    prepared: programs.Prepared | None = None
    compiled: Future | None = None  # (compiled function, compile seconds, loaded from the cache)
    compile_t0: float = 0.0  # when its compile began (perf_counter)
    shardings: tuple = ()  # of its arguments (compiling.shardings for its Prepared.axes), once prepared
    timings: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        cells = self.program.cells
        self.chunks = [cells[i : i + self.size] for i in range(0, len(cells), self.size)]
        self.timings = {
            "program": self.program.index,
            "method": self.program.method,
            "cells": len(cells),
            "chunk": self.size,
            "chunks": [],
        }

    def cell_steps(self, ids: list[int]) -> int:
        return len(ids) * sum(self.program.steps)


def dry_run(sweep) -> dict:
    """The plan, after every check the run makes before its first write (config, data, teacher,
    drift ranges: sweepfile.load's; memory: here), so a dry run that passes promises a run that starts."""
    costs = [
        {
            "program": p.index,
            "bytes_per_cell": compiling.cell_bytes(p.static),
            "chunk": compiling.chunk_size(p.static, len(p.cells), jax.device_count(), None),  # refuses a cell too large
        }
        for p in sweep.programs
    ]
    flops = sum(kinds.critic_work(p) for p in sweep.programs)
    return {
        "cells": len(sweep.cells),
        "mode": sweep.mode,
        "axes": dict(sweep.axes),
        "programs": [{**p.description, **c} for p, c in zip(sweep.programs, costs)],
        "cell_steps": sum(len(p.cells) * sum(p.steps) for p in sweep.programs),
        "critic_flops": flops,
        "estimates": estimate.estimates(sweep.programs, estimate.measured()),
        "device_kind": jax.devices()[0].device_kind,
        "notes": sweep.notes,
        "devices": [str(d) for d in jax.devices()],
    }


@dataclasses.dataclass(frozen=True)
class Options:
    """How a run goes (the command line's flags). chunk: cells per chunk (None: as many as fit);
    serial: one cell at a time on one device; reuse_pretrained: another sweep folder whose
    pre-training cache is tried first; track: "wandb" and/or "tensorboard", each cell logged as a
    run (liftjax/sweep/tracking.py; W&B `project`); progress: "chunks" or "steps"
    (liftjax/sweep/progress.py); save: None, "decoders" (every cell's decoder after every session)
    or "last-decoders" (after the last), into out/decoders (liftjax/sweep/decoders.py)."""

    chunk: int | None = None
    serial: bool = False
    reuse_pretrained: Path | None = None
    track: tuple[str, ...] = ()
    project: str = "liftjax"
    progress: str = "chunks"
    save: str | None = None


@dataclasses.dataclass
class _Run:
    """One run's context, made by `run` and passed down: the plan and its cells as they run, the
    output folder, the device layout, what it keeps and tracks, how it speaks, its timings."""

    sweep: object  # the sweepfile.Sweep
    cells: list[dict]  # its cells as they run (a kernel's fallback changes them): run.json's resolved_cells
    out: Path
    serial: bool
    reuse: Path | None
    save: str | None  # the decoders the programs return and it saves (decoders.SAVE_FLAG's value), or None
    echo: callable
    trackers: tracking.Trackers | None
    programs: list[_ProgramRun]
    replicated: object  # the sharding of what every device holds whole (the start)
    timings: dict = dataclasses.field(default_factory=dict)
    # pre-training hash -> (Start on the devices, meta, normaliser)
    pretrained: dict = dataclasses.field(default_factory=dict)


def run(sweep, out: Path, options: Options = Options(), echo=None) -> dict:
    """Runs (or resumes) a sweepfile.Sweep into `out` as `options` say; returns run.json's
    content. echo: prints a line (default: above the progress bar)."""
    out = Path(out).expanduser().resolve()  # once, here: a relative, ~ or symlinked --out resumes as an absolute one
    reuse = options.reuse_pretrained
    if reuse is not None:
        reuse = Path(reuse).expanduser().resolve()
        if not (reuse / "pretrained").is_dir():
            what = "is not a folder" if not reuse.is_dir() else "holds no pretrained/ folder"
            what = "does not exist" if not reuse.exists() else what
            raise UserError(f"--reuse-pretrained {reuse} {what}: name a sweep folder that pre-trained")
    if options.save is not None and options.save not in decoders.SAVE_FLAG:
        raise UserError(f"--save {options.save!r}: expected one of {', '.join(decoders.SAVE_FLAG)}")
    if options.serial and distributed.multi():
        raise UserError("--serial runs the cells one at a time in one process; start one process for it")
    n_dev = jax.device_count()  # every process's devices: one global mesh
    runs = [
        _ProgramRun(p, 1 if options.serial else compiling.chunk_size(p.static, len(p.cells), n_dev, options.chunk))
        for p in sweep.programs
    ]
    primary = distributed.primary()
    trackers = None
    if options.track and primary:
        swept = tracking.swept_keys(sweep.axes, sweep.cells)
        trackers = tracking.Trackers(list(options.track), out, out.name, options.project, swept)
    if primary:
        outdir.claim(out, sweep)
        lock = outdir.lock(out)
    distributed.barrier("liftjax-claimed")
    if not primary:
        outdir.check_claim(out, sweep)
        lock = None
    if not primary:
        echo = lambda msg: None  # noqa: E731  (the primary speaks for all)
    replicated = compiling.shardings(options.serial)[-1]
    ctx = _Run(
        sweep,
        list(sweep.cells),
        out,
        options.serial,
        reuse,
        decoders.SAVE_FLAG.get(options.save),
        echo or (lambda msg: tqdm.write(msg)),
        trackers,
        runs,
        replicated,
    )
    try:
        return _execute(ctx, options.progress)
    finally:
        if lock is not None:
            lock.close()


def _execute(ctx: _Run, progress_mode: str) -> dict:
    """run's work once the folder is claimed and locked: find the saved chunks (with their
    decoders where ctx.save asks for them), prepare and compile in the background, then each chunk
    (pre-training first where its program needs it), results.csv after each, run.json at the end."""
    for r in ctx.programs:
        _find_saved(ctx, r)
    ctx.timings = {"programs": [r.timings for r in ctx.programs], "started": time.time()}
    t_start = time.perf_counter()
    bar = progress.Progress(
        sum(r.cell_steps(r.program.cells) for r in ctx.programs),
        sum(r.cell_steps(ids) for r in ctx.programs for ids, m in zip(r.chunks, r.saved) if m is not None),
        quiet=not distributed.primary(),
    )
    on_steps = bar.steps if progress_mode == "steps" else None
    for r in ctx.programs:
        if any(m is None for m in r.saved):
            _prepare(ctx, r, on_steps)
    # rows by chunk, the saved ones from the start: results.csv never holds fewer cells than before
    rows = {
        (r.program.index, c): outdir.rows(ctx.sweep, r.program, ids, m)
        for r in ctx.programs
        for c, (ids, m) in enumerate(zip(r.chunks, r.saved))
        if m is not None
    }
    for r in ctx.programs:
        for c, ids in enumerate(r.chunks):
            metrics = r.saved[c]
            if metrics is not None:
                r.timings["chunks"].append({"chunk": c, "resumed": True})
            else:
                start, normalizer = _pretrained_start(ctx, r)
                compiled = _compiled(ctx, r)
                if not r.timings["chunks"] or all(ch.get("resumed") for ch in r.timings["chunks"]):
                    distributed.rendezvous(f"liftjax-program-{r.program.index}")  # before its first collective
                bar.chunk_started(len(ids), r.program.steps + [0])
                metrics = _run_chunk(ctx, r, c, compiled, start, normalizer)
                bar.chunk_done(len(ids), r.cell_steps(ids))
            rows[r.program.index, c] = outdir.rows(ctx.sweep, r.program, ids, metrics)
            if distributed.primary():
                outdir.write_results(ctx.out, [row for key in sorted(rows) for row in rows[key]])
            if ctx.trackers is not None:
                _track(ctx, r, ids, rows[r.program.index, c], metrics)
    bar.close()
    ctx.timings["total_s"] = time.perf_counter() - t_start
    # every invocation's wall time, the earlier ones' from the run.json they left (a resume adds to it)
    ctx.timings["all_invocations_s"] = outdir.earlier_seconds(ctx.out) + ctx.timings["total_s"]
    ran = [r.prepared.program if r.prepared is not None else r.program for r in ctx.programs]
    info = outdir.run_info(ctx.sweep, ctx.cells, ran, ctx.serial, ctx.timings)
    if distributed.primary():
        outdir.write_run_info(ctx.out, info)
    distributed.barrier("liftjax-done")
    return info


def _find_saved(ctx: _Run, r: _ProgramRun) -> None:
    """r.saved: each chunk's saved metrics, or None where it must be computed (again: its decoders
    are missing where ctx.save asks for them)."""
    p = r.program.index
    r.saved = [outdir.saved_chunk(outdir.chunk_path(ctx.out, p, c), ids, ctx.echo) for c, ids in enumerate(r.chunks)]
    if ctx.save is None:
        return
    sessions = decoders.sessions_saved(ctx.save, len(r.program.steps))
    for c, ids in enumerate(r.chunks):
        path = decoders.chunk_path(ctx.out, p, c)
        if r.saved[c] is not None and not decoders.has_chunk(path, ids, sessions):
            ctx.echo(f"program {p} chunk {c + 1}: no saved decoders in {path}: computing it again to save them")
            r.saved[c] = None


def _prepare(ctx: _Run, r: _ProgramRun, on_steps) -> None:
    """The program's host-side preparation, then its compile in the background."""
    p = r.program
    ctx.echo(
        f"program {p.index} ({p.method}, {len(p.cells)} cells): critic {p.static['critic_kernel']}, "
        f"{p.static['matmul_dtype']} matmuls"
    )
    t0 = time.perf_counter()
    r.prepared = kinds.prepare(p, ctx.cells, on_steps, ctx.save)
    r.shardings = compiling.shardings(ctx.serial, r.prepared.axes)
    r.compile_t0 = time.perf_counter()
    r.compiled = compiling.background(compiling.compile_program, r.prepared, r.size, r.shardings)
    r.timings["prepare_s"] = time.perf_counter() - t0


def _pretrained_start(ctx: _Run, r: _ProgramRun):
    """(the program's start on the devices, its normaliser): pre-trained (or loaded) once per
    pre-training hash; a program without a shared pre-training (pretrain_hash None) starts from ()."""
    name = r.program.pretrain_hash
    if name is None:
        return (), None
    if name not in ctx.pretrained:
        t0 = time.perf_counter()
        if distributed.primary():  # pre-trains (or loads) and caches; the others then load its cache
            start, pre = pretrained.load_or_train(r.prepared, ctx.out, ctx.echo, ctx.reuse)
        distributed.barrier(f"liftjax-pretrained-{name}")
        if not distributed.primary():
            start, pre = pretrained.load_or_train(r.prepared, ctx.out, ctx.echo, ctx.reuse)
        ctx.pretrained[name] = (distributed.put(start, ctx.replicated), pre.meta, pre.normalizer)
        r.timings["pretrain_s"] = time.perf_counter() - t0
    start, r.timings["pretrained"], normalizer = ctx.pretrained[name]
    return start, normalizer


def _compiled(ctx: _Run, r: _ProgramRun):
    """The program's compiled function, waiting for its background compile the first time; where
    it fails to compile with a kernel that has a fallback, the program as compiling.fall_back
    prepares it again (its cells in ctx.cells changed to match, `critic_fallback` in its timings)."""
    if "compile_s" in r.timings:
        return r.compiled.result()[0]
    r.timings["teacher"] = {k: r.prepared.teacher_meta.get(k) for k in ("robot", "hidden", "training")}
    t0 = time.perf_counter()
    try:
        compiled, r.timings["compile_s"], r.timings["compile_cached"] = _await_compile(r, len(ctx.programs), ctx.echo)
    except Exception as e:  # XLA and Mosaic GPU raise several types
        r.prepared, ctx.cells, r.timings["critic_fallback"] = compiling.fall_back(
            r.prepared, ctx.cells, named_kernels(ctx.sweep), e, ctx.echo
        )
        result = compiling.compile_program(r.prepared, r.size, r.shardings)
        compiled, r.timings["compile_s"], r.timings["compile_cached"] = result
        r.compiled = Future()
        r.compiled.set_result(result)
    r.timings["compile_wait_s"] = time.perf_counter() - t0
    return compiled


def _await_compile(r: _ProgramRun, n_programs: int, echo):
    """The background compile's (compiled, seconds, from the cache), saying while it is awaited
    every COMPILE_NOTE_EVERY s how long it has taken, and once it is done how long and whether the
    persistent compilation cache held it."""
    name = f"program {r.program.index} ({r.program.index + 1} of {n_programs})"
    while True:
        try:
            result = r.compiled.result(timeout=COMPILE_NOTE_EVERY)
            break
        except FutureTimeout:
            echo(f"{name}: compiling, {time.perf_counter() - r.compile_t0:.0f} s so far")
    echo(f"{name}: compiled in {result[1]:.1f} s" + (" (from the compilation cache)" if result[2] else ""))
    return result


def named_kernels(sweep) -> set[str]:
    """The critic kernels the sweep names itself (an axis, a variant's or a draw's value), as
    opposed to what `critic_kernel: auto` picked."""
    return {str(v) for v in sweep.axes.get("critic_kernel", [])}


def _run_chunk(ctx: _Run, r: _ProgramRun, c: int, compiled, start, normalizer) -> dict:
    """Chunk c's cells (padded to the compiled size with its last cell) on the devices; its
    metrics checkpointed before they are returned, after its decoders where the program keeps them."""
    ids = r.chunks[c]
    positions = list(range(c * r.size, c * r.size + len(ids)))
    positions += [positions[-1]] * (r.size - len(ids))
    inputs = distributed.put(compiling.chunk_inputs(r.prepared, positions), r.shardings[:3])
    t0 = time.perf_counter()
    res = jax.block_until_ready(compiled(*inputs, start))
    seconds = time.perf_counter() - t0
    res = jax.tree_util.tree_map(lambda v: np.asarray(v)[: len(ids)], distributed.gather(res))
    params = res.pop("params", None)
    metrics = res
    prepared = r.prepared
    prog = prepared.program
    if distributed.primary():
        if params is not None:
            own = prepared.normalizers or {}
            decoders.save_chunk(
                decoders.chunk_path(ctx.out, prog.index, c),
                ids,
                [ctx.cells[i] for i in ids],
                params,
                [own.get(i, normalizer) for i in ids],
                decoders.sessions_saved(prepared.save, len(prog.steps)),
                prog.finetune.loss,
            )
        outdir.save_chunk(outdir.chunk_path(ctx.out, prog.index, c), ids, metrics)
    r.timings["chunks"].append({"chunk": c, "cells": len(ids), "seconds": seconds})
    ctx.echo(
        f"program {prog.index} ({prog.method}) chunk {c + 1}/{len(r.chunks)}: {len(ids)} cells in {seconds:.1f} s "
        f"({len(ids) / seconds * 3600:,.0f} cells/h); mean validation {prog.headline} "
        f"{metrics[prog.headline][:, -1].mean():.4f}"
    )
    return metrics


def _track(ctx: _Run, r: _ProgramRun, ids: list[int], rows: list[dict], metrics: dict) -> None:
    """Each of the chunk's cells, its rows in session order and its training curves, to the
    trackers, with the EMG data the program's pre-training read (its source, "synthetic ..." for
    the stand-in), or its cells' data where it has no shared pre-training."""
    data = (r.timings.get("pretrained") or {}).get("data")
    names = [column(n) for n in metrics if not is_curve(n)]
    curve_every = ctx.cells[ids[0]]["curve_every"]
    per_cell = len(rows) // len(ids)
    for j, ci in enumerate(ids):
        cell_rows = rows[j * per_cell : (j + 1) * per_cell]
        curves = {n: metrics[n][j] for n in metrics if is_curve(n)}
        ctx.trackers.log(
            ci,
            ctx.cells[ci],
            cell_rows[0]["method"],
            cell_rows,
            names,
            echo=ctx.echo,
            data=data,
            curves=curves,
            curve_every=curve_every,
        )
