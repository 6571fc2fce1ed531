"""A whole sweep end to end (compile included), against the same cells run one at a time.

    python benchmarks/sweep_throughput.py sweeps/user_adaptation.yaml data=PATH [--serial-cells 2]

The vectorised run is `liftjax sweep` itself; the serial baseline runs the first few cells
with `--serial` (the same code, one cell per call, what a W&B agent looping over runs gets)
and is extrapolated per cell to the whole grid (it reuses the vectorised run's
pre-training and is charged the same pre-training time; with its one-off costs, host
preparation and compile waits, measured as they came). The FLOP fraction counts the critic's
analytic FLOPs (liftjax.lift.losses.critic_flops; one batch for a copy-the-teacher-only
program) over every gradient step of the grid.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import jax

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import common  # noqa: E402
from benchmarks.lift_throughput import peak_tflops  # noqa: E402
from liftjax.sweep import engine, kinds, sweepfile  # noqa: E402


def _chunk_seconds(timings: dict) -> float:
    return sum(c.get("seconds", 0.0) for pr in timings["programs"] for c in pr["chunks"])


def _serial(sub: sweepfile.Sweep, n_cells: int, vec_out: Path, pretrain_s: float, out: Path) -> dict:
    """The first cells one at a time, extrapolated to the grid's n_cells. Everything but the cells
    (host preparation, waiting for compiles) is paid once; the serial grid pays the vectorised
    run's pre-training (pretrain_s) in place of loading it."""
    t = engine.run(sub, out, engine.Options(serial=True, reuse_pretrained=vec_out))["timings"]
    k = len(sub.cells)
    per_cell = _chunk_seconds(t) / k
    overhead = t["total_s"] - _chunk_seconds(t) - common.program_sum(t, "pretrain_s")
    return {
        "cells_run": k,
        "wall_s": t["total_s"],
        "compile_s": common.program_sum(t, "compile_s"),
        "overhead_s": overhead,
        "per_cell_s": per_cell,
        "pretraining_s": pretrain_s,
        "extrapolated_grid_s": pretrain_s + overhead + per_cell * n_cells,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("file")
    p.add_argument("overrides", nargs="*")
    p.add_argument("--serial-cells", type=int, default=2, help="cells of the serial baseline (0: none)")
    p.add_argument("--chunk", type=int, default=None)
    p.add_argument("--out", default=None, help="keep the vectorised run's output here")
    p.add_argument(
        "--vectorised-run",
        default=None,
        metavar="DIR",
        help="take the vectorised timings from this completed sweep (same file, same device "
        "kind) and run only the serial baseline",
    )
    p.add_argument(
        "--reuse-pretrained",
        default=None,
        metavar="DIR",
        help="take the pre-trained decoder from this sweep directory's cache where it matches "
        "(its pre-training time is then not in wall_s)",
    )
    p.add_argument("--tag", default="", help="suffix of the result file's name (e.g. the critic kernel)")
    args = p.parse_args()
    sweep = sweepfile.load(args.file, args.overrides)
    cells = sweep.cells
    payload = {"sweep": args.file, "overrides": args.overrides, "cells": len(cells)}
    steps = sum(len(p.cells) * sum(p.steps) for p in sweep.programs)
    flops = sum(kinds.critic_work(p) for p in sweep.programs)
    payload["cell_steps"] = steps
    with tempfile.TemporaryDirectory() as tmp:
        if args.vectorised_run:  # a completed `liftjax sweep` of this file: take its run.json
            vec_out = Path(args.vectorised_run)
            info = json.loads((vec_out / "run.json").read_text())
            if info["resolved_cells"] != cells or info["device_kind"] != jax.devices()[0].device_kind:
                raise SystemExit(f"{vec_out} holds another sweep or ran on another device")
        else:
            vec_out = Path(args.out) if args.out else Path(tmp) / "vec"
            info = engine.run(sweep, vec_out, engine.Options(chunk=args.chunk, reuse_pretrained=args.reuse_pretrained))
        t = info["timings"]
        payload["vectorised"] = {
            "wall_s": t["total_s"],
            "programs": t["programs"],
            "out": str(vec_out),
            "from_earlier_run": bool(args.vectorised_run),
        }
        peak = peak_tflops()
        payload["critic_tflops_end_to_end"] = flops / t["total_s"] / 1e12
        if peak:
            dtype = cells[0]["matmul_dtype"]
            payload["fraction_of_dense_peak_end_to_end"] = payload["critic_tflops_end_to_end"] / peak[dtype]
        k = min(args.serial_cells, len(cells))
        if k:
            payload["serial"] = _serial(
                sweepfile.load(args.file, args.overrides, first=k),
                len(cells),
                vec_out,
                common.program_sum(t, "pretrain_s"),
                Path(tmp) / "serial",
            )
            payload["serial_over_vectorised"] = payload["serial"]["extrapolated_grid_s"] / t["total_s"]
    common.write("sweep_throughput_" + Path(args.file).stem, payload, args.tag)


if __name__ == "__main__":
    main()
