"""A sweep end to end at XLA's default CPU backend optimisation level beside level 1 (what the test
suite compiles at: tests/conftest.py's FAST_COMPILE), the compilation cache off.

    python benchmarks/xla_opt_level.py sweeps/smoke.yaml [key=value ...] [--repeats 2]

Each repeat runs one `liftjax sweep` process per level, the levels alternating, each with
--compile-cache off and XLA_FLAGS naming the level (nothing for the default). Per run: the
process's wall time and the engine's timings (benchmarks/compile_cache.py's `_sweep`), and the
cells' final (validation) MAE, with the largest difference from the default level's.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import common  # noqa: E402
from benchmarks.compile_cache import _sweep  # noqa: E402

LEVELS = {"default": "", "level1": "--xla_backend_optimization_level=1"}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("file")
    p.add_argument("overrides", nargs="*")
    p.add_argument("--repeats", type=int, default=2)
    args = p.parse_args()
    base = os.environ.get("XLA_FLAGS", "")
    runs: dict[str, list] = {name: [] for name in LEVELS}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):
            for name, flag in LEVELS.items():
                os.environ["XLA_FLAGS"] = " ".join(filter(None, (base, flag)))
                r = _sweep(args.file, args.overrides, "off", Path(tmp) / f"{name}_{i}")
                runs[name].append(r)
                print(name, i, {k: round(v, 4) for k, v in r.items() if isinstance(v, float)}, flush=True)
    os.environ["XLA_FLAGS"] = base
    reference = runs["default"][0]["final_mae"]
    for r in (r for rs in runs.values() for r in rs):
        r["max_abs_mae_diff_vs_default"] = float(np.abs(np.subtract(r["final_mae"], reference)).max())
    best = {
        name: {k: min(r[k] for r in rs) for k in ("process_wall_s", "total_s", "compile_s")}
        for name, rs in runs.items()
    }
    payload = {
        "sweep": args.file,
        "overrides": args.overrides,
        "levels": LEVELS,
        "runs": runs,
        "best": best,
        "default_over_level1": {k: best["default"][k] / best["level1"][k] for k in best["default"]},
    }
    print("best of", args.repeats, best, "default / level 1:", payload["default_over_level1"])
    common.write("xla_opt_level_" + Path(args.file).stem, payload)


if __name__ == "__main__":
    main()
