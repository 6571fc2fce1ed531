"""The report of a pre-training sweep or search: its cells ranked by the metric, and the metric
over each searched (varying) key."""

from __future__ import annotations

import html
import json
from pathlib import Path

import pandas as pd

from liftjax.report import figures, page, search
from liftjax.sweep.columns import PRETRAIN_METRICS as METRICS

NOT_KEYS = {"cell", "method", "data", "session", "round", *METRICS}


def is_pretraining(columns) -> bool:
    return set(METRICS) <= set(columns)


def metric_of(rdir: Path) -> tuple[str, str]:
    """(the metric, its goal): a search's (search.json), else val_mae, minimised."""
    record = rdir / "search.json"
    metric = json.loads(record.read_text()).get("metric") if record.is_file() else None
    if metric and metric["name"] in METRICS:
        return metric["name"], metric["goal"]
    return "val_mae", "minimize"


def build(rdir: Path, df: pd.DataFrame, out: Path, provenance: str, footer: str) -> Path:
    """report.md / report.html, a ranked table (tables/ranked.csv) and metric_by_key.png in `out`."""
    metric, goal = metric_of(rdir)
    varying = [c for c in df.columns if c not in NOT_KEYS and df[c].nunique() > 1]
    ranked = df.sort_values(metric, ascending=goal == "minimize")
    columns = [c for c in ("round", "cell") if c in df] + varying + list(METRICS)
    table = ranked[columns].reset_index(drop=True)
    (out / "tables").mkdir(exist_ok=True)
    table.to_csv(out / "tables" / "ranked.csv", index=False)
    files = []
    if varying:
        fig, axes = figures.plt.subplots(1, len(varying), figsize=(3.2 * len(varying), 3), squeeze=False)
        for ax, key in zip(axes[0], varying):
            x = pd.to_numeric(df[key], errors="coerce")
            numeric = x.notna().all()
            xs = x if numeric else df[key].astype(str)
            color = df["round"] if "round" in df else None
            ax.scatter(xs, df[metric], c=color, cmap="viridis", s=18)
            if numeric and (x > 0).all() and x.max() / x.min() > 50:
                ax.set_xscale("log")
            ax.set_xlabel(key)
            ax.set_ylabel(metric)
        figures.save(fig, out / "metric_by_key.png", footer)
        files.append("metric_by_key.png")
    title = f"{metric} ({goal}d) over the searched keys" + (", coloured by round" if "round" in df else "")
    best = table.iloc[0]
    lead = f"{len(df)} pre-training cells; best {metric} {best[metric]:.4f}" + (
        f" (round {int(best['round'])}, cell {int(best['cell'])})"
        if "round" in table
        else f" (cell {int(best['cell'])})"
    )
    shown = table.head(20).round(4)
    md = [f"# liftjax report: {rdir}", "", lead, "", provenance, "", f"## {title}", ""]
    md += [f"![{f}]({f})" for f in files] + [""]
    searched = search.section(rdir, out, footer)
    if searched is not None:
        md += [f"## {searched[0]}", "", searched[1], ""] + [f"![{f}]({f})" for f in searched[2]] + [""]
    md += ["## Cells ranked by the metric (`tables/ranked.csv`)", ""]
    md += [shown.to_markdown(index=False), ""]
    (out / "report.md").write_text("\n".join(md))
    body = [f"<h1>liftjax report: {html.escape(str(rdir))}</h1>", f"<p>{html.escape(lead)}</p>"]
    body += [f"<p>{html.escape(provenance.replace('**', '').replace('`', ''))}</p>", f"<h2>{html.escape(title)}</h2>"]
    body += [page.figure(out, f) for f in files]
    if searched is not None:
        body += [f"<h2>{searched[0]}</h2>", f"<p>{html.escape(searched[1])}</p>"]
        body += [page.figure(out, f) for f in searched[2]]
    body += ["<h2>Cells ranked by the metric</h2>", shown.to_html(index=False)]
    page.write(out / "report.html", body)
    return out
