"""The conditioned policy's checkpoints (see liftjax.checkpoints for the layout)."""

from __future__ import annotations

from pathlib import Path

import jax
from brax.training.acme import running_statistics, specs

from liftjax import checkpoints
from liftjax.errors import UserError
from liftjax.users.policy import Policy, PolicyParams, make_networks

DEFAULT = Path(__file__).parent / "checkpoints" / "teacher_gripper"


def save(path: str | Path, params: PolicyParams, meta: dict) -> Path:
    return checkpoints.write(path, params, meta)


def template(meta: dict) -> PolicyParams:
    nets = make_networks(meta["obs_size"], meta["hidden"])
    return PolicyParams(
        running_statistics.init_state(specs.Array((meta["obs_size"],), jax.numpy.float32)),
        nets.policy_network.init(jax.random.PRNGKey(0)),
    )


def load(path: str | Path | None = None, robot: str | None = None, obs_size: int = 18):
    """(PolicyParams, meta) from a checkpoint dir (the shipped default if None).

    Fails with a UserError naming the path if it is missing or corrupt, or was made for
    another robot or observation size."""
    path = Path(path) if path is not None else DEFAULT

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
