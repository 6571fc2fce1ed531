"""The numbers of docs/results.md, from the runs' results.csv files.

    python docs/results_numbers.py --ua docs/results/user_adaptation_results.csv \
        --ti docs/results/teacher_importance_results.csv --ablation docs/results/ablation_results.csv \
        --paper ../shared/paper/fig3_alpha1.csv --people docs/results/every_person_results.csv \
        --factorial docs/results/factorial_results.csv

The tables are `liftjax report`'s (liftjax.report.numbers); the lines after them are the few
extra cuts the text quotes. "ci95" is the 95% t-interval over the "n" values: seeds, the
independent unit (the cells of one seed share its random streams).
"""

from __future__ import annotations

import argparse

import pandas as pd

from liftjax.report import figures, numbers

ABLATION_KEYS = ("preset", "schedule", "sample_intent", "episode_length", "pretrain_kl_weight", "copy_teacher_entropy")


def user_adaptation(df: pd.DataFrame, paper: str | None, fig8: str | None = None) -> None:
    print("## user_adaptation")
    for table in (
        numbers.gain_by(df, "noise"),
        numbers.best_cells(df),
        numbers.reward_gap(df),
        numbers.by_session(df, "mae"),
        numbers.by_session(df, "reward"),
        numbers.by_session(df[df["noise"] >= 0.75], "mae").rename_axis("method, b >= 0.75"),
    ):
        print(table.round(4).to_string(), end="\n\n")
    if df["alpha"].nunique() > 1:
        print(numbers.gain_by(df, "alpha").round(4).to_string(), end="\n\n")
    val = figures.validation(df)
    teacher = val.groupby(["noise", "noise_slope"])["teacher_mae"].mean()
    print(f"teacher-vs-user mode MAE over (b, k): {teacher.min():.3f}-{teacher.max():.3f}")
    if "steps" in df:
        print("steps per session:", sorted(df[df["session"].astype(str) != "val"]["steps"].unique().tolist()))
    print("diverged cells:", int(df.groupby("cell")["diverged"].any().sum()), end="\n\n")
    if paper:
        cells = numbers.paper_cells(df, numbers.read_paper(paper))
        print(cells.round(4).to_string(), end="\n\n")
        print(numbers.paper_rows(df, cells).round(4).to_string(), end="\n\n")
        print(numbers.paper_summary(cells).round(4).to_string(), end="\n\n")
    if fig8:
        points = numbers.paper_sessions(df, pd.read_csv(fig8))
        print(points.round(4).to_string(), end="\n\n")
        print(f"Fig. 8 points within 0.04: {(points['d'].abs() <= 0.04).sum()} of {len(points)}", end="\n\n")


def teacher_importance(df: pd.DataFrame) -> None:
    print("## teacher_importance")
    print(numbers.mae_by_beta(df).round(4).to_string())
    val = figures.validation(df)
    print(val.pivot_table(index="beta", columns="lam", values="mae").round(4).to_string())
    print("steps:", sorted(df[df["session"].astype(str) != "val"]["steps"].unique().tolist()))
    print("diverged cells:", int(df.groupby("cell")["diverged"].any().sum()), end="\n\n")


def ablation(df: pd.DataFrame) -> None:
    """Per variant (the keys it fixes), both methods' validation MAE and LIFT's gain per b, with
    intervals over seeds."""
    print("## ablation")
    keys = [k for k in ABLATION_KEYS if k in df.columns]
    for variant, sub in df.groupby(keys, dropna=False):
        gain = numbers.gain_by(sub, "noise")
        mae = figures.validation(sub).groupby(["noise", "method"])["mae"].mean().unstack()
        print(dict(zip(keys, variant)))
        print(
            pd.concat([mae, gain[["mean", "ci95", "n"]].rename(columns={"mean": "gain"})], axis=1).round(4).to_string(),
            end="\n\n",
        )


FACTORIAL_KEYS = ("teacher", "dropout", "rollout_dropout", "people")


