"""A fine-tuning program's pre-trained start (its decoder and labelled set), pre-trained once per hash.

The pre-trained decoder is cached in OUT/pretrained/HASH (HASH: the program's `pretrain_hash`,
of the keys the pre-training reads); `reuse` names another sweep folder whose cache is tried first.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax.numpy as jnp

from liftjax.lift import checkpoint, pretraining
from liftjax.lift.finetune import Start


def load_or_train(
    prepared, out_dir: Path, echo=print, reuse: Path | None = None
) -> tuple[Start, pretraining.Pretrained]:
    """(Start, the pre-trained decoder with its normaliser; its meta names the cache) of a
    programs.Prepared: loaded from the cache, or pre-trained and cached."""
    prog = prepared.program
    data, split, ps = prepared.labelled
    cache = Path(out_dir) / "pretrained" / prog.pretrain_hash
    if reuse is not None:
        if (Path(reuse) / "pretrained" / prog.pretrain_hash / "meta.json").is_file():
            cache = Path(reuse) / "pretrained" / prog.pretrain_hash
        else:
            echo(f"{reuse} holds no pre-trained decoder of this pre-training ({prog.pretrain_hash}): pre-training")
    if (cache / "meta.json").is_file():
        pre = checkpoint.load(cache, prog.finetune.loss)
        echo(f"pre-trained decoder loaded from {cache} (val MAE {pre.meta['best_val_mae']:.4f})")
    else:
        echo(f"pre-training on {data.source} ({prog.pretrain.epochs} epochs)...")
        pre = pretraining.run(data, split, ps, prog.pretrain, prog.static["pretrain_seed"], prog.static["n_augment"])
        checkpoint.save(cache, pre)
        echo(f"pre-trained in {pre.meta['seconds']:.1f} s, val MAE {pre.meta['best_val_mae']:.4f} -> {cache}")
    norm = pre.normalizer
    first = Start(pre.params, jnp.asarray(norm(ps.train_x), jnp.float32), jnp.asarray(ps.train_y, jnp.float32))
    return first, dataclasses.replace(pre, meta={**pre.meta, "cache": str(cache)})
