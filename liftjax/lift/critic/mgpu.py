"""The fused InfoNCE critic's forward+backward on Pallas Mosaic GPU (Hopper wgmma and TMA).

The Mosaic GPU backend of the fused path (critic/fused.py, `Tuning(backend="mgpu")`): bfloat16
matmuls with float32 accumulation, the 3 x 256 critic, at most 63 negatives, an H100-class GPU;
`require_gpu` refuses it elsewhere, and `pair_grads(..., interpret=PARAMS)` runs it in Mosaic
GPU's interpret mode (tests). The kernel's design: docs/critic_kernels.md.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax import lax
from jax.experimental import pallas as pl
from jax.experimental.pallas import mosaic_gpu as plgpu

JP, H = 64, 256  # candidates per row, width
PIECE = 64  # columns of a row's tile that the kernel's maths take at a time
# The kernel's grid and warpgroup axes. Mosaic GPU resolves `lax.axis_index(name)` to a JAX mesh axis
# before its own grid's, and a mesh axis index is the device id (NVSHMEM, which XLA refuses): these
# names must never be a mesh axis's (the engine's is "cells"), so they are the kernel's own.
CELLS, PROGRAMS, WG = "mgpu_kernel_cells", "mgpu_kernel_programs", "mgpu_kernel_wg"


def _sig(z):
    """sigmoid(z) through tanh: one tanh.approx.f32 under approx_math, where 1 / (1 + exp(-z))
    costs an IEEE division."""
    return 0.5 * jnp.tanh(0.5 * z) + 0.5


def _slope(z, s):
    """silu'(z), given s = sigmoid(z)."""
    return s * (1.0 + z * (1.0 - s))


def _layout_ops(interpret):
    """(load(ref, idx, layout), iota(shape, dim, layout)): plgpu's loads from SMEM and int32 iotas
    in a register layout. GPU interpret mode holds refs as plain arrays and registers without
    layouts, so there they are indexing and lax.broadcasted_iota."""
    if interpret is not None:
        return (
            lambda ref, idx, layout: ref[idx],
            lambda shape, dim, layout: lax.broadcasted_iota(jnp.int32, shape, dim),
        )
    return (
        lambda ref, idx, layout: plgpu.load(ref, idx, layout=layout),
        lambda shape, dim, layout: plgpu.broadcasted_iota(jnp.int32, shape, dim, layout=layout),
    )


