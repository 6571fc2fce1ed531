"""Assemble a report from a sweep directory: which figures apply, what is missing, md + html."""

from __future__ import annotations

import datetime
import functools
import html
import io
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from liftjax.errors import UserError
from liftjax.report import figures, numbers, page, pretraining, search


def _missing(out_dir: Path, df: pd.DataFrame) -> tuple[int, int]:
    cells_file = out_dir / "cells.json"
    total = len(json.loads(cells_file.read_text())) if cells_file.is_file() else df["cell"].nunique()
    return df["cell"].nunique(), total


def _tables(df: pd.DataFrame, noise_varies: bool, beta_varies: bool) -> list[tuple[str, str, pd.DataFrame]]:
    """(title, text, table) for the numbers that apply to this sweep (liftjax.report.numbers)."""
    out = []
    if (people := numbers.gain_by_person(df)) is not None:
        out += [
            (
                "LIFT's gain per person",
                "Validation MAE of both methods and LIFT's gain per target person: means over the "
                "person's user types, ci95 over seeds; lift_better is the share of its (user type, seed) "
                "pairs where LIFT is better.",
                people,
            ),
            (
                "Spread across people and seeds",
                "Per believed noise b: the mean gain; sd_people, the sd over people of each person's "
                "seed-mean gain; sd_seeds, the sd over seeds of each seed's mean over people; "
                "sd_seeds_within_person, the sd over one person's seeds, averaged over people; "
                "people_lift_better, the share of people whose mean gain is positive.",
                numbers.person_spread(df),
            ),
        ]
    if noise_varies and numbers.paired(df, "mae") is not None:
        out += [
            (
                "LIFT's gain by believed noise b",
                "Validation MAE of copy-the-teacher minus LIFT's, per b over slopes, α and seeds (positive: "
                "LIFT better); lift_better is the share of those pairs where LIFT is better.",
                numbers.gain_by(df, "noise"),
            ),
            (
                "LIFT's gain by expertise α",
                "The same per α, over b, k and seeds (paper Fig. 6).",
                numbers.gain_by(df, "alpha"),
            ),
            (
                "Best cell per α",
                "The (b, k) cell of the largest seed-mean gain; relative = gain / "
                "copy-the-teacher's MAE; ci95 over seeds (paper Fig. 3's best case).",
                numbers.best_cells(df),
            ),
            (
                "Reward gap",
                "LIFT minus copy-the-teacher validation reward, m per step, over every user type "
                "and seed (paper Fig. 7).",
                numbers.reward_gap(df),
            ),
        ]
    out.append(
        (
            "MAE by session",
            "Mean intent MAE per method and session; session 0 is the pre-trained "
            "decoder's rollout, val the one after the last training (paper Fig. 8).",
            numbers.by_session(df, "mae"),
        )
    )
    if beta_varies and (table := numbers.mae_by_beta(df)) is not None:
        out.append(
            (
                "Validation MAE by β",
                "LIFT's validation MAE per β (mean and sd over λ and seeds), beside the "
                "pre-trained decoder's session-0 MAE (paper Fig. 2).",
                table,
            )
        )
    return out


REQUIRED = ("cell", "session", "method", "mae", "reward")


def read_results(results_dir: str | Path) -> pd.DataFrame:
    """A sweep directory's results.csv, without the rows `_read_results` leaves out (a warning on
    stderr names each kind); a pre-training sweep's (one row per cell, its metrics) as it is."""
    csv = Path(results_dir) / "results.csv"
    if not csv.is_file():
        raise UserError(f"no results.csv in {results_dir}: not a liftjax sweep directory (or nothing finished yet)")
    if pretraining.is_pretraining(_header(csv)):
        return pd.read_csv(csv)
    df, dropped = _read_results(csv)
    _warn(csv, dropped)
    return df


def _header(csv: Path):
    """results.csv's columns ([] where it cannot be read: _read_results names what is wrong)."""
    try:
        return pd.read_csv(csv, nrows=0).columns
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError, ValueError):
        return []


def _warn(csv: Path, dropped: list[str]) -> None:
    for note in dropped:
        print(f"warning: {csv}: {note}", file=sys.stderr)


