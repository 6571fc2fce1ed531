"""Pre-training sweeps (liftjax/sweep/pretraining_program.py, through the engine) and Bayesian
search in rounds (bayes.py)."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from liftjax.cli import main

FIXTURES = Path(__file__).resolve().parent / "fixtures" / "original"
# a search at smoke sizes: 2 rounds of 4 pre-training cells (lr and dropout searched)
SEARCH = """
program: scripts/pretrain_mi.py
method: bayes
run_cap: 8
metric: {name: encoder_mae, goal: minimize}
parameters:
  pretrain:
    parameters:
      lr: {distribution: log_uniform_values, min: 0.0001, max: 0.01}
      epochs: {value: 2}
      num_augmentation: {value: 20}
      batch_size: {value: 64}
  encoder:
    parameters:
      dropout: {min: 0.0, max: 0.5}
      hidden_size: {value: 16}
      n_layers: {value: 2}
  pretrain_eval_samples: {value: 100}
  episode_length: {value: 50}
"""


@pytest.mark.parametrize("name, rounds, metric", [("pretrain", 2, "encoder_reward"), ("pretrain_mi", 2, "encoder_mae")])
def test_the_originals_pretraining_searches_are_accepted(capsys, name, rounds, metric):
    """Both of the original's Bayesian pre-training files (unchanged copies) plan: rounds, N and the
    first round's programs, which differ in shape (width, depth, batch size, epochs)."""
    assert main(["sweep", str(FIXTURES / f"{name}.yaml"), "--run-cap", "8", "--round", "4", "--dry-run", "--json"]) == 0
    plan = json.loads(capsys.readouterr().out)
    assert (plan["rounds"], plan["round"], plan["metric"], plan["mode"]) == (rounds, 4, metric, "pretrain")
    assert len(plan["first_round"]) == 4 and 1 <= plan["first_round_programs"] <= 4
    assert {"pretrain_lr", "hidden_size", "n_layers", "dropout", "pretrain_batch_size"} <= set(plan["space"])
    assert any(n.startswith("program: 'scripts/") for n in plan["notes"])


@pytest.fixture(scope="module")
def search(tmp_path_factory):
    """The search run once, killed in its second round (after that round's first chunk of 2 cells),
    and resumed: (folder, sweep, the round sweeps' proposals of each attempt, the record)."""
    from liftjax.sweep import bayes, engine, outdir, sweepfile

    d = tmp_path_factory.mktemp("search")
    (d / "s.yaml").write_text(SEARCH)
    sweep = sweepfile.load(d / "s.yaml")
    attempts = [[], []]

    def run_round(attempt):
        def run(rsweep, folder):
            attempts[attempt].append([{k: c[k] for k in ("pretrain_lr", "dropout")} for c in rsweep.cells])
            if attempt == 0 and len(attempts[0]) == 2:  # the kill: once round 2's first chunk is saved
                real = outdir.save_chunk

                def save_then_kill(*args):
                    real(*args)
                    raise KeyboardInterrupt

                with pytest.MonkeyPatch.context() as patch:
                    patch.setattr(outdir, "save_chunk", save_then_kill)
                    return engine.run(rsweep, folder, engine.Options(chunk=2), echo=lambda m: None)
            return engine.run(rsweep, folder, engine.Options(chunk=2), echo=lambda m: None)

        return run

    with pytest.raises(KeyboardInterrupt):
        bayes.search(sweep, d / "out", run_round(0), 4, echo=lambda m: None)
    record = bayes.search(sweep, d / "out", run_round(1), 4, echo=lambda m: None)
    return d / "out", sweep, attempts, record


