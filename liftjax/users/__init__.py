"""Simulated users and the teacher: one SAC policy pi(a | s, z) conditioned on beliefs z = (k, b)."""

from liftjax.envs import _mjx  # noqa: F401  (first: brax imports MJX, quietly here)
from liftjax.users.checkpoint import load
from liftjax.users.policy import Policy, PolicyParams, UserType, make_networks

__all__ = ["Policy", "PolicyParams", "UserType", "load", "make_networks"]
