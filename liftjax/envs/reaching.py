"""A proportional reaching controller in FetchReach: a batch of episodes under decoder noise, timed.

`liftjax demo` runs it: a check that the physics runs on this machine and how fast, with no
dataset or teacher.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp

from liftjax import envs


def reaching_action(obs: jax.Array) -> jax.Array:
    """Unit-clipped proportional controller toward the desired goal; obs (..., 16)."""
    return jnp.clip((obs[..., 13:16] - obs[..., 0:3]) / envs.fetch_reach.ACTION_SCALE, -1.0, 1.0)


def rollout(env, key: jax.Array, n_envs: int, noise: jax.Array):
    """Runs one episode in each of n_envs envs under decoder noise (k, b); returns final states."""
    user_env = envs.UserNoise(env)
    z = jnp.broadcast_to(noise, (n_envs, 2))
    state = jax.vmap(user_env.reset_with)(jax.random.split(key, n_envs), z, z)

    def body(state, _):
        return jax.vmap(user_env.step)(state, reaching_action(state.obs)), state.reward

    state, rewards = jax.lax.scan(body, state, None, length=env.episode_length)
    return state, rewards


def run(args) -> dict:
    env = envs.make("FetchReach", robot=args.robot, episode_length=args.episode_length)
    fn = jax.jit(rollout, static_argnums=(0, 2))
    key, noise = jax.random.PRNGKey(args.seed), jnp.array([args.k, args.b])
    t0 = time.perf_counter()
    jax.block_until_ready(fn(env, key, args.envs, noise))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    state, rewards = jax.block_until_ready(fn(env, key, args.envs, noise))
    run_s = time.perf_counter() - t0
    return {
        "robot": args.robot,
        "envs": args.envs,
        "episode_length": args.episode_length,
        "noise": {"k": args.k, "b": args.b},
        "success_rate": float(state.info["is_success"].mean()),
        "final_distance_m": float(state.metrics["distance"].mean()),
        "return": float(rewards.sum(0).mean()),
        "compile_s": round(compile_s, 2),
        "env_steps_per_s": round(args.envs * args.episode_length / run_s, 1),
        "device": str(jax.devices()[0]),
    }
