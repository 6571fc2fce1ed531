"""The InfoNCE critic's forward+backward per cell-step: XLA (f32, bf16) against the fused
Pallas kernel (liftjax/lift/critic/fused.py), at 1, 64 and 400 cells vmapped, side by side.

    python benchmarks/critic_kernel.py [--cells 1 64 400] [--steps 10] [--variants ...] [--skip-checks] [--tag T]

Results go to benchmarks/results/critic_kernel[_T]-<platform>.json (the tag keeps an earlier run).

One cell-step is what a LIFT gradient step asks of the critic: the InfoNCE loss and its
gradient (critic weights and actions) for the fine-tuning batch and the labelled batch, 256 rows
each, 50 shared negatives, critic 3 x 256 SiLU (~21 GFLOP, liftjax.lift.losses.critic_flops).
`steps` cell-steps run in a scan per call (weights nudged by each gradient so nothing is
hoisted). Before timing, each bf16 or fused variant's loss and gradients are checked on the
device against XLA f32 (and the fused ones against XLA in their own dtype): the max error
relative to each array's largest magnitude, over every gradient but the output bias's (exactly
zero: the softmax cancels it).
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
from benchmarks.lift_throughput import peak_tflops  # noqa: E402
from liftjax.lift import (
    critic,  # noqa: E402
    losses,  # noqa: E402
)
from liftjax.lift.critic import fused  # noqa: E402
from liftjax.lift.losses import LossConfig, critic_flops  # noqa: E402
from liftjax.lift.networks import init_params  # noqa: E402

BATCH, N_NEG = 256, 50
# name: (kernel, matmul dtype, fused tuning)
VARIANTS = {
    "xla-f32": ("xla", "float32", None),
    "xla-bf16": ("xla", "bfloat16", None),
    "fused-f32": ("fused", "float32", fused.Tuning(rows=8, block=64, warps=4)),
    "fused-bf16": ("fused", "bfloat16", fused.Tuning(rows=8, block=64, warps=4)),
    "fused-bf16-w8": ("fused", "bfloat16", fused.Tuning(rows=8, block=64, warps=8)),
    "fused-bf16-b32": ("fused", "bfloat16", fused.Tuning(rows=8, block=32, warps=4)),
    "fused-bf16-b128": ("fused", "bfloat16", fused.Tuning(rows=8, block=128, warps=8)),
    "mgpu-bf16": ("fused", "bfloat16", fused.Tuning(rows=8, backend="mgpu")),  # lift/critic/mgpu.py
    "mgpu-bf16-wg2": ("fused", "bfloat16", critic.MGPU_TUNING),  # critic_kernel: mgpu
    "mgpu-bf16-wg2-h0xla": ("fused", "bfloat16", dataclasses.replace(critic.MGPU_TUNING, store_h0=False)),
}

# the four; the tuning variants are asked for by name (each fused one compiles for ~25 s or more)
DEFAULT_VARIANTS = ["xla-f32", "xla-bf16", "fused-f32", "fused-bf16"]


def loss_fn(kernel: str, dtype: str, tuning):
    cfg = LossConfig(n_negatives=N_NEG, matmul_dtype=dtype)

    def infonce(p, x, a, xn):
        if kernel == "fused":
            return fused.infonce(p, cfg.hidden, x, a, xn, jnp.dtype(dtype), tuning)
        return losses.infonce(p, cfg, x, a, xn)

    def both(p, a_ft, a_pt, data):
        x_ft, x_pt, xn = data
        return infonce(p, x_ft, a_ft, xn) + infonce(p, x_pt, a_pt, xn)

    return jax.value_and_grad(both, argnums=(0, 1, 2))


def cell_data(key):
    ks = jax.random.split(key, 6)
    x = lambda k, n: jax.random.normal(k, (n, 8))  # noqa: E731
    a = lambda k: jax.random.uniform(k, (BATCH, 3), minval=-1, maxval=1)  # noqa: E731
    return (
        init_params(ks[0], LossConfig())["critic"],
        a(ks[1]),
        a(ks[2]),
        (x(ks[3], BATCH), x(ks[4], BATCH), x(ks[5], N_NEG)),
    )


def make_run(grad, steps: int):
    def one_cell(params, a_ft, a_pt, data):
        def step(p, _):
            loss, (g, _, _) = grad(p, a_ft, a_pt, data)
            return jax.tree_util.tree_map(lambda w, d: w - 1e-6 * d, p, g), loss

        return jax.lax.scan(step, params, None, length=steps)[1][-1]

    return jax.jit(jax.vmap(one_cell))


def _error(e: Exception) -> str:
    return f"{type(e).__name__}: {str(e)[:300]}"


def max_rel_error(got, want) -> float:
    errs = [
        float(jnp.max(jnp.abs(g.astype(jnp.float32) - w.astype(jnp.float32))) / max(float(jnp.max(jnp.abs(w))), 1e-6))
        for (path, w), g in zip(jax.tree_util.tree_leaves_with_path(want), jax.tree_util.tree_leaves(got))
        if "out" not in jax.tree_util.keystr(path) or "bias" not in jax.tree_util.keystr(path)
    ]
    return max(errs)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--cells", nargs="+", type=int, default=[1, 64, 400])
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--variants", nargs="+", default=DEFAULT_VARIANTS, choices=list(VARIANTS))
    p.add_argument("--tag", default="", help="suffix of the result file's name (keeps an earlier run's JSON)")
    p.add_argument("--skip-checks", action="store_true", help="time only (each check compiles every variant once more)")
    args = p.parse_args()
    peak = peak_tflops()
    flops = critic_flops(LossConfig(n_negatives=N_NEG), BATCH)
    rows, checks = [], []
    payload = {
        "batch": BATCH,
        "n_negatives": N_NEG,
        "hidden": [256, 256, 256],
        "critic_gflop_per_step": flops / 1e9,
        "peak_tflops_assumed": peak,
        "variants": {
            k: [VARIANTS[k][0], VARIANTS[k][1], dataclasses.asdict(VARIANTS[k][2]) if VARIANTS[k][2] else None]
            for k in args.variants
        },
        "checks": checks,
        "results": rows,
    }
    data = jax.vmap(cell_data)(jax.random.split(jax.random.PRNGKey(0), 4))
    ref = {d: jax.jit(jax.vmap(loss_fn("xla", d, None)))(*data) for d in ("float32", "bfloat16")}
    for name in [] if args.skip_checks else args.variants:  # on the device, 4 cells, vs XLA f32 and same-dtype XLA
        kernel, dtype, tuning = VARIANTS[name]
        if kernel != "fused" and dtype == "float32":
            continue
        try:
            got = jax.jit(jax.vmap(loss_fn(kernel, dtype, tuning)))(*data)
        except Exception as e:  # noqa: BLE001 (a variant that does not build is a result, as in the timings)
            checks.append({"variant": name, "error": _error(e)})
            print(json.dumps(checks[-1]), flush=True)
            continue
        for vs in dict.fromkeys(("float32", dtype) if kernel == "fused" else ("float32",)):
            checks.append(
                {
                    "variant": name,
                    "vs": f"xla-{vs}",
                    "loss_rel_error": max_rel_error(got[0], ref[vs][0]),
                    "grad_rel_error": max_rel_error(got[1], ref[vs][1]),
                }
            )
            print(json.dumps(checks[-1]), flush=True)
            common.write("critic_kernel", payload, args.tag)
    for n in args.cells:
        data = jax.vmap(cell_data)(jax.random.split(jax.random.PRNGKey(1), n))
        for name in args.variants:
            kernel, dtype, tuning = VARIANTS[name]
            row = {"variant": name, "cells": n, "steps": args.steps}
            try:
                first, best = common.timed(make_run(loss_fn(kernel, dtype, tuning), args.steps), *data, repeats=3)
            except Exception as e:  # noqa: BLE001 (an out-of-memory variant is a result, not a crash)
                row["error"] = _error(e)
            else:
                per = best / (n * args.steps)
                row.update(
                    compile_and_first_s=first,
                    seconds=best,
                    ms_per_cell_step=per * 1e3,
                    critic_tflops=flops / per / 1e12,
                )
                if peak:
                    row["fraction_of_dense_peak"] = row["critic_tflops"] / peak[dtype]
            rows.append(row)
            print(json.dumps(row), flush=True)
            common.write("critic_kernel", payload, args.tag)
    base = {(r["cells"]): r["ms_per_cell_step"] for r in rows if r["variant"] == "xla-bf16" and "error" not in r}
    for r in rows:
        if "error" not in r and r["cells"] in base:
            r["speedup_vs_xla_bf16"] = base[r["cells"]] / r["ms_per_cell_step"]
    common.write("critic_kernel", payload, args.tag)


if __name__ == "__main__":
    main()
