"""One episode of a teacher acting with its mode in liftjax's FetchReach (gripper), step by step:
the goal-minus-gripper offset (m), its norm and the action, to see how it ends (at rest, still
approaching, or cycling).

    python benchmarks/teacher_trace.py [--checkpoint DIR] [--reset-key 3] [--steps 50]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from liftjax import envs, users  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--checkpoint", default=None, help="teacher checkpoint dir (default: the shipped one)")
    p.add_argument("--reset-key", type=int, default=3)
    p.add_argument("--steps", type=int, default=50)
    args = p.parse_args()
    params, meta = users.load(args.checkpoint)
    policy = users.Policy.from_meta(meta)
    env = envs.UserNoise(envs.make("FetchReach", robot=meta["robot"], episode_length=args.steps))
    state = env.reset_with(jax.random.PRNGKey(args.reset_key), jnp.zeros(2), jnp.zeros(2))
    step, act = jax.jit(env.step), jax.jit(lambda o: policy.teacher_mode(params, o))
    for t in range(args.steps):
        obs = state.obs[:16]
        a = act(obs)
        offset = np.asarray(obs[13:16] - obs[0:3])
        norm, shown = np.linalg.norm(offset), np.round(np.asarray(a), 3)
        print(f"{t:3d} offset {np.round(offset, 4)} |offset| {norm:.4f} action {shown}")
        state = step(state, a)


if __name__ == "__main__":
    main()
