"""JAX's persistent compilation cache, on for the command line: a sweep that is resumed, rerun or
re-launched with other traced values (β, λ, noise, seeds, data of the same shapes) loads its
compiled programs from disk instead of compiling them again.

Where it lives, first match: `liftjax --compile-cache DIR|off`, the environment variable
LIFTJAX_COMPILE_CACHE (DIR or off), JAX's own JAX_COMPILATION_CACHE_DIR, else
$XDG_CACHE_HOME/liftjax/xla (~/.cache/liftjax/xla). Only programs that took at least a second to
compile are stored (JAX's default). A cache entry that cannot be read is compiled again, with
JAX's warning; a directory that cannot be created leaves the cache off, with a warning.
On a GPU the Mosaic GPU kernel's programs are stored and loaded too, and a loaded program gives
the results of the run that stored it bit for bit (docs/sweeps.md).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import jax

OFF = "off"
ENV = "LIFTJAX_COMPILE_CACHE"


def default_dir() -> Path:
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "liftjax" / "xla"


def choose(flag: str | None) -> str:
    """The cache directory to use, or OFF: the flag, else $LIFTJAX_COMPILE_CACHE, else JAX's own
    setting (JAX_COMPILATION_CACHE_DIR), else default_dir()."""
    for where in (flag, os.environ.get(ENV), jax.config.jax_compilation_cache_dir):
        if where:
            return where
    return str(default_dir())


def enable(flag: str | None = None) -> Path | None:
    """Turns the cache on where `choose` says; returns its directory, or None when it is off."""
    where = choose(flag)
    if where == OFF:
        jax.config.update("jax_enable_compilation_cache", False)
        return None
    path = Path(where).expanduser()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        print(
            f"liftjax: warning: compilation cache {path} unusable ({e.strerror}); compiling without it", file=sys.stderr
        )
        jax.config.update("jax_enable_compilation_cache", False)
        return None
    jax.config.update("jax_enable_compilation_cache", True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    return path


def in_use() -> str | None:
    """The directory compiled programs are read from and written to now, or None."""
    if not jax.config.jax_enable_compilation_cache:
        return None
    return jax.config.jax_compilation_cache_dir
