"""The fused InfoNCE critic's forward+backward on Pallas Mosaic GPU (Hopper wgmma and TMA).

The Mosaic GPU backend of lift/critic_kernel.py (`Tuning(backend="mgpu")`): bfloat16 matmuls
with float32 accumulation, the 3 x 256 critic, at most 63 negatives, an H100-class GPU.

One program (one warpgroup, 128 threads) takes `rows` batch rows; each row is one tile of
JP = 64 candidates (the positive, the negatives, zero padding) x H = 256. Per row, four wgmma
passes over the weights [W1, W2, W2^T, W1^T] give z1, z2, dh1 and dh0; the weights stream
through a 2-slot SMEM ring in (64, H) K-chunks by TMA, two chunks ahead. The activations stay in
registers and two SMEM buffers (each a wgmma operand and a TMA store's source); the row's
softmax and its gradient g = softmax - onehot(0) are taken in place. To HBM go the logits, the
output weight's per-row gradient, and, in bfloat16, the tensors the weight gradients and the
first layer's inputs need: h0, h1, dz1, dz2 and dz0 (B * JP, H). XLA reduces them
(critic_kernel._mgpu_grads): a 256 x 256 float32 weight gradient does not fit a program.

Measured on one H200 (benchmarks/results/critic_kernel_mgpu-gpu.json, 400 cells): 0.424 ms per
cell-step against XLA bf16's 0.234, so XLA stays the default. ptxas -v (MOSAIC_GPU_DUMP_PTXAS=1,
same device): 255 registers and 2,960 bytes of spill stores per thread. By reasoning, not a
profile: each chunk's TMA is issued only after the wgmma before it, so the L2 latency of the
streamed weights is exposed, and one warpgroup per program re-reads all four weights for
every 64-row tile (512 KiB of L2 reads per row). Off the GPU the kernel does not run (Pallas's GPU
interpret mode has no `plgpu.load` yet); `reference` is its contract in jnp, for the CPU tests
of the XLA side and the benchmark's device check.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax import lax
from jax.experimental import pallas as pl
from jax.experimental.pallas import mosaic_gpu as plgpu

JP, H, KC = 64, 256, 64  # candidates per row, width, K-chunk of the streamed weights
N_CHUNK = H // KC
STEPS = 4 * N_CHUNK  # chunk loads per row


def _sig(z):
    return 1.0 / (1.0 + jnp.exp(-z))


def _slope(z, s):
    """silu'(z), given s = sigmoid(z)."""
    return s * (1.0 + z * (1.0 - s))


