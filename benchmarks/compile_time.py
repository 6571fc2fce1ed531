"""Compile time of a sweep's programs, split into tracing, lowering and XLA compilation.

    python benchmarks/compile_time.py sweeps/smoke.yaml [key=value ...] [--chunk 2]

Each program is built as `liftjax sweep` builds it (programs.prepare) and compiled for a chunk
of `--chunk` cells, one program at a time, nothing else running: the cost the engine hides
behind the pre-training and the earlier programs' chunks.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import common  # noqa: E402
from liftjax.sweep import compiling, programs, sweepfile  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("file")
    p.add_argument("overrides", nargs="*")
    p.add_argument("--chunk", type=int, default=2)
    args = p.parse_args()
    sweep = sweepfile.load(args.file, args.overrides)
    rows = []
    for prog in sweep.programs:
        prepared = programs.prepare(prog, sweep.cells)
        t0 = time.perf_counter()  # the program as the engine compiles it
        traced = compiling.sharded(prepared.batched, compiling.shardings(False)).trace(
            *compiling.input_shapes(prepared, args.chunk)
        )
        t1 = time.perf_counter()
        lowered = traced.lower()
        t2 = time.perf_counter()
        lowered.compile()
        t3 = time.perf_counter()
        rows.append(
            {
                "program": prog.index,
                "method": prog.method,
                "chunk": args.chunk,
                "trace_s": t1 - t0,
                "lower_s": t2 - t1,
                "compile_s": t3 - t2,
                "hlo_chars": len(lowered.as_text()),
            }
        )
        print(rows[-1], flush=True)
    common.write(
        "compile_time_" + Path(args.file).stem, {"sweep": args.file, "overrides": args.overrides, "programs": rows}
    )


if __name__ == "__main__":
    main()
