"""The InfoNCE critic's three paths behind one interface: `infonce(params, kernel, ...)`.

- "xla": the pair grid through lift/networks.py's critic_pair_logits (any shapes and devices).
- "fused": a custom VJP around one forward+backward Pallas Triton kernel (critic/fused.py; any
  power-of-two width; interpret mode off the GPU).
- "mgpu": the same custom VJP around the Pallas Mosaic GPU kernel (critic/mgpu.py; bfloat16, the
  3 x 256 critic, at most 63 negatives, an H100-class GPU only), at MGPU_TUNING.

All three compute the same loss and gradients to the matmul dtype's rounding (tests/test_critic_kernel.py).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from liftjax.lift.critic import fused, mgpu
from liftjax.lift.networks import critic_pair_logits

KERNELS = ("xla", "fused", "mgpu")
# a kernel that can fail to compile where check() passes (Mosaic GPU on an untried GPU or driver),
# and the kernel a program that `critic_kernel: auto` gave it runs on instead
FALLBACK = {"mgpu": "xla"}
# the Mosaic GPU kernel's tuning: 8 rows a program on 2 warpgroups (the faster one measured, docs/performance.md)
MGPU_TUNING = fused.Tuning(rows=8, backend="mgpu", warpgroups=2)


def check(kernel: str, hidden, n_negatives: int, matmul_dtype: str) -> None:
    """ValueError naming what `kernel` cannot handle here (shapes, dtype, device)."""
    if kernel not in KERNELS:
        raise ValueError(f"critic_kernel {kernel!r} is not one of {', '.join(KERNELS)}")
    if kernel in ("fused", "mgpu"):
        fused.check_shapes(hidden)
    if kernel == "mgpu":
        mgpu.check(hidden, n_negatives, matmul_dtype)
        mgpu.require_gpu()


def auto(hidden, n_negatives: int, matmul_dtype: str, backend: str) -> str:
    """`critic_kernel: auto` on `backend`: the Mosaic GPU kernel on a GPU where its shapes allow
    (3 x 256, at most 63 negatives, bfloat16), else XLA."""
    fits = tuple(hidden) == (256, 256, 256) and n_negatives <= 63
    return "mgpu" if backend == "gpu" and fits and matmul_dtype == "bfloat16" else "xla"


def infonce(params: dict, kernel: str, hidden, x, z, x_neg, matmul_dtype: str = "float32"):
    """Mean cross-entropy of the positive (column 0) among 1 + N critic logits: x (B, 8) with
    actions z (B, 3), the N shared negatives x_neg (N, 8); params are the critic's."""
    dtype = jnp.dtype(matmul_dtype)
    if kernel in ("fused", "mgpu"):
        return fused.infonce(params, hidden, x, z, x_neg, dtype, MGPU_TUNING if kernel == "mgpu" else fused.Tuning())
    logits = critic_pair_logits(params, hidden, x, z, x_neg, dtype)
    return -jnp.mean(jax.nn.log_softmax(logits, axis=-1)[:, 0])
