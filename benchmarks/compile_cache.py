"""A sweep end to end through the command line with the compilation cache off, cold and warm.

    python benchmarks/compile_cache.py sweeps/smoke.yaml [key=value ...]

Three `liftjax sweep` processes, one after the other, each into its own directory: with
`--compile-cache off`; with an empty cache; with that cache again (what a rerun, a resumed
sweep or the same grid with other traced values gets). Per run: the process's wall time and the
engine's own timings (run.json: end to end, pre-training, compile, the wait for the compile).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import common  # noqa: E402

RUNS = ("off", "cold", "warm")


def _sweep(file: str, overrides: list[str], cache: str, out: Path) -> dict:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "liftjax.cli", "--compile-cache", cache, "sweep", file, *overrides,
                    "--out", str(out)], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    t = json.loads((out / "run.json").read_text())["timings"]
    return {"process_wall_s": wall, "total_s": t["total_s"],
            **{key: common.program_sum(t, key) for key in ("pretrain_s", "compile_s", "compile_wait_s")}}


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
            runs[run] = _sweep(args.file, args.overrides, cache, Path(tmp) / run)
            print(run, {k: round(v, 1) for k, v in runs[run].items()}, flush=True)
    ratio = runs["off"]["total_s"] / runs["warm"]["total_s"]
    print(f"end to end: off {runs['off']['total_s']:.1f} s, warm {runs['warm']['total_s']:.1f} s ({ratio:.2f}x)")
    common.write("compile_cache_" + Path(args.file).stem, {"sweep": args.file, "overrides": args.overrides,
                                                           "runs": runs, "off_over_warm": ratio}, args.tag)


if __name__ == "__main__":
    main()
