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
import sys
import threading

import jax
import numpy as np

from liftjax.errors import UserError, first_line
from liftjax.sweep.limits import INIT_TIMEOUT_S

ENV = {
    "coordinator": "LIFTJAX_COORDINATOR",
    "num_processes": "LIFTJAX_NUM_PROCESSES",
    "process_id": "LIFTJAX_PROCESS_ID",
}


def _env_int(name: str) -> int | None:
    raw = os.environ.get(ENV[name])
    if not raw:
        return None
    try:
        return int(raw)
    except ValueError:
        raise UserError(f"{ENV[name]}={raw!r}: expected an integer") from None


def check(coordinator: str | None, num_processes: int | None, process_id: int | None, auto: bool) -> None:
    """UserError for flags that cannot make a run: a process count or id without a coordinator
    (it would run alone as the primary), a count below 1, an id outside [0, count), a coordinator
    without a port."""
    if coordinator is None and not auto:
        if (num_processes or 1) > 1 or process_id not in (None, 0):
            raise UserError(
                "--num-processes / --process-id need the coordinator: --coordinator HOST:PORT (or "
                f"{ENV['coordinator']}), or --distributed for a cluster's own detection"
            )
        return
    if num_processes is not None and num_processes < 1:
        raise UserError(f"--num-processes {num_processes}: expected at least 1")
    if process_id is not None and (process_id < 0 or (num_processes is not None and process_id >= num_processes)):
        raise UserError(f"--process-id {process_id}: expected 0 ... {(num_processes or 1) - 1} (--num-processes - 1)")
    if coordinator is not None:
        host, sep, port = coordinator.rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise UserError(f"--coordinator {coordinator!r}: expected HOST:PORT, e.g. node0:12355")
        if process_id in (None, 0) and not _port_free(int(port)):  # process 0 serves the coordinator there
            raise UserError(
                f"--coordinator {coordinator}: port {port} is in use on this machine, where process 0 serves the "
                "coordinator: choose a free port"
            )


def _port_free(port: int) -> bool:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("", port))
        except OSError:
            return False
    return True


def initialize(
    coordinator: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
    auto: bool = False,
    timeout_s: int = INIT_TIMEOUT_S,
) -> bool:
    """Joins the distributed runtime when asked (arguments, else the LIFTJAX_* variables; `auto`:
    JAX's cluster detection), waiting at most `timeout_s` for the coordinator and the other
    processes (then a UserError naming what it waited for). Must come before the first
    computation. Returns whether it did."""
    coordinator = coordinator or os.environ.get(ENV["coordinator"])
    num_processes = _env_int("num_processes") if num_processes is None else num_processes
    process_id = _env_int("process_id") if process_id is None else process_id
    check(coordinator, num_processes, process_id, auto)
    if coordinator is None and not auto:
        return False
    # CPU processes reduce over gloo (TCP); GPUs keep NCCL, which this setting does not touch
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    what = f"{num_processes or 'all'} processes at {coordinator or 'the cluster coordinator'}"
    advice = (
        "start every process with the same --coordinator and --num-processes, and check the host resolves "
        "and the port is free"
    )
    print(f"waiting for {what} (at most {timeout_s} s: --init-timeout)", file=sys.stderr, flush=True)
    # JAX aborts the process (a C++ fatal error, no exception) when its own deadline passes: the
    # watchdog says what was awaited and exits 2 first, JAX's deadline set past it
    watchdog = threading.Timer(timeout_s, _gave_up, (f"could not join {what} within {timeout_s} s: {advice}",))
    watchdog.daemon = True
    watchdog.start()
    global _wait_s
    _wait_s = timeout_s
    try:
        jax.distributed.initialize(
            coordinator_address=coordinator,
            num_processes=num_processes,
            process_id=process_id,
            initialization_timeout=timeout_s + 60,
        )
    except (RuntimeError, ValueError, jax.errors.JaxRuntimeError) as e:
        raise UserError(f"could not join {what} ({first_line(e)[:200]}): {advice}") from e
    finally:
        watchdog.cancel()
    return True


def _gave_up(message: str) -> None:
    print(f"liftjax sweep: error: {message}", file=sys.stderr, flush=True)
    os._exit(2)


def multi() -> bool:
    return jax.process_count() > 1


def primary() -> bool:
    """Whether this process writes (process 0; the only one without the distributed runtime)."""
    return jax.process_index() == 0


_wait_s = INIT_TIMEOUT_S  # --init-timeout, as initialize was given it


def rendezvous(name: str) -> None:
    """Every process waits here for the others through the coordinator (no collective), at most
    --init-timeout seconds, then a UserError naming what it waited for. Called before a program's
    first chunk: a collective's first use sets up gloo's context, which waits only 30 s for the
    other processes, less than a busy machine's compile can differ between them."""
    if not multi():
        return
    from jax._src import distributed as jax_distributed

    try:
        jax_distributed.global_state.client.wait_at_barrier(name, timeout_in_ms=_wait_s * 1000)
    except jax.errors.JaxRuntimeError as e:
        raise UserError(
            f"process {jax.process_index()} waited {_wait_s} s at {name!r} for the other processes "
            f"({first_line(e)[:160]}): raise --init-timeout on a busy machine, or check the others still run"
        ) from e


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