def _read_results(csv: Path) -> tuple[pd.DataFrame, list[str]]:
    """(results, what was left out and why, one phrase each). Left out: incomplete rows (a cut-off
    write), a cell's session repeated with the same values (kept once), and rows whose MAE or
    reward is not finite although the cell is not marked diverged (a hand-edited or foreign
    file); a session repeated with other values, and a file that is not a sweep's results.csv,
    are refused by name, with what is wrong."""
    try:
        df = pd.read_csv(csv)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError, ValueError) as e:
        raise UserError(f"{csv}: not a readable results.csv ({type(e).__name__}: {str(e).splitlines()[0]})") from e
    missing = [c for c in REQUIRED if c not in df.columns]
    if missing:
        raise UserError(f"{csv}: missing column(s) {', '.join(missing)}: not a liftjax results.csv")
    for col in ("mae", "reward"):
        values = pd.to_numeric(df[col], errors="coerce")
        if (values.isna() & df[col].notna()).any():
            raise UserError(f"{csv}: column {col!r} holds text where numbers belong: damaged")
        df[col] = values
    dropped = []
    ends_clean = csv.read_bytes().endswith(b"\n")
    if not ends_clean and len(df) and df.iloc[-1].isna().any():  # the last row lost its end: a cut-off write
        df = df.iloc[:-1]
        dropped.append("1 incomplete row of results.csv (a cut-off write) was left out")
    key = df[["cell", "session"]].astype(str)
    repeated = key.duplicated(keep="first")
    if repeated.any():
        clash = key[repeated & ~df.duplicated(keep="first")]
        if len(clash):
            cell, session = clash.iloc[0]
            raise UserError(
                f"{csv}: cell {cell} session {session} appears more than once with different values: two runs' "
                "rows in one file; keep one run's (or rerun the sweep into its own folder)"
            )
        dropped.append(f"{int(repeated.sum())} repeated rows (the same cell and session twice) counted once")
        df = df[~repeated]
    flagged = df["diverged"].astype(str).str.lower().isin(("true", "1", "1.0")) if "diverged" in df else False
    unflagged = ~np.isfinite(df[["mae", "reward"]].to_numpy(float)).all(axis=1) & ~flagged
    if unflagged.any():
        dropped.append(
            f"{int(unflagged.sum())} rows with a non-finite MAE or reward but not marked diverged (a hand-edited or "
            "foreign results.csv) were left out"
        )
    unnamed = df[["cell", "session", "method"]].isna().any(axis=1) & ~unflagged
    if unnamed.any():
        dropped.append(f"{int(unnamed.sum())} rows without a cell, session or method were left out")
    keep = ~unflagged & ~unnamed
    if keep.all() and not dropped:
        return df, dropped
    # re-read without the rows left out, so a cut-off value leaves no column typed as text
    return pd.read_csv(io.StringIO(df[keep].to_csv(index=False))), dropped


def _read_user_model(path) -> list[dict]:
    try:
        rows = json.loads(Path(path).read_text())["rows"]
        if not all({"b", "k"} <= set(r) for r in rows):
            raise KeyError("b, k")
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise UserError(
            f"--user-model {path}: not a `liftjax teacher eval --table --json` file ({type(e).__name__}: {e})"
        ) from e
    return rows


def _paper_tables(df: pd.DataFrame, paper_path) -> list[tuple[str, str, pd.DataFrame]]:
    paper = numbers.read_paper(paper_path)
    cells = numbers.paper_cells(df, paper)
    if cells is None:
        return [("Against the paper", f"No α = 1 cell of both methods matches a cell of {paper_path}.", pd.DataFrame())]
    cols = [
        "noise",
        "noise_slope",
        "copy_teacher",
        "copy_teacher_mae",
        "d_copy_teacher",
        "lift",
        "lift_mae",
        "d_lift",
        "gain",
        "gain_ci95",
        "improvement",
        "d_gain",
        "seeds",
    ]
    return [
        (
            "Against the paper: cells",
            f"Validation MAE per (b, k) at α = 1, seed means (ours) beside the "
            f"paper's ({paper_path}: copy_teacher_mae, lift_mae, improvement); d_* = ours - paper's; "
            "gain_ci95 over seeds.",
            cells[cols].set_index(["noise", "noise_slope"]),
        ),
        ("Against the paper: rows", "Means over k per b; gain_ci95 over seeds.", numbers.paper_rows(df, cells)),
        ("Against the paper: mean absolute differences", "Over the cells compared.", numbers.paper_summary(cells)),
    ]