@pytest.mark.slow
def test_a_bayes_search_runs_in_rounds_and_resumes_with_the_same_proposals(search):
    out, _, attempts, record = search
    assert len(record["rounds"]) == 2 and all(len(r["values"]) == 4 for r in record["rounds"])
    # the resumed search replayed round 1 (no rerun) and proposed round 2 as the killed one had,
    # whose first chunk it resumed
    assert len(attempts[1]) == 1 and attempts[1][0] == attempts[0][1]
    chunks = json.loads((out / "rounds" / "r1" / "run.json").read_text())["timings"]["programs"][0]["chunks"]
    assert chunks[0] == {"chunk": 0, "resumed": True} and chunks[1]["cells"] == 2
    table = pd.read_csv(out / "results.csv")
    assert len(table) == 8 and sorted(table["round"].unique()) == [0, 1]
    assert (
        set(table["method"]) == {"pretrain"} and table[["val_mae", "encoder_mae", "encoder_reward"]].notna().all().all()
    )
    assert record["best"]["value"] == table["encoder_mae"].min()
    best = table.loc[table["encoder_mae"].idxmin()]
    assert record["best"]["params"] == {"pretrain_lr": best["pretrain_lr"], "dropout": best["dropout"]}


# a pre-training grid at SEARCH's sizes: 4 cells over two pre-training seeds (each its own labelled
# set and normaliser) in one vmapped program
GRID = (
    SEARCH.replace("method: bayes\nrun_cap: 8\n", "method: grid\n")
    .replace("lr: {distribution: log_uniform_values, min: 0.0001, max: 0.01}", "lr: {values: [0.001, 0.003]}")
    .replace("dropout: {min: 0.0, max: 0.5}", "dropout: {value: 0.1}")
    + "  pretrain_seed: {values: [0, 1]}\n"
)


@pytest.mark.slow
def test_a_pretraining_sweep_runs_through_the_engine_tracked_saved_and_resumed(tmp_path, capsys):
    """A pre-training grid is a sweep as any other: one program, chunks resumed, --save keeps each
    cell's pre-trained decoder with its own normaliser (its pre-training seed's), --track logs each
    cell once, and a rerun computes nothing."""
    from liftjax.lift import pretraining
    from liftjax.sweep import decoders, programs, sweepfile

    (tmp_path / "g.yaml").write_text(GRID)
    out = tmp_path / "out"
    args = ["sweep", str(tmp_path / "g.yaml"), "--out", str(out), "--chunk", "2"]
    assert main(args + ["--dry-run"]) == 0
    said = capsys.readouterr().out
    assert "4 pre-training cells in 1 program(s)" in said and "contrastive loss" in said
    assert main(args + ["--save", "decoders", "--track", "tensorboard"]) == 0
    table = pd.read_csv(out / "results.csv")
    assert len(table) == 4 and set(table["method"]) == {"pretrain"} and set(table["session"]) == {"val"}
    assert table[["val_mae", "encoder_mae", "encoder_reward"]].notna().all().all()
    assert sorted(table["pretrain_seed"]) == [0, 0, 1, 1]
    assert json.loads((out / "tracking.json").read_text())["tensorboard"] == [0, 1, 2, 3]
    sweep = sweepfile.load(tmp_path / "g.yaml")
    static = sweep.cells[0]
    data, split = programs.split_of(static)
    for cell in range(4):
        seed = sweep.cells[cell]["pretrain_seed"]
        own = pretraining.training_set(data, split, seed, static["n_augment"], static["augment_distribution"])
        decoder = decoders.load(out, cell)
        assert decoder.meta["session"] == 0
        assert decoder.normalizer.mean == pytest.approx(own.normalizer.mean)
    seeds = [pretraining.training_set(data, split, s, static["n_augment"]).normalizer.mean for s in (0, 1)]
    assert not (seeds[0] == pytest.approx(seeds[1]))  # the check above tells the two apart
    assert main(args + ["--save", "decoders"]) == 0
    chunks = json.loads((out / "run.json").read_text())["timings"]["programs"][0]["chunks"]
    assert chunks == [{"chunk": 0, "resumed": True}, {"chunk": 1, "resumed": True}]
    pd.testing.assert_frame_equal(pd.read_csv(out / "results.csv"), table)


@pytest.mark.slow
def test_a_search_writes_its_trials_to_an_optuna_storage_once_each(search):
    """OUT/study.db holds each cell once (the killed round's resume rewrote it, not appended),
    with its parameters, value and cell, for optuna-dashboard."""
    import optuna

    out, _, _, record = search
    assert record["storage"]["url"] == f"sqlite:///{(out / 'study.db').resolve()}"
    study = optuna.load_study(study_name=record["storage"]["study"], storage=record["storage"]["url"])
    table = pd.read_csv(out / "results.csv").sort_values("cell")
    trials = sorted(study.trials, key=lambda t: t.user_attrs["cell"])
    assert [t.user_attrs["cell"] for t in trials] == table["cell"].tolist()
    assert [t.value for t in trials] == pytest.approx(table["encoder_mae"].tolist())
    assert [t.params["pretrain_lr"] for t in trials] == pytest.approx(table["pretrain_lr"].tolist())
    assert study.best_value == pytest.approx(record["best"]["value"])


