"""Simulated users and the teacher: one SAC policy pi(a | s, z) conditioned on beliefs z = (k, b).

Its names load on first use (liftjax/_lazy.py): importing `liftjax.users.cli` imports no JAX."""

from liftjax._lazy import exports

__getattr__ = exports(
    __name__,
    {
        "Policy": "policy",
        "PolicyParams": "policy",
        "UserType": "policy",
        "make_networks": "policy",
        "load": "checkpoint",
    },
)

__all__ = ["Policy", "PolicyParams", "UserType", "load", "make_networks"]
