"""LIFT fine-tuning gradient steps/s, per cell and for 1 ... 512 cells vmapped, f32 and bf16.

    python benchmarks/lift_throughput.py [--cells 1 8 64 256 512] [--steps 20] [--kernels xla fused]

One cell-step is one fine-tuning gradient step at the paper's sizes: decoder and critic
3 x 256 SiLU, a fine-tuning batch of 256 with its labelled batch of 256, 50 negatives each,
the teacher's log-density, global-norm clip and Adam. The critic's FLOPs per step are
counted analytically over its 2 x 256 x 51 (x, a) pairs, forward and backward (3x forward).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import common  # noqa: E402
from liftjax import users  # noqa: E402
from liftjax.lift import optim  # noqa: E402
from liftjax.lift.finetune import hparams  # noqa: E402
from liftjax.lift.losses import LossConfig, critic_flops, finetune_loss  # noqa: E402
from liftjax.lift.networks import build, init_params  # noqa: E402

PEAK_TFLOPS = {"H100": {"float32": 494.7, "bfloat16": 989.4}, "H200": {"float32": 494.7, "bfloat16": 989.4}}


def peak_tflops() -> dict | None:
    """The dense peak (TFLOP/s per matmul dtype) of device 0, where we know it."""
    kind = jax.devices()[0].device_kind
    return next((v for k, v in PEAK_TFLOPS.items() if k in kind), None)


def make_steps(loss: LossConfig, batch: int, n_steps: int):
    decoder, _ = build(loss)
    policy = users.Policy(users.make_networks(18))
    tparams = users.checkpoint.template({"obs_size": 18, "hidden": [256, 256, 256]})
    tlp = lambda obs, a: policy.teacher_log_prob(tparams, obs, a)  # noqa: E731
    tx = optim.make(2.0)

    def one_cell(key, params, hp):
        k_data, k_loop = jax.random.split(key)
        ks = jax.random.split(k_data, 4)
        ft = (jax.random.normal(ks[0], (batch, 8)), jax.random.normal(ks[1], (batch, 16)))
        pt = (jax.random.normal(ks[2], (batch, 8)), jax.random.uniform(ks[3], (batch, 3), minval=-1, maxval=1))

        def step(carry, key):
            params, opt = carry
            (value, _), g = jax.value_and_grad(finetune_loss, has_aux=True)(params, decoder, loss, tlp, ft, pt, hp, key)
            params, opt, _ = optim.apply(tx, params, opt, g, value, hp.lr)
            return (params, opt), value

        (params, _), ls = jax.lax.scan(step, (params, tx.init(params)), jax.random.split(k_loop, n_steps))
        return ls[-1]

    return jax.jit(jax.vmap(one_cell, in_axes=(0, None, 0)))


def main() -> None:
    gpu = jax.devices()[0].platform != "cpu"
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--cells", nargs="+", type=int, default=[1, 8, 64, 256, 512] if gpu else [1, 2])
    p.add_argument("--steps", type=int, default=20 if gpu else 2)
    p.add_argument("--dtypes", nargs="+", default=["float32", "bfloat16"])
    p.add_argument(
        "--kernels",
        nargs="+",
        default=["xla"],
        choices=["xla", "fused", "mgpu"],
        help="critic_kernel (mgpu: bfloat16 only)",
    )
    args = p.parse_args()
    peak = peak_tflops()
    rows: list[dict] = []
    payload = {"batch": 256, "n_negatives": 50, "hidden": [256, 256, 256], "peak_tflops_assumed": peak, "results": rows}
    if "mgpu" in args.kernels and "float32" in args.dtypes:
        print("lift_throughput: mgpu runs bfloat16 only; its float32 case is skipped", file=sys.stderr)
    for dtype, kernel in [(d, k) for k in args.kernels for d in args.dtypes if k != "mgpu" or d == "bfloat16"]:
        loss = LossConfig(matmul_dtype=dtype, critic_kernel=kernel)
        flops = critic_flops(loss, 256)
        fn = make_steps(loss, 256, args.steps)
        params = init_params(jax.random.PRNGKey(0), loss)
        for n in args.cells:
            keys = jax.random.split(jax.random.PRNGKey(1), n)
            hp = hparams(beta=jnp.full(n, 0.5), lam=jnp.full(n, 0.5), copy_teacher=jnp.zeros(n), lr=jnp.full(n, 1e-3))
            first, best = common.timed(fn, keys, params, hp, repeats=2)
            per = best / (n * args.steps)
            row = {
                "matmul_dtype": dtype,
                "critic_kernel": kernel,
                "cells": n,
                "steps": args.steps,
                "seconds": best,
                "ms_per_cell_step": per * 1e3,
                "cell_steps_per_s": 1 / per,
                "grad_steps_per_s_per_cell": args.steps / best,
                "critic_gflop_per_step": flops / 1e9,
                "critic_tflops": flops / per / 1e12,
            }
            if peak:
                row["fraction_of_dense_peak"] = row["critic_tflops"] / peak[dtype]
            rows.append(row)
            print(json.dumps(row), flush=True)
            common.write("lift_throughput", payload)


if __name__ == "__main__":
    main()
