"""The conditioned policy's checkpoints (see liftjax.checkpoints for the layout)."""

from __future__ import annotations

from liftjax.envs import _mjx  # noqa: F401  (first: brax imports MJX, quietly here)

# isort: split

from pathlib import Path

import jax
import numpy as np
from brax.training.acme import running_statistics, specs

from liftjax import checkpoints
from liftjax.errors import UserError
from liftjax.users.policy import Policy, PolicyParams, make_networks

_SHIPPED = Path(__file__).parent / "checkpoints"
DEFAULT = _SHIPPED / "teacher_gripper"
# Teachers shipped with the package, by name (a checkpoint path works wherever a name does):
# "brax" (the default: brax's SAC settings, 200k frames), "original" (every user-model key at the
# original code's value, `teacher train --preset original` with 64 envs, 150k frames) and
# "original_e100" (the original's SAC settings with brax's normaliser and 100-step episodes: the
# teacher of the grid runs in docs/results.md); docs/user_model.md.
NAMED = {
    "brax": DEFAULT,
    "original": _SHIPPED / "teacher_gripper_original",
    "original_e100": _SHIPPED / "teacher_gripper_original_e100",
}


def resolve(path: str | Path | None) -> Path:
    """The checkpoint folder a teacher key or flag names: a shipped teacher's name, a path, or None (the default)."""
    if path is None:
        return DEFAULT
    return NAMED.get(str(path), Path(path))


def save(path: str | Path, params: PolicyParams, meta: dict) -> Path:
    return checkpoints.write(path, params, meta)


def template(meta: dict) -> PolicyParams:
    """The checkpoint's tree, zeros of its shapes and dtypes (the networks' shapes by jax.eval_shape:
    nothing is initialised on a device)."""
    nets = make_networks(meta["obs_size"], meta["hidden"])
    shapes = jax.eval_shape(
        lambda: PolicyParams(
            running_statistics.init_state(specs.Array((meta["obs_size"],), jax.numpy.float32)),
            nets.policy_network.init(jax.random.PRNGKey(0)),
        )
    )
    return jax.tree_util.tree_map(lambda s: np.zeros(s.shape, s.dtype), shapes)


def load(path: str | Path | None = None, robot: str | None = None, obs_size: int = 18):
    """(PolicyParams, meta) from a checkpoint dir (the shipped default if None).

    Fails with a UserError naming the path if it is missing or corrupt, or was made for
    another robot or observation size."""
    path = resolve(path)

    def check(meta):
        if robot is not None and meta["robot"] != robot:
            raise UserError(f"teacher checkpoint {path} was trained for robot {meta['robot']!r}, not {robot!r}")
        if meta["obs_size"] != obs_size:
            raise UserError(f"teacher checkpoint {path} expects {meta['obs_size']}-d observations, not {obs_size}")

    params, meta = checkpoints.read(path, "teacher", ("obs_size", "hidden", "robot"), template, check)
    probe = Policy.from_meta(meta).gaussian(params, jax.numpy.asarray(params.normalizer.mean)[:-2], jax.numpy.zeros(2))
    if not all(bool(jax.numpy.all(jax.numpy.isfinite(v))) for v in probe):
        raise UserError(
            f"teacher checkpoint {path}: its policy gives non-finite actions at the mean observation "
            "(damaged weights); restore it from a copy or train it again"
        )
    return params, meta
