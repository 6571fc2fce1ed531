"""Env steps/s against batch size for both FetchReach robots, and Gymnasium-Robotics as the peer.

    python benchmarks/env_throughput.py                       # sizes suited to the device
    python benchmarks/env_throughput.py --sizes 1 64 1024 --steps 20

An env step is one 0.04 s control step (20 physics substeps). The peer,
FetchReachDense-v4 stepped one env at a time on the CPU, runs in a side environment
(`--peer-python PATH`, a Python with gymnasium-robotics and mujoco<3.4) when given.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import jax

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import common  # noqa: E402
from liftjax import envs  # noqa: E402

PEER_SCRIPT = """
import time, json, gymnasium as gym, gymnasium_robotics, numpy as np
gym.register_envs(gymnasium_robotics)
env = gym.make("FetchReachDense-v4"); env.reset(seed=0)
rng = np.random.default_rng(0); n = {steps}
t0 = time.perf_counter()
for i in range(n):
    obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 4))
    if term or trunc: env.reset()
dt = time.perf_counter() - t0
import mujoco, gymnasium_robotics as gr
print(json.dumps({{"env_steps_per_s": n / dt, "mujoco": mujoco.__version__, "gymnasium_robotics": gr.__version__}}))
"""


def make_rollout(env, n_envs: int, steps: int):
    @jax.jit
    def rollout(key):
        state = jax.vmap(env.reset)(jax.random.split(key, n_envs))

        def body(carry, _):
            state, key = carry
            key, sub = jax.random.split(key)
            action = jax.random.uniform(sub, (n_envs, 3), minval=-1.0, maxval=1.0)
            return (jax.vmap(env.step)(state, action), key), None

        (state, _), _ = jax.lax.scan(body, (state, key), None, length=steps)
        return state.obs

    return rollout


def measure(robot: str, sizes: list[int], steps: int, rows: list[dict], save) -> list[dict]:
    """Appends one row per batch size to `rows`, saving after each (a cut-off run keeps them)."""
    env = envs.make("FetchReach", robot=robot, episode_length=10**9)
    for n in sizes:
        first, best = common.timed(make_rollout(env, n, steps), jax.random.PRNGKey(0), repeats=2)
        rows.append(
            {
                "robot": robot,
                "envs": n,
                "steps": steps,
                "seconds": best,
                "compile_s": first - best,
                "env_steps_per_s": n * steps / best,
            }
        )
        print(json.dumps(rows[-1]), flush=True)
        save()
    return rows


def peer(python: str, steps: int) -> dict:
    out = subprocess.run([python, "-c", PEER_SCRIPT.format(steps=steps)], capture_output=True, text=True)
    if out.returncode != 0:
        return {"error": out.stderr.strip().splitlines()[-1]}
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    gpu = jax.devices()[0].platform != "cpu"
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--robots", nargs="+", default=["gripper", "arm"])
    p.add_argument(
        "--sizes", nargs="+", type=int, default=[1, 64, 1024, 4096, 16384, 65536] if gpu else [1, 16, 64, 256, 1024]
    )
    p.add_argument(
        "--arm-max",
        type=int,
        default=None,
        help="largest batch for the arm (CPU default 16: MJX on the CPU steps the arm at ~2 env steps/s once vmapped)",
    )
    p.add_argument("--steps", type=int, default=50 if gpu else 20, help="control steps per rollout")
    p.add_argument("--peer-python", default=None)
    args = p.parse_args()
    arm_max = args.arm_max or (max(args.sizes) if gpu else 16)
    rows: list[dict] = []
    payload = {"substeps_per_env_step": envs.fetch_reach.N_SUBSTEPS, "results": rows}
    if args.peer_python:
        payload["peer"] = {"env": "FetchReachDense-v4 (Gymnasium-Robotics, 1 env, CPU)", **peer(args.peer_python, 2000)}
    for robot in args.robots:
        sizes = [n for n in args.sizes if robot != "arm" or n <= arm_max]
        measure(robot, sizes, args.steps, rows, lambda: common.write("env_throughput", payload))
    if "env_steps_per_s" in payload.get("peer", {}):
        best = {r: max(x["env_steps_per_s"] for x in rows if x["robot"] == r) for r in args.robots}
        payload["ratio_best_to_peer"] = {r: v / payload["peer"]["env_steps_per_s"] for r, v in best.items()}
    common.write("env_throughput", payload)


if __name__ == "__main__":
    main()
