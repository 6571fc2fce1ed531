"""Shared fixtures: compiled env functions are built once per test session."""

import atexit
import os
import shutil
import tempfile

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=1")
# the CLI's persistent compilation cache (liftjax/compile_cache.py): one per test session, shared
# by the subprocesses the tests start, never the user's ~/.cache
os.environ["LIFTJAX_COMPILE_CACHE"] = tempfile.mkdtemp(prefix="liftjax-test-xla-")
atexit.register(shutil.rmtree, os.environ["LIFTJAX_COMPILE_CACHE"], True)

import jax  # noqa: E402  (after the environment above)
import pytest  # noqa: E402

from liftjax import envs  # noqa: E402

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
