"""Decoder checkpoints: a pre-trained (or fine-tuned) decoder and critic with their normaliser.

The layout is liftjax.checkpoints': params and normaliser arrays, meta.json with the LossConfig
(`loss`) and the data source. `tree`/`template` are also the layout of a sweep's saved decoders
(liftjax.sweep.decoders), whose params carry leading axes.
"""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np

from liftjax import checkpoints, emg
from liftjax.errors import UserError
from liftjax.lift.losses import LossConfig
from liftjax.lift.networks import init_params
from liftjax.lift.pretraining import Pretrained


def loss_of(meta: dict) -> LossConfig:
    """The LossConfig (network sizes, dtype, dropout) a checkpoint's meta.json records."""
    loss = meta["loss"]
    return LossConfig(**{**loss, "hidden": tuple(loss["hidden"]), "pt_weights": tuple(loss["pt_weights"])})


def tree(params, normalizer) -> dict:
    """The arrays a checkpoint holds: params and the normaliser."""
    return {"params": params, "normalizer": {"mean": np.asarray(normalizer.mean), "std": np.asarray(normalizer.std)}}


def template(loss: LossConfig, lead: tuple = (), normalizer_lead: tuple = ()) -> dict:
    """`tree`'s structure and shapes for networks of `loss`, the params with `lead` leading axes,
    the normaliser with `normalizer_lead`."""
    shapes = jax.eval_shape(lambda: init_params(jax.random.PRNGKey(0), loss))
    params = jax.tree_util.tree_map(lambda s: np.zeros(lead + s.shape, np.float32), shapes)
    zeros = np.zeros(normalizer_lead + (8,), np.float32)
    return tree(params, emg.Normalizer(zeros, zeros))


def normalizer_of(restored: dict) -> emg.Normalizer:
    """The normaliser of a restored `tree`."""
    return emg.Normalizer(np.asarray(restored["normalizer"]["mean"]), np.asarray(restored["normalizer"]["std"]))


def save(path, pre: Pretrained) -> Path:
    return checkpoints.write(path, tree(pre.params, pre.normalizer), pre.meta)


def load(path, loss: LossConfig | None = None) -> Pretrained:
    """A decoder checkpoint; with `loss`, its network sizes must match."""

    def check(meta):
        if loss is not None and list(meta["loss"]["hidden"]) != list(loss.hidden):
            raise UserError(
                f"pre-trained checkpoint {path} has hidden sizes {meta['loss']['hidden']}, "
                f"the config asks for {list(loss.hidden)}"
            )

    restored, meta = checkpoints.read(path, "pre-trained", ("loss", "data"), lambda m: template(loss_of(m)), check)
    return Pretrained(restored["params"], normalizer_of(restored), meta)
