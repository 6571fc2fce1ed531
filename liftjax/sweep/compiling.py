"""Sizing and compiling a program's batched function: bytes per cell, chunk size, shardings, and
the kernel a program falls back to where its own fails to compile.

The cells of a chunk are split over the devices of one mesh axis, "cells" (shard_map: each
device runs its own cells with no communication); the feature bank and the start are replicated.
"""

from __future__ import annotations

import collections
import math
import os
import threading
import time
from concurrent.futures import Future

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from liftjax.errors import UserError, first_line
from liftjax.lift import critic
from liftjax.lift.finetune import batch_axes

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


def chunk_size(static: dict, n_cells: int, n_devices: int, forced: int | None) -> int:
    """Cells per chunk of a program of `n_cells` cells with these static keys: `forced`, or as few
    chunks as fit half a device's memory, of equal size; a multiple of n_devices."""
    per_cell = cell_bytes(static)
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
        size = math.ceil(n_cells / math.ceil(n_cells / fit))
    return max(n_devices, math.ceil(size / n_devices) * n_devices)


def shardings(serial: bool, axes=batch_axes) -> tuple:
    """A program's argument shardings (`axes`: its Prepared.axes, batch_axes's contract): cells
    split over the devices (one local device when serial), the rest (feature bank, start) replicated."""
    devices = np.array(jax.local_devices()[:1] if serial else jax.devices())
    mesh = Mesh(devices, ("cells",))
    return axes(NamedSharding(mesh, PartitionSpec("cells")), NamedSharding(mesh, PartitionSpec()))


def sharded(batched, shardings):
    """`batched` jitted over the mesh of `shardings` with each device running its own cells and no
    communication (shard_map over the cells axis): a loop whose trip count differs between cells
    (MJX's solver, the schedule) never waits on another device's."""
    per_device = jax.shard_map(
        batched,
        mesh=shardings[0].mesh,
        in_specs=jax.tree_util.tree_map(lambda s: s.spec, shardings),
        out_specs=PartitionSpec("cells"),
        check_vma=False,
    )
    return jax.jit(per_device, in_shardings=shardings)


def chunk_inputs(prepared, positions: list[int]) -> tuple:
    """The inputs (all but the start) of the cells at `positions` of a prepared program's: each
    per-cell leaf indexed, the shared ones (the feature bank) kept."""
    idx = np.asarray(positions)
    per_cell = prepared.axes(True, False)[:3]
    take = lambda cell, tree: jax.tree_util.tree_map(lambda a: a[idx], tree) if cell else tree  # noqa: E731
    return jax.tree_util.tree_map(take, per_cell, prepared.inputs)


def input_shapes(prepared, size: int) -> tuple:
    """A prepared program's arguments (inputs, start) for a chunk of `size` cells, as shapes."""
    chunk = chunk_inputs(prepared, [0] * size)
    return (*jax.tree_util.tree_map(lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype), chunk), prepared.start_shape)


_hits: dict[int, int] = {}  # persistent-cache hits by compiling thread (jax.monitoring's event)
_listening = threading.Lock()


def _count_hit(event: str, **_) -> None:
    if event == "/jax/compilation_cache/cache_hits":
        t = threading.get_ident()
        _hits[t] = _hits.get(t, 0) + 1


def _listen() -> None:
    if _listening.acquire(blocking=False):  # once per process, never released
        jax.monitoring.register_event_listener(_count_hit)


MEMO_SIZE = 8  # compiled programs this process keeps for its later runs
_memo: collections.OrderedDict = collections.OrderedDict()
_memo_lock = threading.Lock()


def compile_program(prepared, size: int, shardings):
    """(the prepared program's batched function compiled for chunks of `size` cells, its compile
    seconds, whether it came from a cache: compiled earlier in this process (the last MEMO_SIZE
    programs, by Prepared.identity, shapes and shardings: a second run in one Python session
    neither traces nor compiles), or loaded from the persistent compilation cache)."""
    _listen()
    me = threading.get_ident()
    before = _hits.get(me, 0)
    t0 = time.perf_counter()
    shapes = input_shapes(prepared, size)
    key = None
    if prepared.identity is not None:
        key = (prepared.identity, size, repr(shapes), repr(shardings))
        with _memo_lock:
            if key in _memo:
                _memo.move_to_end(key)
                return _memo[key], time.perf_counter() - t0, True
    compiled = sharded(prepared.batched, shardings).lower(*shapes).compile()
    if key is not None:
        with _memo_lock:
            _memo[key] = compiled
            while len(_memo) > MEMO_SIZE:
                _memo.popitem(last=False)
    return compiled, time.perf_counter() - t0, _hits.get(me, 0) > before


def background(fn, *args) -> Future:
    """fn(*args) in a daemon thread (XLA compiles without holding the GIL)."""
    fut: Future = Future()

    def work():
        try:
            fut.set_result(fn(*args))
        except BaseException as e:  # re-raised by fut.result() in the caller
            fut.set_exception(e)

    threading.Thread(target=work, daemon=True).start()
    return fut


def fall_back(prepared, cells: list[dict], named: set[str], error: Exception, echo):
    """(the program prepared again on its kernel's fallback (liftjax.lift.critic.FALLBACK), the
    sweep's cells with its cells' kernel changed, run.json's `critic_fallback`) for a program that
    failed to compile with `error`; `error` again for a kernel without a fallback, a UserError for
    one the sweep names itself (`named`) rather than `critic_kernel: auto` picked."""
    from liftjax.sweep import kinds

    prog = prepared.program
    kernel = prog.static["critic_kernel"]
    to = critic.FALLBACK.get(kernel)
    if to is None:
        raise error
    reason = first_line(error)[:300]
    if kernel in named:
        raise UserError(
            f"program {prog.index}: the critic kernel {kernel} (critic_kernel: {kernel}) failed to compile on "
            f"{jax.devices()[0].device_kind}: {reason}; run with critic_kernel={to} (or auto, which falls back)"
        ) from error
    echo(f"program {prog.index}: the critic kernel {kernel} failed to compile ({reason}); running it on {to}")
    cells = [{**c, "critic_kernel": to} if i in prog.cells else c for i, c in enumerate(cells)]
    again = kinds.prepare(kinds.replanned(prog, cells), cells, prepared.progress, prepared.save)
    echo(f"program {prog.index}: compiling on {to}")
    return again, cells, {"from": kernel, "to": to, "reason": reason}
