"""The numbers behind the figures: tables of the paper's claims from a sweep's results.

Each function takes the results DataFrame (engine layout) and returns a DataFrame, or None
where the sweep lacks the axes. "ci95" is the 95% t-interval over the values counted in "n".
"""

from __future__ import annotations

import pandas as pd

from liftjax.report.figures import ci95, validation

USER = ["noise", "noise_slope", "alpha", "seed"]


def paired(df: pd.DataFrame, metric: str) -> pd.DataFrame | None:
    """Validation `metric` of both methods side by side, one row per user type and seed, with
    gain = copy_teacher - lift (positive: LIFT better for the MAE)."""
    val = validation(df)
    if not {"lift", "copy_teacher"} <= set(val["method"]):
        return None
    wide = val.pivot_table(index=USER, columns="method", values=metric).dropna().reset_index()
    return wide.assign(gain=wide["copy_teacher"] - wide["lift"])


def _stats(g: pd.Series) -> pd.Series:
    return pd.Series({"mean": g.mean(), "ci95": ci95(g), "n": len(g)})


def gain_by(df: pd.DataFrame, by: str) -> pd.DataFrame | None:
    """LIFT's MAE gain over copy-the-teacher per value of `by` (over the other axes and seeds)."""
    mae = paired(df, "mae")
    if mae is None:
        return None
    out = mae.groupby(by)["gain"].apply(_stats).unstack().astype({"n": int})
    out["lift_better"] = mae.groupby(by)["gain"].apply(lambda g: (g > 0).mean())
    return out


def best_cells(df: pd.DataFrame) -> pd.DataFrame | None:
    """Per alpha, the (b, k) cell with the largest seed-mean gain: both MAEs, the gain, its share
    of copy-the-teacher's MAE and its interval over seeds."""
    mae = paired(df, "mae")
    if mae is None:
        return None
    cells = mae.groupby(["alpha", "noise", "noise_slope"]).agg(
        copy_teacher=("copy_teacher", "mean"), lift=("lift", "mean"), gain=("gain", "mean"),
        ci95=("gain", ci95), n=("gain", "count")).reset_index()
    best = cells.loc[cells.groupby("alpha")["gain"].idxmax()]
    return best.assign(relative=best["gain"] / best["copy_teacher"]).set_index("alpha")


def reward_gap(df: pd.DataFrame) -> pd.DataFrame | None:
    """LIFT - copy-the-teacher validation reward (m per step), over every user type and seed."""
    reward = paired(df, "reward")
    if reward is None:
        return None
    return _stats(reward["lift"] - reward["copy_teacher"]).to_frame("lift - copy_teacher").T.astype({"n": int})


def by_session(df: pd.DataFrame, metric: str) -> pd.DataFrame:
    """Mean `metric` per method and session (0 is the pre-trained decoder's rollout)."""
    table = df.assign(session=df["session"].astype(str)).pivot_table(index="method", columns="session",
                                                                     values=metric)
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
