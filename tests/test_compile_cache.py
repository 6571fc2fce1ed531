"""Where the CLI's persistent compilation cache goes, and what it does when it cannot be used
(liftjax/compile_cache.py; a sweep that loads its programs from it: tests/test_sweep.py)."""

import jax
import pytest

from liftjax import compile_cache


@pytest.fixture
def jax_cache_config():
    """Restores JAX's cache settings after the test changes them."""
    keys = ("jax_enable_compilation_cache", "jax_compilation_cache_dir")
    saved = {k: getattr(jax.config, k) for k in keys}
    yield
    for k, v in saved.items():
        jax.config.update(k, v)


def test_flag_then_environment_then_jax_then_default(monkeypatch, tmp_path, jax_cache_config):
    monkeypatch.setenv(compile_cache.ENV, str(tmp_path / "env"))
    assert compile_cache.choose(str(tmp_path / "flag")) == str(tmp_path / "flag")
    assert compile_cache.choose(None) == str(tmp_path / "env")
    monkeypatch.delenv(compile_cache.ENV)
    jax.config.update("jax_compilation_cache_dir", str(tmp_path / "jax"))
    assert compile_cache.choose(None) == str(tmp_path / "jax")
    jax.config.update("jax_compilation_cache_dir", None)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert compile_cache.choose(None) == str(tmp_path / "xdg" / "liftjax" / "xla")


def test_enable_off_and_unusable(tmp_path, capsys, jax_cache_config):
    assert compile_cache.enable(str(tmp_path / "c")) == tmp_path / "c" and (tmp_path / "c").is_dir()
    assert compile_cache.in_use() == str(tmp_path / "c")
    assert compile_cache.enable("off") is None and compile_cache.in_use() is None
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    assert compile_cache.enable(str(blocker / "cache")) is None and compile_cache.in_use() is None
    err = capsys.readouterr().err
    assert f"compilation cache {blocker / 'cache'} unusable" in err and "compiling without it" in err
