"""`liftjax --deterministic` (liftjax/determinism.py): XLA's deterministic GPU mode added to the
user's XLA_FLAGS; a sweep run with it records it (tests/test_sweep.py, the sharded run)."""

import os

import pytest

from liftjax import determinism


def test_enable_keeps_the_users_flags_and_adds_the_flag_once(monkeypatch):
    monkeypatch.setattr(determinism, "_backend_started", lambda: False)
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    assert not determinism.in_use()
    determinism.enable()
    determinism.enable()
    assert os.environ["XLA_FLAGS"].split() == ["--xla_force_host_platform_device_count=2", determinism.FLAG]
    assert determinism.in_use()
    monkeypatch.delenv("XLA_FLAGS")
    determinism.enable()
    assert os.environ["XLA_FLAGS"] == determinism.FLAG


def test_enable_after_the_backend_started_is_refused(monkeypatch):
    monkeypatch.setattr(determinism, "_backend_started", lambda: True)
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    with pytest.raises(RuntimeError, match="before JAX's first computation"):
        determinism.enable()