def factorial(df: pd.DataFrame, paper: str, fig8: str) -> None:
    """Per variant of sweeps/factorial.yaml (the keys it fixes): the issue's bars on the cells it
    shares with the paper's Fig. 3 (copy-the-teacher at b = k = 0, LIFT's gain per b row, the mean
    absolute differences per cell) and the pre-trained decoder's session-0 MAE per b against Fig. 8
    (the paper's is a mean over k and alpha; ours over the variant's k), each with its interval
    over seeds where it has one."""
    print("## factorial")
    paper_cells = numbers.read_paper(paper)
    sessions = pd.read_csv(fig8)
    s0 = sessions[sessions["session"] == 0].groupby("noise_b")["mae"].mean()
    keys = [k for k in FACTORIAL_KEYS if k in df.columns]
    for variant, sub in df.groupby(keys, dropna=False):
        print(dict(zip(keys, variant)))
        cells = numbers.paper_cells(sub, paper_cells)
        rows = numbers.paper_rows(sub, cells)
        print(rows.round(4).to_string())
        print(numbers.paper_summary(cells).round(4).to_string(index=False))
        first = sub[sub["session"].astype(str) == "0"]
        per_seed = first.groupby(["noise", "seed"])["mae"].mean().groupby("noise")
        ours = (
            per_seed.mean()
            .rename("session0")
            .to_frame()
            .assign(ci95=per_seed.apply(numbers.ci95), paper=s0.reindex(per_seed.mean().index).values)
        )
        print(ours.assign(diff=ours["session0"] - ours["paper"]).round(4).to_string())
        base = cells[(cells["noise"] == 0) & (cells["noise_slope"] == 0)]
        print(f"copy-the-teacher at b = k = 0: {float(base['copy_teacher'].iloc[0]):.4f} (paper 0.064, bar 0.09)")
        print(f"by session: {numbers.by_session(sub, 'mae').round(4).to_dict('index')}", end="\n\n")


def every_person(df: pd.DataFrame, figures_dir: str | None = None) -> None:
    """LIFT's gain per target person and the spread across people beside the spread across seeds,
    with each person's session-0 MAE (the pre-trained decoder's); every cell counts (the report
    leaves out cells marked diverged, which the rule before the run's fix marked for a session-0
    MAE above 1 alone); `figures_dir`: person_gains.png there."""
    print("## every_person")
    first = df[df["session"].astype(str) == "0"].groupby("target")["mae"].mean().rename("session0_mae")
    print(first.round(4).to_string(), end="\n\n")
    if figures_dir:
        figures.person_gains(df, f"{figures_dir}/person_gains.png")
    for table in (numbers.gain_by(df, "noise"), numbers.person_spread(df)):
        print(table.round(4).to_string(), end="\n\n")
    for b, sub in df.groupby("noise"):
        print(f"b = {b:g}")
        print(numbers.gain_by_person(sub).round(4).to_string(), end="\n\n")
    print("steps per session:", sorted(df[df["session"].astype(str) != "val"]["steps"].unique().tolist()))
    print("diverged cells:", int(df.groupby("cell")["diverged"].any().sum()), end="\n\n")


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--ua")
    p.add_argument("--ti")
    p.add_argument("--ablation")
    p.add_argument("--paper")
    p.add_argument("--people", help="every_person's results.csv")
    p.add_argument("--factorial", help="sweeps/factorial.yaml's results.csv (with --paper and --fig8)")
    p.add_argument("--fig8", default="../shared/paper/fig8_sessions.csv")
    p.add_argument("--figures", help="with --people: write its figure (person_gains.png) into this folder")
    a = p.parse_args()
    if a.ua:
        user_adaptation(pd.read_csv(a.ua), a.paper, a.fig8)
    if a.ti:
        teacher_importance(pd.read_csv(a.ti))
    if a.ablation:
        ablation(pd.read_csv(a.ablation))
    if a.people:
        every_person(pd.read_csv(a.people), a.figures)
    if a.factorial:
        factorial(pd.read_csv(a.factorial), a.paper, a.fig8)
