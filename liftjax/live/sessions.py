"""LIFT session updates between blocks of live use.

While the decoder runs on a stream, each decoded action drives liftjax's FetchReach (the user's
environment: an episode of the cell's `episode_length` windows, then a reset), and each window's
normalised features and the environment's observation before that action are recorded. After a
block of `block` windows, `SessionUpdate.run` applies one LIFT session to it, as `finetune` does after
a rollout: the cell's schedule of Adam steps (upsampled: min(max_steps, epochs x ceil(max(M,
block) / batch_size))) on the block beside the labelled pre-training set (M rows), with the
cell's beta, lambda, method and learning rate, starting from the current decoder and critic.

The update needs what the cell's config names (teacher, data, loss weights), so it takes a
sweep's saved decoder (`liftjax.sweep.decoders.load`), whose meta holds the config.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from liftjax import envs
from liftjax.errors import UserError
from liftjax.lift import checkpoint, pretraining
from liftjax.lift.decoder import Decoder
from liftjax.lift.finetune import hparams, is_curve, make_session_update


class Environment:
    """The user's FetchReach, stepped one decoded action at a time (host-side, jitted)."""

    def __init__(self, robot: str, episode_length: int, seed: int = 0):
        self.env = envs.make("FetchReach", robot=robot, episode_length=episode_length)
        self.episode_length = episode_length
        self._reset, self._step = jax.jit(self.env.reset), jax.jit(self.env.step)
        self.key = jax.random.PRNGKey(seed)
        self._new_episode()
        jax.block_until_ready(self._step(self.state, jnp.zeros(3)))  # compiled now, not at the first window

    def _new_episode(self) -> None:
        self.key, k = jax.random.split(self.key)
        self.state, self.t = self._reset(k), 0

    def act(self, action) -> np.ndarray:
        """The observation (16,) the action was taken in; the environment then steps."""
        obs = np.asarray(self.state.obs)
        self.state, self.t = self._step(self.state, jnp.asarray(action, jnp.float32)), self.t + 1
        if self.t >= self.episode_length:
            self._new_episode()
        return obs


class SessionUpdate:
    """One LIFT session on a recorded block: `run(decoder, x (block, 8) normalised, obs (block, 16))`
    -> (the updated Decoder, its losses)."""

    def __init__(self, decoder: Decoder, block: int, seed: int = 0):
        from liftjax.sweep import programs, schema
        from liftjax.users import Policy
        from liftjax.users import load as load_teacher

        config = decoder.meta.get("config")
        if config is None:
            raise UserError(
                f"{decoder.meta.get('checkpoint')}: session updates need a sweep's saved decoder (--save decoders): "
                "its cell's config names the teacher, the data and the loss weights"
            )
        self.config, self.block, self.key = config, block, jax.random.PRNGKey(seed)
        cfg = schema.finetune_config(config)
        teacher_params, teacher_meta = load_teacher(config["teacher"], robot=config["robot"])
        ps = programs.labelled_set(config)
        self.pt_x = jnp.asarray(decoder.normalizer(ps.train_x), jnp.float32)
        self.pt_y = jnp.asarray(ps.train_y, jnp.float32)
        rows = max(len(ps.train_x), block) if cfg.schedule == "upsampled" else cfg.train_ratio * block
        self.steps = min(cfg.max_steps, cfg.epochs * math.ceil(rows / cfg.batch_size))
        self.n_train = block if cfg.schedule == "upsampled" else max(1, int(cfg.train_ratio * block))
        self.hp = hparams(**{k: config[k] for k in ("beta", "lam", "copy_teacher", "lr")})
        update = make_session_update(cfg, (Policy.from_meta(teacher_meta), teacher_params), block)
        example = self._args(
            self.key, decoder.params, np.zeros((block, 8)), np.zeros((block, envs.fetch_reach.OBS_SIZE))
        )
        self._update = jax.jit(update).lower(*example).compile()  # before the stream: no pause at the first block

    def _ints(self):
        return tuple(jnp.asarray(v, jnp.int32) for v in (self.block, self.n_train, self.steps))

    def _args(self, key, params, x, obs) -> tuple:
        """train_session's arguments for a block (its round index 0)."""
        n, n_train, steps = self._ints()
        f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
        round_index = jnp.asarray(0, jnp.int32)
        return (key, params, f32(x), f32(obs), n, n_train, steps, self.hp, self.pt_x, self.pt_y, round_index)

    def run(self, decoder: Decoder, x: np.ndarray, obs: np.ndarray) -> tuple[Decoder, dict]:
        if len(x) != self.block:
            raise ValueError(f"a block of {self.block} windows expected, got {len(x)}")
        self.key, k = jax.random.split(self.key)
        t0 = time.perf_counter()
        params, losses, diverged = self._update(*self._args(k, decoder.params, x, obs))
        params = jax.block_until_ready(params)
        info = {k: float(v) for k, v in losses.items() if not is_curve(k)}  # a block's means
        info.update(diverged=bool(diverged), seconds=time.perf_counter() - t0)
        if info["diverged"]:  # a skipped step or a non-finite loss: the decoder in use is kept
            return decoder, info
        return dataclasses.replace(decoder, params=params), info


def save_version(folder: Path, version: int, decoder: Decoder, info: dict) -> Path:
    """The decoder after `version` session updates, as a checkpoint `liftjax decode` and `liftjax live
    run` read (folder/version_K)."""
    meta = {
        "loss": pretraining.loss_meta(decoder.loss),
        "data": decoder.meta.get("config", {}).get("data"),
        "config": decoder.meta.get("config"),
        "live_version": version,
        "update": info,
    }
    return checkpoint.save(
        Path(folder) / f"version_{version}", pretraining.Pretrained(decoder.params, decoder.normalizer, meta)
    )
