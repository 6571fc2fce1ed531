"""The first stage of every GPU session: does the default path compile and run here, and agree with XLA?

    python benchmarks/gpu_check.py [--data PATH] [key=value ...]

A few cells of sweeps/user_adaptation.yaml at the paper's sizes (the 3 x 256 critic, batch 256,
2,000-sample sessions, its pre-training; one session of CHECK_STEPS Adam steps, b in {0, .5, 1},
LIFT, two seeds) run twice through the sweep engine, as `liftjax sweep` runs them: first on the
default path (critic_kernel and matmul_dtype auto), which must be the Mosaic GPU kernel on a GPU
and must not have fallen back to XLA, then on XLA bfloat16 from the same pre-training. It passes
when both finish, no cell diverged, every MAE is finite, the grid means of the validation MAE
differ by at most MEAN_BAR and no cell's by more than CELL_BAR (sanity bars against a broken
kernel: one session's closed loop already spreads single cells; benchmarks/smoke_agreement.py
measures the agreement itself). `--out DIR` keeps both runs (DIR/default, DIR/xla), so a later
sweep can reuse the pre-training (`--reuse-pretrained DIR/default`).
The JSON (benchmarks/results/gpu_check-<platform>.json) records both runs either way; the last
line is `check: ok ...` or `check: FAILED: <why>`, and the exit status 0 or 1.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import traceback
from pathlib import Path

import jax
import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import common  # noqa: E402
from liftjax.errors import first_line  # noqa: E402
from liftjax.sweep import engine, sweepfile  # noqa: E402

SWEEP = Path(__file__).resolve().parents[1] / "sweeps" / "user_adaptation.yaml"
CHECK_STEPS = 200
MEAN_BAR, CELL_BAR = 0.02, 0.1
SEEDS = (1001, 123)
CELLS = [
    "noise_slope=0.0",
    "alpha=1.0",
    "copy_teacher=false",
    "n_sessions=1",
    f"max_steps={CHECK_STEPS}",
]
NOISE = (0.0, 0.5, 1.0)


def _run(overrides: list[str], out: Path, reuse: Path | None) -> dict:
    """One engine run of the check's cells (one per b in NOISE and seed): timings, kernel, per-cell val MAE."""
    grid = [f"seed={','.join(map(str, SEEDS))}", f"noise={','.join(map(str, NOISE))}"]
    sweep = sweepfile.load(SWEEP, [*CELLS, *grid, *overrides])
    lines: list[str] = []
    t0 = time.perf_counter()
    info = engine.run(sweep, out, engine.Options(reuse_pretrained=reuse), echo=lines.append)
    wall = time.perf_counter() - t0
    df = pd.read_csv(out / "results.csv")
    val = df[df.session == "val"].sort_values("cell")
    prog = info["timings"]["programs"]
    return {
        "wall_s": wall,
        "critic_kernel": [p["critic_kernel"] for p in info["programs"]],
        "matmul_dtype": [p["matmul_dtype"] for p in info["programs"]],
        "fallback": [p.get("critic_fallback") for p in prog],
        "compile_s": common.program_sum(info["timings"], "compile_s"),
        "val_mae": val["mae"].tolist(),
        "diverged": bool(df["diverged"].any()),
        "finite": bool(np.isfinite(df["mae"]).all()),
        "log": lines,
    }


def _verdict(default: dict, xla: dict, gpu: bool) -> str | None:
    """None if the check passes, else why not."""
    if gpu and (default["critic_kernel"] != ["mgpu"] * len(default["critic_kernel"]) or any(default["fallback"])):
        ran = f"{default['critic_kernel']} (fallback {default['fallback']})"
        return f"the default path ran {ran}, not the Mosaic GPU kernel"
    for name, run in (("default", default), ("xla", xla)):
        if run["diverged"] or not run["finite"]:
            return f"the {name} run diverged or gave a non-finite MAE"
    diff = np.subtract(default["val_mae"], xla["val_mae"])
    if abs(diff.mean()) > MEAN_BAR or np.abs(diff).max() > CELL_BAR:
        return (
            f"validation MAE differs from XLA's by {diff.mean():+.4f} on the mean (bar {MEAN_BAR}), up to "
            f"{np.abs(diff).max():.4f} in a cell (bar {CELL_BAR})"
        )
    return None


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", default=None, help="dataset folder or feature export (default: the synthetic stand-in)")
    p.add_argument("--out", default=None, help="keep both runs here (default: a temporary folder)")
    p.add_argument("overrides", nargs="*", help="more key=value for both runs")
    args = p.parse_args()
    extra = [*([f"data={args.data}"] if args.data else []), *args.overrides]
    gpu = jax.default_backend() == "gpu"
    payload: dict = {"sweep": str(SWEEP.name), "cells": CELLS, "noise": list(NOISE), "overrides": extra}
    why = None
    with tempfile.TemporaryDirectory() as tmp:
        tmp = args.out or tmp
        try:
            payload["default"] = _run(extra, Path(tmp) / "default", None)
            payload["xla"] = _run(
                [*extra, "critic_kernel=xla", "matmul_dtype=bfloat16"], Path(tmp) / "xla", Path(tmp) / "default"
            )
            why = _verdict(payload["default"], payload["xla"], gpu)
        except Exception as e:  # a compile or run that raised: the reason, in one line, and the traceback in the JSON
            why = first_line(e)[:400]
            payload["traceback"] = traceback.format_exc()
    payload["ok"] = why is None
    payload["why"] = why
    common.write("gpu_check", payload)
    if why is not None:
        print(f"check: FAILED: {why}")
        return 1
    d, x = payload["default"], payload["xla"]
    print(
        f"check: ok on {common.device_name()}: default path {d['critic_kernel']} ({d['wall_s']:.1f} s, compile "
        f"{d['compile_s']:.1f} s), XLA {x['wall_s']:.1f} s; val MAE {np.round(d['val_mae'], 4).tolist()} against "
        f"{np.round(x['val_mae'], 4).tolist()}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
