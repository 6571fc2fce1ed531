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
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import common  # noqa: E402
from liftjax.emg import dataset  # noqa: E402
from liftjax.live import decoding  # noqa: E402
from liftjax.sweep.decoders import open_decoder  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("decoder", help="a sweep folder with saved decoders, or a pre-training checkpoint")
    p.add_argument("--cell", type=int, default=None)
    p.add_argument("--data", required=True, help="a MyoArmbandDataset folder (raw recordings)")
    p.add_argument("--person", default="eval/Male0")
    p.add_argument("--duration", type=float, default=30.0, help="seconds of live decoding")
    p.add_argument("--speed", type=float, default=1.0, help="the replay's speed (x 200 Hz)")
    p.add_argument("--session-samples", type=int, default=None, help="LIFT session updates every N windows")
    p.add_argument("--tag", default="", help="a suffix for the JSON's name")
    args = p.parse_args()
    decoder = open_decoder(args.decoder, args.cell)
    replay = [sys.executable, "-m", "liftjax.cli", "live", "replay", "--data", args.data, "--person", args.person]
    proc = subprocess.Popen([*replay, "--stream", "bench-live", "--speed", str(args.speed)])
    versions = Path(tempfile.mkdtemp(prefix="liftjax-live-"))
    try:
        res = decoding.decode_stream(
            decoder,
            "bench-live",
            duration=args.duration,
            timeout=60,
            session_samples=args.session_samples,
            save_dir=versions if args.session_samples else None,
            echo=print,
        )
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
        "expected_windows_per_s": stream.RATE * args.speed / dataset.HOP,
        "live_latency_ms": {"p50": float(np.percentile(live_ms, 50)), "p99": float(np.percentile(live_ms, 99))},
        "decode_alone_ms": {"p50": float(np.percentile(alone_ms, 50)), "p99": float(np.percentile(alone_ms, 99))},
    }
    payload["live_over_decode_p50"] = payload["live_latency_ms"]["p50"] / payload["decode_alone_ms"]["p50"]
    payload["speed"] = args.speed
    # each window's label: the class of its last sample in the replayed recordings (the run reads from the first)
    parts = stream.recordings(args.data, args.person)
    classes = np.concatenate([np.full(len(raw), c) for c, raw in parts])
    ends = dataset.WINDOW - 1 + dataset.HOP * np.arange(len(res["actions"]))
    labels = dataset.CLASS_ACTIONS[classes[ends]]
    payload["mae_live"] = float(np.abs(res["actions"] - labels).mean())
    if args.session_samples:
        payload["session_samples"] = args.session_samples
        payload["updates"] = [{k: v.get(k) for k in ("version", "steps", "seconds", "loss")} for v in res["versions"]]
        last = max(v["version"] for v in res["versions"])
        before, after = (open_decoder(versions / f"version_{k}") for k in (0, last))
        payload["mae_before_updates"] = float(np.abs(before(res["features"]) - labels).mean())
        payload["mae_after_updates"] = float(np.abs(after(res["features"]) - labels).mean())
        payload["mae_after_updates_version"] = last
    print(payload)
    common.write("live_latency", payload, args.tag)


if __name__ == "__main__":
    main()
