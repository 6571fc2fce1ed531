"""Rollouts of simulated users and the teacher: success, distance, return, action size, MAE.

`evaluate` is pure and vmap-able over user types, so a whole b x k table is one program.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from liftjax import envs
from liftjax.users.policy import Policy, PolicyParams, UserType


def rollout(
    policy: Policy,
    params: PolicyParams,
    env: envs.UserNoise,
    key: jax.Array,
    user: UserType,
    true_noise: jax.Array,
    episodes: int,
    sample: bool = True,
):
    """(final state, per-step trajectory) of `episodes` parallel episodes of one user type under
    decoder noise (k, b): the user believes z = (user.k, user.b); the env applies `true_noise`.
    The trajectory holds, per step and episode, obs (the env's 16-d observation the user acted
    on), reward, magnitude (mean |a| of the intended action) and mae (mean |user mode - teacher
    mode|)."""
    z = jnp.stack([user.k, user.b])
    k_reset, k_run = jax.random.split(key)
    state = jax.vmap(env.reset_with, in_axes=(0, None, None))(jax.random.split(k_reset, episodes), z, true_noise)

    def step(state, key):
        obs = state.obs[:, :16]
        keys = jax.random.split(key, episodes)
        act = jax.vmap(lambda k, o: policy.user_action(k, params, o, user, sample))(keys, obs)
        user_mode = jax.vmap(lambda o: policy.user_mode(params, o, user))(obs)
        teacher_mode = jax.vmap(lambda o: policy.teacher_mode(params, o))(obs)
        nxt = jax.vmap(env.step)(state, act)
        out = {
            "obs": obs,
            "reward": nxt.reward,
            "magnitude": jnp.abs(act).mean(-1),
            "mae": jnp.abs(user_mode - teacher_mode).mean(-1),
        }
        return nxt, out

    length = env.unwrapped.episode_length
    return jax.lax.scan(step, state, jax.random.split(k_run, length))


def evaluate(
    policy: Policy, params: PolicyParams, env, key, user: UserType, true_noise, episodes: int, sample=True
) -> dict:
    """Metrics of `rollout`'s episodes. Returns means of: success_rate and final_distance (m) at
    the last step, return (sum of rewards), action_magnitude (mean |a| per dimension of the
    intended actions), and teacher_mae (mean |user mode - teacher mode| along the user's own
    trajectories).
    """
    state, traj = rollout(policy, params, env, key, user, true_noise, episodes, sample)
    return {
        "success_rate": state.info["is_success"].mean(),
        "final_distance": state.metrics["distance"].mean(),
        "return": traj["reward"].sum(0).mean(),
        "action_magnitude": traj["magnitude"].mean(),
        "teacher_mae": traj["mae"].mean(),
    }