def _kernel(hxp_ref, ha_ref, hxn_ref, w_ref, vec_ref,  # inputs (GMEM)
            logits_ref, dwout_ref, h0_ref, h1_ref, dz1_ref, dz2_ref, dz0_ref,  # outputs (GMEM)
            ring, buf_a, buf_b, hxn_s, rows_s, vec_s, row_s, col_s, ring_bar, init_bar,
            *, rows, n_valid):
    c = lax.axis_index("cells")
    hxp_ref, ha_ref, hxn_ref, w_ref, vec_ref = (r.at[c] for r in (hxp_ref, ha_ref, hxn_ref, w_ref, vec_ref))
    logits_ref, dwout_ref, h0_ref, h1_ref, dz1_ref, dz2_ref, dz0_ref = (
        r.at[c] for r in (logits_ref, dwout_ref, h0_ref, h1_ref, dz1_ref, dz2_ref, dz0_ref))
    row0 = lax.axis_index("programs") * rows
    wg = plgpu.Layout.WGMMA
    # one-off loads: the negatives' first layer, the program's row vectors, b1, b2, wout
    plgpu.copy_gmem_to_smem(hxn_ref, hxn_s, init_bar.at[0])
    plgpu.copy_gmem_to_smem(hxp_ref.at[pl.ds(row0, rows)], rows_s.at[0], init_bar.at[1])
    plgpu.copy_gmem_to_smem(ha_ref.at[pl.ds(row0, rows)], rows_s.at[1], init_bar.at[2])
    plgpu.copy_gmem_to_smem(vec_ref, vec_s, init_bar.at[3])

    def load(step, slot):  # chunk `step` (static, mod STEPS) of matrix step // N_CHUNK into a ring slot
        m, k = divmod(step % STEPS, N_CHUNK)
        plgpu.copy_gmem_to_smem(w_ref.at[m, pl.ds(k * KC, KC)], ring.at[slot], ring_bar.at[slot])

    load(0, 0)
    load(1, 1)
    for i in range(4):
        plgpu.barrier_wait(init_bar.at[i])
    first = plgpu.broadcasted_iota(jnp.int32, (JP, H), 0, layout=wg) == 0
    valid = plgpu.broadcasted_iota(jnp.int32, (JP,), 0, layout=wg.reduce(1)) < n_valid
    first_1d = plgpu.broadcasted_iota(jnp.int32, (JP,), 0, layout=wg.reduce(1)) == 0

    def vec(i):  # (H,) vector i of [b1, b2, wout] broadcast over the tile
        v = plgpu.load(vec_s, i, layout=wg.reduce(0))
        return lax.broadcast_in_dim(v, (JP, H), [1])

    def z0(r):  # first-layer pre-activation: candidate 0 is the row's positive
        hxp = lax.broadcast_in_dim(plgpu.load(rows_s, (0, r), layout=wg.reduce(0)), (JP, H), [1])
        ha = lax.broadcast_in_dim(plgpu.load(rows_s, (1, r), layout=wg.reduce(0)), (JP, H), [1])
        return jnp.where(first, hxp, plgpu.load(hxn_s, (), layout=wg)) + ha

    def matmul(a_buf, pass_idx, r):
        """acc (JP, H) f32 = a_buf @ matrix pass_idx, prefetching two chunks ahead."""
        def body(acc_ref):
            for k in range(N_CHUNK):
                step = pass_idx * N_CHUNK + k
                slot = step % 2
                plgpu.barrier_wait(ring_bar.at[slot])
                plgpu.wgmma(acc_ref, a_buf.at[:, pl.ds(k * KC, KC)], ring.at[slot])
                plgpu.wgmma_wait(0)
                if step + 2 < STEPS:
                    load(step + 2, slot)
                else:  # the next row's first chunks
                    @pl.when(r + 1 < rows)
                    def _():
                        load(step + 2, slot)
            return acc_ref[...]
        return pl.run_scoped(body, plgpu.ACC((JP, H), jnp.float32))

    def store(buf, out_ref, row):
        plgpu.commit_smem()
        plgpu.copy_smem_to_gmem(buf, out_ref.at[pl.ds(row * JP, JP)])

    @pl.loop(0, rows)
    def _row(r):
        row = row0 + r
        plgpu.wait_smem_to_gmem(0, wait_read_only=True)  # the previous row's copies have read their buffers
        zin = z0(r)
        buf_b[...] = (zin * _sig(zin)).astype(jnp.bfloat16)
        store(buf_b, h0_ref, row)
        z1 = matmul(buf_b, 0, r) + vec(0)
        s = _sig(z1)
        slope1 = _slope(z1, s).astype(jnp.bfloat16)
        buf_a[...] = (z1 * s).astype(jnp.bfloat16)
        store(buf_a, h1_ref, row)
        z2 = matmul(buf_a, 1, r) + vec(1)
        s = _sig(z2)
        h2 = z2 * s
        wout = vec(2)
        o = jnp.where(valid, jnp.sum(h2 * wout, axis=1), -jnp.inf)
        m = jnp.max(o)
        e = jnp.exp(o - m)
        g = e / jnp.sum(e) - jnp.where(first_1d, 1.0, 0.0)
        gb = lax.broadcast_in_dim(g, (JP, H), [0])
        plgpu.wait_smem_to_gmem(1, wait_read_only=True)  # buf_b free (h0 read)
        row_s[...] = o
        col_s[...] = jnp.sum(h2 * gb, axis=0)
        buf_b[...] = (gb * wout * _slope(z2, s)).astype(jnp.bfloat16)
        plgpu.commit_smem()
        plgpu.copy_smem_to_gmem(row_s, logits_ref.at[row])
        plgpu.copy_smem_to_gmem(col_s, dwout_ref.at[row])
        plgpu.copy_smem_to_gmem(buf_b, dz2_ref.at[pl.ds(row * JP, JP)])
        dh1 = matmul(buf_b, 2, r)
        plgpu.wait_smem_to_gmem(3, wait_read_only=True)  # buf_a free (h1 read)
        buf_a[...] = (dh1 * slope1.astype(jnp.float32)).astype(jnp.bfloat16)
        store(buf_a, dz1_ref, row)
        dh0 = matmul(buf_a, 3, r)
        zin = z0(r)
        s = _sig(zin)
        plgpu.wait_smem_to_gmem(1, wait_read_only=True)  # buf_b free (dz2 read)
        buf_b[...] = (dh0 * _slope(zin, s)).astype(jnp.bfloat16)
        store(buf_b, dz0_ref, row)

    plgpu.wait_smem_to_gmem(0)


def check(hidden, n_negatives: int, dtype) -> None:
    """What the kernel handles: bfloat16, the 3 x 256 critic, at most JP - 1 negatives."""
    if tuple(hidden) != (H, H, H) or n_negatives + 1 > JP or jnp.dtype(dtype) != jnp.bfloat16:
        raise ValueError(f"the Mosaic GPU critic kernel needs hidden {[H] * 3}, at most {JP - 1} negatives and "
                         f"bfloat16 matmuls; got hidden {list(hidden)}, {n_negatives} negatives, {jnp.dtype(dtype).name}")


