"""One cell-step of a sweep by component, on the device at hand: knockouts of the real programs,
and the rollout's parts timed alone at the programs' shapes.

    python benchmarks/step_profile.py sweeps/user_adaptation_small.yaml data=PATH [key=value ...] [--tag T]

The sweep runs twice through the engine (one pre-training, shared): as it is, and with
max_steps=1, where a chunk is the sessions' rollouts and one step a session. Per cell, with R
rounds (sessions and the validation) and T gradient steps in all:

- rollout (per cell) = the max_steps=1 chunk's seconds / cells, less its R - 1 steps;
- a gradient step, per method = (its full chunk seconds / cells - rollout) / T: LIFT's and
  copy-the-teacher's, whose difference is the critic (copy-the-teacher computes none);
- within the rollout, each part timed alone, jitted and vmapped over the chunk's cells x envs, one
  env step: the MJX env step, the user policy (its action and the teacher's mode beside it, as the
  rollout computes both), the EMG simulator (KNN weights and the feature draw), the decoder's
  forward; the rest of the rollout (its scan, the buffers) is what they leave;
- host work: the run's wall time less its chunks, pre-training and compile waits.

Every figure is per cell-step (a gradient step of one cell), the rollout's spread over the
cell's steps, so the parts add up to the measured chunk rate. benchmarks/results/step_profile[_T]-<platform>.json.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import common  # noqa: E402
from liftjax import emg, envs  # noqa: E402
from liftjax.lift.networks import build, decode  # noqa: E402
from liftjax.sweep import engine, programs, sweepfile  # noqa: E402
from liftjax.users.policy import UserType  # noqa: E402


def _chunks(timings: dict, method: str) -> tuple[float, int]:
    """(chunk seconds, cells) of the run's programs of `method`."""
    progs = [p for p in timings["programs"] if p["method"] in (method, "both")]
    chunks = [c for p in progs for c in p["chunks"] if "seconds" in c]
    return sum(c["seconds"] for c in chunks), sum(c["cells"] for c in chunks)


def _parts(prepared, chunk: int) -> dict:
    """Seconds of one env step of each rollout part, vmapped over `chunk` cells x the envs."""
    prog = prepared.program
    cfg = prog.finetune
    n = chunk * (cfg.samples_per_session // cfg.episode_length)
    policy, tparams = prepared.teacher
    env = envs.make("FetchReach", robot=cfg.robot, episode_length=cfg.episode_length)
    decoder, _ = build(cfg.loss)
    key = jax.random.PRNGKey(0)
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(key, n))
    obs = state.obs
    action = jnp.zeros((n, 3))
    bank = prepared.bank  # one person's; a stacked bank's first person
    if bank.features.ndim == 4:
        bank = jax.tree_util.tree_map(lambda x: x[0], bank)
    utype = UserType(jnp.float32(0.5), jnp.float32(0.5), jnp.float32(1.0))
    params = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), prepared.start_shape.params)

    def user(keys, obs):
        intended = jax.vmap(lambda k, o: policy.user_action(k, tparams, o, utype, cfg.sample_intent))(keys, obs)
        gap = jax.vmap(lambda o: jnp.abs(policy.teacher_mode(tparams, o) - policy.user_mode(tparams, o, utype)))(obs)
        return intended, gap

    x = emg.simulate(key, bank, action)
    timed = {
        "env_step": (jax.jit(jax.vmap(env.step)), (state, action)),
        "user_policy": (jax.jit(user), (jax.random.split(key, n), obs)),
        "emg_simulator": (jax.jit(emg.simulate), (key, bank, action)),
        "decoder_forward": (jax.jit(lambda p, x: decode(decoder, p, x)), (params, x)),
    }
    return {name: common.timed(fn, *args, repeats=5)[1] for name, (fn, args) in timed.items()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file")
    p.add_argument("overrides", nargs="*")
    p.add_argument("--tag", default="")
    args = p.parse_args()
    sweep = sweepfile.load(args.file, args.overrides)
    quick = sweepfile.load(args.file, [*args.overrides, "max_steps=1"])
    with tempfile.TemporaryDirectory() as tmp:
        full = engine.run(sweep, Path(tmp) / "full")["timings"]
        reuse = engine.Options(reuse_pretrained=Path(tmp) / "full")
        knocked = engine.run(quick, Path(tmp) / "rollouts", reuse)["timings"]
    prog = sweep.programs[0]
    cfg = prog.finetune
    rounds = cfg.n_sessions + 1
    steps = sum(prog.steps)
    chunk = full["programs"][0]["chunk"]
    quick_s, quick_cells = _chunks(knocked, prog.method if prog.method != "both" else "lift")
    per_round = quick_s / quick_cells / rounds  # one rollout of one cell (its one step a session included)
    rollout = per_round * rounds
    per_step = {}
    for method in ("lift", "copy_teacher"):
        seconds, cells = _chunks(full, method)
        if cells:
            per_step[method] = (seconds / cells - rollout) / steps
    prepared = programs.prepare(prog, sweep.cells)
    parts = _parts(prepared, chunk)
    env_steps = cfg.episode_length * rounds  # per cell: each part runs once per env step
    rollout_parts = {k: v * env_steps / chunk for k, v in parts.items()}  # seconds per cell
    rollout_parts["rest_of_rollout"] = rollout - sum(rollout_parts.values())
    ms = lambda s: 1e3 * s / steps  # noqa: E731  (a cell's seconds, per cell-step)
    profile = {
        "rollout": {k: ms(v) for k, v in rollout_parts.items()},
        "rollout_total": ms(rollout),
        "gradient_step": {m: 1e3 * v for m, v in per_step.items()},
    }
    if "lift" in per_step and "copy_teacher" in per_step:
        profile["critic"] = 1e3 * (per_step["lift"] - per_step["copy_teacher"])
    chunks_s = sum(_chunks(full, m)[0] for m in ("lift", "copy_teacher"))
    waits = common.program_sum(full, "compile_wait_s") + common.program_sum(full, "pretrain_s")
    payload = {
        "sweep": args.file,
        "overrides": args.overrides,
        "cells": len(sweep.cells),
        "chunk": chunk,
        "steps_per_cell": steps,
        "rounds": rounds,
        "samples_per_session": cfg.samples_per_session,
        "ms_per_cell_step": profile,
        "lift_ms_per_cell_step": 1e3 * (rollout / steps + per_step.get("lift", 0.0)),
        "copy_teacher_ms_per_cell_step": 1e3 * (rollout / steps + per_step.get("copy_teacher", 0.0)),
        "host_s": full["total_s"] - chunks_s - waits,
        "wall_s": full["total_s"],
        "timings": {"full": full, "max_steps_1": knocked},
    }
    for k, v in profile.items():
        print(f"{k}: {v}")
    common.write("step_profile", payload, args.tag)


if __name__ == "__main__":
    main()
