"""The user-noise wrapper (meta-RL env): observation, belief sampling and the noise law."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from liftjax.envs import noise_std

KEY = jax.random.PRNGKey(3)


def test_obs_and_belief_sampling(user_env):
    s = user_env.vreset(jax.random.split(KEY, 1000))
    assert s.obs.shape == (1000, 18)
    z = np.asarray(s.info["z"])
    np.testing.assert_array_equal(s.obs[:, 16:], z)
    assert z.min() >= -0.2 and z.max() <= 1.2 and z.min() < -0.15 and z.max() > 1.15
    np.testing.assert_array_equal(s.info["noise"], z)


def test_noise_law():
    a = jnp.array([0.0, 0.5, -1.0])
    np.testing.assert_allclose(noise_std(a, jnp.array([0.4, 0.1])), [0.1, 0.3, 0.5], atol=1e-6)
    np.testing.assert_allclose(noise_std(a, jnp.array([-0.2, -0.1])), [0.0, 0.0, 0.0])
    np.testing.assert_allclose(noise_std(a, jnp.array([1.2, 1.2])), [1.2, 1.8, 2.0], atol=1e-6)


@pytest.mark.slow
def test_sample_std_matches_sigma(user_env):
    """Decoded minus intended action has the law's std (small actions: clipping is rare)."""
    n = 4000
    z = jnp.tile(jnp.array([0.1, 0.05]), (n, 1))  # (k, b)
    s = jax.vmap(user_env.env.reset_with)(jax.random.split(KEY, n), z, z)
    a = jnp.tile(jnp.array([0.0, 0.3, -0.5]), (n, 1))
    decoded = []
    step = jax.jit(jax.vmap(user_env.env.step))
    # the decoded action is the env's mocap displacement / 0.05 at the first substep: read it
    # back from the wrapper by replaying the noise draw with the same keys
    nxt = step(s, a)
    np.testing.assert_array_equal(nxt.info["intended_action"], a)
    eps_keys = jax.vmap(lambda k: jax.random.split(k)[1])(s.info["noise_rng"])
    sigma = noise_std(a, z)
    decoded = jnp.clip(a + sigma * jax.vmap(lambda k: jax.random.normal(k, (3,)))(eps_keys), -1, 1)
    np.testing.assert_allclose(decoded.std(0), [0.05, 0.08, 0.10], rtol=0.06)
    np.testing.assert_allclose(decoded.mean(0), a[0], atol=0.01)
    # and the env moved by what was decoded, not what was intended
    moved = np.asarray(nxt.pipeline_state.mocap_pos[:, 0] - s.pipeline_state.xpos[:, 1])
    np.testing.assert_allclose(moved / 0.05, decoded, atol=1e-5)
    assert not np.allclose(decoded, a)


@pytest.mark.slow
def test_reset_with_traced_types(user_env):
    zs = jnp.array([[0.0, 0.0], [1.0, 0.5]])
    s = jax.jit(jax.vmap(user_env.env.reset_with))(jax.random.split(KEY, 2), zs, zs * 0)
    np.testing.assert_array_equal(s.obs[:, 16:], zs)
    s = jax.vmap(user_env.env.step)(s, jnp.ones((2, 3)) * 0.5)
    np.testing.assert_array_equal(s.obs[:, 16:], zs)
