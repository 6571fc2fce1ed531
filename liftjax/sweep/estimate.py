"""What a sweep will cost: its fine-tuning time estimated from the sweeps measured in
benchmarks/results/ (a liftjax checkout's; absent from an installed package, then no estimate).

Each measured sweep_throughput JSON gives its fine-tuning chunks' seconds per critic FLOP (its
critic FLOPs: `critic_tflops_end_to_end` x its wall time); a sweep's estimate on that device and
critic path is its own critic FLOPs times that rate. It covers the fine-tuning chunks only, not
compiling, pre-training or host work, and scales by FLOPs what was measured at other sizes, so it
is a rough guide: the JSON it came from is named beside it.
"""

from __future__ import annotations

import json
from pathlib import Path

RESULTS = Path(__file__).resolve().parents[2] / "benchmarks" / "results"


def measured_rates(results: Path = RESULTS) -> list[dict]:
    """Per (device, critic kernel) measured: the seconds per critic FLOP of its largest measured
    sweep (the most cell-steps), with the JSON's name."""
    best: dict = {}
    for path in sorted(results.glob("sweep_throughput_*.json")):
        try:
            d = json.loads(path.read_text())
            chunks = sum(c.get("seconds", 0.0) for p in d["vectorised"]["programs"] for c in p["chunks"])
            flops = d["critic_tflops_end_to_end"] * 1e12 * d["vectorised"]["wall_s"]
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if (
            d["vectorised"].get("from_earlier_run")
            or chunks <= 0
            or flops <= 0
            or "deterministic" in d.get("xla_flags", "")
        ):
            continue  # a serial-only rerun, or deterministic kernels (slower by design)
        kernel = next((o.split("=", 1)[1] for o in d.get("overrides", []) if o.startswith("critic_kernel=")), "auto")
        key = (d["device"], kernel)
        if key not in best or d["cell_steps"] > best[key]["cell_steps"]:
            best[key] = {
                "device": d["device"],
                "critic_kernel": kernel,
                "cell_steps": d["cell_steps"],
                "s_per_flop": chunks / flops,
                "json": path.name,
            }
    return list(best.values())


def estimates(flops: float, rates: list[dict]) -> list[dict]:
    """The fine-tuning seconds of a sweep of `flops` critic FLOPs at each measured rate."""
    return [{**r, "fine_tuning_s": flops * r["s_per_flop"]} for r in rates]
