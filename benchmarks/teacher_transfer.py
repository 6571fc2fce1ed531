"""The shipped teacher in Gymnasium-Robotics FetchReachDense-v4, on its real, untouched
observations, beside liftjax's own FetchReach on the same number of episodes.

    python benchmarks/teacher_transfer.py --peer-python VENV/bin/python [--episodes 200]

The peer (a Python with gymnasium-robotics and mujoco<3.4, as env_throughput's) steps the gym
env and sends each observation over a pipe; this process answers with the teacher's action
(its mode, or a draw from it), so the policy is liftjax's code in both simulators. Gym's 4-d
action gets gripper command 0. An episode is 50 steps (gym's limit); success is a final distance
below 0.05 m. Gym also runs with the normaliser's std floor off (`Policy.std_floor=0`), as the
teacher ran before the floor. JSON: benchmarks/results/teacher_transfer-<platform>.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import common  # noqa: E402
from liftjax import envs, users  # noqa: E402
from liftjax.users.evaluate import rollout  # noqa: E402
from liftjax.users.policy import UserType  # noqa: E402

EPISODE = 50
PEER = r"""
import sys, json, numpy as np, gymnasium as gym, gymnasium_robotics, mujoco
gym.register_envs(gymnasium_robotics)
env = gym.make("FetchReachDense-v4", max_episode_steps=10**6)
def out(o):
    flat = np.concatenate([o["observation"], o["achieved_goal"], o["desired_goal"]]).tolist()
    distance = float(np.linalg.norm(o["achieved_goal"] - o["desired_goal"]))
    print(json.dumps({"obs": flat, "distance": distance}), flush=True)
print(json.dumps({"mujoco": mujoco.__version__, "gymnasium_robotics": gymnasium_robotics.__version__}), flush=True)
for line in sys.stdin:
    cmd, *args = line.split()
    if cmd == "reset":
        out(env.reset(seed=int(args[0]))[0])
    else:
        out(env.step(np.array([float(a) for a in args] + [0.0]))[0])
"""


def gym_episodes(peer, act, episodes: int, key) -> dict:
    """Final distances (m) of `episodes` gym episodes driven by act(key, obs (16,)) -> (3,)."""
    final = []
    for ep in range(episodes):
        peer.stdin.write(f"reset {ep}\n")
        peer.stdin.flush()
        msg = json.loads(peer.stdout.readline())
        for t in range(EPISODE):
            a = np.asarray(act(jax.random.fold_in(key, ep * EPISODE + t), jnp.asarray(msg["obs"], jnp.float32)))
            peer.stdin.write("step " + " ".join(f"{v:.9g}" for v in a) + "\n")
            peer.stdin.flush()
            msg = json.loads(peer.stdout.readline())
        final.append(msg["distance"])
    return _stats(np.asarray(final))


def _stats(final: np.ndarray) -> dict:
    return {
        "episodes": int(final.size),
        "success_rate": float((final < 0.05).mean()),
        "final_distance_mean": float(final.mean()),
        "final_distance_median": float(np.median(final)),
        "final_distance_max": float(final.max()),
    }


def liftjax_episodes(policy, params, episodes: int, key, sample: bool) -> dict:
    """The same teacher in liftjax's env: the final distances of `evaluate`'s own rollout."""
    env = envs.UserNoise(envs.make("FetchReach", episode_length=EPISODE))
    teacher = UserType(jnp.zeros(()), jnp.zeros(()), jnp.ones(()))
    final = jax.jit(lambda k: rollout(policy, params, env, k, teacher, jnp.zeros(2), episodes, sample)[0])(key)
    return _stats(np.asarray(final.metrics["distance"]))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--peer-python", required=True, help="a Python with gymnasium-robotics and mujoco<3.4")
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--checkpoint", default=None, help="teacher checkpoint dir (default: the shipped one)")
    p.add_argument("--name", default="teacher_transfer", help="result file name (before -<platform>.json)")
    args = p.parse_args()
    params, meta = users.load(args.checkpoint)
    policy = users.Policy.from_meta(meta)
    teacher = UserType(jnp.zeros(()), jnp.zeros(()), jnp.ones(()))
    key = jax.random.PRNGKey(0)
    peer = subprocess.Popen([args.peer_python, "-c", PEER], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    payload = {
        "checkpoint": str(args.checkpoint or users.checkpoint.DEFAULT),
        "episode_length": EPISODE,
        "peer": json.loads(peer.stdout.readline()),
        "results": [],
    }

    def record(simulator: str, std_floor: float, sample: bool, episodes: dict) -> None:
        row = {"simulator": simulator, "std_floor": std_floor, "action": "sampled" if sample else "mode", **episodes}
        payload["results"].append(row)
        print(row, flush=True)

    for floor in (True, False):
        pol = policy if floor else dataclasses.replace(policy, std_floor=0.0)
        for sample in (False, True):
            act = jax.jit(lambda k, o, pol=pol, sample=sample: pol.user_action(k, params, o, teacher, sample))
            gym = gym_episodes(peer, act, args.episodes, key)
            record("gymnasium-robotics FetchReachDense-v4", pol.std_floor, sample, gym)
    for sample in (False, True):
        ours = liftjax_episodes(policy, params, args.episodes, key, sample)
        record("liftjax FetchReach (gripper)", policy.std_floor, sample, ours)
    peer.stdin.close()
    peer.wait()
    common.write(args.name, payload)


if __name__ == "__main__":
    main()