def _provenance(run: dict, df: pd.DataFrame) -> str:
    """Where the numbers come from: the data (real or the synthetic stand-in), the sweep file, the
    device, the commit and the date (run.json's; what a results.csv alone holds where it has none)."""
    data = run.get("data") or sorted({str(c.get("data") or "synthetic") for c in run.get("resolved_cells", [])})
    if not data and "data" in df:
        data = sorted({str(d) for d in df["data"].fillna("synthetic")})
    synthetic = data is not None and all(d == "synthetic" for d in data)
    started = run.get("timings", {}).get("started")
    when = (
        datetime.datetime.fromtimestamp(started, datetime.timezone.utc).strftime("%Y-%m-%d") if started else "unknown"
    )
    data_text = "**the synthetic EMG stand-in**" if synthetic else (", ".join(map(str, data)) if data else "unknown")
    timings = run.get("timings", {})
    seconds = timings.get("all_invocations_s", timings.get("total_s", float("nan")))
    return (
        f"Data: {data_text}. Sweep file `{run.get('source', 'unknown')}`, device {run.get('device_kind', 'unknown')}, "
        f"commit {run.get('commit') or 'unknown'}, run {when}; {seconds:.1f} s over every invocation."
    )


def _run_json(rdir: Path) -> dict:
    """The run.json of a sweep folder (a search's: its first round's), or {}."""
    for path in (rdir / "run.json", rdir / "rounds" / "r0" / "run.json"):
        if path.is_file():
            return json.loads(path.read_text())
    return {}


def _footer(run: dict, df: pd.DataFrame) -> str:
    """The provenance as one plain line for a figure's footer."""
    return _provenance(run, df).replace("**", "").replace("`", "")


def _slug(title: str) -> str:
    """An ASCII file name for a table's title ("LIFT's gain by expertise α" -> lift_s_gain_by_expertise_alpha)."""
    for greek, name in (("α", "alpha"), ("β", "beta"), ("λ", "lambda")):
        title = title.replace(greek, name)
    return "".join(c if c.isascii() and c.isalnum() else "_" for c in title.lower()).strip("_").replace("__", "_")


def _shown(table: pd.DataFrame) -> pd.DataFrame:
    """The table as the report prints it: 4 decimals, and "n=1" where an interval has one value."""
    shown = table.round(4).astype(object)
    for col in [c for c in table.columns if "ci95" in str(c)]:
        shown[col] = [("n=1" if pd.isna(v) else v) for v in shown[col]]
    return shown


def _varies(df: pd.DataFrame, col: str) -> bool:
    return col in df.columns and df[col].nunique() > 1


def _figures(df: pd.DataFrame, rdir: Path, out: Path, footer: str, user_rows) -> list[tuple[str, str, list[str]]]:
    """The figures that apply to the sweep, drawn into `out`: (title, text, figure files) each."""
    sections: list[tuple[str, str, list[str]]] = []
    varies = functools.partial(_varies, df)
    methods = set(df["method"])
    if varies("noise") and {"lift", "copy_teacher"} <= methods:
        for alpha in sorted(df["alpha"].unique()):
            files = []
            for metric in ("mae", "reward"):
                f = f"{metric}_heatmaps_alpha{alpha:g}.png"
                figures.method_heatmaps(df, metric, alpha, out / f, footer)
                files.append(f)
            sections.append(
                (
                    f"User adaptation, α = {alpha:g}",
                    "Validation-rollout intent MAE and reward over believed noise b × slope k for "
                    "copy-the-teacher, LIFT and LIFT's improvement (paper Fig. 3, 6 and 7); "
                    "seed means ± 95% t-interval and n, the interval shown as [low, high] where it is "
                    "clipped at the metric's bound (an MAE is never below 0, a reward never above 0).",
                    files,
                )
            )
        figures.sessions_plot(df, out / "sessions.png", footer)
        sections.append(
            (
                "Over sessions",
                "MAE and reward per session for each b, averaged over seeds, slopes and α (paper Fig. 8).",
                ["sessions.png"],
            )
        )
    if varies("target") and {"lift", "copy_teacher"} <= methods:
        figures.person_gains(df, out / "person_gains.png", footer)
        sections.append(
            (
                "Across people",
                "LIFT's validation-MAE gain over copy-the-teacher for each target person and believed "
                "noise b, seed means ± 95% t-interval over seeds (positive: LIFT better).",
                ["person_gains.png"],
            )
        )
    if varies("beta") and varies("lam"):
        figures.beta_lambda_heatmap(df, out / "beta_lambda.png", footer)
        sections.append(
            ("Teacher importance", "Validation MAE of LIFT over β × λ (paper Fig. 2).", ["beta_lambda.png"])
        )
    searched = search.section(rdir, out, footer)
    if searched is not None:
        sections.append(searched)
    if user_rows is not None:
        figures.user_model_plots(user_rows, out / "user_model.png", footer)
        sections.append(
            (
                "User model",
                "The simulated users over believed b × k (paper Fig. 4 and 5), from "
                "`liftjax teacher eval --table --json`.",
                ["user_model.png"],
            )
        )
    return sections


