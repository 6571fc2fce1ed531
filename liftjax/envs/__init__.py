"""Environments: `make("FetchReach", robot=..., episode_length=...)` and the user-noise wrapper.

Its names load on first use (liftjax/_lazy.py): importing `liftjax.envs.robots` imports no JAX."""

from liftjax._lazy import exports

__getattr__ = exports(__name__, {"FetchReach": "fetch_reach", "UserNoise": "user_noise", "noise_std": "user_noise"})
ENVS = ("FetchReach",)


def make(name: str = "FetchReach", **kwargs):
    """A brax Env by name; kwargs go to its constructor (robot, episode_length, target_range)."""
    if name not in ENVS:
        raise ValueError(f"unknown env {name!r}; available: {sorted(ENVS)}")
    from liftjax.envs.fetch_reach import FetchReach

    return FetchReach(**kwargs)


__all__ = ["FetchReach", "UserNoise", "make", "noise_std"]
