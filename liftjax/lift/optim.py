"""The decoder+critic optimiser: global-norm clipping, Adam, and a traced learning rate.

The learning rate is an argument of `apply`, not part of the optax chain, so cells with
different learning rates share one compiled program. A step whose loss or gradients are
not finite, or that would make a parameter non-finite, is skipped and flagged: a diverging
cell keeps finite parameters (and finite metrics) and never affects other cells.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax


def make(grad_clip: float | None) -> optax.GradientTransformation:
    parts = ([optax.clip_by_global_norm(grad_clip)] if grad_clip else []) + [optax.scale_by_adam()]
    return optax.chain(*parts)


def apply(tx, params, opt_state, grads, loss, lr):
    """(params, opt_state, finite) after one guarded step of size lr."""
    updates, new_state = tx.update(grads, opt_state, params)
    new_params = jax.tree_util.tree_map(lambda p, u: p - lr * u, params, updates)
    finite = jnp.isfinite(loss) & _all_finite(grads) & _all_finite(new_params)
    keep = lambda new, old: jax.tree_util.tree_map(lambda n, o: jnp.where(finite, n, o), new, old)  # noqa: E731
    return keep(new_params, params), keep(new_state, opt_state), finite


def _all_finite(tree) -> jax.Array:
    return jnp.all(jnp.asarray([jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(tree)]))
