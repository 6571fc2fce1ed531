"""Sizing and compiling a program's batched finetune: bytes per cell, chunk size, shardings.

The cells of a chunk are split over the devices of one mesh axis, "cells" (shard_map: each
device runs its own cells with no communication); the feature bank and the start are replicated.
"""

from __future__ import annotations

import math
import os
import threading
import time
from concurrent.futures import Future

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from liftjax.errors import UserError
from liftjax.lift.finetune import batch_axes, select_cells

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


def shardings(serial: bool) -> tuple:
    """The batched finetune's argument shardings: cells split over the devices (one local device
    when serial), the feature bank and the start replicated."""
    devices = np.array(jax.local_devices()[:1] if serial else jax.devices())
    mesh = Mesh(devices, ("cells",))
    return batch_axes(NamedSharding(mesh, PartitionSpec("cells")), NamedSharding(mesh, PartitionSpec()))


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


def chunk_inputs(inputs: tuple, positions: list[int]) -> tuple:
    """(keys, users, hparams) of the cells at `positions` of a program's inputs."""
    return select_cells(*inputs, np.asarray(positions))


def input_shapes(inputs: tuple, start_shape, size: int) -> tuple:
    """(keys, users, hparams, start) of a chunk of `size` cells, as shapes."""
    chunk = chunk_inputs(inputs, [0] * size)
    return (*jax.tree_util.tree_map(lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype), chunk), start_shape)


_hits: dict[int, int] = {}  # persistent-cache hits by compiling thread (jax.monitoring's event)
_listening = threading.Lock()


def _count_hit(event: str, **_) -> None:
    if event == "/jax/compilation_cache/cache_hits":
        t = threading.get_ident()
        _hits[t] = _hits.get(t, 0) + 1


def _listen() -> None:
    if _listening.acquire(blocking=False):  # once per process, never released
        jax.monitoring.register_event_listener(_count_hit)


def compile_program(prepared, size: int, shardings):
    """(the prepared program's batched finetune compiled for chunks of `size` cells, its compile
    seconds, whether it was loaded from the persistent compilation cache)."""
    _listen()
    me = threading.get_ident()
    before = _hits.get(me, 0)
    t0 = time.perf_counter()
    shapes = input_shapes(prepared.inputs, prepared.start_shape, size)
    compiled = sharded(prepared.batched, shardings).lower(*shapes).compile()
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