def _status(done: int, total: int, dropped: list[str], diverged: list) -> str:
    """The report's first line: cells finished, rows dropped, cells diverged."""
    status = f"{done} of {total} cells finished" + (
        ""
        if done == total
        else f" — **partial results**: {total - done} cells are missing; figures show what has finished"
    )
    for note in dropped:
        status += f". {note}"
    if diverged:
        status += (
            f". **{len(diverged)} diverged** (non-finite values, intent MAE above 1 or a mean training loss "
            f"above 1e6; cells {', '.join(map(str, diverged[:10]))}{' ...' if len(diverged) > 10 else ''}): "
            "left out of every table and figure"
        )
    return status


def _write_pages(rdir: Path, out: Path, status: str, provenance: str, summary, sections, tables) -> None:
    """report.md, report.html (self-contained) and tables/*.csv and .json."""
    md = [f"# liftjax report: {rdir}", "", status, "", provenance, ""]
    if not sections:
        md += ["No figure applies: the sweep varies neither noise (with both methods) nor β × λ.", ""]
    md += ["## Validation means by method", "", summary.to_markdown(), ""]
    for title, text, files in sections:
        md += [f"## {title}", "", text, ""] + [f"![{f}]({f})" for f in files] + [""]
    tables_dir = out / "tables"
    tables_dir.mkdir(exist_ok=True)
    for title, text, table in tables:
        slug = _slug(title)
        table.to_csv(tables_dir / f"{slug}.csv")
        (tables_dir / f"{slug}.json").write_text(table.reset_index().to_json(orient="records", indent=1))
        md += [f"## {title}", "", text, f"(`tables/{slug}.csv`, `.json`)", "", _shown(table).to_markdown(), ""]
    (out / "report.md").write_text("\n".join(md))
    body = [
        f"<h1>liftjax report: {html.escape(str(rdir))}</h1>",
        f"<p>{html.escape(status.replace('**', ''))}</p>",
        f"<p>{html.escape(provenance.replace('**', '').replace('`', ''))}</p>",
        "<h2>Validation means by method</h2>",
        summary.to_html(),
    ]
    for title, text, files in sections:
        body += [f"<h2>{html.escape(title)}</h2>", f"<p>{html.escape(text)}</p>"] + [page.figure(out, f) for f in files]
    for title, text, table in tables:
        body += [f"<h2>{html.escape(title)}</h2>", f"<p>{html.escape(text)}</p>", _shown(table).to_html()]
    page.write(out / "report.html", body)


def _out_folder(rdir: Path, out) -> Path:
    out = Path(out) if out else rdir / "report"
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out} is a file, not a folder (nothing was written)")
    out.mkdir(parents=True, exist_ok=True)
    return out


def build(
    results_dir: str | Path,
    out: str | Path | None = None,
    user_model: str | Path | None = None,
    paper: str | Path | None = None,
) -> Path:
    """Writes figures, report.md and report.html of a sweep directory into `out` (default
    RESULTS/report); `paper`: a CSV of the paper's cells (numbers.PAPER_COLUMNS) to compare with."""
    rdir = Path(results_dir)
    csv = rdir / "results.csv"
    if not csv.is_file():
        raise UserError(f"no results.csv in {rdir}: not a liftjax sweep directory (or nothing finished yet)")
    if pretraining.is_pretraining(_header(csv)):  # a pre-training sweep or search
        df = pd.read_csv(csv)
        out = _out_folder(rdir, out)
        run = _run_json(rdir)
        return pretraining.build(rdir, df, out, _provenance(run, df), _footer(run, df))
    df, dropped = _read_results(csv)
    _warn(csv, dropped)  # said on the terminal too, not only inside report.md
    user_rows = _read_user_model(user_model) if user_model is not None else None
    diverged = sorted(df.loc[df["diverged"].astype(bool), "cell"].unique()) if "diverged" in df else []
    done_all = df
    df = df[~df["cell"].isin(diverged)]
    paper_tables = _paper_tables(df, paper) if paper is not None else []  # read before anything is written
    out = _out_folder(rdir, out)
    done, total = _missing(rdir, done_all)
    run = _run_json(rdir)
    footer = _footer(run, df)
    sections = _figures(df, rdir, out, footer, user_rows)
    tables = _tables(df, _varies(df, "noise"), _varies(df, "beta")) + paper_tables
    summary = figures.validation(df).groupby("method")[["mae", "reward", "teacher_mae"]].mean().round(4)
    _write_pages(rdir, out, _status(done, total, dropped, diverged), _provenance(run, df), summary, sections, tables)
    return out
