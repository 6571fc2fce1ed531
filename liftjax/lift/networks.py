"""The EMG decoder Q(a|x) and the critic f(x, a) (paper section 2, appendix A.3).

Decoder: MLP (3 x 256 SiLU) -> mean and log-std (clipped to [-20, 2]) of a Normal squashed
by tanh onto [-1, 1]^3; the decoded action is its mode tanh(mean). With `dropout` > 0 and a key
given to its call, dropout of that rate follows each hidden layer's Dense, before its SiLU (the
original's placement); without a key it is the deterministic network. Critic: MLP (3 x 256 SiLU)
on concat(x, a) -> scalar. Its first layer is kept as separate x and a blocks so the InfoNCE
pair grid W_x x'_j + W_a a_i + b can be formed without materialising concat(x'_j, a_i).
"""

from __future__ import annotations

from typing import Sequence

import distrax
import jax
import jax.numpy as jnp
from flax import linen as nn

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0
ACTION_SIZE = 3


def may_drop(rate) -> bool:
    """Whether a dropout rate may drop: a number above 0, or a traced rate (whose value is unknown)."""
    return not isinstance(rate, (int, float)) or rate > 0


class MLP(nn.Module):
    hidden: Sequence[int]
    out: int
    dtype: jnp.dtype = jnp.float32  # matmul input dtype (bfloat16 for the fast path)
    dropout: float = 0.0  # rate after each hidden Dense (before its SiLU) where a key is given

    @nn.compact
    def __call__(self, x, key=None):
        drop = key is not None and may_drop(self.dropout)
        keys = jax.random.split(key, len(self.hidden)) if drop else [None] * len(self.hidden)
        for i, (h, k) in enumerate(zip(self.hidden, keys)):
            x = nn.Dense(h, dtype=self.dtype, name=f"hidden_{i}")(x)
            if drop:
                keep = jax.random.bernoulli(k, 1.0 - self.dropout, x.shape)
                x = jnp.where(keep, x / (1.0 - self.dropout), 0.0).astype(x.dtype)
            x = nn.silu(x)
        return nn.Dense(self.out, dtype=self.dtype, name="out")(x).astype(jnp.float32)


class Decoder(nn.Module):
    """x (..., 8) -> (mean, log_std), each (..., 3); `key`: a dropout draw (None: none)."""

    hidden: Sequence[int] = (256, 256, 256)
    dtype: jnp.dtype = jnp.float32
    dropout: float = 0.0

    @nn.compact
    def __call__(self, x, key=None):
        out = MLP(self.hidden, 2 * ACTION_SIZE, self.dtype, self.dropout, name="mlp")(x, key)
        mean, log_std = jnp.split(out, 2, axis=-1)
        return mean, jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)


def squashed_normal(mean, log_std) -> distrax.Distribution:
    """Q(a|x): tanh-squashed diagonal Normal on [-1, 1]^3."""
    base = distrax.MultivariateNormalDiag(mean, jnp.exp(log_std))
    return distrax.Transformed(base, distrax.Block(distrax.Tanh(), ndims=1))


def gaussian_entropy(log_std) -> jax.Array:
    """Closed-form entropy of the pre-tanh Normal, summed over the 3 dims."""
    return jnp.sum(log_std + 0.5 * jnp.log(2 * jnp.pi * jnp.e), axis=-1)


class Critic(nn.Module):
    """f(x, a): x (..., 8), a (..., 3) -> (...,)."""

    hidden: Sequence[int] = (256, 256, 256)
    dtype: jnp.dtype = jnp.float32

    def setup(self):
        self.mlp = MLP(self.hidden, 1, self.dtype)

    def __call__(self, x, a):
        return self.mlp(jnp.concatenate([x, a], axis=-1))[..., 0]


def critic_pair_logits(params: dict, hidden: Sequence[int], x_pos, a, x_neg, dtype=jnp.float32):
    """InfoNCE logits (B, 1 + N): column 0 is f(x_i, a_i), column 1 + j is f(x'_j, a_i).

    x_pos (B, 8), a (B, 3), x_neg (N, 8). The first layer is factorised: W_x x + W_a a + b
    with the (B, 1 + N, H) grid formed by broadcasting; XLA keeps that grid in memory.
    Matmul inputs are `dtype` (bfloat16 for the fast path); products accumulate and biases add
    in float32, so the bias gradients (sums over all B (1 + N) pairs) are float32 sums.
    """
    p = params["params"]["mlp"]
    hx_pos, ha, hx_neg = first_layer(params, x_pos, a, x_neg, dtype)
    grid = jnp.concatenate([hx_pos[:, None], jnp.broadcast_to(hx_neg[None], (a.shape[0],) + hx_neg.shape)], 1)
    h = nn.silu(grid + ha[:, None, :])
    for i in range(1, len(hidden)):
        h = nn.silu(dense(h, p[f"hidden_{i}"]["kernel"], dtype) + p[f"hidden_{i}"]["bias"])
    return (dense(h, p["out"]["kernel"], dtype) + p["out"]["bias"])[..., 0]


def dense(h, kernel, dtype):
    """h @ kernel with matmul inputs in `dtype` and float32 accumulation."""
    return jnp.dot(h.astype(dtype), kernel.astype(dtype), preferred_element_type=jnp.float32)


def first_layer(params: dict, x_pos, a, x_neg, dtype=jnp.float32):
    """The critic's factorised first layer (float32): W_x x_pos (B, H), W_a a + b0 (B, H) and
    W_x x_neg (N, H); the pair (i, j) pre-activation is the sum of a row of each."""
    p = params["params"]["mlp"]
    k0, b0 = p["hidden_0"]["kernel"], p["hidden_0"]["bias"]
    n_x = x_pos.shape[-1]
    return dense(x_pos, k0[:n_x], dtype), dense(a, k0[n_x:], dtype) + b0, dense(x_neg, k0[:n_x], dtype)


def build(loss) -> tuple[Decoder, Critic]:
    """(Decoder, Critic) of a LossConfig's sizes, matmul dtype and dropout."""
    dtype = jnp.dtype(loss.matmul_dtype)
    return Decoder(tuple(loss.hidden), dtype, loss.dropout), Critic(tuple(loss.hidden), dtype)


def init_params(key, loss, n_features: int = 8) -> dict:
    """{"decoder", "critic"} parameters for networks of a LossConfig."""
    decoder, critic = build(loss)
    kd, kc = jax.random.split(key)
    return {
        "decoder": decoder.init(kd, jnp.zeros((1, n_features))),
        "critic": critic.init(kc, jnp.zeros((1, n_features)), jnp.zeros((1, 3))),
    }


def decode(decoder, params, x, key=None):
    """The decoded action (mode) tanh(mean) for features x (..., 8); `key`: with the decoder's
    dropout drawn from it (the original's rollouts: its decoder stays in train mode), else without."""
    return jnp.tanh(decoder.apply(params["decoder"], x, key)[0])
