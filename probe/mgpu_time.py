"""Temporary device probe: kernel-only time, glue time and reference check per Mosaic GPU tuning."""
import sys, time, jax, jax.numpy as jnp
from liftjax.lift import critic_mgpu as cm
from liftjax.lift import critic_kernel as ck


def inputs(C, B=256, seed=0):
    k = jax.random.split(jax.random.PRNGKey(seed), 8)
    hxp = jax.random.normal(k[0], (C, B, 256)); ha = jax.random.normal(k[1], (C, B, 256))
    hxn = jax.random.normal(k[2], (C, 64, 256)).at[:, 0].set(0).at[:, 51:].set(0)
    w1 = (jax.random.normal(k[3], (C, 256, 256)) / 16).astype(jnp.bfloat16)
    w2 = (jax.random.normal(k[4], (C, 256, 256)) / 16).astype(jnp.bfloat16)
    return hxp, ha, hxn, jnp.stack([w1, w2, w2.mT, w1.mT], 1), jax.random.normal(k[5], (C, 3, 256)) * 0.1


def timed(f, *a, n=5):
    jax.block_until_ready(f(*a)); t = time.perf_counter()
    for _ in range(n): out = f(*a)
    jax.block_until_ready(out); return (time.perf_counter() - t) / n


want = jax.jit(jax.vmap(lambda *a: cm.reference(*a, n_valid=51)))(*inputs(4))
big = inputs(400)
for spec in sys.argv[1:]:
    rows, kc, slots, wgs = map(int, spec.split(","))
    f = jax.jit(jax.vmap(lambda *a: cm.pair_grads(*a, n_valid=51, rows=rows, kc=kc, slots=slots, wgs=wgs)))
    try:
        got = f(*inputs(4))
    except Exception as e:  # noqa: BLE001
        print(spec, "error", str(e)[:300], flush=True); continue
    fin = lambda w: jnp.where(jnp.isfinite(w), w.astype(jnp.float32), 0.0)  # noqa: E731
    errs = [float(jnp.max(jnp.abs(fin(g) - fin(w))) / float(jnp.max(jnp.abs(fin(w)))))
            for g, w in zip(got, want)]
    t = timed(f, *big)
    tune = ck.Tuning(rows=rows, backend="mgpu", chunk=kc, slots=slots, warpgroups=wgs)
    glue = jax.jit(jax.vmap(lambda *a: ck._mgpu_grads(51, tune, a[0], a[1], a[2], (a[3][0], a[3][1]),
                                                      (a[4][0], a[4][1]), a[4][2])))
    tg = timed(glue, *big)
    print(f"{spec}: kernel {2 * t / 400 * 1e3:.4f} ms/cell-step, kernel+glue {2 * tg / 400 * 1e3:.4f}, "
          f"max rel err vs contract {max(errs):.2e}", flush=True)
