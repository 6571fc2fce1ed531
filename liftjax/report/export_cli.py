"""`liftjax export DIR [--out FILE]`: a sweep's results as one row per cell.

The shape of W&B's runs table, as the original's notebooks read it from `api.sweep(...).runs`:
`name` (the cell's one name, as `--track` names its run: tracking.run_name) and `group` (the
folder's name, as the tracked runs' group), the cell's swept keys and method as `config.KEY`, and the validation
rollout's metrics as `summary.NAME`, under liftjax's names and the original's
(`summary.encoder_mae`, `summary.encoder_reward`), the Adam steps in all (`summary.steps`),
and each session's intent MAE (`mae.session_S`). CSV, JSON (records) or Parquet, by the file's suffix.
"""

from __future__ import annotations

import json
from pathlib import Path

from liftjax.errors import UserError

SUFFIXES = (".csv", ".json", ".parquet")


def configure(p) -> None:
    p.add_argument("results", help="a `liftjax sweep` output directory (partial results work)")
    p.add_argument("--out", default=None, help="file to write: .csv, .json or .parquet (default: RESULTS/cells.csv)")
    p.set_defaults(func=_main)


def _names(results_dir: Path, df, labels: list[str]) -> dict:
    """Each cell's name (tracking.run_name): from run.json's resolved cells and axes where the
    folder has them (what the trackers named), else from the `labels` columns (the cells' keys,
    no metric) that vary between the cells (a search's folder, which has no run.json of its own)."""
    from liftjax.sweep.tracking import run_name, swept_keys

    methods = df.groupby("cell")["method"].first()
    try:
        run = json.loads((results_dir / "run.json").read_text())
        cells = run["resolved_cells"]
        swept = swept_keys(run["axes"], cells)
        return {c: run_name(c, cells[c], methods[c], swept) for c in methods.index}
    except (OSError, ValueError, KeyError, IndexError, TypeError):
        rows = df.groupby("cell")[labels].first()
        swept = [k for k in labels if k != "round_cell" and rows[k].nunique() > 1]
        return {c: run_name(c, rows.loc[c].to_dict(), methods[c], swept) for c in methods.index}


def cell_table(results_dir: str | Path):
    """The one-row-per-cell DataFrame of a sweep directory."""
    import pandas as pd  # the heavy imports load here, not for --help

    from liftjax.lift.finetune import LOSS_KEYS
    from liftjax.report.build import read_results
    from liftjax.report.pretraining import is_pretraining
    from liftjax.sweep.columns import PRETRAIN_METRICS, ROLLOUT_METRICS
    from liftjax.sweep.tracking import ORIGINAL_NAMES

    def is_metric(column: str) -> bool:
        return column in ROLLOUT_METRICS or column in LOSS_KEYS or column == "steps"

    results_dir = Path(results_dir)
    df = read_results(results_dir)
    name = results_dir.resolve().name
    if is_pretraining(df.columns):  # a pre-training sweep's row is its cell's already
        labels = [c for c in df.columns if c not in ("cell", "method", "session", *PRETRAIN_METRICS)]
        names = _names(results_dir, df.assign(method="pretrain"), labels)
        table = pd.DataFrame({"cell": df["cell"], "name": [names[c] for c in df["cell"]], "group": name})
        for c in df.columns.drop("cell"):
            table[f"summary.{c}" if c in PRETRAIN_METRICS else f"config.{c}"] = df[c].to_numpy()
        return table
    meta = {"cell", "session", "method"}
    metrics = [c for c in ROLLOUT_METRICS if c in df]
    labels = [c for c in df.columns if c not in meta and not is_metric(c)]
    val = df[df["session"].astype(str) == "val"].set_index("cell")
    sessions = df[df["session"].astype(str) != "val"]
    table = pd.DataFrame(index=val.index)
    names = _names(results_dir, df, labels)
    table["name"] = [names[c] for c in val.index]
    table["group"] = name
    table["config.method"] = val["method"]
    for c in labels:
        table[f"config.{c}"] = val[c]
    for c in metrics:
        table[f"summary.{c}"] = val[c]
    for ours, theirs in ORIGINAL_NAMES.items():
        if ours in val:
            table[f"summary.{theirs}"] = val[ours]
    if "steps" in df:
        table["summary.steps"] = sessions.groupby("cell")["steps"].sum()
    by_session = sessions.pivot_table(index="cell", columns="session", values="mae", aggfunc="first")
    for s in by_session.columns:
        table[f"mae.session_{s}"] = by_session[s]
    return table.reset_index()


def _main(args) -> int:
    out = Path(args.out) if args.out else Path(args.results) / "cells.csv"
    if out.suffix not in SUFFIXES:
        raise UserError(f"--out {out}: expected a file ending in {', '.join(SUFFIXES)}")
    if out.is_dir():
        raise UserError(f"--out {out} is a folder; name a file")
    from liftjax.checkpoints import atomic_write

    table = cell_table(args.results)
    if out.suffix == ".csv":
        atomic_write(out, lambda p: table.to_csv(p, index=False))
    elif out.suffix == ".json":
        atomic_write(out, lambda p: p.write_text(json.dumps(table.to_dict(orient="records"), default=str)))
    else:
        try:
            import pyarrow  # noqa: F401
        except ImportError as e:
            raise UserError("--out FILE.parquet needs pyarrow: pip install pyarrow (or liftjax[parquet])") from e
        atomic_write(out, lambda p: table.to_parquet(p, index=False))
    print(f"wrote {out}: {len(table)} cells x {table.shape[1]} columns")
    return 0