def _kernel(*refs, rows, n_valid, kc, slots, wgs, interpret, store_h0):
    """refs: the inputs hxp, ha, hxn, w_all, vecs and the outputs logits, [h0,] h1, h2, dz1, dz2, dz0
    (GMEM), then the scratch."""
    n_out = 7 if store_h0 else 6
    hxp_ref, ha_ref, hxn_ref, w_ref, vec_ref = refs[:5]
    logits_ref, *pair_refs = refs[5 : 5 + n_out]
    h0_ref, h1_ref, h2_ref, dz1_ref, dz2_ref, dz0_ref = pair_refs if store_h0 else [None, *pair_refs]
    ring, bufs, sides, rows_s, vec_s, rows_o, ring_bar, free_bar, init_bar, side_bar = refs[5 + n_out :]
    load_smem, iota = _layout_ops(interpret)
    n_chunk = H // kc
    steps = 4 * n_chunk  # chunk loads per row; slots divides it, so a step's slot is the same every row
    c = lax.axis_index(CELLS)
    hxp_ref, ha_ref, hxn_ref, w_ref, vec_ref = (r.at[c] for r in (hxp_ref, ha_ref, hxn_ref, w_ref, vec_ref))
    logits_ref, h0_ref, h1_ref, h2_ref, dz1_ref, dz2_ref, dz0_ref = (
        None if r is None else r.at[c] for r in (logits_ref, h0_ref, h1_ref, h2_ref, dz1_ref, dz2_ref, dz0_ref)
    )
    w = lax.axis_index(WG) if wgs > 1 else 0  # this warpgroup takes rows w, w + wgs, ...
    buf, side, row_s = bufs.at[w], sides.at[w], rows_o.at[w]
    row0 = lax.axis_index(PROGRAMS) * rows
    wg = plgpu.Layout.WGMMA

    def load(step):  # chunk `step` (static, mod steps) of matrix step // n_chunk into its ring slot
        m, k = divmod(step % steps, n_chunk)
        slot = step % slots
        plgpu.copy_gmem_to_smem(w_ref.at[m, pl.ds(k * kc, kc)], ring.at[slot], ring_bar.at[slot])

    @pl.when(w == 0)
    def _():  # one-off loads: the program's row vectors, b1, b2, wout; the ring
        plgpu.copy_gmem_to_smem(hxp_ref.at[pl.ds(row0, rows)], rows_s.at[0], init_bar.at[0])
        plgpu.copy_gmem_to_smem(ha_ref.at[pl.ds(row0, rows)], rows_s.at[1], init_bar.at[1])
        plgpu.copy_gmem_to_smem(vec_ref, vec_s, init_bar.at[2])
        for step in range(slots):
            load(step)

    plgpu.copy_gmem_to_smem(hxn_ref, side, side_bar.at[w])  # the negatives' first layer, for the first row
    for i in range(3):
        plgpu.barrier_wait(init_bar.at[i])
    plgpu.barrier_wait(side_bar.at[w])

    def cand(layout):  # (JP,) candidate index
        return iota((JP,), 0, layout)

    def piece(n):  # columns n of a row's tile, the maths' unit
        return pl.ds(n * PIECE, PIECE)

    def vec(ref, idx, n):  # columns n of an (H,) vector of SMEM, broadcast over the candidates
        return lax.broadcast_in_dim(load_smem(ref, (*idx, piece(n)), wg.reduce(0)), (JP, PIECE), [1])

    def z0(r, n):  # columns n of the first-layer pre-activation, with hxn in `side`: candidate 0 is the row's positive
        first = lax.broadcast_in_dim(cand(wg.reduce(1)), (JP, PIECE), [0]) == 0  # (hxn's row 0 is zero)
        hxn = load_smem(side, (slice(None), piece(n)), wg).astype(jnp.float32)
        return hxn + jnp.where(first, vec(rows_s, (0, r), n), 0.0) + vec(rows_s, (1, r), n)

    def matmul(pass_idx, more_rows):
        """acc (JP, H) f32 = buf @ matrix pass_idx. Each slot is refilled `slots` steps ahead once every
        warpgroup's wgmma on it is done (warpgroup 0 issues the copies)."""

        def body(acc_ref):
            for k in range(n_chunk):
                step = pass_idx * n_chunk + k
                slot = step % slots
                plgpu.barrier_wait(ring_bar.at[slot])
                plgpu.wgmma(acc_ref, buf.at[:, pl.ds(k * kc, kc)], ring.at[slot])
                plgpu.wgmma_wait(0)
                if wgs > 1:
                    plgpu.barrier_arrive(free_bar.at[slot])

                @pl.when((w == 0) & (more_rows if step + slots >= steps else True))
                def _():
                    if wgs > 1:
                        plgpu.barrier_wait(free_bar.at[slot])
                    load(step + slots)

            return acc_ref[...]

        return pl.run_scoped(body, plgpu.ACC((JP, H), jnp.float32))

    def stage(part, out_ref, row):
        """The warpgroup's SMEM buffer (the wgmma A operand and a TMA store's source) = [part(n) for each
        column piece n]: the maths go a (JP, PIECE) piece at a time, so few of their values are live
        beside the (JP, H) accumulator."""
        plgpu.wait_smem_to_gmem(0, wait_read_only=True)  # its last store has read it
        for n in range(H // PIECE):
            buf[:, piece(n)] = part(n).astype(jnp.bfloat16)
        plgpu.commit_smem()
        if out_ref is not None:  # h0 is not stored when XLA recomputes it
            plgpu.copy_smem_to_gmem(buf, out_ref.at[pl.ds(row * JP, JP)])

    def cols(value, n):  # columns n of a (JP, H) value
        return value[:, n * PIECE : (n + 1) * PIECE]

    @pl.loop(0, rows // wgs)
    def _row(i):
        r = i * wgs + w
        row, more = row0 + r, i + 1 < rows // wgs

        def silu0(n):
            zin = z0(r, n)
            return zin * _sig(zin)

        stage(silu0, h0_ref, row)
        z1 = matmul(0, more)

        def layer1(n):
            z = cols(z1, n) + vec(vec_s, (0,), n)
            s = _sig(z)
            side[:, piece(n)] = _slope(z, s).astype(jnp.bfloat16)  # silu'(z1) waits in `side` for the backward
            return z * s

        stage(layer1, h1_ref, row)
        z2 = matmul(1, more)
        o_parts = []

        def layer2(n):
            z = cols(z2, n) + vec(vec_s, (1,), n)
            h2 = z * _sig(z)
            o_parts.append(jnp.sum(h2 * vec(vec_s, (2,), n), axis=1))
            return h2

        stage(layer2, h2_ref, row)
        o = jnp.where(cand(wg.reduce(1)) < n_valid, functools.reduce(jnp.add, o_parts), -jnp.inf)
        # the softmax over the row's candidates: through SMEM into a layout that spans them within each warp
        row_s[...] = o
        plgpu.commit_smem()  # the warpgroup's writes are visible to its threads and to the TMA store
        oc = load_smem(row_s, (), wg.reduce(0))
        m = jnp.max(oc)
        total = jnp.sum(jnp.exp(oc - m))
        plgpu.copy_smem_to_gmem(row_s, logits_ref.at[row])
        g = lax.broadcast_in_dim(
            jnp.exp(o - m) / total - jnp.where(cand(wg.reduce(1)) == 0, 1.0, 0.0), (JP, PIECE), [0]
        )

        def grad2(n):
            z = cols(z2, n) + vec(vec_s, (1,), n)
            return g * vec(vec_s, (2,), n) * _slope(z, _sig(z))

        stage(grad2, dz2_ref, row)
        dh1 = matmul(2, more)
        slope1 = load_smem(side, (), wg)  # each thread reads the elements it wrote
        plgpu.commit_smem()  # every thread has read silu'(z1) before the copy below overwrites it
        plgpu.copy_gmem_to_smem(
            hxn_ref, side, side_bar.at[w]
        )  # hxn again, for dz0 and the next row; under dh0's matmul
        stage(lambda n: cols(dh1, n) * cols(slope1, n).astype(jnp.float32), dz1_ref, row)
        dh0 = matmul(3, more)
        plgpu.barrier_wait(side_bar.at[w])

        def grad0(n):
            zin = z0(r, n)
            return cols(dh0, n) * _slope(zin, _sig(zin))

        stage(grad0, dz0_ref, row)

    if wgs > 1:

        @pl.when(w == 0)
        def _():  # each slot's last phase, which no refill waited for: every phase of free_bar is observed
            for slot in range(slots):
                plgpu.barrier_wait(free_bar.at[slot])

    plgpu.wait_smem_to_gmem(0)


def check(hidden, n_negatives: int, dtype) -> None:
    """What the kernel handles: bfloat16, the 3 x 256 critic, at most JP - 1 negatives."""
    if tuple(hidden) != (H, H, H) or n_negatives + 1 > JP or jnp.dtype(dtype) != jnp.bfloat16:
        raise ValueError(
            f"the Mosaic GPU critic kernel needs hidden {[H] * 3}, at most {JP - 1} negatives and "
            f"bfloat16 matmuls; got hidden {list(hidden)}, {n_negatives} negatives, {jnp.dtype(dtype).name}"
        )


def require_gpu() -> None:
    if jax.default_backend() != "gpu":
        raise ValueError(
            "the Mosaic GPU critic kernel (critic_kernel: mgpu) runs on a GPU only (its interpret mode "
            "is for tests, far too slow for a run): off the GPU use critic_kernel: fused (Triton, "
            "interpret mode) or xla"
        )


def pair_grads(
    hxp,
    ha,
    hxn,
    w_all,
    vecs,
    n_valid: int,
    rows: int = 8,
    kc: int = 64,
    slots: int = 2,
    wgs: int = 1,
    interpret=None,
    store_h0: bool = True,
):
    """hxp, ha (B, H) f32; hxn (JP, H) f32 (row 0 and padding zero; the kernel takes it in
    bfloat16); w_all (4, H, H) bf16 =
    [W1, W2, W2^T, W1^T]; vecs (3, H) f32 = [b1, b2, wout]. Returns the logits (B, JP) without
    the output bias (-inf past n_valid) and h0, h1, h2, dz1, dz2, dz0 as (B * JP, H) bf16, where
    dz_l is the row loss's gradient at layer l's pre-activation. vmap-able: a vmapped call is one
    kernel over all the cells. kc: K-chunk of the streamed weights; slots: ring slots; wgs:
    warpgroups per program sharing the ring, one row each. interpret: None compiles it for the
    GPU; Mosaic GPU's interpret-mode parameters (tests/mgpu_interpret.py) run it in that mode on
    the CPU (simulated SMEM, TMA, barriers and warpgroups; slow, for tests). store_h0=False: the
    kernel does not store h0 (one TMA store fewer a row) and returns None in its place;
    `first_layer` recomputes it."""
    if interpret is None:
        require_gpu()
    args = (hxp, ha, hxn.astype(jnp.bfloat16), w_all, vecs)
    run = _cells(n_valid, rows, kc, slots, wgs, interpret, store_h0)
    out = [o[0] for o in run(*(a[None] for a in args))]
    return tuple(out if store_h0 else [out[0], None, *out[1:]])


@functools.lru_cache(maxsize=None)
def _cells(n_valid: int, rows: int, kc: int, slots: int, wgs: int, interpret=None, store_h0: bool = True):
    """pair_grads over a leading cells axis (its outputs without a None h0); under vmap the vmapped
    axis folds into it."""

    @jax.custom_batching.custom_vmap
    def run(*args):
        return _call(
            *args, n_valid=n_valid, rows=rows, kc=kc, slots=slots, wgs=wgs, interpret=interpret, store_h0=store_h0
        )

    @run.def_vmap
    def _rule(axis_size, in_batched, *args):
        args = [a if b else jnp.broadcast_to(a, (axis_size, *a.shape)) for a, b in zip(args, in_batched)]
        n = args[0].shape[1]
        out = run(*(a.reshape(axis_size * n, *a.shape[2:]) for a in args))
        return [o.reshape(axis_size, n, *o.shape[1:]) for o in out], [True] * len(out)

    return run


def _call(hxp, ha, hxn, w_all, vecs, *, n_valid, rows, kc, slots, wgs, interpret, store_h0):
    cells, batch = hxp.shape[:2]
    a_transforms = (plgpu.TilingTransform((8, kc)), plgpu.SwizzleTransform(2 * kc))  # A's K-slices are whole tiles
    bf = jnp.bfloat16
    pair = jax.ShapeDtypeStruct((cells, batch * JP, H), bf)
    out_shape = [jax.ShapeDtypeStruct((cells, batch, JP), jnp.float32)] + [pair] * (6 if store_h0 else 5)
    scratch = [
        plgpu.SMEM((slots, kc, H), bf, transforms=a_transforms),  # weight ring (swizzle as A)
        plgpu.SMEM((wgs, JP, H), bf, transforms=a_transforms),  # per warpgroup: the A operand / store staging
        plgpu.SMEM((wgs, JP, H), bf, transforms=a_transforms),  # per warpgroup: hxn, then silu'(z1), then hxn
        plgpu.SMEM((2, rows, H), jnp.float32),  # hxp, ha rows
        plgpu.SMEM((3, H), jnp.float32),  # b1, b2, wout
        plgpu.SMEM((wgs, JP), jnp.float32),  # per warpgroup: logits staging
        plgpu.Barrier(num_barriers=slots),  # ring slot filled
        plgpu.Barrier(num_arrivals=wgs, num_barriers=slots),  # ring slot read by every warpgroup
        plgpu.Barrier(num_barriers=3),  # one-off loads
        plgpu.Barrier(num_barriers=wgs),  # per warpgroup: hxn in its side buffer
    ]
    body = functools.partial(
        _kernel, rows=rows, n_valid=n_valid, kc=kc, slots=slots, wgs=wgs, interpret=interpret, store_h0=store_h0
    )
    threads = dict(num_threads=wgs, thread_name=WG) if wgs > 1 else {}
    return plgpu.kernel(
        body,
        out_type=out_shape,
        scratch_types=scratch,
        grid=(cells, batch // rows),
        grid_names=(CELLS, PROGRAMS),
        compiler_params=plgpu.CompilerParams(approx_math=True),
        interpret=interpret,
        **threads,
    )(hxp, ha, hxn, w_all, vecs)


def _z0(hxp, ha, hxn):
    """(B, JP, H) f32: the first layer's pre-activation as the kernel forms it (hxn rounded to bfloat16)."""
    first = (jnp.arange(JP) == 0)[None, :, None]
    return jnp.where(first, hxp[:, None], hxn.astype(jnp.bfloat16).astype(jnp.float32)[None]) + ha[:, None]


def first_layer(hxp, ha, hxn):
    """h0 = silu(z0) as (B * JP, H) bf16, pair_grads' h0, from its inputs hxp, ha (B, H) and hxn (JP, H)."""
    z0 = _z0(hxp, ha, hxn)
    return (z0 * _sig(z0)).astype(jnp.bfloat16).reshape(-1, H)


def reference(hxp, ha, hxn, w_all, vecs, n_valid: int):
    """pair_grads in plain jnp (the kernel's contract), same dtypes."""
    f32, bf = jnp.float32, jnp.bfloat16
    batch = hxp.shape[0]
    z0 = _z0(hxp, ha, hxn)
    h0 = first_layer(hxp, ha, hxn).reshape(batch, JP, H)
    mm = lambda a, w: jnp.einsum("bjk,kn->bjn", a, w, preferred_element_type=f32)  # noqa: E731
    z1 = mm(h0, w_all[0]) + vecs[0]
    s1 = _sig(z1)
    h1 = (z1 * s1).astype(bf)
    z2 = mm(h1, w_all[1]) + vecs[1]
    s2 = _sig(z2)
    h2 = z2 * s2
    o = jnp.where(jnp.arange(JP) < n_valid, jnp.sum(h2 * vecs[2], -1), -jnp.inf)
    g = jax.nn.softmax(o, -1) - (jnp.arange(JP) == 0)
    dz2 = (g[..., None] * vecs[2] * _slope(z2, s2)).astype(bf)
    dz1 = (mm(dz2, w_all[2]) * _slope(z1, s1).astype(bf).astype(f32)).astype(bf)
    s0 = _sig(z0)
    dz0 = (mm(dz1, w_all[3]) * _slope(z0, s0)).astype(bf)
    flat = lambda t: t.reshape(batch * JP, H)  # noqa: E731
    return o, flat(h0), flat(h1), flat(h2.astype(bf)), flat(dz1), flat(dz2), flat(dz0)
