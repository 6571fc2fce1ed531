"""What a sweep will cost, end to end, on a device measured before: rates.json beside this module
(package data) holds, per device kind, the rates of one measured run of the defaults (its
run.json: `liftjax sweep` wrote it), and names that run.

A sweep's estimate on a device: host preparation, then the longer of the pre-training (seconds per
row and epoch, times each distinct pre-training's rows and epochs) and one program's compile (the
programs compile in the background from the start, beside the pre-training), then every program's
fine-tuning (seconds per cell-step of its method, times its cells and steps). It carries the
measured run's chunk sizes, critic kernel and matmul dtype: a sweep far from them (a few cells, a
kernel named by hand) is a rough guide. `rates_from_run` turns a run.json into a device's rates
(`python benchmarks/estimate_rates.py RUN_DIR ...` rewrites rates.json).
"""

from __future__ import annotations

import json
from pathlib import Path

RATES = Path(__file__).with_name("rates.json")


def rates_from_run(run: dict, name: str) -> dict:
    """The rates of one run.json (`run`, named `name` in the estimates): seconds per cell-step by
    method (chunk seconds over cells x steps; a "both" program counts as LIFT), per pre-training row
    and epoch, a program's compile and the host preparation, with the run's device and commit."""
    per_method: dict[str, list[float]] = {}
    pretrain = compile_s = prepare = 0.0
    n_compiled = 0
    described = {p["program"]: p for p in run["programs"]}
    for t in run["timings"]["programs"]:
        steps = sum(described[t["program"]]["steps_per_session"])
        chunks = [c for c in t["chunks"] if "seconds" in c]
        if chunks:
            method = "lift" if t["method"] == "both" else t["method"]
            rate = sum(c["seconds"] for c in chunks) / (sum(c["cells"] for c in chunks) * steps)
            per_method.setdefault(method, []).append(rate)
        if t.get("pretrain_s") and t.get("pretrained", {}).get("counts"):
            rows_epochs = t["pretrained"]["counts"]["train"] * t["pretrained"]["epochs"]
            pretrain = max(pretrain, t["pretrain_s"] / rows_epochs)
        if "compile_s" in t:
            compile_s += t["compile_s"]
            n_compiled += 1
        prepare += t.get("prepare_s", 0.0)
    return {
        "device": run["device_kind"],
        "s_per_cell_step": {m: sum(r) / len(r) for m, r in per_method.items()},
        "pretrain_s_per_row_epoch": pretrain,
        "compile_s": compile_s / max(1, n_compiled),
        "prepare_s": prepare,
        "source": {
            "run": name,
            "commit": run.get("commit"),
            "cells": len(run["cells"]) if isinstance(run["cells"], list) else run["cells"],
            "end_to_end_s": run["timings"]["total_s"],
        },
    }


def measured(path: Path = RATES) -> list[dict]:
    """The devices' rates (rates.json); [] where the file is absent or unreadable."""
    try:
        return json.loads(Path(path).read_text())["devices"]
    except (OSError, ValueError, KeyError):
        return []


def estimate(programs, rates: dict) -> dict:
    """The end-to-end seconds of `programs` (sweepfile.load's Programs) at a device's `rates`,
    with its parts; None parts where the rates lack a method (no estimate then)."""
    steps: dict[str, int] = {}  # cell-steps by method ("both" counts as LIFT; a pre-training sweep's "pretrain")
    for p in programs:
        m = "lift" if p.method == "both" else p.method
        steps[m] = steps.get(m, 0) + len(p.cells) * sum(p.steps)
    if any(n and m not in rates["s_per_cell_step"] for m, n in steps.items()):
        return {"device": rates["device"], "end_to_end_s": None, "source": rates["source"]}
    fine_tuning = sum(n * rates["s_per_cell_step"][m] for m, n in steps.items() if n)
    pretrainings = {p.pretrain_hash: p.pretraining_rows * p.pretrain.epochs for p in programs}
    pretrain = rates["pretrain_s_per_row_epoch"] * sum(pretrainings.values())
    waited = max(pretrain, rates["compile_s"] if programs else 0.0)
    return {
        "device": rates["device"],
        "end_to_end_s": rates["prepare_s"] + waited + fine_tuning,
        "fine_tuning_s": fine_tuning,
        "pretrain_s": pretrain,
        "compile_s": rates["compile_s"],
        "source": rates["source"],
    }


def estimates(programs, rates: list[dict]) -> list[dict]:
    """estimate() at each measured device's rates."""
    return [estimate(programs, r) for r in rates]
