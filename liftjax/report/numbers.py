"""The numbers behind the figures: tables of the paper's claims from a sweep's results.

Each function takes the results DataFrame (engine layout) and returns a DataFrame, or None
where the sweep lacks the axes. "ci95" is the 95% t-interval over the values counted in "n".

Pooled intervals are over seeds, the independent unit: the cells of one seed share its PRNG key
(goals, EMG draws, batches, as every run of the original seeded with `seed` does), so their
results are correlated. A pooled statistic first averages over the pooled cells within each
seed, then takes the mean and interval of those seed means ("n" counts seeds). LIFT and
copy-the-teacher of one user type and seed share their draws too: gains are paired.
"""

from __future__ import annotations

import pandas as pd

from liftjax.report.figures import ci95, session_index, validation

USER = ["noise", "noise_slope", "alpha", "seed"]


def paired(df: pd.DataFrame, metric: str) -> pd.DataFrame | None:
    """Validation `metric` of both methods side by side, one row per user type and seed (and
    target person, where the sweep has a target column), with gain = copy_teacher - lift
    (positive: LIFT better for the MAE)."""
    val = validation(df)
    if not {"lift", "copy_teacher"} <= set(val["method"]):
        return None
    index = USER + ["target"] * ("target" in val.columns)
    wide = val.pivot_table(index=index, columns="method", values=metric).dropna().reset_index()
    return wide.assign(gain=wide["copy_teacher"] - wide["lift"])


def _stats(g: pd.Series) -> pd.Series:
    return pd.Series({"mean": g.mean(), "ci95": ci95(g), "n": len(g)})


def seed_means(table: pd.DataFrame, by: list[str], column: str) -> pd.DataFrame:
    """`column` averaged over everything but `by` within each seed: one row per (by, seed)."""
    return table.groupby(by + ["seed"])[column].mean().reset_index()


def gain_by(df: pd.DataFrame, by: str) -> pd.DataFrame | None:
    """LIFT's MAE gain over copy-the-teacher per value of `by`: the mean over the other axes, with
    its interval over seeds; lift_better is the share of (user type, seed) pairs where LIFT wins."""
    mae = paired(df, "mae")
    if mae is None:
        return None
    out = seed_means(mae, [by], "gain").groupby(by)["gain"].apply(_stats).unstack().astype({"n": int})
    out["lift_better"] = mae.groupby(by)["gain"].apply(lambda g: (g > 0).mean())
    return out


def _cell_means(mae: pd.DataFrame, by: list[str]) -> pd.DataFrame:
    """Per cell of `by`: both methods' mean MAE and the gain's mean, interval and count (of seeds)."""
    means = {"copy_teacher": ("copy_teacher", "mean"), "lift": ("lift", "mean"), "gain": ("gain", "mean")}
    return mae.groupby(by).agg(**means, ci95=("gain", ci95), n=("gain", "count")).reset_index()


def best_cells(df: pd.DataFrame) -> pd.DataFrame | None:
    """Per alpha, the (b, k) cell with the largest seed-mean gain: both MAEs, the gain, its share
    of copy-the-teacher's MAE and its interval over seeds."""
    mae = paired(df, "mae")
    if mae is None:
        return None
    cells = _cell_means(mae, ["alpha", "noise", "noise_slope"])
    best = cells.loc[cells.groupby("alpha")["gain"].idxmax()]
    return best.assign(relative=best["gain"] / best["copy_teacher"]).set_index("alpha")


def reward_gap(df: pd.DataFrame) -> pd.DataFrame | None:
    """LIFT - copy-the-teacher validation reward (m per step), the mean over user types with its
    interval over seeds."""
    reward = paired(df, "reward")
    if reward is None:
        return None
    per_seed = seed_means(reward.assign(gap=reward["lift"] - reward["copy_teacher"]), [], "gap")
    return _stats(per_seed["gap"]).to_frame("lift - copy_teacher").T.astype({"n": int})


