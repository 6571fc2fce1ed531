"""Rewrite liftjax/sweep/rates.json (what `liftjax sweep --dry-run` estimates from) from measured
runs: one run folder (or run.json) per device kind, the largest run of the defaults there is.

    python benchmarks/estimate_rates.py ../shared/results/user_adaptation_1e0e0d3_h200 \
        docs/results/user_adaptation_run.json

A later run of a device kind already listed replaces it. Each entry names its run, commit, cells
and measured end-to-end seconds.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from liftjax.checkpoints import atomic_write
from liftjax.sweep import estimate


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", help="run folders (holding run.json) or run.json files")
    p.add_argument("--out", default=str(estimate.RATES))
    a = p.parse_args()
    devices = {d["device"]: d for d in estimate.measured(Path(a.out))}
    for run in map(Path, a.runs):
        path = run / "run.json" if run.is_dir() else run
        rates = estimate.rates_from_run(json.loads(path.read_text()), str(path))
        devices[rates["device"]] = rates
        print(f"{rates['device']}: {json.dumps(rates['s_per_cell_step'])} s per cell-step, from {path}")
    text = json.dumps({"devices": sorted(devices.values(), key=lambda d: d["device"])}, indent=1) + "\n"
    atomic_write(Path(a.out), lambda f: f.write_text(text))


if __name__ == "__main__":
    main()
