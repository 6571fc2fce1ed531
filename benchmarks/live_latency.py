"""The live decoder's latency on this machine: a person's raw recordings replayed at their real rate
(`liftjax live replay`, another process) and decoded live (`liftjax.live.decoding`), beside the
decoder call alone on the same windows; all over LSL on this machine (loopback).

    python benchmarks/live_latency.py DECODER_DIR [--cell N] --data ../shared/data/MyoArmbandDataset \\
        --person eval/Male0 --duration 30

Latency: from the window's last sample (its LSL stamp, given by the replay as it sends) to the
action's publication. Writes benchmarks/results/live_latency-<platform>.json.
"""

from __future__ import annotations

from liftjax.live import stream

stream.local_only()  # before pylsl loads

import argparse  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import common  # noqa: E402
from liftjax.live import decoding  # noqa: E402
from liftjax.sweep.decoders import open_decoder  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("decoder", help="a sweep folder with saved decoders, or a pre-training checkpoint")
    p.add_argument("--cell", type=int, default=None)
    p.add_argument("--data", required=True, help="a MyoArmbandDataset folder (raw recordings)")
    p.add_argument("--person", default="eval/Male0")
    p.add_argument("--duration", type=float, default=30.0, help="seconds of live decoding")
    args = p.parse_args()
    decoder = open_decoder(args.decoder, args.cell)
    replay = [sys.executable, "-m", "liftjax.cli", "live", "replay", "--data", args.data, "--person", args.person]
    proc = subprocess.Popen([*replay, "--stream", "bench-live"])
    try:
        res = decoding.decode_stream(decoder, "bench-live", duration=args.duration, timeout=30)
    finally:
        proc.terminate()
        proc.wait(30)
    alone = []
    for x in res["features"]:
        t0 = time.perf_counter()
        decoder(x[None])
        alone.append(time.perf_counter() - t0)
    live_ms, alone_ms = res["latency_s"] * 1e3, np.asarray(alone) * 1e3
    payload = {
        "person": args.person,
        "data": args.data,
        "decoder": decoder.meta["checkpoint"],
        "windows": len(res["actions"]),
        "seconds": res["seconds"],
        "windows_per_s": len(res["actions"]) / res["seconds"],
        "expected_windows_per_s": stream.RATE / 50,
        "live_latency_ms": {"p50": float(np.percentile(live_ms, 50)), "p99": float(np.percentile(live_ms, 99))},
        "decode_alone_ms": {"p50": float(np.percentile(alone_ms, 50)), "p99": float(np.percentile(alone_ms, 99))},
    }
    payload["live_over_decode_p50"] = payload["live_latency_ms"]["p50"] / payload["decode_alone_ms"]["p50"]
    print(payload)
    common.write("live_latency", payload)


if __name__ == "__main__":
    main()
