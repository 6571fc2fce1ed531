"""Bit-reproducible runs on a GPU: XLA's deterministic mode, on for the command line with
`liftjax --deterministic`.

On a GPU, XLA chooses among kernels by timing them while it compiles (autotuning), and some of
its ops sum with atomics, so two compiles of one program can differ in the last bits, which
closed-loop sessions grow into visible differences in a cell's final MAE (docs/performance.md).
`--xla_gpu_deterministic_ops=true` makes both deterministic. On the CPU runs are deterministic
already and the flag changes nothing. XLA reads its flags when its backend
starts, so `enable` must come before the process's first computation.
"""

from __future__ import annotations

import os

try:  # JAX's own check (internal, long-standing); without it, enable trusts its caller
    from jax._src.xla_bridge import backends_are_initialized as _backend_started
except ImportError:  # pragma: no cover

    def _backend_started() -> bool:
        return False


FLAG = "--xla_gpu_deterministic_ops=true"


def enable() -> None:
    """Adds FLAG to $XLA_FLAGS (keeping what is there) for the backend this process starts."""
    if in_use():
        return
    if _backend_started():
        raise RuntimeError("deterministic mode must be enabled before JAX's first computation in this process")
    os.environ["XLA_FLAGS"] = " ".join(filter(None, (os.environ.get("XLA_FLAGS", ""), FLAG)))


def in_use() -> bool:
    """Whether $XLA_FLAGS asks XLA for deterministic GPU programs (--deterministic or the user's own)."""
    return FLAG in os.environ.get("XLA_FLAGS", "").split()
