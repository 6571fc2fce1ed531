"""A decoder ready to use: its parameters, the feature normaliser it was trained with, and its sizes.

`Decoder(features)` maps raw MAV features (..., 8), as `liftjax.emg` windows them, to the decoded
3-DOF actions (..., 3) in [-1, 1] (the mode tanh(mean), deterministic: no dropout);
`distribution(features)` gives Q(a|x) itself. `params` holds the decoder's and the critic's
parameters (the critic is what a further LIFT session trains on). Made from a pre-training
checkpoint (`from_pretrained`) or a sweep's saved decoders (`liftjax.sweep.decoders.load`).
"""

from __future__ import annotations

import dataclasses
import functools

import distrax
import jax
import numpy as np

from liftjax import emg
from liftjax.errors import UserError
from liftjax.lift.losses import LossConfig
from liftjax.lift.networks import build, decode, squashed_normal

N_FEATURES = 8


@dataclasses.dataclass(frozen=True)
class Decoder:
    params: dict  # {"decoder": ..., "critic": ...}
    normalizer: emg.Normalizer
    loss: LossConfig  # the network sizes and matmul dtype it was trained with
    meta: dict  # where it comes from: the checkpoint, the cell's config, the session

    def __call__(self, features) -> np.ndarray:
        """Decoded actions (..., 3) of raw features (..., 8)."""
        return np.asarray(_mode(build(self.loss)[0], self.params, self._normalised(features)))

    def distribution(self, features) -> distrax.Distribution:
        """Q(a|x) of raw features (..., 8): the tanh-squashed Normal whose mode `__call__` gives."""
        mean, log_std = build(self.loss)[0].apply(self.params["decoder"], self._normalised(features))
        return squashed_normal(mean, log_std)

    def _normalised(self, features) -> np.ndarray:
        x = np.asarray(features, np.float32)
        if x.ndim < 1 or x.shape[-1] != N_FEATURES:
            raise UserError(f"features of shape {x.shape}: expected (..., {N_FEATURES}), one MAV value per channel")
        return self.normalizer(x)

    @property
    def pretrained_on(self) -> str:
        """The EMG its pre-training read: "synthetic" (liftjax's stand-in) or the dataset's path."""
        if "synthetic" in self.meta:  # a pre-training checkpoint's meta
            return "synthetic" if self.meta["synthetic"] else str(self.meta.get("data"))
        data = self.meta["config"].get("data") if "config" in self.meta else self.meta.get("data", "")
        return "synthetic" if data is None or str(data).startswith("synthetic") else str(data)

    def warn_if_synthetic(self, what: str) -> str | None:
        """A warning where this decoder, pre-trained on the synthetic stand-in, decodes `what`
        (recorded EMG); None where it was pre-trained on recordings."""
        if self.pretrained_on != "synthetic":
            return None
        return (
            f"warning: {self.meta['checkpoint']} was pre-trained on synthetic EMG (liftjax's stand-in), and decodes "
            f"{what}, recorded EMG: its actions say little about a real decoder (pre-train with data=PATH)"
        )

    @classmethod
    def from_pretrained(cls, path) -> "Decoder":
        """The decoder of a pre-training checkpoint (a sweep's OUT/pretrained/HASH)."""
        from liftjax.lift import checkpoint

        pre = checkpoint.load(path)
        return cls(pre.params, pre.normalizer, checkpoint.loss_of(pre.meta), {"checkpoint": str(path), **pre.meta})


@functools.partial(jax.jit, static_argnums=0)
def _mode(decoder, params, x):
    return decode(decoder, params, x)
