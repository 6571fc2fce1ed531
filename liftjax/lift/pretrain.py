"""Contrastive pre-training of decoder and critic on labelled EMG (paper section 2.3).

`make_pretrain(cfg)` returns a pure `pretrain(key, train_x, train_y, val_x, val_y)` ->
(params, history): Adam (lr 3e-4), batch 128, `epochs` passes over a fresh permutation each,
keeping the parameters of the epoch with the best validation MAE of the decoder's mode
(`select="best"`, the paper's text) or of the last epoch (`"last"`, the original code's; it keeps
no checkpoint). The validation MAE is the deterministic decoder's (no dropout), as Lightning
validates in eval mode. Features must already be normalised.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from liftjax.keys import key
from liftjax.lift import optim
from liftjax.lift.losses import LossConfig, pretrain_loss
from liftjax.lift.networks import Critic, Decoder


@dataclasses.dataclass(frozen=True)
class PretrainConfig:
    epochs: int = key(50, "pre-training epochs", name="pretrain_epochs", low=1)
    learning_rate: float = key(3e-4, "pre-training learning rate", name="pretrain_lr", low=0.0)
    batch_size: int = key(128, "pre-training batch size", name="pretrain_batch_size", low=1)
    select: str = key(
        "best",
        "the pre-trained decoder: best (the epoch of the best validation MAE) or last (the last epoch, the original's)",
        name="pretrain_select",
        choices=("best", "last"),
    )
    grad_clip: float | None = 2.0
    loss: LossConfig = LossConfig()


def networks(loss: LossConfig):
    dtype = jnp.dtype(loss.matmul_dtype)
    return Decoder(tuple(loss.hidden), dtype, loss.dropout), Critic(tuple(loss.hidden), dtype)


def init_params(key, loss: LossConfig, n_features: int = 8) -> dict:
    decoder, critic = networks(loss)
    kd, kc = jax.random.split(key)
    return {
        "decoder": decoder.init(kd, jnp.zeros((1, n_features))),
        "critic": critic.init(kc, jnp.zeros((1, n_features)), jnp.zeros((1, 3))),
    }


def decode(decoder, params, x, key=None):
    """The decoded action (mode) tanh(mean) for features x (..., 8); `key`: with the decoder's
    dropout drawn from it (the original's rollouts: its decoder stays in train mode), else without."""
    return jnp.tanh(decoder.apply(params["decoder"], x, key)[0])


def make_pretrain(cfg: PretrainConfig):
    decoder, _ = networks(cfg.loss)
    tx = optim.make(cfg.grad_clip)

    def step(carry, batch):
        params, opt_state, key = carry
        key, k_neg, k_loss = jax.random.split(key, 3)
        x, y = batch
        x_neg = x[jax.random.randint(k_neg, (cfg.loss.n_negatives,), 0, x.shape[0])]
        (loss, parts), grads = jax.value_and_grad(pretrain_loss, has_aux=True)(
            params, decoder, cfg.loss, x, y, x_neg, k_loss
        )
        params, opt_state, _ = optim.apply(tx, params, opt_state, grads, loss, cfg.learning_rate)
        return (params, opt_state, key), dict(parts, loss=loss)

    def pretrain(key, train_x, train_y, val_x, val_y):
        n_batches = train_x.shape[0] // cfg.batch_size
        k_init, k_loop = jax.random.split(key)
        params = init_params(k_init, cfg.loss, train_x.shape[1])

        def epoch(carry, key):
            params, opt_state, best, best_mae = carry
            k_perm, k_steps = jax.random.split(key)
            idx = jax.random.permutation(k_perm, train_x.shape[0])[: n_batches * cfg.batch_size]
            idx = idx.reshape(n_batches, cfg.batch_size)
            (params, opt_state, _), parts = jax.lax.scan(
                step, (params, opt_state, k_steps), (train_x[idx], train_y[idx])
            )
            mae = jnp.mean(jnp.abs(decode(decoder, params, val_x) - val_y))
            better = mae < best_mae
            best = jax.tree_util.tree_map(lambda n, o: jnp.where(better, n, o), params, best)
            log = {k: v.mean() for k, v in parts.items()}
            log["val_mae"] = mae
            return (params, opt_state, best, jnp.minimum(mae, best_mae)), log

        carry = (params, tx.init(params), params, jnp.inf)
        (last, _, best, best_mae), history = jax.lax.scan(epoch, carry, jax.random.split(k_loop, cfg.epochs))
        if cfg.select == "last":
            return last, dict(history, best_val_mae=history["val_mae"][-1])
        return best, dict(history, best_val_mae=best_mae)

    return pretrain
