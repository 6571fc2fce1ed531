"""The numbers of docs/results.md, from the two grids' results.csv.

    python docs/results_numbers.py docs/results/user_adaptation_results.csv docs/results/teacher_importance_results.csv

The tables are `liftjax report`'s (liftjax.report.numbers); the lines after them are the few
extra cuts the text quotes. "ci95" is the 95% t-interval over the "n" values.
"""

from __future__ import annotations

import sys

import pandas as pd

from liftjax.report import figures, numbers


def user_adaptation(df: pd.DataFrame) -> None:
    print("## user_adaptation")
    for table in (numbers.gain_by(df, "noise"), numbers.gain_by(df, "alpha"), numbers.best_cells(df),
                  numbers.reward_gap(df), numbers.by_session(df, "mae"), numbers.by_session(df, "reward"),
                  numbers.by_session(df[df["noise"] >= 0.5], "mae").rename_axis("method, b >= 0.5")):
        print(table.round(4).to_string(), end="\n\n")
    val = figures.validation(df)
    corner = val[(val["noise"] == 1) & (val["noise_slope"] == 1) & (val["method"] == "copy_teacher")]
    print("copy-the-teacher val MAE at b = k = 1 by alpha:", corner.groupby("alpha")["mae"].mean().round(4).to_dict())
    teacher = val.groupby(["noise", "noise_slope"])["teacher_mae"].mean()
    print(f"teacher-vs-intended MAE over (b, k): {teacher.min():.3f}-{teacher.max():.3f}")
    print("diverged cells:", int(df.groupby("cell")["diverged"].any().sum()), end="\n\n")


def teacher_importance(df: pd.DataFrame) -> None:
    print("## teacher_importance")
    print(numbers.mae_by_beta(df).round(4).to_string())
    val = figures.validation(df)
    print("val MAE at beta = 0 by lambda:", val[val["beta"] == 0].groupby("lam")["mae"].mean().round(4).to_dict())
    print("diverged cells:", int(df.groupby("cell")["diverged"].any().sum()))


if __name__ == "__main__":
    user_adaptation(pd.read_csv(sys.argv[1]))
    teacher_importance(pd.read_csv(sys.argv[2]))
