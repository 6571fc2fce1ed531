"""`liftjax report` on a sweep's output (issue: reports)."""

import base64
import json
import re

import numpy as np
import pandas as pd
import pytest

from liftjax.cli import main

PNG = b"\x89PNG"


def fake_results(path, cells, sessions=2, partial=False):
    """A results.csv shaped like the engine's, with user-adaptation and beta x lambda axes."""
    rng = np.random.default_rng(0)
    rows = []
    for ci, c in enumerate(cells):
        for s in list(range(sessions)) + ["val"]:
            rows.append(
                {
                    **c,
                    "cell": ci,
                    "session": s,
                    "method": "copy_teacher" if c["copy_teacher"] else "lift",
                    "mae": rng.uniform(0.1, 0.4),
                    "reward": -rng.uniform(0.05, 0.2),
                    "teacher_mae": 0.2,
                    "diverged": False,
                }
            )
    path.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(rows[: len(rows) // 2] if partial else rows).to_csv(path / "results.csv", index=False)
    (path / "cells.json").write_text(json.dumps(cells))


def grid(**axes):
    import itertools

    keys = list(axes)
    base = {"noise": 0.0, "noise_slope": 0.0, "alpha": 1.0, "beta": 0.5, "lam": 0.5, "seed": 0, "copy_teacher": False}
    return [dict(base, **dict(zip(keys, v))) for v in itertools.product(*axes.values())]


def test_report_user_adaptation(tmp_path, capsys):
    cells = grid(noise=[0.0, 1.0], noise_slope=[0.0, 0.5], alpha=[1.0, 3.0], seed=[0, 1], copy_teacher=[False, True])
    fake_results(tmp_path / "ua", cells)
    um = tmp_path / "um.json"
    um.write_text(
        json.dumps(
            {
                "rows": [
                    {
                        "b": b,
                        "k": k,
                        "return": -5.0 - b,
                        "action_magnitude": 0.3 + b,
                        "teacher_mae": 0.1 * b,
                        "success_rate": 1.0,
                    }
                    for b in (0, 0.5)
                    for k in (0, 0.5)
                ]
            }
        )
    )
    assert main(["report", str(tmp_path / "ua"), "--user-model", str(um)]) == 0
    out = tmp_path / "ua" / "report"
    figs = [
        "mae_heatmaps_alpha1.png",
        "reward_heatmaps_alpha1.png",
        "mae_heatmaps_alpha3.png",
        "reward_heatmaps_alpha3.png",
        "sessions.png",
        "user_model.png",
    ]
    md, page = (out / "report.md").read_text(), (out / "report.html").read_text()
    for f in figs:
        assert (out / f).read_bytes()[:4] == PNG and (out / f).stat().st_size > 10_000, f
        assert f in md and base64.b64encode((out / f).read_bytes()).decode() in page  # embedded
    sources = re.findall(r'src="([^"]*)"', page)  # one file: no image outside it
    assert len(sources) == len(figs) and all(s.startswith("data:image/png;base64,") for s in sources)
    assert "32 of 32 cells finished" in md
    assert "LIFT's gain by believed noise b" in md and "Best cell per α" in md and "Reward gap" in md


def validation_rows(pairs) -> pd.DataFrame:
    """Validation rows of both methods: (keys, copy-the-teacher's MAE, LIFT's) per user type and seed."""
    base = {"noise": 0.0, "noise_slope": 0.0, "alpha": 1.0, "session": "val"}
    return pd.DataFrame(
        [
            {**base, **keys, "method": method, "mae": mae, "reward": -mae}
            for keys, copy, lift in pairs
            for method, mae in (("copy_teacher", copy), ("lift", lift))
        ]
    )


def test_numbers_against_hand_computation():
    from liftjax.report import numbers

    pairs = [(0.0, 0, 0.30, 0.28), (0.0, 1, 0.30, 0.31), (1.0, 0, 0.40, 0.30), (1.0, 1, 0.50, 0.40)]
    df = validation_rows([({"noise": b, "seed": seed}, copy, lift) for b, seed, copy, lift in pairs])
    gain = numbers.gain_by(df, "noise")
    np.testing.assert_allclose(gain["mean"], [0.005, 0.10])
    np.testing.assert_allclose(gain["lift_better"], [0.5, 1.0])
    assert list(gain["n"]) == [2, 2]
    best = numbers.best_cells(df).loc[1.0]
    assert best["noise"] == 1.0 and abs(best["gain"] - 0.10) < 1e-12 and abs(best["relative"] - 0.10 / 0.45) < 1e-12
    np.testing.assert_allclose(numbers.reward_gap(df)["mean"], [(0.02 - 0.01 + 0.10 + 0.10) / 4])


def test_report_teacher_importance_partial(tmp_path):
    cells = grid(beta=[0.0, 0.5, 1.0], lam=[0.0, 1.0], seed=[0, 1])
    fake_results(tmp_path / "ti", cells, sessions=1, partial=True)
    assert main(["report", str(tmp_path / "ti"), "--out", str(tmp_path / "rep")]) == 0
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "partial results" in md and "beta_lambda.png" in md and "Validation MAE by β" in md
    assert (tmp_path / "rep" / "beta_lambda.png").stat().st_size > 10_000


def test_report_errors(tmp_path, capsys):
    assert main(["report", str(tmp_path / "nothing")]) == 2
    assert "no results.csv" in capsys.readouterr().err


def test_report_against_the_papers_cells(tmp_path, capsys):
    """--paper: per cell ours beside the paper's, row means with intervals over seeds, and the
    mean absolute differences, all hand-checkable; a bad CSV is refused by name."""
    cells = grid(noise=[0.0, 1.0], noise_slope=[0.0, 0.5], seed=[0, 1, 2], copy_teacher=[False, True])
    fake_results(tmp_path / "ua", cells, sessions=1)
    paper = tmp_path / "paper.csv"
    pd.DataFrame(
        {
            "noise_b": [0.0, 0.0, 1.0, 1.0],
            "slope_k": [0.0, 0.5, 0.0, 0.5],
            "copy_teacher_mae": [0.1] * 4,
            "lift_mae": [0.05] * 4,
            "improvement": [0.05] * 4,
        }
    ).to_csv(paper, index=False)
    assert main(["report", str(tmp_path / "ua"), "--paper", str(paper)]) == 0
    printed = capsys.readouterr().out
    assert "Against the paper: cells" in printed and "mean absolute differences" in printed
    from liftjax.report import numbers

    df = pd.read_csv(tmp_path / "ua" / "results.csv")
    both = numbers.paper_cells(df, numbers.read_paper(paper))
    val = df[df["session"] == "val"]
    ours = val[(val["noise"] == 1.0) & (val["noise_slope"] == 0.5)].groupby("method")["mae"].mean()
    row = both[(both["noise"] == 1.0) & (both["noise_slope"] == 0.5)].iloc[0]
    assert (
        abs(row["copy_teacher"] - ours["copy_teacher"]) < 1e-12 and abs(row["d_lift"] - (ours["lift"] - 0.05)) < 1e-12
    )
    summary = numbers.paper_summary(both)
    assert abs(summary["mad_copy_teacher"][0] - (both["copy_teacher"] - 0.1).abs().mean()) < 1e-12
    rows = numbers.paper_rows(df, both)
    assert list(rows["seeds"]) == [3, 3]  # the interval's unit is the seed
    bad = tmp_path / "bad.csv"
    bad.write_text("noise_b,slope_k\n0,0\n")
    assert main(["report", str(tmp_path / "ua"), "--paper", str(bad)]) == 2
    assert "missing column(s) copy_teacher_mae" in capsys.readouterr().err


def test_report_across_people_and_the_spread_against_hand_computation(tmp_path):
    """A sweep over target people gets the per-person figure and tables; the per-person gain and the
    spreads across people and seeds equal a hand computation."""
    from liftjax.report import numbers

    gains = {("eval/A", 0): 0.10, ("eval/A", 1): 0.06, ("eval/B", 0): -0.02, ("eval/B", 1): 0.00}
    df = validation_rows(
        [({"target": p, "noise": 1.0, "seed": seed}, 0.30, 0.30 - g) for (p, seed), g in gains.items()]
    )
    people = numbers.gain_by_person(df)
    np.testing.assert_allclose(people.loc[["eval/A", "eval/B"], "gain"], [0.08, -0.01])
    np.testing.assert_allclose(people.loc["eval/A", "lift_better"], 1.0)
    spread = numbers.person_spread(df).loc[1.0]
    np.testing.assert_allclose(spread["gain"], 0.035)
    np.testing.assert_allclose(spread["sd_people"], np.std([0.08, -0.01], ddof=1))
    np.testing.assert_allclose(spread["sd_seeds"], np.std([0.04, 0.03], ddof=1))
    np.testing.assert_allclose(
        spread["sd_seeds_within_person"], np.mean([np.std([0.10, 0.06], ddof=1), np.std([-0.02, 0.0], ddof=1)])
    )
    assert spread["people_lift_better"] == 0.5

    cells = [
        dict(c, target=t)
        for t in ("eval/A", "eval/B")
        for c in grid(noise=[0.0, 1.0], seed=[0, 1], copy_teacher=[False, True])
    ]
    fake_results(tmp_path / "people", cells)
    assert main(["report", str(tmp_path / "people"), "--out", str(tmp_path / "rep")]) == 0
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "person_gains.png" in md and "LIFT's gain per person" in md and "Spread across people and seeds" in md
    assert (tmp_path / "rep" / "person_gains.png").read_bytes()[:4] == PNG


def test_method_panels_share_one_colour_scale_and_the_gain_is_centred(tmp_path, monkeypatch):
    """The two methods' MAE panels use one colour scale (0.182 and 0.177 are told apart), the
    gain panel a diverging one centred on 0; small values keep their digits."""
    from liftjax.report import figures

    cells = grid(noise=[0.0, 1.0], noise_slope=[0.0, 1.0], seed=[0, 1], copy_teacher=[False, True])
    fake_results(tmp_path / "ua", cells, sessions=1)
    df = pd.read_csv(tmp_path / "ua" / "results.csv")
    shown = []
    monkeypatch.setattr(figures, "save", lambda fig, path, footer="": shown.append(fig))
    figures.method_heatmaps(df, "mae", 1.0, tmp_path / "m.png")
    (fig,) = shown
    clims = [ax.images[0].get_clim() for ax in fig.axes if ax.images]
    assert clims[0] == clims[1] and clims[2][0] == -clims[2][1]
    assert figures.number(0.00042) == "0.00042" and figures.number(0.182) == "0.182"


def test_report_states_its_provenance(tmp_path, monkeypatch):
    """report.md, report.html and every figure's footer say which data (the synthetic stand-in,
    in bold in the report), sweep file, device, commit and date the numbers come from."""
    from liftjax.report import figures

    footers, save = [], figures.save
    monkeypatch.setattr(figures, "save", lambda fig, path, footer="": (footers.append(footer), save(fig, path, footer)))
    cells = grid(noise=[0.0, 1.0], seed=[0, 1], copy_teacher=[False, True])
    fake_results(tmp_path / "ua", cells, sessions=1)
    run = {"source": "sweeps/x.yaml", "device_kind": "NVIDIA H200", "commit": "abc123", "data": ["synthetic"]}
    (tmp_path / "ua" / "run.json").write_text(json.dumps({**run, "timings": {"total_s": 3.0, "started": 0}}))
    assert main(["report", str(tmp_path / "ua")]) == 0
    md = (tmp_path / "ua" / "report" / "report.md").read_text()
    assert (
        "Data: **the synthetic EMG stand-in**. Sweep file `sweeps/x.yaml`, device NVIDIA H200, commit abc123" in md
        and "3.0 s over every invocation" in md
    )
    assert "synthetic EMG stand-in" in (tmp_path / "ua" / "report" / "report.html").read_text()
    assert footers and all(
        f.startswith("Data: the synthetic EMG stand-in. Sweep file sweeps/x.yaml, device NVIDIA H200, commit abc123")
        for f in footers
    ), footers


def test_an_interval_of_few_seeds_stops_at_the_metrics_bound_and_says_n():
    """Two seeds' MAE 0.01 and 0.09: the t-interval's half-width (0.51) would take it below 0; the
    figures show it clipped at 0, as [low, high], with n beside it."""
    from liftjax.report import figures

    t = figures.summarise(pd.DataFrame({"b": [0, 0], "mae": [0.01, 0.09]}), ["b"], "mae").iloc[0]
    assert t["mean"] - t["ci95"] < 0 and t["low"] == 0.0 and t["high"] == pytest.approx(t["mean"] + t["ci95"])
    assert figures._cell_text(t["mean"], t["ci95"], t["n"], t["low"], t["high"]) == "0.050\n[0.000, 0.558]\nn=2"
    reward = figures.summarise(pd.DataFrame({"b": [0, 0], "reward": [-0.01, -0.09]}), ["b"], "reward").iloc[0]
    assert reward["high"] == 0.0
    gain = figures.summarise(pd.DataFrame({"b": [0, 0], "gain": [0.01, 0.09]}), ["b"], "gain").iloc[0]
    assert gain["low"] == pytest.approx(gain["mean"] - gain["ci95"])  # a gain has no bound
    assert figures._cell_text(0.05, 0.01, 4, 0.04, 0.06) == "0.050\n±0.010\nn=4"