def pair_grads(hxp, ha, hxn, w_all, vecs, n_valid: int, rows: int = 8):
    """hxp, ha (B, H) f32; hxn (JP, H) f32 (row 0 and padding zero); w_all (4, H, H) bf16 =
    [W1, W2, W2^T, W1^T]; vecs (3, H) f32 = [b1, b2, wout]. Returns the logits (B, JP) without
    the output bias (-inf past n_valid), the output weight's gradient per row (B, H), and h0, h1,
    dz1, dz2, dz0 as (B * JP, H) bf16, where dz_l is the row loss's gradient at layer l's
    pre-activation. vmap-able: a vmapped call is one kernel over all the cells."""
    if jax.default_backend() != "gpu":
        raise ValueError("the Mosaic GPU critic kernel runs on a GPU only (no interpret mode): "
                         "use critic_kernel.Tuning(backend='triton') off the GPU")
    args = (hxp, ha, hxn, w_all, vecs)
    return jax.tree_util.tree_map(lambda o: o[0], _cells(n_valid, rows)(*(a[None] for a in args)))


@functools.lru_cache(maxsize=None)
def _cells(n_valid: int, rows: int):
    """pair_grads over a leading cells axis; under vmap the vmapped axis folds into it (Mosaic
    GPU kernels have no batching rule of their own)."""

    @jax.custom_batching.custom_vmap
    def run(*args):
        return _call(*args, n_valid=n_valid, rows=rows)

    @run.def_vmap
    def _rule(axis_size, in_batched, *args):
        args = [a if b else jnp.broadcast_to(a, (axis_size, *a.shape)) for a, b in zip(args, in_batched)]
        n = args[0].shape[1]
        out = run(*(a.reshape(axis_size * n, *a.shape[2:]) for a in args))
        return [o.reshape(axis_size, n, *o.shape[1:]) for o in out], [True] * len(out)

    return run


def _call(hxp, ha, hxn, w_all, vecs, *, n_valid, rows):
    cells, batch = hxp.shape[:2]
    tiling, swizzle = plgpu.TilingTransform((8, 64)), plgpu.SwizzleTransform(128)
    bf = jnp.bfloat16
    pair = jax.ShapeDtypeStruct((cells, batch * JP, H), bf)
    out_shape = [jax.ShapeDtypeStruct((cells, batch, JP), jnp.float32),
                 jax.ShapeDtypeStruct((cells, batch, H), jnp.float32), pair, pair, pair, pair, pair]
    scratch = [
        plgpu.SMEM((2, KC, H), bf, transforms=(tiling, swizzle)),  # weight ring
        plgpu.SMEM((JP, H), bf, transforms=(tiling, swizzle)),  # buf_a
        plgpu.SMEM((JP, H), bf, transforms=(tiling, swizzle)),  # buf_b
        plgpu.SMEM((JP, H), jnp.float32, transforms=(plgpu.TilingTransform((8, 32)), swizzle)),  # hxn
        plgpu.SMEM((2, rows, H), jnp.float32),  # hxp, ha rows
        plgpu.SMEM((3, H), jnp.float32),  # b1, b2, wout
        plgpu.SMEM((JP,), jnp.float32),  # logits staging
        plgpu.SMEM((H,), jnp.float32),  # dwout staging
        plgpu.Barrier(num_barriers=2),  # ring slots
        plgpu.Barrier(num_barriers=4),  # one-off loads
    ]
    body = functools.partial(_kernel, rows=rows, n_valid=n_valid)
    return plgpu.kernel(body, out_type=out_shape, scratch_types=scratch, grid=(cells, batch // rows),
                        grid_names=("cells", "programs"),
                        compiler_params=plgpu.CompilerParams(approx_math=True))(hxp, ha, hxn, w_all, vecs)


def reference(hxp, ha, hxn, w_all, vecs, n_valid: int):
    """pair_grads in plain jnp: the kernel's contract, with its roundings to bf16."""
    f32, bf = jnp.float32, jnp.bfloat16
    batch = hxp.shape[0]
    first = (jnp.arange(JP) == 0)[None, :, None]
    z0 = jnp.where(first, hxp[:, None], hxn[None]) + ha[:, None]
    h0 = (z0 * _sig(z0)).astype(bf)
    mm = lambda a, w: jnp.einsum("bjk,kn->bjn", a, w, preferred_element_type=f32)  # noqa: E731
    z1 = mm(h0, w_all[0]) + vecs[0]
    s1 = _sig(z1)
    h1 = (z1 * s1).astype(bf)
    z2 = mm(h1, w_all[1]) + vecs[1]
    s2 = _sig(z2)
    h2 = z2 * s2
    o = jnp.where(jnp.arange(JP) < n_valid, jnp.sum(h2 * vecs[2], -1), -jnp.inf)
    g = jax.nn.softmax(o, -1) - (jnp.arange(JP) == 0)
    dz2 = (g[..., None] * vecs[2] * s2 * (1 + z2 * (1 - s2))).astype(bf)
    dz1 = (mm(dz2, w_all[2]) * _slope(z1, s1).astype(bf).astype(f32)).astype(bf)
    s0 = _sig(z0)
    dz0 = (mm(dz1, w_all[3]) * s0 * (1 + z0 * (1 - s0))).astype(bf)
    flat = lambda t: t.reshape(batch * JP, H)  # noqa: E731
    return o, jnp.sum(h2 * g[..., None], 1), flat(h0), flat(h1), flat(dz1), flat(dz2), flat(dz0)
