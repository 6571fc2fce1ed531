"""A sweep end to end through the command line with the compilation cache off, cold, warm, and
twice in one process.

    python benchmarks/compile_cache.py sweeps/smoke.yaml [key=value ...]

Three `liftjax sweep` processes, one after the other, each into its own directory: with
`--compile-cache off`; with an empty cache; with that cache again (what a rerun, a resumed
sweep or the same grid with other traced values gets); then one process that runs the sweep twice
(`again`: the second run's figures, which reuses the program the first compiled in that process:
compiling.compile_program's memo). Per run: the process's wall time and the
engine's own timings (run.json: end to end, pre-training, compile, the wait for the compile);
the cache's entries after it; the lines of JAX's cache warnings in its stderr (an executable that
could not be written or read back); and its cells' final (validation) intent MAE, with the largest
difference from the cache-off run's and, for the warm run, from the cold run's (whose executables it
loads: 0 where a loaded program computes what it computed when stored; on a GPU a separate compile,
the cache-off run, need not give the same bits: liftjax/determinism.py).
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import common  # noqa: E402
from liftjax.report import figures  # noqa: E402

RUNS = ("off", "cold", "warm", "again")
TWICE = """
import sys
from liftjax.cli import main
for out in sys.argv[2:]:
    assert main(["--compile-cache", sys.argv[1], "sweep", *OVERRIDES, "--out", out]) == 0
"""
CACHE_WARNING = re.compile(r"persistent (compilation )?cache", re.IGNORECASE)


def _sweep(file: str, overrides: list[str], cache: str, out: Path, twice: bool = False) -> dict:
    """One process's run into `out`; `twice`: the process runs it into out/first, then into `out`."""
    t0 = time.perf_counter()
    if twice:
        script = TWICE.replace("OVERRIDES", repr([file, *overrides]))
        cmd = [sys.executable, "-c", script, cache, str(out.parent / (out.name + "_first")), str(out)]
    else:
        cmd = [sys.executable, "-m", "liftjax.cli", "--compile-cache", cache, "sweep", file, *overrides]
        cmd += ["--out", str(out)]
    proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode:
        raise SystemExit(f"liftjax sweep --compile-cache {cache} failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    t = json.loads((out / "run.json").read_text())["timings"]
    val = figures.validation(pd.read_csv(out / "results.csv")).sort_values("cell")
    warnings = sorted({line.strip()[:300] for line in proc.stderr.splitlines() if CACHE_WARNING.search(line)})
    return {
        "process_wall_s": wall,
        "total_s": t["total_s"],
        **{key: common.program_sum(t, key) for key in ("pretrain_s", "compile_s", "compile_wait_s")},
        "cache_entries": len(list(Path(cache).iterdir())) if cache != "off" else 0,
        "cache_warnings": warnings,
        "final_mae": val["mae"].round(6).tolist(),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("file")
    p.add_argument("overrides", nargs="*")
    p.add_argument("--tag", default="", help="suffix of the result file's name (e.g. the critic kernel)")
    args = p.parse_args()
    runs: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for run in RUNS:
            cache = "off" if run == "off" else str(Path(tmp) / "xla")
            r = runs[run] = _sweep(args.file, args.overrides, cache, Path(tmp) / run, twice=run == "again")
            for other in ("off", "cold") if run in ("warm", "again") else ("off",):
                diff = np.subtract(r["final_mae"], runs[other]["final_mae"])
                r[f"max_abs_mae_diff_vs_{other}"] = float(np.abs(diff).max())
            print(
                run,
                {k: round(v, 4) for k, v in r.items() if isinstance(v, float)},
                f"{r['cache_entries']} entries, {len(r['cache_warnings'])} cache warnings",
                flush=True,
            )
            payload = {"sweep": args.file, "overrides": args.overrides, "runs": runs}
            if "warm" in runs:
                payload["off_over_warm"] = runs["off"]["total_s"] / runs["warm"]["total_s"]
            if "again" in runs:
                payload["warm_over_again"] = runs["warm"]["total_s"] / runs["again"]["total_s"]
            if run == "again":
                t = {k: runs[k]["total_s"] for k in RUNS}
                print(
                    f"end to end: off {t['off']:.1f} s, cold {t['cold']:.1f} s, warm {t['warm']:.1f} s "
                    f"({payload['off_over_warm']:.2f}x), again in one process {t['again']:.1f} s "
                    f"({payload['warm_over_again']:.2f}x over warm)"
                )
            common.write("compile_cache_" + Path(args.file).stem, payload, args.tag)  # after every run


if __name__ == "__main__":
    main()
