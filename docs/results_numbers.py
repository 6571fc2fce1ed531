"""The numbers of docs/results.md, from the two grids' results.csv.

    python docs/results_numbers.py docs/results/user_adaptation_results.csv docs/results/teacher_importance_results.csv

"±" is the 95% t-interval (liftjax.report.figures.ci95) over the values named.
"""

from __future__ import annotations

import sys

import pandas as pd

from liftjax.report.figures import ci95


def _val(df: pd.DataFrame) -> pd.DataFrame:
    return df[df["session"].astype(str) == "val"]


def _paired(val: pd.DataFrame, metric: str) -> pd.DataFrame:
    """One row per user type and seed: copy-the-teacher and LIFT side by side."""
    keys = ["noise", "noise_slope", "alpha", "seed"]
    return val.pivot_table(index=keys, columns="method", values=metric).reset_index()


def _pm(values: pd.Series) -> str:
    return f"{values.mean():.4f} ± {ci95(values):.4f} (n = {len(values)})"


def user_adaptation(df: pd.DataFrame) -> None:
    val = _val(df)
    mae = _paired(val, "mae")
    mae["gain"] = mae["copy_teacher"] - mae["lift"]
    print("## user_adaptation")
    print("val MAE by method:", val.groupby("method")["mae"].mean().round(4).to_dict())
    for b, g in mae.groupby("noise"):
        print(f"gain at b = {b:g} (over k, alpha, seeds): {_pm(g['gain'])}; LIFT better in "
              f"{(g['gain'] > 0).mean():.0%}")
    for alpha, g in mae.groupby("alpha"):
        cells = g.groupby(["noise", "noise_slope"]).agg(copy=("copy_teacher", "mean"), lift=("lift", "mean"),
                                                        gain=("gain", "mean"), ci=("gain", ci95))
        best = cells["gain"].idxmax()
        row = cells.loc[best]
        print(f"alpha = {alpha:g}: mean gain {_pm(g['gain'])}; best cell b, k = {best[0]:g}, {best[1]:g}: "
              f"{row['copy']:.4f} -> {row['lift']:.4f} = {row['gain']:.4f} ({row['gain'] / row['copy']:.0%}) "
              f"± {row['ci']:.4f} over seeds")
    corner = val[(val["noise"] == 1) & (val["noise_slope"] == 1) & (val["method"] == "copy_teacher")]
    print("copy-the-teacher at b = k = 1 by alpha:", corner.groupby("alpha")["mae"].mean().round(4).to_dict())
    reward = _paired(val, "reward")
    print(f"reward LIFT - copy (m per step): {_pm(reward['lift'] - reward['copy_teacher'])}")
    teacher = val.groupby(["noise", "noise_slope"])["teacher_mae"].mean()
    print(f"teacher-vs-intended MAE over (b, k): {teacher.min():.3f}-{teacher.max():.3f}")
    sessions = df.assign(session=df["session"].astype(str))
    print("MAE by session and method:")
    print(sessions.pivot_table(index="method", columns="session", values="mae").round(4).to_string())
    print("reward by session and method:")
    print(sessions.pivot_table(index="method", columns="session", values="reward").round(4).to_string())
    high = sessions[sessions["noise"] >= 0.5]
    print("MAE by session and method, b >= 0.5:")
    print(high.pivot_table(index="method", columns="session", values="mae").round(4).to_string())
    print("diverged cells:", int(df.groupby("cell")["diverged"].any().sum()))


def teacher_importance(df: pd.DataFrame) -> None:
    val = _val(df)
    print("## teacher_importance")
    first = df[df["session"].astype(str) == "0"]
    print(f"MAE of the pre-trained decoder's rollout (session 0): {first['mae'].mean():.4f}")
    by_beta = val.groupby("beta")["mae"].agg(["mean", "std"]).round(4)
    print("val MAE by beta (std over lambda, seeds):")
    print(by_beta.to_string())
    print("val MAE at beta = 0 by lambda:", val[val["beta"] == 0].groupby("lam")["mae"].mean().round(4).to_dict())
    print("diverged cells:", int(df.groupby("cell")["diverged"].any().sum()))


if __name__ == "__main__":
    user_adaptation(pd.read_csv(sys.argv[1]))
    teacher_importance(pd.read_csv(sys.argv[2]))
