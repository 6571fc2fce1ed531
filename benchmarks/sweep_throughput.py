"""A whole sweep end to end (compile included), against the same cells run one at a time.

    python benchmarks/sweep_throughput.py sweeps/user_adaptation.yaml data=PATH [--serial-cells 2]

The vectorised run is `liftjax sweep` itself; the serial baseline runs the first few cells
with `--serial` (the same code, one cell per call, what a W&B agent looping over runs gets)
and is extrapolated per cell to the whole grid. The FLOP fraction counts the critic's
analytic FLOPs (benchmarks/lift_throughput.py) over every gradient step of the grid.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
from pathlib import Path

import jax

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import common  # noqa: E402
from benchmarks.lift_throughput import PEAK_TFLOPS, critic_flops  # noqa: E402
from liftjax import config  # noqa: E402
from liftjax.sweep import engine, sweepfile  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("file")
    p.add_argument("overrides", nargs="*")
    p.add_argument("--serial-cells", type=int, default=2)
    p.add_argument("--chunk", type=int, default=None)
    p.add_argument("--out", default=None, help="keep the vectorised run's output here")
    args = p.parse_args()
    axes, notes, text = sweepfile.load(args.file, args.overrides)
    cells = sweepfile.cells(axes)
    sweep = engine.Sweep(cells, axes, notes, text, args.file)
    payload = {"sweep": args.file, "overrides": args.overrides, "cells": len(cells)}
    steps = sum(sum(config.finetune_config(c).session_steps()) for c in cells)
    flops = sum(critic_flops(config.loss_config(c), c["batch_size"]) * sum(config.finetune_config(c).session_steps())
                for c in cells)
    payload["cell_steps"] = steps
    with tempfile.TemporaryDirectory() as tmp:
        info = engine.run(sweep, Path(args.out) if args.out else Path(tmp) / "vec", chunk=args.chunk)
        t = info["timings"]
        payload["vectorised"] = {"wall_s": t["total_s"], "programs": t["programs"], "out": args.out}
        kind = jax.devices()[0].device_kind
        peak = next((v for k, v in PEAK_TFLOPS.items() if k in kind), None)
        payload["critic_tflops_end_to_end"] = flops / t["total_s"] / 1e12
        if peak:
            dtype = cells[0]["matmul_dtype"]
            payload["fraction_of_dense_peak_end_to_end"] = payload["critic_tflops_end_to_end"] / peak[dtype]
        k = min(args.serial_cells, len(cells))
        sub = dataclasses.replace(sweep, cells=cells[:k])
        info = engine.run(sub, Path(tmp) / "serial", serial=True)
        t = info["timings"]
        compile_s = sum(pr.get("compile_s", 0.0) for pr in t["programs"])
        per_cell = (t["total_s"] - compile_s - sum(pr.get("prepare_s", 0.0) for pr in t["programs"])) / k
        payload["serial"] = {"cells_run": k, "wall_s": t["total_s"], "compile_s": compile_s,
                             "per_cell_s": per_cell, "extrapolated_grid_s": compile_s + per_cell * len(cells)}
        payload["serial_over_vectorised"] = payload["serial"]["extrapolated_grid_s"] / payload["vectorised"]["wall_s"]
    name = "sweep_throughput_" + Path(args.file).stem
    common.write(name, payload)


if __name__ == "__main__":
    main()
