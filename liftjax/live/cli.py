"""`liftjax live run DIR --stream NAME` and `liftjax live replay --data DIR --person NAME` (docs/live.md)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from liftjax.errors import UserError


def _network(p) -> None:
    p.add_argument(
        "--network",
        action="store_true",
        help="find and offer streams on the local network as liblsl is configured (LSLAPICFG); by default on this "
        "machine only (loopback)",
    )


def configure(p) -> None:
    sub = p.add_subparsers(dest="live_command", metavar="ACTION", required=True)
    r = sub.add_parser("run", help="decode an 8-channel EMG LSL stream with a saved decoder; publish the actions")
    r.add_argument("dir", help="a sweep folder with saved decoders (--save decoders), or a pre-training checkpoint")
    r.add_argument("--cell", type=int, default=None, help="the cell whose decoder to use (a sweep folder)")
    r.add_argument("--session", type=int, default=-1, help="after which session (default -1: the last saved)")
    r.add_argument("--stream", required=True, metavar="NAME", help="the EMG stream's LSL name")
    r.add_argument("--out-stream", default="liftjax-actions", metavar="NAME", help="the actions' LSL stream name")
    r.add_argument("--windows", type=int, default=None, metavar="N", help="stop after N windows")
    r.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    r.add_argument("--timeout", type=float, default=10.0, metavar="S", help="how long to look for the stream")
    r.add_argument("--stall", type=float, default=2.0, metavar="S", help="a stream silent this long has stopped")
    r.add_argument("--record", default=None, metavar="FILE.npz", help="save features, actions, stamps, latencies")
    r.add_argument(
        "--session-samples",
        type=int,
        default=None,
        metavar="N",
        help="every N windows, one LIFT session update on them (the user's actions drive liftjax's FetchReach; "
        "needs a sweep's saved decoder), swapped in without stopping the stream",
    )
    r.add_argument(
        "--save-dir",
        default="runs/live",
        metavar="DIR",
        help="with --session-samples: each decoder version's checkpoint, DIR/version_K (default runs/live)",
    )
    r.add_argument("--json", action="store_true", help="print the summary as JSON")
    _network(r)
    r.set_defaults(func=_run)
    rp = sub.add_parser("replay", help="stream a person's raw Myo Armband recordings at their rate as an LSL outlet")
    rp.add_argument("--data", required=True, help="a MyoArmbandDataset folder (raw recordings)")
    rp.add_argument("--person", required=True, help="e.g. eval/Male0")
    rp.add_argument("--stream", default="liftjax-replay", metavar="NAME", help="the outlet's LSL name")
    rp.add_argument("--speed", type=float, default=1.0, help="times the real 200 Hz (default 1)")
    rp.add_argument("--wait", type=float, default=30.0, metavar="S", help="wait this long for a reader first")
    _network(rp)
    rp.set_defaults(func=_replay)


def _lsl_scope(args) -> None:
    from liftjax.live import stream

    if not args.network:
        stream.local_only()


def _replay(args) -> int:
    from liftjax.live import stream

    if args.speed <= 0:
        raise UserError(f"--speed must be positive, not {args.speed}")
    _lsl_scope(args)
    n = stream.replay(args.data, args.person, args.stream, args.speed, wait=args.wait, echo=_err)
    _err(f"replayed {n:,} samples")
    return 0


def _run(args) -> int:
    import numpy as np

    from liftjax.live import decoding
    from liftjax.sweep.decoders import open_decoder

    if args.record and Path(args.record).suffix != ".npz":
        raise UserError(f"--record {args.record}: expected a .npz file")
    if args.session_samples is not None and args.session_samples < 1:
        raise UserError(f"--session-samples must be at least 1, not {args.session_samples}")
    _lsl_scope(args)
    decoder = open_decoder(args.dir, args.cell, args.session)
    warning = decoder.warn_if_synthetic(f"the stream {args.stream!r}")
    if warning:
        _err(f"liftjax live run: {warning}")
    res = decoding.decode_stream(
        decoder,
        args.stream,
        args.out_stream,
        args.windows,
        args.duration,
        args.timeout,
        args.stall,
        args.session_samples,
        Path(args.save_dir) if args.session_samples else None,
        echo=_err,
    )
    lat = res["latency_s"] * 1e3
    summary = {
        "windows": len(res["actions"]),
        "stopped": res["stopped"],
        "latency_ms_p50": float(np.percentile(lat, 50)) if len(lat) else None,
        "latency_ms_p99": float(np.percentile(lat, 99)) if len(lat) else None,
        "windows_per_s": len(res["actions"]) / res["seconds"],
        "decoder": decoder.meta["checkpoint"],
    }
    if args.session_samples:
        summary["versions"] = [{k: v.get(k) for k in ("version", "path", "steps", "seconds")} for v in res["versions"]]
    if args.record:
        from liftjax.checkpoints import atomic_write

        arrays = {k: res[k] for k in ("features", "actions", "stamps", "latency_s", "version")}
        atomic_write(Path(args.record), lambda p: np.savez(open(p, "wb"), **arrays))
        summary["record"] = args.record
    print(json.dumps(summary) if args.json else "\n".join(f"{k:>16}: {_shown(v)}" for k, v in summary.items()))
    if res["stalled"]:
        _err(f"liftjax live run: {res['stopped']}: stopped (what was decoded is above)")
        return 1
    return 0


def _err(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _shown(v):
    """A summary value as the terminal shows it: floats to 3 decimals (the JSON keeps them whole)."""
    if isinstance(v, float):
        return f"{v:.3f}"
    if isinstance(v, list):
        return [{k: _shown(x) for k, x in d.items()} if isinstance(d, dict) else _shown(d) for d in v]
    return v
