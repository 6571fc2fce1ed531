"""Where the Mosaic GPU critic path's time goes, per cell-step, side by side in one run (GPU only).

    python benchmarks/critic_split.py [--cells 64 256] [--repeats 5] [--recompute-h0] [--tag T]

A cell-step is fused.py's: the InfoNCE loss and its gradients for the fine-tuning and the
labelled batch (256 rows each, 50 negatives, the 3 x 256 critic, bf16), with `critic_kernel: mgpu`.
Three jitted programs over the same vmapped cells, each timed alone (best of `repeats` calls):

- whole: the loss and its gradients with respect to the critic, the actions and the data
  (fused.py's mgpu-bf16-wg2, one cell-step per call);
- kernel: mgpu.pair_grads alone (fused.mgpu_pairs), on both batches' prepared inputs;
- reductions: fused.mgpu_reduce alone (XLA's reductions of the kernel's pair tensors),
  on the kernel's outputs (with --recompute-h0, the kernel does not store h0 and the reductions
  recompute it: Tuning.store_h0=False).

whole - kernel - reductions is the rest: the factorised first layer and its backward, the
weights' stacking. The pair tensors' bytes give the bandwidth each part implies.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import common  # noqa: E402
from benchmarks.critic_kernel import BATCH, N_NEG, cell_data, loss_fn  # noqa: E402
from liftjax.lift import critic  # noqa: E402
from liftjax.lift.critic import fused, mgpu  # noqa: E402

TUNING = critic.MGPU_TUNING
HIDDEN = (256, 256, 256)


def prepared(params, a_ft, a_pt, data):
    """One cell's kernel inputs, per batch: (hxp, ha, hxn, w_all, vecs)."""
    x_ft, x_pt, xn = data
    out = []
    for x, a in ((x_ft, a_ft), (x_pt, a_pt)):
        hxp, ha, hxn, ws, bs, wout, _ = fused.prepare(params, HIDDEN, x, a, xn, jnp.bfloat16, "mgpu")
        out.append((hxp, ha, hxn, *fused.mgpu_weights(ws, bs, wout)))
    return out


def kernel(inputs, tuning=TUNING):
    return [fused.mgpu_pairs(N_NEG + 1, tuning, *i) for i in inputs]


def pair_tensor_bytes(tuning) -> int:
    """Both batches' bf16 pair tensors that the kernel writes and XLA reads, per cell-step."""
    return 2 * (6 if tuning.store_h0 else 5) * BATCH * mgpu.JP * mgpu.H * 2


def reductions(pairs, inputs):
    return [fused.mgpu_reduce(N_NEG + 1, p, i[:3]) for p, i in zip(pairs, inputs)]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--cells", nargs="+", type=int, default=[64, 256])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--recompute-h0", action="store_true", help="Tuning.store_h0=False: XLA recomputes h0")
    p.add_argument("--tag", default="")
    args = p.parse_args()
    mgpu.require_gpu()
    tuning = dataclasses.replace(TUNING, store_h0=not args.recompute_h0)
    pair_bytes = pair_tensor_bytes(tuning)
    rows = []
    payload = {
        "batch": BATCH,
        "n_negatives": N_NEG,
        "hidden": list(HIDDEN),
        "tuning": dataclasses.asdict(tuning),
        "pair_tensor_mb_per_cell_step": pair_bytes / 1e6,
        "results": rows,
    }
    whole_fn = jax.jit(jax.vmap(loss_fn("fused", "bfloat16", tuning)))
    prep_fn, reduce_fn = jax.jit(jax.vmap(prepared)), jax.jit(jax.vmap(reductions))
    kernel_fn = jax.jit(jax.vmap(lambda inputs: kernel(inputs, tuning)))
    for n in args.cells:
        data = jax.vmap(cell_data)(jax.random.split(jax.random.PRNGKey(1), n))
        row = {"cells": n}
        inputs = jax.block_until_ready(prep_fn(*data))
        for name, fn, fargs in (("whole", whole_fn, data), ("kernel", kernel_fn, (inputs,))):
            first, best = common.timed(fn, *fargs, repeats=args.repeats)
            row[f"{name}_ms_per_cell_step"] = best / n * 1e3
            row[f"{name}_compile_and_first_s"] = first
        pairs = kernel_fn(inputs)
        first, best = common.timed(reduce_fn, pairs, inputs, repeats=args.repeats)
        row["reductions_ms_per_cell_step"] = best / n * 1e3
        row["reductions_compile_and_first_s"] = first
        del pairs
        w, k, r = (row[f"{x}_ms_per_cell_step"] for x in ("whole", "kernel", "reductions"))
        row.update(
            rest_ms_per_cell_step=w - k - r,
            kernel_fraction=k / w,
            reductions_fraction=r / w,
            kernel_pair_write_gb_s=pair_bytes / (k * 1e-3) / 1e9,
            reductions_pair_read_once_gb_s=pair_bytes / (r * 1e-3) / 1e9,
        )
        rows.append(row)
        print(json.dumps(row), flush=True)
        common.write("critic_split", payload, args.tag)


if __name__ == "__main__":
    main()
