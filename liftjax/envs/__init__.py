"""Environments: `make("FetchReach", robot=..., episode_length=...)` and the user-noise wrapper."""

from liftjax.envs import _mjx  # noqa: F401  (first: MJX imported quietly)
from liftjax.envs.fetch_reach import FetchReach
from liftjax.envs.user_noise import UserNoise, noise_std

ENVS = {"FetchReach": FetchReach}


def make(name: str = "FetchReach", **kwargs) -> FetchReach:
    """A brax Env by name; kwargs go to its constructor (robot, episode_length, target_range)."""
    if name not in ENVS:
        raise ValueError(f"unknown env {name!r}; available: {sorted(ENVS)}")
    return ENVS[name](**kwargs)


__all__ = ["FetchReach", "UserNoise", "make", "noise_std"]
