"""Shared by the benchmarks: timing, the machine/version record, and the JSON writer."""

from __future__ import annotations

import datetime
import json
import os
import platform
import shlex
import sys
import time
from pathlib import Path

import jax

from liftjax import checkpoints

RESULTS = Path(__file__).parent / "results"


def device_name() -> str:
    d = jax.devices()[0]
    if d.platform == "cpu":
        return f"cpu ({platform.processor() or platform.machine()}, {_cpu_count()} cores)"
    return f"{d.platform} {d.device_kind} x{jax.device_count()}"


def _cpu_count() -> int:
    import os

    return len(os.sched_getaffinity(0))


def versions() -> dict[str, str]:
    return {"python": platform.python_version(), **checkpoints.versions()}


def timed(fn, *args, repeats: int = 3) -> tuple[float, float]:
    """(compile+first-call seconds, best of `repeats` seconds) for a jitted fn."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return first, best


def program_sum(timings: dict, key: str) -> float:
    """A per-program time of a sweep's run.json timings (compile_s, pretrain_s) summed over its programs."""
    return sum(pr.get(key, 0.0) for pr in timings["programs"])


def write(name: str, payload: dict, tag: str = "") -> Path:
    """Writes benchmarks/results/NAME[_TAG]-<platform>.json with device, versions and command (a tag
    keeps an earlier run's file)."""
    name += f"_{tag}" if tag else ""
    RESULTS.mkdir(parents=True, exist_ok=True)
    platform_tag = jax.devices()[0].platform
    record = {
        "benchmark": name,
        "device": device_name(),
        "versions": versions(),
        "command": "python " + shlex.join(sys.argv),
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        **({"xla_flags": os.environ["XLA_FLAGS"]} if os.environ.get("XLA_FLAGS") else {}),
        **payload,
    }
    path = RESULTS / f"{name}-{platform_tag}.json"
    path.write_text(json.dumps(record, indent=2) + "\n")
    print(f"wrote {path}")
    return path
