"""`liftjax decode DIR --cell N --data FILE`: a saved decoder's actions for a file of EMG features."""

from __future__ import annotations

import sys
from pathlib import Path

from liftjax.errors import UserError

COLUMNS = ("a0", "a1", "a2")


def configure(p) -> None:
    p.description = (
        "Decode EMG features with a fine-tuned decoder that `liftjax sweep --save decoders` saved (or a "
        "pre-training checkpoint): one row of actions (a0, a1, a2 in [-1, 1], the decoder's mode) per row of "
        "features, and the MAE against the file's labels where it has them."
    )
    p.add_argument("dir", help="a sweep's output folder (its decoders/), or a pre-training checkpoint folder")
    p.add_argument("--cell", type=int, default=None, help="the cell whose decoder to use (a sweep folder)")
    p.add_argument("--session", type=int, default=-1, help="after which session, 0-based (default -1: the last saved)")
    p.add_argument(
        "--data",
        required=True,
        metavar="FILE",
        help="raw MAV features, 8 a row: .npy, .csv (8 columns, then optionally 3 of action labels; a header "
        "row is allowed) or .npz (`features`, optionally `actions` or class `labels`: a `liftjax data export` is "
        "one); with --person, an EMG dataset (a MyoArmbandDataset folder, an export, or `synthetic`)",
    )
    p.add_argument("--person", default=None, help="decode this person's windows of the --data dataset")
    p.add_argument("--out", default=None, metavar="CSV", help="where to write the actions (default: standard output)")
    p.set_defaults(func=_main)


def _main(args) -> int:
    import numpy as np
    import pandas as pd

    from liftjax.sweep.decoders import open_decoder

    features, actions, synthetic = _read(args.data, args.person)
    features = np.asarray(features, np.float64)
    if features.ndim != 2 or features.shape[1] != 8:
        raise UserError(f"--data {args.data}: expected features of shape (rows, 8), got {features.shape}")
    bad = np.flatnonzero(~np.isfinite(features).all(axis=1))
    if bad.size:
        rows = ", ".join(map(str, bad[:5])) + (f" and {bad.size - 5} more" if bad.size > 5 else "")
        raise UserError(f"--data {args.data}: non-finite features (NaN or inf) in row(s) {rows} (0-based)")
    decoder = open_decoder(args.dir, args.cell, args.session)
    warning = None if synthetic else decoder.warn_if_synthetic(args.data if args.person is None else args.person)
    if warning:
        print(f"liftjax decode: {warning}", file=sys.stderr)
    decoded = decoder(features)
    table = pd.DataFrame(decoded, columns=list(COLUMNS))
    if args.out:
        try:
            table.to_csv(args.out, index=False)
        except OSError as e:
            raise UserError(f"cannot write {args.out}: {e.strerror or e}") from e
    else:
        table.to_csv(sys.stdout, index=False)
    what = f"{len(features)} rows decoded by {decoder.meta['checkpoint']}"
    if actions is not None:
        what += f"; MAE against the labels {float(np.mean(np.abs(decoded - actions))):.5f}"
    print(what + (f" -> {args.out}" if args.out else ""), file=sys.stderr)
    return 0


def _read(path: str, person: str | None):
    """(features (n, 8), action labels (n, 3) or None, whether they are synthetic) from a features
    file (taken as recorded) or a dataset's person."""

    from liftjax import emg

    if person is not None:
        data = emg.load(None if path == "synthetic" else path)
        if person not in data.people:
            raise UserError(f"--person {person!r} is not in {data.source}; it holds {', '.join(data.people)}")
        return data.people[person].features, data.people[person].actions, data.synthetic
    return (*_read_file(path), False)


def _read_file(path: str):
    """(features, action labels or None) of a .npy, .npz or .csv file."""
    import numpy as np

    from liftjax import emg

    file = Path(path)
    if not file.is_file():
        raise UserError(f"--data {path}: no such file")
    try:
        if file.suffix == ".npy":
            return np.load(file), None
        if file.suffix == ".npz":
            with np.load(file) as f:
                if "features" not in f:
                    raise UserError(f"--data {path}: the .npz holds no `features` array (it has {', '.join(f.files)})")
                labels = f["actions"] if "actions" in f else emg.CLASS_ACTIONS[f["labels"]] if "labels" in f else None
                return f["features"], labels
        if file.suffix == ".csv":
            return _read_csv(file)
    except (OSError, ValueError) as e:
        raise UserError(f"--data {path}: cannot read it ({e})") from e
    raise UserError(f"--data {path}: expected a .npy, .npz or .csv file (or --person with a dataset)")


def _read_csv(file: Path):
    import numpy as np

    rows = np.genfromtxt(file, delimiter=",", dtype=np.float64)
    rows = np.atleast_2d(rows)
    if np.isnan(rows[0]).all():  # a header row
        rows = rows[1:]
    if rows.shape[1] not in (8, 11) or np.isnan(rows).any():
        raise ValueError(f"expected 8 numeric columns of features (or 11: then 3 of actions), got {rows.shape[1]}")
    return rows[:, :8], (rows[:, 8:] if rows.shape[1] == 11 else None)