PAPER_COLUMNS = ("noise_b", "slope_k", "copy_teacher_mae", "lift_mae", "improvement")


def read_paper(path) -> pd.DataFrame:
    """A CSV of the paper's cells (columns PAPER_COLUMNS, as ../shared/paper/fig3_alpha1.csv)."""
    from liftjax.errors import UserError

    try:
        paper = pd.read_csv(path)
    except (OSError, pd.errors.ParserError, UnicodeDecodeError) as e:
        raise UserError(f"--paper {path}: cannot read it as CSV ({e})") from e
    missing = [c for c in PAPER_COLUMNS if c not in paper.columns]
    if missing:
        raise UserError(f"--paper {path}: missing column(s) {', '.join(missing)} (expected {', '.join(PAPER_COLUMNS)})")
    if not all(pd.api.types.is_numeric_dtype(paper[c]) for c in PAPER_COLUMNS):
        raise UserError(f"--paper {path}: every column must be numeric")
    return paper.rename(columns={"noise_b": "noise", "slope_k": "noise_slope"})


def paper_cells(df: pd.DataFrame, paper: pd.DataFrame, alpha: float = 1.0) -> pd.DataFrame | None:
    """Per (b, k) cell at `alpha`: this sweep's seed-mean validation MAEs and gain beside the
    paper's, with the differences (ours - paper's)."""
    mae = paired(df, "mae")
    if mae is None or not (mae["alpha"] == alpha).any():
        return None
    ours = _cell_means(mae[mae["alpha"] == alpha], ["noise", "noise_slope"]).rename(
        columns={"ci95": "gain_ci95", "n": "seeds"}
    )
    both = ours.merge(paper, on=["noise", "noise_slope"], how="inner")
    if both.empty:
        return None
    return both.assign(
        d_copy_teacher=both["copy_teacher"] - both["copy_teacher_mae"],
        d_lift=both["lift"] - both["lift_mae"],
        d_gain=both["gain"] - both["improvement"],
    )


def paper_rows(df: pd.DataFrame, cells: pd.DataFrame, alpha: float = 1.0) -> pd.DataFrame:
    """Row means by b of paper_cells: ours (the gain with its interval over seeds) beside the paper's."""
    rows = cells.groupby("noise").agg(
        copy_teacher=("copy_teacher", "mean"),
        paper_copy_teacher=("copy_teacher_mae", "mean"),
        lift=("lift", "mean"),
        paper_lift=("lift_mae", "mean"),
        paper_gain=("improvement", "mean"),
    )
    sub = df[df["alpha"] == alpha]
    sub = sub[sub.set_index(["noise", "noise_slope"]).index.isin(cells.set_index(["noise", "noise_slope"]).index)]
    gain = gain_by(sub, "noise")
    rows = rows.assign(gain=gain["mean"], gain_ci95=gain["ci95"], seeds=gain["n"])
    return rows.assign(d_gain=rows["gain"] - rows["paper_gain"])[
        [
            "copy_teacher",
            "paper_copy_teacher",
            "lift",
            "paper_lift",
            "gain",
            "gain_ci95",
            "paper_gain",
            "d_gain",
            "seeds",
        ]
    ]


def paper_summary(cells: pd.DataFrame) -> pd.DataFrame:
    """Mean absolute differences from the paper's cells (baseline, LIFT, gain) over the cells compared."""
    return pd.DataFrame(
        {
            "cells": [len(cells)],
            "mad_copy_teacher": [cells["d_copy_teacher"].abs().mean()],
            "mad_lift": [cells["d_lift"].abs().mean()],
            "mad_gain": [cells["d_gain"].abs().mean()],
        }
    )


def by_session(df: pd.DataFrame, metric: str) -> pd.DataFrame:
    """Mean `metric` per method and session (0 is the pre-trained decoder's rollout)."""
    table = df.assign(session=df["session"].astype(str)).pivot_table(index="method", columns="session", values=metric)
    order = sorted((c for c in table.columns if c != "val"), key=int) + ["val"] * ("val" in table.columns)
    return table[order]


