"""The simulated user's view of FetchReach: the meta-RL environment of the paper's eq. 4.

Per episode a belief z = (k, b) about the decoder's noise is drawn (or given) and appended
to the observation (16 -> 18). The env is stepped with the decoded action
u = clip(a + eps, -1, 1), eps ~ N(0, sigma^2) per dimension,
sigma = clip(max(b, 0) + max(k, 0) * |a|, 0, 2), where (k, b) is the *true* noise, which
equals the belief unless given separately (to evaluate users under a noise they misjudge).
"""

from __future__ import annotations

from liftjax.envs import _mjx  # noqa: F401  (first: brax imports MJX, quietly here)

# isort: split

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State, Wrapper

Z_RANGE = (-0.2, 1.2)
MAX_SIGMA = 2.0


def noise_std(action: jax.Array, noise: jax.Array) -> jax.Array:
    """Per-dimension std of the decoder noise for intended `action` (..., 3), noise = (k, b)."""
    k, b = noise[..., 0:1], noise[..., 1:2]
    return jnp.clip(jnp.maximum(b, 0.0) + jnp.maximum(k, 0.0) * jnp.abs(action), 0.0, MAX_SIGMA)


class UserNoise(Wrapper):
    """Adds the user's belief z = (k, b) to the observation and noise to the actions.

    `reset(rng)` draws z uniformly from `z_range`^2 and uses it as the true noise;
    `reset_with(rng, z, noise)` takes both as (traced) arrays of shape (2,).
    `info` carries "z", "noise" and the intended action "intended_action".
    """

    def __init__(self, env: Env, z_range: tuple[float, float] = Z_RANGE):
        super().__init__(env)
        self.z_range = tuple(float(v) for v in z_range)

    @property
    def observation_size(self) -> int:
        return self.env.observation_size + 2

    def reset(self, rng: jax.Array) -> State:
        rng, z_key = jax.random.split(rng)
        z = jax.random.uniform(z_key, (2,), minval=self.z_range[0], maxval=self.z_range[1])
        return self.reset_with(rng, z, z)

    def reset_with(self, rng: jax.Array, z: jax.Array, noise: jax.Array) -> State:
        rng, env_key = jax.random.split(rng)
        state = self.env.reset(env_key)
        info = dict(state.info, z=z, noise=noise, noise_rng=rng, intended_action=jnp.zeros(3))
        return state.replace(obs=jnp.concatenate([state.obs, z]), info=info)

    def step(self, state: State, action: jax.Array) -> State:
        rng, eps_key = jax.random.split(state.info["noise_rng"])
        sigma = noise_std(action, state.info["noise"])
        decoded = jnp.clip(action + sigma * jax.random.normal(eps_key, action.shape), -1.0, 1.0)
        inner = state.replace(obs=state.obs[: self.env.observation_size])
        nstate = self.env.step(inner, decoded)
        info = dict(nstate.info, noise_rng=rng, intended_action=action)
        return nstate.replace(obs=jnp.concatenate([nstate.obs, state.info["z"]]), info=info)