@pytest.mark.slow
def test_the_second_rounds_proposals_depend_on_the_first_rounds_results(search):
    from liftjax.sweep import bayes

    _, sweep, _, record = search
    first = record["rounds"][0]
    assert bayes.next_round(sweep.search, 4, [first]) == record["rounds"][1]["proposals"]  # replayed exactly
    flipped = {**first, "values": [-v for v in first["values"]]}  # the same cells, the opposite results
    assert bayes.next_round(sweep.search, 4, [flipped]) != record["rounds"][1]["proposals"]
    assert bayes.next_round(sweep.search, 4, []) == first["proposals"]  # seeded by the file: the same first round


@pytest.mark.slow
def test_a_pretraining_search_exports_and_reads_as_any_sweep(search, tmp_path):
    from liftjax import api

    out = search[0]
    assert main(["export", str(out), "--out", str(tmp_path / "runs.csv")]) == 0
    runs = pd.read_csv(tmp_path / "runs.csv")
    assert len(runs) == 8 and runs["name"].is_unique and runs["summary.encoder_mae"].notna().all()
    assert {"config.pretrain_lr", "config.round"} <= set(runs.columns)
    assert len(api.results(out)) == 8
    assert main(["export", str(out / "rounds" / "r0"), "--out", str(tmp_path / "r0.csv")]) == 0  # one round
    # a round's folder is a plain pre-training sweep: it reports too
    assert main(["report", str(out / "rounds" / "r0"), "--out", str(tmp_path / "r0_report")]) == 0
    assert (tmp_path / "r0_report" / "report.html").is_file()


@pytest.mark.slow
def test_the_report_ranks_a_searchs_cells_and_plots_the_metric_over_its_keys(search):
    out = search[0]
    assert main(["report", str(out)]) == 0
    ranked = pd.read_csv(out / "report" / "tables" / "ranked.csv")
    assert len(ranked) == 8 and ranked["encoder_mae"].is_monotonic_increasing
    assert {"pretrain_lr", "dropout", "round"} <= set(ranked.columns)
    md = (out / "report" / "report.md").read_text()
    assert (out / "report" / "metric_by_key.png").is_file() and "best encoder_mae" in md
    for f in ("search_history.png", "search_importances.png"):  # drawn by optuna from the study
        assert (out / "report" / f).is_file() and f in md


def test_a_search_folder_of_another_search_is_refused(tmp_path, capsys):
    (tmp_path / "s.yaml").write_text(SEARCH)
    out = tmp_path / "out"
    out.mkdir()
    (out / "search.json").write_text(json.dumps({"identity": {"text": "other"}, "rounds": []}))
    assert main(["sweep", str(tmp_path / "s.yaml"), "--round", "4", "--out", str(out)]) == 2
    assert "holds another search" in capsys.readouterr().err


def test_the_behaviour_cloning_loss_is_the_originals():
    """pretrain_loss: bc (the original's pretrain.py): smooth L1 of the mode against the labels plus
    0.1 x (std - 0.5)^2."""
    import jax
    import jax.numpy as jnp

    from liftjax.lift.losses import LossConfig, bc_loss
    from liftjax.lift.networks import build, init_params

    loss_cfg = LossConfig(hidden=(8,))
    decoder, _ = build(loss_cfg)
    params = init_params(jax.random.PRNGKey(0), loss_cfg)
    x, y = jax.random.normal(jax.random.PRNGKey(1), (5, 8)), jnp.full((5, 3), 0.9)
    mean, log_std = decoder.apply(params["decoder"], x)
    err = jnp.abs(jnp.tanh(mean) - y)
    huber = jnp.where(err < 1, 0.5 * err**2, err - 0.5).mean()
    want = huber + 0.1 * ((jnp.exp(log_std) - 0.5) ** 2).mean()
    assert float(bc_loss(params, decoder, x, y, None)[0]) == pytest.approx(float(want), rel=1e-6)


