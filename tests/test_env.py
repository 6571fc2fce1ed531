"""FetchReach semantics against FetchReachDense-v4 (issue: foundation and MJX env)."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from liftjax.envs import fetch_reach
from liftjax.envs.fetch_reach import INITIAL_GRIP_POS, OBS_KEYS

KEY = jax.random.PRNGKey(0)


@pytest.mark.slow
def test_obs_layout(reach):
    s = reach.reset(KEY)
    assert s.obs.shape == (16,)
    assert np.allclose(s.obs, np.concatenate([s.info[k] for k in OBS_KEYS]))
    np.testing.assert_allclose(s.info["grip_pos"], INITIAL_GRIP_POS, atol=1e-4)
    np.testing.assert_array_equal(s.info["achieved_goal"], s.info["grip_pos"])
    np.testing.assert_array_equal(s.obs[3:5], 0.0)  # blocked fingers
    s = reach.step(s, jnp.array([1.0, -0.5, 0.3]))
    assert np.allclose(s.obs, np.concatenate([s.info[k] for k in OBS_KEYS]))


@pytest.mark.slow
def test_grip_velocity_matches_mujoco(reach):
    """grip_velocity is the site's linear velocity as mj_objectVelocity computes it.

    After a step, as in Gymnasium-Robotics after mj_step, positions and velocities in the
    observation are those of the last substep's forward pass; here both sides are refreshed."""
    s = reach.step(reach.reset(KEY), jnp.array([1.0, 0.5, -0.7]))
    d = mjx.forward(reach.env.sys, s.pipeline_state)
    m = reach.env.mj_model
    data = mujoco.MjData(m)
    data.qpos[:], data.qvel[:] = np.asarray(d.qpos), np.asarray(d.qvel)
    data.mocap_pos[:] = np.asarray(d.mocap_pos)
    mujoco.mj_forward(m, data)
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(m, data, mujoco.mjtObj.mjOBJ_SITE, m.site("grip").id, vel, 0)
    np.testing.assert_allclose(reach.env.grip_velocity(d), vel[3:], atol=2e-4)
    assert np.linalg.norm(vel[3:]) > 1e-2
    np.testing.assert_allclose(s.info["grip_velp"], reach.env.grip_velocity(s.pipeline_state) * 0.04)


def test_goal_sampling_range(gripper):
    s = gripper.vreset(jax.random.split(KEY, 2000))
    offset = np.asarray(s.info["desired_goal"]) - INITIAL_GRIP_POS
    assert np.all(np.abs(offset) <= 0.15 + 1e-6)
    assert np.all(offset.max(0) > 0.14) and np.all(offset.min(0) < -0.14)
    assert np.allclose(offset.mean(0), 0.0, atol=0.01)


def test_reward_and_success(gripper):
    s = gripper.reset(KEY)
    for a in ([1.0, 1.0, 1.0], [0.0, 0.0, 0.0], [-1.0, 0.2, 0.0]):
        s = gripper.step(s, jnp.array(a))
        d = np.linalg.norm(np.asarray(s.info["achieved_goal"]) - np.asarray(s.info["desired_goal"]))
        assert np.isclose(s.reward, -d, atol=1e-6)
        assert s.info["is_success"] == float(d < 0.05)
    # drive to the goal with a proportional controller: success must switch on
    for _ in range(15):
        s = gripper.step(s, jnp.clip((s.info["desired_goal"] - s.info["grip_pos"]) / 0.05, -1, 1))
    assert s.info["is_success"] == 1.0 and -s.reward < 0.05


def test_truncation_and_nonfinite(gripper):
    s = gripper.reset(KEY)
    for t in range(5):
        assert s.done == 0.0
        s = gripper.step(s, jnp.array([jnp.nan, 0.0, 0.0]) if t == 0 else jnp.zeros(3))
    assert s.done == 1.0 and s.info["truncation"] == 1.0 and int(s.info["steps"]) == 5
    assert int(s.info["nonfinite_actions"]) == 1
    assert np.all(np.isfinite(s.obs))
    np.testing.assert_allclose(s.info["grip_pos"], INITIAL_GRIP_POS, atol=1e-4)  # NaN -> 0


def test_action_clipped(gripper):
    s0 = gripper.reset(KEY)
    a = gripper.step(s0, jnp.array([1.0, -1.0, 1.0])).obs
    b = gripper.step(s0, jnp.array([7.0, -3.0, 1.5])).obs
    np.testing.assert_allclose(a, b)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_response_matches_fetch(reach, axis):
    """FetchReachDense-v4: held +1 -> 0.030 m first step, 0.033 m/step after;
    one +1 step then zeros -> 0.0324 m after 2 steps. Within 10% on every axis."""
    a = jnp.zeros(3).at[axis].set(1.0)
    s = reach.reset(KEY)
    p = [float(s.info["grip_pos"][axis])]
    for _ in range(4):
        s = reach.step(s, a)
        p.append(float(s.info["grip_pos"][axis]))
    held = np.diff(p)
    assert held[0] == pytest.approx(0.030, rel=0.1)
    for d in held[1:]:
        assert d == pytest.approx(0.033, rel=0.1)
    s = reach.step(reach.reset(KEY), a)
    for _ in range(2):
        s = reach.step(s, jnp.zeros(3))
    assert float(s.info["grip_pos"][axis]) - p[0] == pytest.approx(0.0324, rel=0.1)
    others = [i for i in range(3) if i != axis]
    assert np.all(np.abs(np.asarray(s.info["grip_pos"])[others] - INITIAL_GRIP_POS[others]) < 0.003)


def test_determinism(reach):
    def roll(key):
        s = reach.reset(key)
        for t in range(3):
            s = reach.step(s, jnp.array([0.3, -0.2, 0.1 * t]))
        return s.obs

    np.testing.assert_array_equal(roll(KEY), roll(KEY))
    assert not np.array_equal(roll(KEY), roll(jax.random.PRNGKey(1)))


@pytest.mark.slow
def test_vmap_8_envs(reach):
    """vmapped reset and step equal the single env's (8 envs: on this CPU one vmapped arm step of
    64 envs runs 48 s, of 8 envs 5.8 s; the property is the same)."""
    keys = jax.random.split(KEY, 8)
    s = reach.vreset(keys)
    actions = jax.random.uniform(KEY, (8, 3), minval=-1, maxval=1)
    s = reach.vstep(s, actions)
    assert s.obs.shape == (8, 16) and s.reward.shape == (8,)
    single = reach.step(reach.reset(keys[7]), actions[7])
    np.testing.assert_allclose(s.obs[7], single.obs, atol=1e-5)


def test_unknown_robot():
    with pytest.raises(ValueError, match="unknown robot 'hand'"):
        fetch_reach.load_model("hand")
