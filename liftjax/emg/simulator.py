"""KNN feature interpolation (paper eq. 14-18): the augmentation and the EMG simulator.

For an action a (3,), the k nearest of the 7 class actions (0.8 x the unit directions) are
found, one recorded feature vector of each of those classes is drawn at random, and the
result is their inverse-distance weighted sum, w_j = 1 / (d_j + eps), normalised.
Pure JAX: jit-able and vmap-able over people (banks) and keys.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from liftjax.emg.dataset import CLASS_ACTIONS, N_CLASSES, Person

K_NEAREST = 3
EPSILON = 1e-5


@struct.dataclass
class FeatureBank:
    """One person's recorded features grouped by class: features (7, n_max, 8), counts (7,).

    Rows past counts[c] are padding and never drawn. Banks padded to the same n_max stack
    into a batch of users (leading axis) for vmap.
    """

    features: jax.Array
    counts: jax.Array


def feature_bank(person: Person, n_max: int | None = None, normalize=None) -> FeatureBank:
    """Groups a person's windows by class (optionally normalised by a `Normalizer`)."""
    feats = person.features if normalize is None else normalize(person.features)
    counts = np.bincount(person.labels, minlength=N_CLASSES)
    n_max = int(n_max or counts.max())
    if counts.max() > n_max:
        raise ValueError(f"{person.name}: {counts.max()} windows in a class exceed n_max={n_max}")
    out = np.zeros((N_CLASSES, n_max, feats.shape[1]), np.float32)
    for c in range(N_CLASSES):
        rows = feats[person.labels == c]
        out[c, : len(rows)] = rows
    return FeatureBank(jnp.asarray(out), jnp.asarray(counts, jnp.int32))


def stack_banks(banks: list[FeatureBank]) -> FeatureBank:
    """A batch of banks (same n_max) as one FeatureBank with a leading user axis."""
    return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *banks)


def neighbour_weights(actions: jax.Array, k: int = K_NEAREST, eps: float = EPSILON):
    """Classes (n, k) of the k nearest class actions and their normalised weights (n, k)."""
    d = jnp.linalg.norm(actions[:, None, :] - jnp.asarray(CLASS_ACTIONS)[None], axis=-1)  # (n, 7)
    neg_d, classes = jax.lax.top_k(-d, k)
    w = 1.0 / (-neg_d + eps)
    return classes, w / w.sum(-1, keepdims=True)


def simulate(
    key: jax.Array, bank: FeatureBank, actions: jax.Array, k: int = K_NEAREST, eps: float = EPSILON
) -> jax.Array:
    """EMG features (n, 8) for intended actions (n, 3) of the person in `bank`."""
    classes, w = neighbour_weights(actions, k, eps)
    u = jax.random.uniform(key, classes.shape)
    rows = jnp.minimum((u * bank.counts[classes]).astype(jnp.int32), bank.counts[classes] - 1)
    picked = bank.features[classes, rows]  # (n, k, 8)
    return jnp.einsum("nk,nkf->nf", w, picked)


AUGMENT_DISTRIBUTIONS = ("uniform", "normal")


def augment(key: jax.Array, bank: FeatureBank, n: int, distribution: str = "uniform") -> tuple[jax.Array, jax.Array]:
    """n augmented (features (n, 8), actions (n, 3)), the actions uniform in [-1, 1]^3 or, as the
    original's `augmentation_distribution: normal`, N(0, 0.5^2) clipped to [-1, 1]."""
    a_key, s_key = jax.random.split(key)
    if distribution == "normal":
        actions = jnp.clip(0.5 * jax.random.normal(a_key, (n, 3)), -1.0, 1.0)
    else:
        actions = jax.random.uniform(a_key, (n, 3), minval=-1.0, maxval=1.0)
    return simulate(s_key, bank, actions), actions
