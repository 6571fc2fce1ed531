"""Faults a user meets: damaged checkpoints, bad sizes, diverged cells (issue: nothing lost,
nothing silent). Each asserts the exit code, the message, and that nothing earlier is lost."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from liftjax.cli import main
from liftjax.users import checkpoint

from tests.test_report import fake_results, grid

ROOT_SMOKE = str(Path(__file__).resolve().parents[1] / "sweeps" / "smoke.yaml")


def test_damaged_teacher_weights_are_refused(tmp_path, capsys):
    """A teacher whose weights hold a NaN loads no more: exit 2 naming the checkpoint."""
    params, meta = checkpoint.load()
    leaves, treedef = jax.tree_util.tree_flatten(params.policy)
    leaves[0] = jnp.asarray(leaves[0]).at[0].set(jnp.nan)
    damaged = params.replace(policy=jax.tree_util.tree_unflatten(treedef, leaves))
    path = tmp_path / "teacher"
    checkpoint.save(path, damaged, {k: v for k, v in meta.items() if k != "versions"})
    assert main(["teacher", "eval", "--checkpoint", str(path), "--episodes", "2"]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "NaN or infinite" in err


def test_teacher_eval_needs_an_episode(capsys):
    assert main(["teacher", "eval", "--episodes", "0"]) == 2
    assert "--episodes (0)" in capsys.readouterr().err


def test_meta_is_written_atomically(tmp_path, monkeypatch):
    """A write killed while writing meta.json leaves no meta.json (an unfinished checkpoint,
    computed again), never a half-written one."""
    from liftjax import checkpoints

    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(checkpoints.os, "replace", boom)
    try:
        checkpoints.write(tmp_path / "c", {"x": np.zeros(2)}, {"cells": [0]})
    except KeyboardInterrupt:
        pass
    assert not (tmp_path / "c" / checkpoints.META).exists()


def test_report_leaves_diverged_cells_out_and_says_so(tmp_path):
    cells = grid(noise=[0.0, 1.0], seed=[0, 1], copy_teacher=[False, True])
    fake_results(tmp_path / "ua", cells, sessions=1)
    df = pd.read_csv(tmp_path / "ua" / "results.csv")
    df.loc[df["cell"] == 3, ["diverged", "mae"]] = [True, 1.69]
    df.to_csv(tmp_path / "ua" / "results.csv", index=False)
    assert main(["report", str(tmp_path / "ua")]) == 0
    md = (tmp_path / "ua" / "report" / "report.md").read_text()
    assert "8 of 8 cells finished" in md and "**1 diverged**" in md and "cells 3)" in md
    kept = df[(df["cell"] != 3) & (df["session"] == "val")]
    expected = kept.groupby("method")["mae"].mean().round(4)
    for method, value in expected.items():
        assert f"{value:.4f}".rstrip("0") in md, method



@pytest.mark.parametrize("override, message", [
    ("seed=-1", "seed: -1 is out of range"), ("samples_per_session=-500", "samples_per_session: -500 is out of range"),
    ("n_sessions=0", "n_sessions: 0 is out of range"), ("batch_size=0", "batch_size: 0 is out of range"),
    ("episode_length=0", "episode_length: 0 is out of range"),
    ("pretrain_batch_size=0", "pretrain_batch_size: 0 is out of range"),
    ("train_ratio=1.5", "train_ratio: 1.5 is out of range"), ("max_steps=0", "max_steps: 0 is out of range"),
    ("lr=.nan", "lr: expected a finite number"), ("noise=.inf", "noise: expected a finite number"),
])
def test_bad_sizes_and_values_are_refused_before_anything_is_written(tmp_path, capsys, override, message):
    out = tmp_path / "out"
    for extra in (["--dry-run"], ["--out", str(out)]):
        assert main(["sweep", ROOT_SMOKE, override, *extra]) == 2
        assert message in capsys.readouterr().err
    assert not out.exists()


def test_yaml_1_1_exponent_is_a_number():
    from liftjax.sweep import sweepfile

    axes, _ = sweepfile.parse("parameters: {lr: {value: 5e-1}}")
    assert sweepfile.cells(axes)[0]["lr"] == 0.5


def test_bad_target_and_colliding_validation_are_refused_before_writing(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["sweep", ROOT_SMOKE, "target=eval/Nobody", "--out", str(out)]) == 2
    assert "person 'eval/Nobody' not found" in capsys.readouterr().err
    assert main(["sweep", ROOT_SMOKE, "validation=[eval/Synth0]", "target=eval/Synth0", "--out", str(out)]) == 2
    assert "is also a validation person" in capsys.readouterr().err
    assert not out.exists()


def test_a_second_sweep_into_a_running_folder_is_refused(tmp_path, capsys):
    """While one sweep holds out/.lock, a second into the same folder exits 2 and writes nothing."""
    import fcntl

    from liftjax.sweep import engine, sweepfile

    out = tmp_path / "out"
    axes, notes, text = sweepfile.load(ROOT_SMOKE)
    engine._claim(out, engine.Sweep(sweepfile.cells(axes), sweepfile.labels(axes), notes, text, ROOT_SMOKE))
    before = sorted(p.name for p in out.iterdir())
    with open(out / ".lock", "a+") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert main(["sweep", ROOT_SMOKE, "--out", str(out)]) == 2
    assert "another liftjax sweep is running into this folder" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == sorted(set(before) | {".lock"})


@pytest.mark.parametrize("content, message", [
    (b"\x00\xff\x13garbage\n\x01", "results.csv"), (b"", "not a readable results.csv"),
    (b"cell,session,method,reward\n0,0,lift,-0.1\n", "missing column(s) mae"),
    (b"cell,session,method,mae,reward\n0,val,lift,abc,-0.1\n", "'mae' holds text"),
])
def test_report_refuses_a_damaged_results_csv(tmp_path, capsys, content, message):
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "results.csv").write_bytes(content)
    assert main(["report", str(tmp_path / "r")]) == 2
    assert message in capsys.readouterr().err and not (tmp_path / "r" / "report").exists()


def test_report_drops_a_half_written_row_and_refuses_bad_outputs(tmp_path, capsys):
    cells = grid(noise=[0.0, 1.0], seed=[0, 1], copy_teacher=[False, True])
    fake_results(tmp_path / "ua", cells, sessions=1)
    csv = tmp_path / "ua" / "results.csv"
    text = csv.read_text()
    last = text.rstrip("\n").split("\n")[-1]
    csv.write_text(text + last[: len(last) // 2])  # a cut-off copy of the last row
    assert main(["report", str(tmp_path / "ua")]) == 0
    assert "1 incomplete rows" in (tmp_path / "ua" / "report" / "report.md").read_text()
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["report", str(tmp_path / "ua"), "--out", str(blocker)]) == 2
    assert "is a file" in capsys.readouterr().err and blocker.read_text() == "x"
    bad = tmp_path / "um.json"
    bad.write_text("{not json")
    assert main(["report", str(tmp_path / "ua"), "--out", str(tmp_path / "rep"), "--user-model", str(bad)]) == 2
    assert "--user-model" in capsys.readouterr().err and not (tmp_path / "rep").exists()
