"""`liftjax data info`: what an EMG dataset holds, as a table or JSON."""

from __future__ import annotations

import json


def configure(p) -> None:
    dsub = p.add_subparsers(dest="data_command", metavar="ACTION", required=True)
    info = dsub.add_parser("info", help="people, windows per class and totals of a dataset")
    info.add_argument("--data", default=None, help="MyoArmbandDataset folder (default: the synthetic dataset)")
    info.add_argument("--json", action="store_true", help="print JSON")
    info.set_defaults(func=_info)
    exp = dsub.add_parser(
        "export", help="save a dataset's MAV features and labels to one .npz (accepted wherever --data or data: is)"
    )
    exp.add_argument("--data", required=True, help="MyoArmbandDataset folder")
    exp.add_argument("--out", required=True, help=".npz file to write")
    exp.set_defaults(func=_export)


def _info(args) -> int:
    from liftjax import emg  # JAX loads here, not for --help

    out = emg.load(args.data).info()
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"source: {out['source']}{'  [SYNTHETIC]' if out['synthetic'] else ''}")
    print(f"windows of {out['window']} samples, hop {out['hop']}, feature {out['feature']} x {out['channels']}")
    short = ["neutral", "radial", "flexion", "ulnar", "extension", "close", "open"]
    print(f"{'person':<20}" + "".join(f"{c:>10}" for c in short) + f"{'windows':>9}")
    for name, p in out["people"].items():
        print(f"{name:<20}" + "".join(f"{n:>10}" for n in p["windows_per_class"]) + f"{p['windows']:>9}")
    print(f"{'total':<20}" + " " * 10 * len(short) + f"{out['total_windows']:>9}")
    return 0


def _export(args) -> int:
    from liftjax import emg
    from liftjax.emg import dataset

    path = dataset.export(emg.load(args.data), args.out)
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    return 0
