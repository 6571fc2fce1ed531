"""Does the fast path change the science? The smoke grid's final (validation) intent MAE per
cell under each critic path (XLA f32 / bf16, fused f32 / bf16, on the GPU Mosaic GPU bf16), against XLA f32.

    python benchmarks/smoke_agreement.py [sweeps/smoke.yaml] [key=value ...] [--variants ...]
    (the Mosaic GPU kernel, on a GPU: ... sweeps/smoke.yaml hidden=[256,256,256] --variants xla-f32 mgpu-bf16 ...)

Every variant runs the same cells with the same seeds through `liftjax sweep`'s engine; the
JSON gives each variant's per-cell final MAE, its largest per-cell difference from XLA f32 and
the difference of the grid means with its standard error over the cells (the bar: 0.005;
benchmarks/agreement.yaml, the smoke grid over 16 seeds, makes that error small). Two
yardsticks: XLA f32 with the other seed (one-seed grids only), what a cell's final MAE after 3
closed-loop sessions does when only the sample path changes; and XLA f32 again with the same
seed, what the same path does run to run on this device (on a GPU it is not bit-reproducible).

    python benchmarks/smoke_agreement.py --summarise RESULT.json [--reference xla-bf16]

re-reads a written result and prints every variant against the reference variant, over all
cells and per method (LIFT, copy-the-teacher), from its per-cell MAEs.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import jax
import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import common  # noqa: E402
from liftjax.report import figures  # noqa: E402
from liftjax.sweep import engine, sweepfile  # noqa: E402

VARIANTS = {
    "xla-f32": ["critic_kernel=xla", "matmul_dtype=float32"],
    "xla-bf16": ["critic_kernel=xla", "matmul_dtype=bfloat16"],
    "fused-f32": ["critic_kernel=fused", "matmul_dtype=float32"],
    "fused-bf16": ["critic_kernel=fused", "matmul_dtype=bfloat16"],
    # GPU only, and the 3 x 256 critic: run every variant with the override hidden=[256,256,256]
    "mgpu-bf16": ["critic_kernel=mgpu", "matmul_dtype=bfloat16"],
    # the yardstick: XLA f32 again with the other seed, i.e. what a different sample path does
    "xla-f32-seed1": ["critic_kernel=xla", "matmul_dtype=float32", "seed=1"],
    # the floor: XLA f32 again, same seed (on a GPU, XLA's reductions are not bit-reproducible)
    "xla-f32-again": ["critic_kernel=xla", "matmul_dtype=float32"],
}
BAR = 0.005


def _against(diffs: np.ndarray) -> dict:
    """A variant's per-cell final-MAE differences from XLA f32, summarised: the largest, the mean
    (with its standard error over the cells, paired), the mean absolute, and the bar on each."""
    n = len(diffs)
    se = float(np.std(diffs, ddof=1) / np.sqrt(n)) if n > 1 else float("nan")
    out = {
        "max_abs_diff_vs_xla_f32": float(np.abs(diffs).max()),
        "grid_mean_diff_vs_xla_f32": float(diffs.mean()),
        "grid_mean_diff_se": se,
        "mean_abs_diff_vs_xla_f32": float(np.abs(diffs).mean()),
    }
    out["cells_within_bar"] = out["max_abs_diff_vs_xla_f32"] <= BAR
    out["grid_mean_within_bar"] = abs(out["grid_mean_diff_vs_xla_f32"]) <= BAR
    return out


def _compare(results: dict) -> None:
    """Adds each finished variant's summary against XLA f32 (once that has run) to its entry."""
    ref = results.get("xla-f32")
    for r in results.values() if ref else ():
        r.update(_against(np.subtract(r["final_mae"], ref["final_mae"])))


def summarise(path: str, reference: str) -> None:
    """Prints each variant of a written result against `reference`, over all cells and per method."""
    record = json.loads(Path(path).read_text())
    cells = sweepfile.load(record["sweep"], record["overrides"]).cells
    method = np.array(["copy_teacher" if c["copy_teacher"] else "lift" for c in cells])
    variants = record["variants"]
    if reference not in variants:
        raise SystemExit(f"{path}: no variant {reference!r} (it has {', '.join(variants)})")
    ref = np.array(variants[reference]["final_mae"])
    rows = []
    for name, v in variants.items():
        diffs = np.array(v["final_mae"]) - ref
        for which, keep in (
            ("all", np.ones(len(ref), bool)),
            ("lift", method == "lift"),
            ("copy_teacher", method == "copy_teacher"),
        ):
            if keep.any():
                a = _against(diffs[keep])
                rows.append(
                    {
                        "variant": name,
                        "cells": which,
                        "n": int(keep.sum()),
                        "max_abs": a["max_abs_diff_vs_xla_f32"],
                        "mean": a["grid_mean_diff_vs_xla_f32"],
                        "se": a["grid_mean_diff_se"],
                        "mean_abs": a["mean_abs_diff_vs_xla_f32"],
                    }
                )
    print(f"{path}: final MAE against {reference}")
    print(pd.DataFrame(rows).to_string(index=False, float_format=lambda x: f"{x:.4f}"))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("file", nargs="?", default="sweeps/smoke.yaml")
    p.add_argument("overrides", nargs="*")
    p.add_argument("--summarise", metavar="RESULT.json", help="print a written result per method, and run nothing")
    p.add_argument("--reference", default="xla-f32", help="the variant --summarise compares against")
    gpu = jax.default_backend() == "gpu"
    p.add_argument(
        "--variants",
        nargs="+",
        default=[v for v in VARIANTS if gpu or not v.startswith("mgpu")],
        choices=list(VARIANTS),
    )
    p.add_argument("--tag", default="", help="suffix of the result file's name")
    args = p.parse_args()
    if args.summarise:
        summarise(args.summarise, args.reference)
        return
    results: dict[str, dict] = {}
    payload = {"sweep": args.file, "overrides": args.overrides, "bar": BAR, "variants": results}
    sweeps = {}
    for name in args.variants:
        sweeps[name] = sweepfile.load(args.file, args.overrides + VARIANTS[name])
    sizes = {name: len(s.cells) for name, s in sweeps.items()}
    if len(set(sizes.values())) > 1:  # e.g. xla-f32-seed1 on a file that sweeps the seed
        raise SystemExit(f"{args.file}: the variants' grids differ in size ({sizes}), so their cells do not pair up")
    with tempfile.TemporaryDirectory() as tmp:
        for name, sweep in sweeps.items():
            info = engine.run(sweep, Path(tmp) / name)
            df = pd.read_csv(Path(tmp) / name / "results.csv")
            val = figures.validation(df).sort_values("cell")
            results[name] = {
                "final_mae": val["mae"].round(6).tolist(),
                "wall_s": info["timings"]["total_s"],
                "diverged": bool(val["diverged"].any()),
            }
            _compare(results)
            common.write("smoke_agreement", payload, args.tag)  # after every variant: a time limit keeps the done ones
    for name, r in results.items() if "xla-f32" in results else ():
        print(
            f"{name}: final MAE {r['final_mae']}  vs xla-f32: max |diff| {r['max_abs_diff_vs_xla_f32']:.4f}, "
            f"grid mean diff {r['grid_mean_diff_vs_xla_f32']:+.4f} (standard error {r['grid_mean_diff_se']:.4f})"
        )


if __name__ == "__main__":
    main()
