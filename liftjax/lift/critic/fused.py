"""The fused InfoNCE critic: a Pallas kernel for the critic's pair grid and its backward.

`critic_pair_logits` (forward) writes the (B, JP) logits of every (candidate, action) pair of a
batch; `infonce` wraps the forward+backward kernel in a custom VJP. Matmuls take the matmul dtype
and accumulate in float32; off the GPU the kernels run in Pallas interpret mode (same numbers,
slow). `Tuning(backend="mgpu")` swaps in the Mosaic GPU kernel (lift/critic/mgpu.py). The design
and what bounds it: docs/critic_kernels.md.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
from jax.experimental import pallas as pl

from liftjax.lift import networks
from liftjax.lift.critic import mgpu

try:  # the Triton backend's compiler options (GPU builds)
    from jax.experimental.pallas import triton as plgpu
except ImportError:  # pragma: no cover
    plgpu = None


@dataclasses.dataclass(frozen=True)
class Tuning:
    """backend: "triton" (this module's kernels: any power-of-two width, float32 or bfloat16,
    interpret mode off the GPU) or "mgpu" (lift/critic/mgpu.py: bfloat16, the 3 x 256 critic, at
    most 63 negatives, an H100-class GPU only). rows: batch rows per program (looped on chip).
    Triton only: block, the column block of the hidden layers (the unit of every on-chip matmul);
    warps per program. Mosaic GPU only: chunk, the K-chunk of the streamed weights; slots of the
    weight ring; warpgroups per program sharing the ring (2 is the faster on an H100: docs/performance.md);
    store_h0=False: XLA recomputes h0 = silu(z0) from the first layer's vectors for dW1 instead of the
    kernel storing it (one TMA store fewer a row; slower on an H200: docs/performance.md)."""

    rows: int = 8
    block: int = 64
    warps: int = 4
    backend: str = "triton"
    chunk: int = 64
    slots: int = 2
    warpgroups: int = 1
    store_h0: bool = True


def padded_candidates(n_negatives: int, backend: str = "triton") -> int:
    """JP: 1 + N rounded up to a power of two, at least 16 (the GPU's smallest matmul tile); the
    Mosaic GPU kernel's tile is always mgpu.JP."""
    return mgpu.JP if backend == "mgpu" else max(16, pl.next_power_of_2(n_negatives + 1))


def check_shapes(hidden) -> None:
    """The kernel needs L >= 1 layers of one power-of-two width >= 16."""
    hidden = tuple(hidden)
    h = hidden[0]
    if len(set(hidden)) != 1 or h < 16 or h & (h - 1):
        raise ValueError(f"critic_kernel fused needs hidden layers of one power-of-two width >= 16, got {list(hidden)}")


def _silu(z):
    s = 1.0 / (1.0 + jnp.exp(-z))
    return z * s, s * (1.0 + z * (1.0 - s))  # silu(z), silu'(z)


def _row_forward(r, hxp_ref, ha_ref, hxn_ref, w_refs, b_refs, wout_ref, *, jp, nb, hb, dtype, store=None):
    """Row r through the MLP, in column blocks, keeping only what the backward needs:
    (the last layer's activations (f32 blocks), silu'(z_l) per layer l >= 1 in the matmul dtype,
    the logits (JP,)). store(l, h) receives each h_{l-1} (matmul dtype) as layer l consumes it."""
    cols = [pl.ds(c * hb, hb) for c in range(nb)]
    h = [_silu(zc)[0] for zc in _first_layer(r, hxp_ref, ha_ref, hxn_ref, jp=jp, nb=nb, hb=hb)]
    slopes = []
    for layer in range(1, len(w_refs) + 1):
        w, b = w_refs[layer - 1], b_refs[layer - 1]
        hd = [hc.astype(dtype) for hc in h]
        if store is not None:
            store(layer, hd)
        z = [
            sum(jnp.dot(hd[k], w[cols[k], cols[c]], preferred_element_type=jnp.float32) for k in range(nb))
            + b[cols[c]][None, :]
            for c in range(nb)
        ]
        act = [_silu(zc) for zc in z]
        h = [a[0] for a in act]
        slopes.append([a[1].astype(dtype) for a in act])
    logits = sum(jnp.sum(h[c] * wout_ref[cols[c]][None, :], axis=1) for c in range(nb))
    return h, slopes, logits


def _first_layer(r, hxp_ref, ha_ref, hxn_ref, *, jp, nb, hb):
    """z0 blocks (JP, hb) of row r: candidate 0 is the positive, the others the negatives."""
    first = jax.lax.broadcasted_iota(jnp.int32, (jp, 1), 0) == 0
    return [
        jnp.where(first, hxp_ref[pl.ds(r, 1), pl.ds(c * hb, hb)], hxn_ref[:, pl.ds(c * hb, hb)])
        + ha_ref[pl.ds(r, 1), pl.ds(c * hb, hb)]
        for c in range(nb)
    ]


def _forward_kernel(hxp_ref, ha_ref, hxn_ref, *refs, n_layers, jp, nb, hb, rows, dtype):
    w_refs, b_refs, wout_ref, logits_ref = (
        refs[: n_layers - 1],
        refs[n_layers - 1 : 2 * n_layers - 2],
        refs[-2],
        refs[-1],
    )

    def body(r, carry):
        _, _, logits = _row_forward(
            r, hxp_ref, ha_ref, hxn_ref, w_refs, b_refs, wout_ref, jp=jp, nb=nb, hb=hb, dtype=dtype
        )
        logits_ref[pl.ds(r, 1), :] = logits[None, :]
        return carry

    jax.lax.fori_loop(0, rows, body, 0)


def _grad_kernel(hxp_ref, ha_ref, hxn_ref, *refs, n_layers, n_valid, jp, nb, hb, rows, dtype):
    n_w = n_layers - 1
    w_refs, b_refs, wout_ref = refs[:n_w], refs[n_w : 2 * n_w], refs[2 * n_w]
    out = refs[2 * n_w + 1 :]
    loss_ref, dha_ref, dhxp_ref, dhxn_ref, dwout_ref = out[:5]
    db_refs, store_refs = out[5 : 5 + n_w], out[5 + n_w :]  # store: (h_{l-1}, dz_l) per layer l >= 1
    cols = [pl.ds(c * hb, hb) for c in range(nb)]
    j = jax.lax.broadcasted_iota(jnp.int32, (jp, 1), 0)
    first, valid = j == 0, j < n_valid
    for c in range(nb):  # d(W_x x'_j) accumulates over the program's rows in its output block
        dhxn_ref[:, cols[c]] = jnp.zeros((jp, hb), jnp.float32)

    def body(r, carry):
        losses, db, dwout = carry
        rows_out = pl.ds(r * jp, jp)

        def store(layer, hd):
            for c in range(nb):
                store_refs[2 * (layer - 1)][rows_out, cols[c]] = hd[c]

        h, slopes, o = _row_forward(
            r, hxp_ref, ha_ref, hxn_ref, w_refs, b_refs, wout_ref, jp=jp, nb=nb, hb=hb, dtype=dtype, store=store
        )
        o = jnp.where(valid[:, 0], o, -jnp.inf)
        m = jnp.max(o)
        e = jnp.exp(o - m)
        s = jnp.sum(e)
        o0 = jnp.sum(jnp.where(first[:, 0], o, 0.0))
        losses = jnp.where(jax.lax.broadcasted_iota(jnp.int32, (rows,), 0) == r, m + jnp.log(s) - o0, losses)
        g = (e / s - jnp.where(first[:, 0], 1.0, 0.0))[:, None]  # d loss_r / d logits, (JP, 1)
        dwout = [dwout[c] + jnp.sum(h[c] * g, axis=0) for c in range(nb)]
        dz = [g * wout_ref[cols[c]][None, :] * slopes[-1][c] for c in range(nb)]
        for layer in range(n_layers - 1, 0, -1):
            w = w_refs[layer - 1]
            dzd = [d.astype(dtype) for d in dz]
            for c in range(nb):
                store_refs[2 * (layer - 1) + 1][rows_out, cols[c]] = dzd[c]
            db[layer - 1] = [db[layer - 1][c] + jnp.sum(dz[c], axis=0) for c in range(nb)]
            if layer > 1:
                below = slopes[layer - 2]
            else:  # silu'(z0) recomputed from the first layer's two loaded vectors
                below = [_silu(zc)[1] for zc in _first_layer(r, hxp_ref, ha_ref, hxn_ref, jp=jp, nb=nb, hb=hb)]
            dz = [
                sum(jnp.dot(dzd[c], w[cols[k], cols[c]].T, preferred_element_type=jnp.float32) for c in range(nb))
                * below[k]
                for k in range(nb)
            ]
        for c in range(nb):
            dha_ref[pl.ds(r, 1), cols[c]] = jnp.sum(dz[c], axis=0)[None, :]
            dhxp_ref[pl.ds(r, 1), cols[c]] = jnp.sum(jnp.where(first, dz[c], 0.0), axis=0)[None, :]
            dhxn_ref[:, cols[c]] += jnp.where(first, 0.0, dz[c])
        return losses, db, dwout

    zero_h = [jnp.zeros((hb,), jnp.float32) for _ in range(nb)]
    init = (jnp.zeros((rows,), jnp.float32), [list(zero_h) for _ in range(n_w)], list(zero_h))
    losses, db, dwout = jax.lax.fori_loop(0, rows, body, init)
    loss_ref[...] = losses
    for c in range(nb):
        dwout_ref[cols[c]] = dwout[c]
        for layer in range(n_w):
            db_refs[layer][cols[c]] = db[layer][c]


def _call(kernel_fn, inputs, outputs, n_layers, jp, tuning: Tuning, dtype, **kw):
    """Runs kernel_fn over programs of `rows` batch rows; outputs(rows) -> (out_shape, out_specs)."""
    batch, h = inputs[0].shape
    rows = min(tuning.rows, batch & -batch)  # a power of two that divides the batch
    hb = min(tuning.block, h)
    out_shape, out_specs = outputs(rows)
    full2, full1 = pl.BlockSpec((h, h), lambda g: (0, 0)), pl.BlockSpec((h,), lambda g: (0,))
    in_specs = (
        [pl.BlockSpec((rows, h), lambda g: (g, 0))] * 2
        + [pl.BlockSpec((jp, h), lambda g: (0, 0))]
        + [full2] * (n_layers - 1)
        + [full1] * (n_layers - 1)
        + [full1]
    )
    interpret = jax.default_backend() != "gpu"
    params = None if interpret or plgpu is None else plgpu.CompilerParams(num_warps=tuning.warps, num_stages=1)
    kernel = functools.partial(kernel_fn, n_layers=n_layers, jp=jp, nb=h // hb, hb=hb, rows=rows, dtype=dtype, **kw)
    return pl.pallas_call(
        kernel,
        grid=(batch // rows,),
        in_specs=in_specs,
        out_shape=out_shape,
        out_specs=out_specs,
        interpret=interpret,
        compiler_params=params,
        name=kernel_fn.__name__.strip("_"),
    )(*inputs)


def prepare(params: dict, hidden, x_pos, a, x_neg, dtype, backend: str = "triton"):
    """The XLA side: the factorised first layer and the weights in the matmul dtype.
    Returns (hxp (B, H), ha (B, H), hxn (JP, H) with row 0 and the padding zero), the hidden
    weights and biases, the output weight (H,) and bias ()."""
    p = params["params"]["mlp"]
    n_layers = len(hidden)
    f32 = jnp.float32
    hxp, ha, hxn = networks.first_layer(params, x_pos, a, x_neg, dtype)
    jp = padded_candidates(x_neg.shape[0], backend)
    hxn = jnp.pad(hxn, ((1, jp - 1 - x_neg.shape[0]), (0, 0)))
    ws = tuple(p[f"hidden_{i}"]["kernel"].astype(dtype) for i in range(1, n_layers))
    bs = tuple(p[f"hidden_{i}"]["bias"].astype(f32) for i in range(1, n_layers))
    return hxp, ha, hxn, ws, bs, p["out"]["kernel"][:, 0].astype(f32), p["out"]["bias"][0]


def critic_pair_logits(params: dict, hidden, x_pos, a, x_neg, dtype=jnp.float32, tuning: Tuning = Tuning()):
    """Logits (B, 1 + N) as networks.critic_pair_logits, from the forward kernel."""
    check_shapes(hidden)
    hxp, ha, hxn, ws, bs, wout, bout = prepare(params, hidden, x_pos, a, x_neg, jnp.dtype(dtype))
    return _logits(len(hidden), jnp.dtype(dtype), tuning, hxp, ha, hxn, ws, bs, wout)[:, : x_neg.shape[0] + 1] + bout


def _logits(n_layers, dtype, tuning, hxp, ha, hxn, ws, bs, wout):
    """(B, JP) logits without the output bias, from the forward kernel."""
    batch, jp = hxp.shape[0], hxn.shape[0]
    outputs = lambda rows: (  # noqa: E731
        jax.ShapeDtypeStruct((batch, jp), jnp.float32),
        pl.BlockSpec((rows, jp), lambda g: (g, 0)),
    )
    return _call(_forward_kernel, (hxp, ha, hxn, *ws, *bs, wout), outputs, n_layers, jp, tuning, dtype)


def infonce(params: dict, hidden, x_pos, a, x_neg, dtype=jnp.float32, tuning: Tuning = Tuning()):
    """Mean InfoNCE cross-entropy of the positive, with the fused forward+backward kernel."""
    check_shapes(hidden)
    dtype = jnp.dtype(dtype)
    if tuning.backend == "mgpu":
        mgpu.check(hidden, x_neg.shape[0], dtype)
    hxp, ha, hxn, ws, bs, wout, _ = prepare(params, hidden, x_pos, a, x_neg, dtype, tuning.backend)
    return _fused_loss((len(hidden), x_neg.shape[0] + 1, dtype.name, tuning), hxp, ha, hxn, ws, bs, wout)


def _grad_outputs(n_layers, batch, jp, h, dtype, rows):
    """The grad kernel's (out_shape, out_specs) for programs of `rows` rows."""
    programs = batch // rows
    shapes = (
        [(batch,), (batch, h), (batch, h), (programs, jp, h), (programs, h)]
        + [(programs, h)] * (n_layers - 1)
        + [(batch * jp, h)] * (2 * (n_layers - 1))
    )
    dtypes = [jnp.float32] * (5 + n_layers - 1) + [dtype] * (2 * (n_layers - 1))
    specs = (
        [
            pl.BlockSpec((rows,), lambda g: (g,)),
            pl.BlockSpec((rows, h), lambda g: (g, 0)),
            pl.BlockSpec((rows, h), lambda g: (g, 0)),
            pl.BlockSpec((None, jp, h), lambda g: (g, 0, 0)),
            pl.BlockSpec((None, h), lambda g: (g, 0)),
        ]
        + [pl.BlockSpec((None, h), lambda g: (g, 0))] * (n_layers - 1)
        + [pl.BlockSpec((rows * jp, h), lambda g: (g, 0))] * (2 * (n_layers - 1))
    )
    return [jax.ShapeDtypeStruct(s, d) for s, d in zip(shapes, dtypes)], specs


def _pair_sum(h, dz, dtype):
    """A hidden weight's gradient: sum over the pairs of h_{l-1}^T dz_l ((P, H) each), in f32, as dtype."""
    return jax.lax.dot_general(h, dz, (((0,), (0,)), ((), ())), preferred_element_type=jnp.float32).astype(dtype)


def _mgpu_grads(n_valid, tuning, hxp, ha, hxn, ws, bs, wout):
    """_fused_grads from the Mosaic GPU kernel and XLA's reductions of its bf16 pair tensors."""
    pair = mgpu_pairs(n_valid, tuning, hxp, ha, hxn, *mgpu_weights(ws, bs, wout))
    return mgpu_reduce(n_valid, pair, (hxp, ha, hxn))


def mgpu_pairs(n_valid, tuning: Tuning, hxp, ha, hxn, w_all, vecs):
    """mgpu.pair_grads with the tuning's rows, chunk, slots, warpgroups and store_h0."""
    return mgpu.pair_grads(
        hxp,
        ha,
        hxn,
        w_all,
        vecs,
        n_valid,
        rows=tuning.rows,
        kc=tuning.chunk,
        slots=tuning.slots,
        wgs=tuning.warpgroups,
        store_h0=tuning.store_h0,
    )


def mgpu_weights(ws, bs, wout):
    """The Mosaic GPU kernel's weights: w_all (4, H, H) = [W1, W2, W2^T, W1^T] (bfloat16:
    mgpu.check) and vecs (3, H) f32 = [b1, b2, wout]."""
    return jnp.stack([ws[0], ws[1], ws[1].T, ws[0].T]), jnp.stack([bs[0], bs[1], wout])


def mgpu_reduce(n_valid, pair, inputs=None):
    """XLA's half of the Mosaic GPU path: from mgpu.pair_grads' outputs (logits (B, JP) and
    the six (B * JP, H) bf16 pair tensors, h0 None if the kernel did not store it: then recomputed
    from `inputs` = the kernel's (hxp, ha, hxn)), the per-row losses (B,) and the gradients of their
    sum, as _fused_grads returns them."""
    logits, h0, h1, h2, dz1, dz2, dz0 = pair
    if h0 is None:
        h0 = mgpu.first_layer(*inputs)
    batch, jp = logits.shape
    o = logits[:, :n_valid]
    losses = jax.nn.logsumexp(o, axis=1) - o[:, 0]
    f32 = jnp.float32
    g = jnp.pad(jax.nn.softmax(o, axis=1), ((0, 0), (0, jp - n_valid))).at[:, 0].add(-1.0)
    dwout = jnp.einsum("bj,bjh->h", g, h2.reshape(*g.shape, -1), preferred_element_type=f32)
    dz0 = dz0.reshape(batch, jp, -1).astype(f32)
    positive = (jnp.arange(jp) == 0)[None, :, None]
    grads = (
        dz0[:, 0],
        dz0.sum(1),
        jnp.where(positive, 0.0, dz0).sum(0),
        (_pair_sum(h0, dz1, h0.dtype), _pair_sum(h1, dz2, h1.dtype)),
        (dz1.astype(f32).sum(0), dz2.astype(f32).sum(0)),
        dwout,
    )
    return losses, grads


def _fused_grads(static, hxp, ha, hxn, ws, bs, wout):
    """Per-row losses and the gradients of their sum with respect to every kernel input."""
    n_layers, n_valid, dtype, tuning = static
    dtype = jnp.dtype(dtype)
    if tuning.backend == "mgpu":
        return _mgpu_grads(n_valid, tuning, hxp, ha, hxn, ws, bs, wout)
    batch, h = hxp.shape
    jp = hxn.shape[0]
    outputs = functools.partial(_grad_outputs, n_layers, batch, jp, h, dtype)
    out = _call(_grad_kernel, (hxp, ha, hxn, *ws, *bs, wout), outputs, n_layers, jp, tuning, dtype, n_valid=n_valid)
    n_w = n_layers - 1
    losses, dha, dhxp, dhxn, dwout = out[:5]
    dbs, stores = out[5 : 5 + n_w], out[5 + n_w :]
    dws = tuple(_pair_sum(stores[2 * i], stores[2 * i + 1], ws[i].dtype) for i in range(n_w))
    grads = (dhxp, dha, dhxn.sum(0), dws, tuple(d.sum(0) for d in dbs), dwout.sum(0))
    return losses, grads


@functools.partial(jax.custom_vjp, nondiff_argnums=(0,))
def _fused_loss(static, hxp, ha, hxn, ws, bs, wout):
    n_layers, n_valid, dtype, tuning = static
    if tuning.backend == "mgpu":  # no forward-only kernel: the forward+backward one, its gradients unused
        return jnp.mean(_fused_grads(static, hxp, ha, hxn, ws, bs, wout)[0])
    logits = _logits(n_layers, jnp.dtype(dtype), tuning, hxp, ha, hxn, ws, bs, wout)[:, :n_valid]
    return -jnp.mean(jax.nn.log_softmax(logits, axis=-1)[:, 0])


def _fused_loss_fwd(static, hxp, ha, hxn, ws, bs, wout):
    losses, grads = _fused_grads(static, hxp, ha, hxn, ws, bs, wout)
    return jnp.mean(losses), grads


def _fused_loss_bwd(static, grads, ct):
    scale = ct / grads[0].shape[0]  # the loss is the mean over the batch's rows
    return jax.tree_util.tree_map(lambda g: (g * scale).astype(g.dtype), grads)


_fused_loss.defvjp(_fused_loss_fwd, _fused_loss_bwd)