@pytest.mark.slow
def test_a_fine_tuning_search_reads_its_metric_from_the_validation_row_and_shares_the_pretraining(tmp_path, capsys):
    """A bayes fine-tuning file: each round is an engine sweep, its metric the validation row's
    (the original's encoder_mae: liftjax's mae); later rounds reuse the first round's pre-training."""
    (tmp_path / "ft.yaml").write_text(
        "method: bayes\nrun_cap: 2\nmetric: {name: encoder_mae, goal: minimize}\nparameters:\n"
        "  hidden: {value: [16]}\n  pretrain_epochs: {value: 1}\n  n_augment: {value: 20}\n"
        "  episode_length: {value: 50}\n  n_sessions: {value: 1}\n  samples_per_session: {value: 100}\n"
        "  max_steps: {value: 4}\n  batch_size: {value: 16}\n  n_negatives: {value: 4}\n"
        "  beta: {min: 0.0, max: 1.0}\n"
    )
    out = tmp_path / "out"
    assert main(["sweep", str(tmp_path / "ft.yaml"), "--round", "1", "--out", str(out)]) == 0
    printed = capsys.readouterr().out  # the best cell's parameters and where the study is
    assert "best parameters: beta=" in printed
    assert f"optuna-dashboard sqlite:///{(out / 'study.db').resolve()}" in printed
    record = json.loads((out / "search.json").read_text())
    table = pd.read_csv(out / "results.csv")
    val = table[table["session"] == "val"]
    assert [r["values"] for r in record["rounds"]] == [[v] for v in val["mae"]]
    assert sorted(table["round"].unique()) == [0, 1] and len({r["proposals"][0]["beta"] for r in record["rounds"]}) == 2
    assert (out / "rounds" / "r0" / "pretrained").is_dir() and not (out / "rounds" / "r1" / "pretrained").exists()
    # cells are numbered across the rounds, so the search reports, exports and reads as any sweep
    assert table.groupby("round")["cell"].unique().map(list).tolist() == [[0], [1]]
    assert table["round_cell"].tolist() == [0] * len(table) and record["best"]["cell"] in (0, 1)
    assert main(["report", str(out)]) == 0 and "search_history.png" in (out / "report" / "report.md").read_text()
    assert main(["export", str(out), "--out", str(tmp_path / "runs.csv")]) == 0
    runs = pd.read_csv(tmp_path / "runs.csv")
    assert len(runs) == 2 and sorted(runs["config.round"]) == [0, 1]
    assert all(n.startswith("beta=") and "mae=" not in n for n in runs["name"])  # named by its keys, no metric
    from liftjax import api

    assert len(api.results(out)) == len(table)


@pytest.mark.slow
def test_a_random_search_runs_reports_and_exports(tmp_path):
    """method: random (W&B's): run_cap cells drawn from the distributions run as one sweep, then
    report and export as a grid's (one named row per cell, the drawn values as config)."""
    (tmp_path / "r.yaml").write_text(
        "method: random\nrun_cap: 2\nmetric: {name: encoder_mae, goal: minimize}\nparameters:\n"
        "  hidden: {value: [16]}\n  pretrain_epochs: {value: 1}\n  n_augment: {value: 20}\n"
        "  episode_length: {value: 50}\n  n_sessions: {value: 1}\n  samples_per_session: {value: 100}\n"
        "  max_steps: {value: 4}\n  batch_size: {value: 16}\n  n_negatives: {value: 4}\n"
        "  beta: {min: 0.0, max: 1.0}\n"
    )
    out = tmp_path / "out"
    assert main(["sweep", str(tmp_path / "r.yaml"), "--out", str(out)]) == 0
    assert main(["report", str(out)]) == 0 and (out / "report" / "report.html").is_file()
    assert main(["export", str(out), "--out", str(tmp_path / "runs.csv")]) == 0
    runs = pd.read_csv(tmp_path / "runs.csv")
    assert len(runs) == 2 and runs["name"].is_unique and runs["config.beta"].nunique() == 2
    assert all(n.startswith("beta=") for n in runs["name"])
