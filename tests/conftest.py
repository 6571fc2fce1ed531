"""Shared fixtures: compiled env functions are built once per test session."""

import atexit
import functools
import inspect
import os
import shutil
import sys
import tempfile
from pathlib import Path

# XLA's CPU backend at optimisation level 1 for every program the suite compiles (its own and its
# subprocesses'): the suite's programs are small, so compiling dominates
# (benchmarks/xla_opt_level.py measures a sweep at both levels).
FAST_COMPILE = "--xla_backend_optimization_level=1"
os.environ.setdefault("XLA_FLAGS", f"--xla_force_host_platform_device_count=1 {FAST_COMPILE}")
# The persistent compilation cache (liftjax/compile_cache.py): one per test run, made by the
# pytest process that starts it and shared by its xdist workers (they inherit the environment), the
# subprocesses the tests start and the tests themselves, never the user's ~/.cache. A program that
# several tests build (the same shapes, other traced values) compiles once per run.
if "PYTEST_XDIST_WORKER" not in os.environ:
    os.environ["LIFTJAX_COMPILE_CACHE"] = tempfile.mkdtemp(prefix="liftjax-test-xla-")
    atexit.register(shutil.rmtree, os.environ["LIFTJAX_COMPILE_CACHE"], True)

# The test files that ran longest (--durations), first: xdist's workers take whole files in this
# order, so the long ones start early and the two workers finish together; the others keep theirs.
LONGEST_FIRST = ("test_sweep.py", "test_distributed.py", "test_users.py", "test_critic_kernel.py", "test_lift.py")


def pytest_collection_modifyitems(items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: each file's own order kept


import jax  # noqa: E402  (after the environment above)
import pytest  # noqa: E402

from liftjax import compile_cache, envs  # noqa: E402

compile_cache.enable()

# A sweep small enough for the CPU: 4 cells, 2 sessions of 100 samples, 8 steps each (the original's
# W&B format, with its `mi` names).
TINY = """
method: grid
program: train.py
metric: {name: mae}
parameters:
  seed: {values: [1, 2]}
  noise: {values: [0.0, 1.0]}
  hidden: {value: [16]}
  pretrain_epochs: {value: 1}
  n_augment: {value: 20}
  episode_length: {value: 50}
  mi:
    parameters:
      num_sessions: {value: 2}
      n_steps_rollout: {value: 100}
      max_steps: {value: 8}
      epochs: {value: 1}
      batch_size: {value: 16}
      num_neg_samples: {value: 4}
"""


class Compiled:
    """An env with jitted single and vmapped reset/step."""

    def __init__(self, env):
        self.env = env
        self.reset = jax.jit(env.reset)
        self.step = jax.jit(env.step)
        self.vreset = jax.jit(jax.vmap(env.reset))
        self.vstep = jax.jit(jax.vmap(env.step))


@pytest.fixture(scope="session", params=["gripper", "arm"])
def reach(request):
    return Compiled(envs.make("FetchReach", robot=request.param, episode_length=5))


@pytest.fixture(scope="session")
def gripper():
    return Compiled(envs.make("FetchReach", robot="gripper", episode_length=5))


@pytest.fixture(scope="session")
def user_env():
    return Compiled(envs.UserNoise(envs.make("FetchReach", robot="gripper", episode_length=50)))


PACKAGE = str(Path(__file__).resolve().parents[1] / "liftjax")


def record_entries(monkeypatch, modules) -> dict[str, set[tuple[str, str]]]:
    """For each module of `modules` (by its path under liftjax/): the (caller, callee) function
    pairs by which calls enter it from another liftjax file, in any thread, recorded from here on
    (each of its functions wrapped; the package reaches them as module attributes)."""
    found: dict[str, set] = {}
    for mod in modules:
        name = Path(mod.__file__).relative_to(PACKAGE).as_posix()
        found[name] = set()
        for attr, fn in list(vars(mod).items()):
            if inspect.isfunction(fn) and fn.__module__ == mod.__name__:
                monkeypatch.setattr(mod, attr, _recording(fn, mod.__file__, found[name]))
    return found


def _recording(fn, own: str, seen: set):
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        caller = sys._getframe(1).f_code
        if caller.co_filename.startswith(PACKAGE) and caller.co_filename != own:
            seen.add((f"{Path(caller.co_filename).relative_to(PACKAGE).as_posix()}:{caller.co_name}", fn.__name__))
        return fn(*args, **kwargs)

    return wrapper


@pytest.fixture(scope="session")
def tiny_saved(tmp_path_factory):
    """TINY run by `liftjax sweep` with every session's decoders saved, two chunks of two cells:
    (its folder, the run's folder, the (caller, callee) pairs by which its engine.run, from its
    start, entered sweep/programs.py and sweep/schema.py)."""
    from liftjax.cli import main
    from liftjax.sweep import engine, programs, schema

    root = tmp_path_factory.mktemp("decoders")
    (root / "tiny.yaml").write_text(TINY)
    out = root / "run"
    real, found = engine.run, {}

    def run(*args, **kwargs):  # planning (sweepfile.load) is done: record from here
        found.update(record_entries(patch, (programs, schema)))
        return real(*args, **kwargs)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(engine, "run", run)
        assert main(["sweep", str(root / "tiny.yaml"), "--out", str(out), "--chunk", "2", "--save", "decoders"]) == 0
    return root, out, found
