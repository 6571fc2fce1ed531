"""Temporary device check: the Mosaic GPU kernel against its jnp contract, 4 cells vmapped."""
import time, jax, jax.numpy as jnp
from liftjax.lift import critic_mgpu as cm
C, B = 4, 256
k = jax.random.split(jax.random.PRNGKey(0), 8)
hxp = jax.random.normal(k[0], (C, B, 256)); ha = jax.random.normal(k[1], (C, B, 256))
hxn = jax.random.normal(k[2], (C, 64, 256)).at[:, 0].set(0).at[:, 51:].set(0)
w1 = (jax.random.normal(k[3], (C, 256, 256)) / 16).astype(jnp.bfloat16)
w2 = (jax.random.normal(k[4], (C, 256, 256)) / 16).astype(jnp.bfloat16)
w_all = jnp.stack([w1, w2, w2.mT, w1.mT], 1)
vecs = jax.random.normal(k[5], (C, 3, 256)) * 0.1
args = (hxp, ha, hxn, w_all, vecs)
t = time.perf_counter()
got = jax.block_until_ready(jax.jit(jax.vmap(lambda *a: cm.pair_grads(*a, n_valid=51)))(*args))
print("compile+first", time.perf_counter() - t, flush=True)
want = jax.jit(jax.vmap(lambda *a: cm.reference(*a, n_valid=51)))(*args)
names = "logits h0 h1 h2 dz1 dz2 dz0".split()
for n, g, w in zip(names, got, want):
    g, w = g.astype(jnp.float32), w.astype(jnp.float32)
    fin = jnp.isfinite(w)
    err = jnp.max(jnp.where(fin, jnp.abs(g - w), 0)) / jnp.max(jnp.where(fin, jnp.abs(w), 0))
    print(n, "max rel err", float(err), "nan", int(jnp.sum(jnp.isnan(g))), flush=True)
