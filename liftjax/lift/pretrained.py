"""A pre-trained decoder and critic with their feature normaliser: run, save and load.

`training_set` builds the pre-training set (recorded windows + KNN augmentations of every
training person; target and validation people held out) with its normaliser fitted on the
training set; `run` pre-trains on it. The checkpoint (liftjax.checkpoints layout) holds params and normaliser;
its meta.json records the data source (and whether it was synthetic), the split, the sample
counts and the validation MAE per epoch.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import jax
import numpy as np

from liftjax import checkpoints, emg
from liftjax.emg import pretraining_set
from liftjax.errors import UserError
from liftjax.lift.losses import LossConfig
from liftjax.lift.pretrain import PretrainConfig, init_params, make_pretrain


@dataclasses.dataclass(frozen=True)
class Pretrained:
    params: dict
    normalizer: emg.Normalizer
    meta: dict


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


def _keys(seed: int):
    """(augmentation key, training key) of a pre-training seed."""
    return jax.random.split(jax.random.PRNGKey(seed))


def training_set(data: emg.EMGData, split, seed: int, n_augment: int):
    """The PretrainingSet that `run` with this seed trains on (built identically every time)."""
    return pretraining_set.build(_keys(seed)[0], data, split, n_augment)


def loss_meta(loss: LossConfig) -> dict:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(loss).items()}


def loss_of(meta: dict) -> LossConfig:
    """The LossConfig (network sizes, dtype, dropout) a checkpoint's meta.json records."""
    loss = meta["loss"]
    return LossConfig(**{**loss, "hidden": tuple(loss["hidden"]), "pt_weights": tuple(loss["pt_weights"])})


def tree(params, normalizer) -> dict:
    """The arrays a checkpoint of decoders holds: params and the normaliser (this module's
    checkpoints, and a sweep's saved decoders with leading axes on the params)."""
    return {"params": params, "normalizer": {"mean": np.asarray(normalizer.mean), "std": np.asarray(normalizer.std)}}


def template(loss: LossConfig, lead: tuple = ()) -> dict:
    """`tree`'s structure and shapes for networks of `loss`, the params with `lead` leading axes."""
    shapes = jax.eval_shape(lambda: init_params(jax.random.PRNGKey(0), loss))
    params = jax.tree_util.tree_map(lambda s: np.zeros(lead + s.shape, np.float32), shapes)
    return tree(params, emg.Normalizer(np.zeros(8, np.float32), np.zeros(8, np.float32)))


def normalizer_of(restored: dict) -> emg.Normalizer:
    """The normaliser of a restored `tree`."""
    return emg.Normalizer(np.asarray(restored["normalizer"]["mean"]), np.asarray(restored["normalizer"]["std"]))


def save(path, pre: Pretrained) -> Path:
    return checkpoints.write(path, tree(pre.params, pre.normalizer), pre.meta)


def load(path, loss: LossConfig | None = None) -> Pretrained:
    """A pre-trained checkpoint; with `loss`, its network sizes must match."""

    def check(meta):
        if loss is not None and list(meta["loss"]["hidden"]) != list(loss.hidden):
            raise UserError(
                f"pre-trained checkpoint {path} has hidden sizes {meta['loss']['hidden']}, "
                f"the config asks for {list(loss.hidden)}"
            )

    restored, meta = checkpoints.read(path, "pre-trained", ("loss", "data"), lambda m: template(loss_of(m)), check)
    return Pretrained(restored["params"], normalizer_of(restored), meta)
