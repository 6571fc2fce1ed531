"""Contrastive pre-training of decoder and critic on labelled EMG (paper section 2.3).

`make_pretrain(cfg)` returns a pure `pretrain(key, train_x, train_y, val_x, val_y)` ->
(params, history) over normalised features: Adam, `epochs` passes over a fresh permutation each,
keeping the parameters of the epoch with the best validation MAE of the decoder's mode
(`select="best"`, the paper's text) or of the last epoch (`"last"`, the original code's). The
validation MAE is the deterministic decoder's (no dropout), as Lightning validates in eval mode.
`training_set` builds the labelled set of a split and `run` pre-trains on it (its meta records
the data, split, counts and validation MAE per epoch); liftjax.lift.checkpoint saves and loads it.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from liftjax import emg
from liftjax.emg import pretraining_set
from liftjax.keys import key
from liftjax.lift import optim
from liftjax.lift.losses import LossConfig, bc_loss, pretrain_loss
from liftjax.lift.networks import build, decode, init_params


@dataclasses.dataclass(frozen=True)
class PretrainConfig:
    epochs: int = key(50, "pre-training epochs", name="pretrain_epochs", low=1, pretrain="always")
    learning_rate: float = key(3e-4, "pre-training learning rate", name="pretrain_lr", low=0.0, pretrain="always")
    batch_size: int = key(128, "pre-training batch size", name="pretrain_batch_size", low=1, pretrain="always")
    select: str = key(
        "best",
        "the pre-trained decoder: best (the epoch of the best validation MAE) or last (the last epoch, the original's)",
        name="pretrain_select",
        choices=("best", "last"),
        pretrain="off_default",
    )
    objective: str = key(
        "contrastive",
        "the pre-training loss: contrastive (InfoNCE, prior and likelihood: the paper's and pretrain_mi.py's) or "
        "bc (behaviour cloning, the original's pretrain.py: smooth L1 on the mode + 0.1 (std - 0.5)^2)",
        name="pretrain_loss",
        choices=("contrastive", "bc"),
        pretrain="off_default",
    )
    grad_clip: float | None = 2.0
    loss: LossConfig = LossConfig()


@struct.dataclass
class PretrainHParams:
    """Pre-training's traced hyperparameters, arrays (a leading axis for a batch of cells):
    what a pre-training sweep vmaps over."""

    lr: jax.Array
    dropout: jax.Array
    pt_weights: tuple  # (MI, KL, SL) weights


@dataclasses.dataclass(frozen=True)
class Pretrained:
    params: dict
    normalizer: emg.Normalizer
    meta: dict


def make_pretrain(cfg: PretrainConfig):
    """pretrain(key, train_x, train_y, val_x, val_y, hp=None) -> (params, history); `hp`
    (PretrainHParams, traced) replaces cfg's learning rate, dropout and pt_weights."""
    tx = optim.make(cfg.grad_clip)

    def pretrain(key, train_x, train_y, val_x, val_y, hp: PretrainHParams | None = None):
        lr, loss_cfg = cfg.learning_rate, cfg.loss
        if hp is not None:
            lr = hp.lr
            loss_cfg = dataclasses.replace(loss_cfg, dropout=hp.dropout, pt_weights=tuple(hp.pt_weights))
        decoder, _ = build(loss_cfg)

        def step(carry, batch):
            params, opt_state, key = carry
            key, k_neg, k_loss = jax.random.split(key, 3)
            x, y = batch
            if cfg.objective == "bc":
                loss_fn = lambda p: bc_loss(p, decoder, x, y, k_loss)  # noqa: E731
            else:
                x_neg = x[jax.random.randint(k_neg, (loss_cfg.n_negatives,), 0, x.shape[0])]
                loss_fn = lambda p: pretrain_loss(p, decoder, loss_cfg, x, y, x_neg, k_loss)  # noqa: E731
            (loss, parts), grads = jax.value_and_grad(loss_fn, has_aux=True)(params)
            params, opt_state, _ = optim.apply(tx, params, opt_state, grads, loss, lr)
            return (params, opt_state, key), dict(parts, loss=loss)

        n_batches = train_x.shape[0] // cfg.batch_size
        k_init, k_loop = jax.random.split(key)
        params = init_params(k_init, loss_cfg, train_x.shape[1])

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


def _keys(seed: int):
    """(augmentation key, training key) of a pre-training seed."""
    return jax.random.split(jax.random.PRNGKey(seed))


def training_key(seed: int) -> jax.Array:
    """The key `run` trains with for a pre-training seed."""
    return _keys(seed)[1]


def training_set(data: emg.EMGData, split, seed: int, n_augment: int, distribution: str = "uniform"):
    """The PretrainingSet that `run` with this seed trains on (built identically every time)."""
    return pretraining_set.build(_keys(seed)[0], data, split, n_augment, distribution)


def loss_meta(loss: LossConfig) -> dict:
    """A LossConfig as JSON (a checkpoint's meta.json `loss`)."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(loss).items()}


def run(data: emg.EMGData, split, ps, cfg: PretrainConfig, seed: int, n_augment: int) -> Pretrained:
    """Pre-trains on ps = training_set(data, split, seed, n_augment)."""
    key_train = _keys(seed)[1]
    norm = ps.normalizer
    t0 = time.perf_counter()
    params, history = jax.block_until_ready(
        jax.jit(make_pretrain(cfg))(key_train, norm(ps.train_x), ps.train_y, norm(ps.val_x), ps.val_y)
    )
    seconds = time.perf_counter() - t0
    meta = {
        "data": data.source,
        "synthetic": data.synthetic,
        "seed": seed,
        "split": dataclasses.asdict(split),
        "counts": ps.counts(),
        "n_augment": n_augment,
        "loss": loss_meta(cfg.loss),
        "epochs": cfg.epochs,
        "learning_rate": cfg.learning_rate,
        "batch_size": cfg.batch_size,
        "best_val_mae": float(history["best_val_mae"]),
        "val_mae": np.asarray(history["val_mae"]).round(5).tolist(),
        "seconds": seconds,
        "device": jax.devices()[0].device_kind,
    }
    return Pretrained(params, norm, meta)