def mae_by_beta(df: pd.DataFrame) -> pd.DataFrame | None:
    """Validation MAE of LIFT per beta (mean and sd over lambda and seeds), beside the
    pre-trained decoder's (session 0) MAE."""
    lift = df[df["method"] == "lift"]
    if lift["beta"].nunique() < 2:
        return None
    val = validation(lift)
    out = val.groupby("beta")["mae"].agg(["mean", "std", "count"])
    return out.assign(pretrained=lift[lift["session"].astype(str) == "0"]["mae"].mean())


def gain_by_person(df: pd.DataFrame) -> pd.DataFrame | None:
    """Per target person (a sweep over people): both methods' validation MAE and LIFT's gain, the
    mean over the person's user types with its interval over seeds; lift_better is the share of
    the person's (user type, seed) pairs where LIFT wins."""
    mae = paired(df, "mae")
    if mae is None or "target" not in mae.columns or mae["target"].nunique() < 2:
        return None
    per_seed = mae.groupby(["target", "seed"])[["copy_teacher", "lift", "gain"]].mean().reset_index()
    out = per_seed.groupby("target").agg(
        copy_teacher=("copy_teacher", "mean"),
        lift=("lift", "mean"),
        gain=("gain", "mean"),
        ci95=("gain", ci95),
        seeds=("gain", "count"),
    )
    out["lift_better"] = mae.groupby("target")["gain"].apply(lambda g: (g > 0).mean())
    return out.sort_values("gain", ascending=False)


def person_spread(df: pd.DataFrame) -> pd.DataFrame | None:
    """Per believed noise b, how LIFT's gain spreads across people beside across seeds: the mean
    gain, the sd over people of each person's seed-mean gain (sd_people), the sd over seeds of each
    seed's person-mean gain (sd_seeds), the mean over people of the sd over that person's seeds
    (sd_seeds_within_person), and how many people gain on average (people_lift_better)."""
    mae = paired(df, "mae")
    if mae is None or "target" not in mae.columns or mae["target"].nunique() < 2:
        return None
    rows = {}
    for b, g in mae.groupby("noise"):
        cell = g.groupby(["target", "seed"])["gain"].mean()  # over k and alpha within a person and seed
        person = cell.groupby("target").mean()
        rows[b] = {
            "gain": cell.mean(),
            "sd_people": person.std(ddof=1),
            "sd_seeds": cell.groupby("seed").mean().std(ddof=1),
            "sd_seeds_within_person": cell.groupby("target").std(ddof=1).mean(),
            "people": len(person),
            "seeds": cell.index.get_level_values("seed").nunique(),
            "people_lift_better": (person > 0).mean(),
        }
    return pd.DataFrame.from_dict(rows, orient="index").rename_axis("noise").astype({"people": int, "seeds": int})


def paper_sessions(df: pd.DataFrame, fig8: pd.DataFrame) -> pd.DataFrame | None:
    """Fig. 8 point by point: per method, b and session, this sweep's intent MAE (the mean over k
    and alpha within each seed, then over seeds, with its interval) beside the paper's
    (../shared/paper/fig8_sessions.csv: method, noise_b, session, mae; its session 5, after the
    last training, is our validation rollout), and the difference ours - paper's."""
    d = df.assign(point=session_index(df))
    per_seed = d.groupby(["method", "noise", "point", "seed"])["mae"].mean().reset_index()
    ours = per_seed.groupby(["method", "noise", "point"])["mae"].agg(mean="mean", ci95=ci95, n="count").reset_index()
    paper = fig8.rename(columns={"noise_b": "noise", "session": "point", "mae": "paper"})
    both = ours.merge(paper, on=["method", "noise", "point"], how="inner")
    if both.empty:
        return None
    return both.assign(d=both["mean"] - both["paper"]).rename(columns={"point": "session"})
