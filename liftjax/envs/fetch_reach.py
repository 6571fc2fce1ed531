"""FetchReach in MJX, with the semantics of Gymnasium-Robotics' FetchReachDense-v4.

Units are metres and seconds. One control step is 20 physics substeps of 0.002 s (0.04 s).
Each step the mocap target is reset to the welded body's position and moved by
0.05 * clip(action, -1, 1); the reward is minus the gripper-goal distance.

Observation (16,): grip_pos(3), gripper_state(2), grip_velp(3, m per control step),
gripper_vel(2), achieved_goal(3) = grip_pos, desired_goal(3). The fingers are blocked, so
gripper_state and gripper_vel are zero, as in FetchReach.
"""

from __future__ import annotations

from liftjax.envs import _mjx  # noqa: F401  (first: MJX imported quietly)

# isort: split

import functools
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import Env, State
from mujoco import mjx

from liftjax.envs.robots import ROBOTS

ASSETS = Path(__file__).parent / "assets"
N_SUBSTEPS = 20
ACTION_SCALE = 0.05  # m of mocap motion per unit action
INITIAL_GRIP_POS = np.array([1.3418, 0.7491, 0.5347])
SUCCESS_DISTANCE = 0.05  # m
OBS_SIZE = 16


@functools.lru_cache(maxsize=None)
def load_model(robot: str) -> tuple[mujoco.MjModel, np.ndarray]:
    """The robot's MjModel and its settled initial qpos (grip site at INITIAL_GRIP_POS).

    As Gymnasium-Robotics does at reset, the arm is settled by holding the mocap at the
    initial target for 2 s of simulation; the result is cached per process.
    """
    if robot not in ROBOTS:
        raise ValueError(f"unknown robot {robot!r}; choose one of {sorted(ROBOTS)}")
    fname, _, guess = ROBOTS[robot]
    model = mujoco.MjModel.from_xml_path(str(ASSETS / fname))
    data = mujoco.MjData(model)
    if guess is not None:
        data.qpos[:] = guess
        for _ in range(1000):
            mujoco.mj_step(model, data)
    return model, data.qpos.copy()


@functools.lru_cache(maxsize=None)
def initial_data(robot: str) -> mujoco.MjData:
    """The state every episode starts from (MuJoCo's forward pass at the settled qpos, at rest),
    with the mocap target at the welded body: reset's, computed once per process on the host."""
    model, qpos0 = load_model(robot)
    data = mujoco.MjData(model)
    data.qpos[:] = qpos0
    mujoco.mj_forward(model, data)
    data.mocap_pos[0] = data.xpos[model.body(ROBOTS[robot][1]).id]
    return data


class FetchReach(Env):
    """Pure-functional FetchReachDense: `reset(rng) -> State`, `step(state, action) -> State`.

    Args:
      robot: "gripper" (end effector on 3 slide joints, connect constraint; cheap) or "arm"
        (Fetch-like 8-DOF arm with a mocap weld).
      episode_length: control steps before truncation (`done` = 1, `info["truncation"]` = 1).
      target_range: goals are INITIAL_GRIP_POS + U(-target_range, target_range)^3, m.
    """

    def __init__(self, robot: str = "gripper", episode_length: int = 50, target_range: float = 0.15):
        model, qpos0 = load_model(robot)
        self.robot = robot
        self.episode_length = int(episode_length)
        self.target_range = float(target_range)
        self.mj_model = model
        # on this process's own device: in a multi-process run jax.devices()[0], MJX's default, may be another's
        self.sys = mjx.put_model(model, device=jax.local_devices()[0])
        self._data0 = mjx.put_data(model, initial_data(robot), device=jax.local_devices()[0])
        self._body = model.body(ROBOTS[robot][1]).id
        self._root = int(model.body_rootid[self._body])
        self._site = model.site("grip").id
        self.dt = N_SUBSTEPS * model.opt.timestep

    # -- brax Env interface -------------------------------------------------------------
    @property
    def observation_size(self) -> int:
        return OBS_SIZE

    @property
    def action_size(self) -> int:
        return 3

    @property
    def backend(self) -> str:
        return "mjx"

    def reset(self, rng: jax.Array) -> State:
        rng, goal_key = jax.random.split(rng)
        data = self._data0  # a constant: no forward pass is traced
        goal = jnp.asarray(INITIAL_GRIP_POS) + jax.random.uniform(
            goal_key, (3,), minval=-self.target_range, maxval=self.target_range
        )
        info = {
            "rng": rng,
            "steps": jnp.zeros((), jnp.int32),
            "truncation": jnp.zeros(()),
            "nonfinite_actions": jnp.zeros((), jnp.int32),
        }
        return self._state(data, goal, info)

    def step(self, state: State, action: jax.Array) -> State:
        finite = jnp.all(jnp.isfinite(action))
        action = jnp.clip(jnp.where(finite, action, 0.0), -1.0, 1.0)
        data = state.pipeline_state
        target = data.xpos[self._body] + ACTION_SCALE * action
        data = data.replace(mocap_pos=target[None])
        data = jax.lax.fori_loop(0, N_SUBSTEPS, lambda _, d: mjx.step(self.sys, d), data)
        steps = state.info["steps"] + 1
        truncation = (steps >= self.episode_length).astype(jnp.float32)
        info = dict(
            state.info,
            steps=steps,
            truncation=truncation,
            nonfinite_actions=state.info["nonfinite_actions"] + (~finite).astype(jnp.int32),
        )
        return self._state(data, state.info["desired_goal"], info, done=truncation)

    # -- helpers ------------------------------------------------------------------------
    def grip_velocity(self, data: mjx.Data) -> jax.Array:
        """Linear velocity (3,) of the grip site in the world frame, m/s."""
        cvel = data.cvel[self._body]  # (angular, linear) at the subtree com of the root body
        offset = data.site_xpos[self._site] - data.subtree_com[self._root]
        return cvel[3:] + jnp.cross(cvel[:3], offset)

    def _state(self, data: mjx.Data, goal: jax.Array, info: dict, done=None) -> State:
        grip_pos = data.site_xpos[self._site]
        pieces = {
            "grip_pos": grip_pos,
            "gripper_state": jnp.zeros(2),
            "grip_velp": self.grip_velocity(data) * self.dt,
            "gripper_vel": jnp.zeros(2),
            "achieved_goal": grip_pos,
            "desired_goal": goal,
        }
        distance = jnp.linalg.norm(grip_pos - goal)
        success = (distance < SUCCESS_DISTANCE).astype(jnp.float32)
        obs = jnp.concatenate([pieces[k] for k in OBS_KEYS])
        info = dict(info, **pieces, is_success=success)
        zero = jnp.zeros(())
        return State(
            pipeline_state=data,
            obs=obs,
            reward=-distance,
            done=zero if done is None else done,
            metrics={"distance": distance, "is_success": success},
            info=info,
        )


OBS_KEYS = ("grip_pos", "gripper_state", "grip_velp", "gripper_vel", "achieved_goal", "desired_goal")
