"""One sweep over many processes and hosts, through JAX's distributed runtime.

`liftjax sweep FILE --out DIR` started once per process, each with the same FILE and DIR (on a
file system they share) and the coordinator given by flags (`--coordinator HOST:PORT
--num-processes N --process-id I`), by LIFTJAX_COORDINATOR / LIFTJAX_NUM_PROCESSES /
LIFTJAX_PROCESS_ID, or found by JAX in a cluster's environment (`--distributed`: SLURM, Open
MPI, ...). Every process then sees one global mesh over all processes' devices, and every chunk of
cells is sharded over it: each process computes its share. Process 0 (the primary) claims DIR,
pre-trains (the others load its cached pre-training), and writes the checkpoints, results.csv,
run.json and the trackers' runs; every process reads the saved chunks, so a restart of all of
them resumes as a one-process sweep does (docs/scale-out.md). With one process all of this is
the local case: the mesh is the local devices, the helpers below do nothing extra.
"""

from __future__ import annotations

import os

import jax
import numpy as np

ENV = {
    "coordinator": "LIFTJAX_COORDINATOR",
    "num_processes": "LIFTJAX_NUM_PROCESSES",
    "process_id": "LIFTJAX_PROCESS_ID",
}


def initialize(
    coordinator: str | None = None, num_processes: int | None = None, process_id: int | None = None, auto: bool = False
) -> bool:
    """Joins the distributed runtime when asked (arguments, else the LIFTJAX_* variables; `auto`:
    JAX's cluster detection). Must come before the first computation. Returns whether it did."""
    coordinator = coordinator or os.environ.get(ENV["coordinator"])
    if num_processes is None and os.environ.get(ENV["num_processes"]):
        num_processes = int(os.environ[ENV["num_processes"]])
    if process_id is None and os.environ.get(ENV["process_id"]):
        process_id = int(os.environ[ENV["process_id"]])
    if coordinator is None and not auto:
        return False
    # CPU processes reduce over gloo (TCP); GPUs keep NCCL, which this setting does not touch
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes, process_id=process_id)
    return True


def multi() -> bool:
    return jax.process_count() > 1


def primary() -> bool:
    """Whether this process writes (process 0; the only one without the distributed runtime)."""
    return jax.process_index() == 0


def barrier(name: str) -> None:
    """Every process waits here until all have come (nothing to wait for in one process)."""
    if multi():
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


def put(tree, shardings):
    """Host arrays (the same values in every process) as global arrays with `shardings` (a tree
    prefix of `tree`): each process places its devices' shards."""

    def one(sharding, sub):
        return jax.tree_util.tree_map(
            lambda a: jax.make_array_from_callback(np.shape(a), sharding, lambda idx, a=np.asarray(a): a[idx]), sub
        )

    return jax.tree_util.tree_map(one, shardings, tree, is_leaf=lambda x: isinstance(x, jax.sharding.Sharding))


def gather(tree):
    """Global arrays as numpy arrays, whole, in every process."""
    if multi():
        from jax.experimental import multihost_utils

        return multihost_utils.process_allgather(tree, tiled=True)
    return jax.device_get(tree)
