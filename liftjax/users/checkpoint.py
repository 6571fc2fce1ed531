"""Saving and loading the conditioned policy: orbax for the arrays, meta.json for the rest.

A checkpoint directory holds `params/` (orbax: normaliser state and policy weights) and
`meta.json` (robot, observation size, hidden sizes, training config and record, versions).
"""

from __future__ import annotations

import importlib.metadata
import json
from pathlib import Path

import jax
import orbax.checkpoint as ocp
from brax.training.acme import running_statistics, specs

from liftjax.errors import UserError
from liftjax.users.policy import PolicyParams, make_networks

DEFAULT = Path(__file__).parent / "checkpoints" / "teacher_gripper"
META = "meta.json"
PARAMS = "params"


def versions() -> dict:
    out = {}
    for name in ("liftjax", "jax", "brax", "mujoco", "mujoco-mjx", "flax", "orbax-checkpoint"):
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "absent"
    return out


def save(path: str | Path, params: PolicyParams, meta: dict) -> Path:
    path = Path(path).expanduser().resolve()
    path.mkdir(parents=True, exist_ok=True)
    with ocp.StandardCheckpointer() as ckpt:
        ckpt.save(path / PARAMS, jax.device_get(params), force=True)
    (path / META).write_text(json.dumps({**meta, "versions": versions()}, indent=2) + "\n")
    return path


def template(meta: dict) -> PolicyParams:
    nets = make_networks(meta["obs_size"], meta["hidden"])
    return PolicyParams(running_statistics.init_state(specs.Array((meta["obs_size"],), jax.numpy.float32)),
                        nets.policy_network.init(jax.random.PRNGKey(0)))


def load(path: str | Path | None = None, robot: str | None = None, obs_size: int = 18):
    """(PolicyParams, meta) from a checkpoint dir (the shipped default if None).

    Fails with a UserError naming the path if it is missing or corrupt, or was made for
    another robot or observation size."""
    path = Path(path).expanduser().resolve() if path is not None else DEFAULT
    meta_file = path / META
    if not meta_file.is_file():
        raise UserError(f"teacher checkpoint not found: {meta_file} does not exist")
    try:
        meta = json.loads(meta_file.read_text())
        meta["obs_size"], meta["hidden"], meta["robot"]
    except (ValueError, KeyError, TypeError) as e:
        raise UserError(f"teacher checkpoint {path}: corrupt {META} ({e})") from e
    if robot is not None and meta["robot"] != robot:
        raise UserError(f"teacher checkpoint {path} was trained for robot {meta['robot']!r}, not {robot!r}")
    if meta["obs_size"] != obs_size:
        raise UserError(f"teacher checkpoint {path} expects {meta['obs_size']}-d observations, not {obs_size}")
    try:
        with ocp.StandardCheckpointer() as ckpt:
            params = ckpt.restore(path / PARAMS, template(meta))
    except Exception as e:  # orbax raises many types for a damaged directory
        raise UserError(f"teacher checkpoint {path}: cannot restore {PARAMS}/ ({type(e).__name__}: "
                        f"{str(e).splitlines()[0] if str(e) else ''})") from e
    return params, meta
