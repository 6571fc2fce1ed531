"""Faults a user meets: damaged checkpoints, bad sizes, diverged cells (issue: nothing lost,
nothing silent). Each asserts the exit code, the message, and that nothing earlier is lost."""

import json
import shutil
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from liftjax.cli import main
from liftjax.errors import UserError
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


@pytest.mark.parametrize(
    "override, message",
    [
        ("seed=-1", "seed: -1 is out of range"),
        ("samples_per_session=-500", "samples_per_session: -500 is out of range"),
        ("n_sessions=0", "n_sessions: 0 is out of range"),
        ("batch_size=0", "batch_size: 0 is out of range"),
        ("episode_length=0", "episode_length: 0 is out of range"),
        ("pretrain_batch_size=0", "pretrain_batch_size: 0 is out of range"),
        ("train_ratio=1.5", "train_ratio: 1.5 is out of range"),
        ("max_steps=0", "max_steps: 0 is out of range"),
        ("lr=.nan", "lr: expected a finite number"),
        ("noise=.inf", "noise: expected a finite number"),
        ("max_steps=4294967297", "max_steps: 4294967297 is out of range (must be between 1 and 2147483647)"),
        ("epochs=4294967297", "epochs: 4294967297 is out of range"),
        ("n_sessions=100000000000", "n_sessions: 100000000000 is out of range (must be between 1 and 100000)"),
    ],
)
def test_bad_sizes_and_values_are_refused_before_anything_is_written(tmp_path, capsys, override, message):
    out = tmp_path / "out"
    for extra in (["--dry-run"], ["--out", str(out)]):
        assert main(["sweep", ROOT_SMOKE, override, *extra]) == 2
        assert message in capsys.readouterr().err
    assert not out.exists()


def test_a_cells_step_count_past_int32_is_refused_at_once(capsys):
    assert main(["sweep", ROOT_SMOKE, "n_sessions=100000", "max_steps=2000000", "epochs=100000", "--dry-run"]) == 2
    assert "Adam steps over its 100000 sessions, past the 2,147,483,647" in capsys.readouterr().err


def test_yaml_1_1_exponent_is_a_number():
    from liftjax.sweep import sweepfile

    grid, _ = sweepfile.parse("parameters: {lr: {value: 5e-1}}")
    assert sweepfile.cells(grid)[0]["lr"] == 0.5


def test_bad_target_and_colliding_validation_are_refused_before_writing(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["sweep", ROOT_SMOKE, "target=eval/Nobody", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "target 'eval/Nobody' is not a person" in err and "valid: eval/Synth0, eval/Synth1" in err
    assert main(["sweep", ROOT_SMOKE, "validation=[eval/Synth0]", "target=eval/Synth0", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "target 'eval/Synth0'" in err and "neither pre-trains nor validates); valid: eval/Synth1" in err
    assert not out.exists()


def test_a_second_sweep_into_a_running_folder_is_refused(tmp_path, capsys):
    """While one sweep holds out/.lock, a second into the same folder exits 2 and writes nothing."""
    import fcntl

    from liftjax.sweep import outdir, sweepfile

    out = tmp_path / "out"
    outdir.claim(out, sweepfile.load(ROOT_SMOKE))
    before = sorted(p.name for p in out.iterdir())
    with open(out / ".lock", "a+") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert main(["sweep", ROOT_SMOKE, "--out", str(out)]) == 2
    assert "another liftjax sweep is running into this folder" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == sorted(set(before) | {".lock"})


@pytest.mark.parametrize(
    "content, message",
    [
        (b"\x00\xff\x13garbage\n\x01", "results.csv"),
        (b"", "not a readable results.csv"),
        (b"cell,session,method,reward\n0,0,lift,-0.1\n", "missing column(s) mae"),
        (b"cell,session,method,mae,reward\n0,val,lift,abc,-0.1\n", "'mae' holds text"),
    ],
)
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
    assert "1 incomplete row of results.csv (a cut-off write)" in (tmp_path / "ua" / "report" / "report.md").read_text()
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["report", str(tmp_path / "ua"), "--out", str(blocker)]) == 2
    assert "is a file" in capsys.readouterr().err and blocker.read_text() == "x"
    bad = tmp_path / "um.json"
    bad.write_text("{not json")
    assert main(["report", str(tmp_path / "ua"), "--out", str(tmp_path / "rep"), "--user-model", str(bad)]) == 2
    assert "--user-model" in capsys.readouterr().err and not (tmp_path / "rep").exists()


def test_repeated_and_non_finite_rows_are_named_not_counted_twice(tmp_path, capsys):
    """results.csv with every row twice: export and report count each cell once and say so; a cell
    repeated with other values is refused; an inf or NaN MAE in a cell not marked diverged is left
    out as what it is (a hand-edited or foreign file), not shown as inf nor called a cut-off write."""
    import pandas as pd

    cells = grid(noise=[0.0, 1.0], seed=[0, 1], copy_teacher=[False, True])
    fake_results(tmp_path / "ua", cells, sessions=1)
    csv = tmp_path / "ua" / "results.csv"
    once = pd.read_csv(csv)
    pd.concat([once, once]).to_csv(csv, index=False)
    assert main(["export", str(tmp_path / "ua"), "--out", str(tmp_path / "runs.csv")]) == 0
    assert "repeated rows" in capsys.readouterr().err
    assert len(pd.read_csv(tmp_path / "runs.csv")) == len(cells)
    assert main(["report", str(tmp_path / "ua")]) == 0
    assert f"warning: {csv}: {len(once)} repeated rows" in capsys.readouterr().err
    text = (tmp_path / "ua" / "report" / "report.md").read_text()
    assert f"{len(once)} repeated rows" in text and f"{len(cells)} of {len(cells)} cells finished" in text
    other = once.copy()
    other.loc[0, "mae"] += 0.5
    pd.concat([once, other.iloc[:1]]).to_csv(csv, index=False)
    assert main(["report", str(tmp_path / "ua"), "--out", str(tmp_path / "rep")]) == 2
    assert "appears more than once with different values" in capsys.readouterr().err
    assert not (tmp_path / "rep").exists()
    bad = once.copy()
    bad.loc[0, "mae"], bad.loc[1, "mae"] = np.inf, np.nan
    bad.to_csv(csv, index=False)
    assert main(["report", str(tmp_path / "ua"), "--out", str(tmp_path / "rep2")]) == 0
    text = (tmp_path / "rep2" / "report.md").read_text()
    assert "non-finite MAE or reward but not marked diverged" in text and "inf" not in text.split("cells finished")[0]
    assert "cut-off write" not in text


def _mad(root, evaluation=True, values=None):
    """A tiny MAD folder: one pre-training person (and one evaluation person), 7 classes."""
    rng = np.random.default_rng(0)
    people = [("PreTrainingDataset", "P0")] + [("EvaluationDataset", "E0")] * evaluation
    for sub, person in people:
        folder = root / sub / person / "training0"
        folder.mkdir(parents=True)
        for i in range(7):
            data = rng.integers(-128, 128, (400, 8)) if values is None else np.full((400, 8), values)
            data.astype("<i2").tofile(folder / f"classe_{i}.dat")
    return root


def test_damaged_and_crafted_feature_exports_are_refused(tmp_path, capsys):
    good = tmp_path / "good.npz"
    assert main(["data", "export", "--data", str(_mad(tmp_path / "mad")), "--out", str(good)]) == 0
    capsys.readouterr()
    z = dict(np.load(good))
    cases = {"zero.npz": b"", "cut.npz": good.read_bytes()[: good.stat().st_size // 2]}
    for name, content in cases.items():
        (tmp_path / name).write_bytes(content)
    np.savez(tmp_path / "labels.npz", **{**z, "labels": z["labels"] + 7})
    np.savez(
        tmp_path / "nan.npz",
        **{
            **z,
            "features": np.where(
                np.arange(z["features"].size).reshape(z["features"].shape) == 3, np.nan, z["features"]
            ),
        },
    )
    np.savez(tmp_path / "one_name.npz", **{**z, "names": np.array([z["names"][0]] * len(z["names"]))})
    np.savez(tmp_path / "text.npz", **{**z, "features": z["features"].astype(str)})
    n = len(z["features"])
    empty = {**z, "features": z["features"][:0], "labels": z["labels"][:0], "lengths": z["lengths"] * 0}
    np.savez(tmp_path / "empty.npz", **empty)
    np.savez(tmp_path / "no_rows.npz", **{**z, "lengths": np.array([n, 0])})
    expect = {
        "zero.npz": "not a liftjax EMG feature export",
        "cut.npz": "not a liftjax EMG feature export",
        "labels.npz": "labels outside the 7 classes",
        "nan.npz": "not finite MAV values",
        "one_name.npz": "under 1 names",
        "text.npz": "expected numbers",
        "empty.npz": "people without windows",
        "no_rows.npz": "people without windows (eval/E0)",
    }
    for name, message in expect.items():
        assert main(["data", "info", "--data", str(tmp_path / name)]) == 2, name
        err = capsys.readouterr().err
        assert message in err and name in err, (name, err)
        out = tmp_path / f"run_{name}"
        assert main(["sweep", ROOT_SMOKE, f"data={tmp_path / name}", "--out", str(out)]) == 2
        assert message in capsys.readouterr().err and not out.exists()


def test_garbage_recordings_and_a_missing_evaluation_set_are_refused(tmp_path, capsys):
    assert main(["data", "info", "--data", str(_mad(tmp_path / "g", values=20000))]) == 2
    assert "outside the Myo armband's [-128, 127]" in capsys.readouterr().err
    empty = _mad(tmp_path / "e")
    (empty / "EvaluationDataset" / "E0" / "training0" / "classe_3.dat").write_bytes(b"")
    assert main(["data", "info", "--data", str(empty)]) == 2
    assert "classe_3.dat: the recording is empty (0 bytes)" in capsys.readouterr().err
    no_eval = _mad(tmp_path / "p", evaluation=False)
    out = tmp_path / "out"
    assert main(["sweep", ROOT_SMOKE, f"data={no_eval}", "--out", str(out)]) == 2
    assert "has no evaluation people" in capsys.readouterr().err and not out.exists()


def test_data_export_without_the_suffix_names_what_it_wrote(tmp_path, capsys):
    assert main(["data", "export", "--data", str(_mad(tmp_path / "mad")), "--out", str(tmp_path / "feats")]) == 0
    assert f"wrote {tmp_path / 'feats.npz'}" in capsys.readouterr().out and (tmp_path / "feats.npz").is_file()


def test_duplicate_keys_binary_files_and_repeated_overrides_are_refused(tmp_path, capsys):
    cases = {
        "dup.yaml": "parameters:\n  noise: {value: 0.1}\n  noise: {value: 0.2}\n",
        "alias.yaml": "parameters:\n  beta: {value: 0.1}\n  mi: {parameters: {beta_2: {value: 0.3}}}\n",
    }
    for name, text in cases.items():
        (tmp_path / name).write_text(text)
    (tmp_path / "bin.yaml").write_bytes(b"\xff\xfe\x00\x81binary")
    for name, message in (
        ("dup.yaml", "'noise' given twice"),
        ("alias.yaml", "'beta' is given twice"),
        ("bin.yaml", "not a text file"),
    ):
        assert main(["sweep", str(tmp_path / name), "--dry-run"]) == 2
        assert message in capsys.readouterr().err, name
    assert main(["sweep", ROOT_SMOKE, "beta=0.1", "mi.beta_2=0.3", "--dry-run"]) == 2
    assert "'beta' is already set by 'beta=0.1'" in capsys.readouterr().err


def test_a_teacher_of_other_sizes_is_refused_before_writing(tmp_path, capsys):
    teacher = tmp_path / "teacher"
    shutil.copytree(checkpoint.DEFAULT, teacher)
    meta = json.loads((teacher / "meta.json").read_text())
    (teacher / "meta.json").write_text(json.dumps({**meta, "hidden": [64, 64]}))
    out = tmp_path / "out"
    assert main(["sweep", ROOT_SMOKE, f"teacher={teacher}", "--out", str(out)]) == 2
    assert str(teacher) in capsys.readouterr().err and not out.exists()


def test_flipped_bytes_in_the_teachers_weights_are_refused(tmp_path, capsys):
    """The red team's case: 16 bytes flipped in the middle of the teacher's weight file."""
    teacher = tmp_path / "teacher"
    shutil.copytree(checkpoint.DEFAULT, teacher)
    data = max((p for p in (teacher / "params").rglob("*") if p.is_file()), key=lambda p: p.stat().st_size)
    raw = bytearray(data.read_bytes())
    mid = len(raw) // 2
    raw[mid : mid + 16] = bytes(b ^ 0xFF for b in raw[mid : mid + 16])
    data.write_bytes(bytes(raw))
    assert main(["teacher", "eval", "--checkpoint", str(teacher), "--episodes", "2"]) == 2
    assert str(teacher) in capsys.readouterr().err
    out = tmp_path / "out"
    assert main(["sweep", ROOT_SMOKE, f"teacher={teacher}", "--out", str(out)]) == 2
    assert "damaged" in capsys.readouterr().err and not out.exists()


def test_sweep_out_at_a_file_or_unwritable_place_is_refused(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["sweep", ROOT_SMOKE, "--out", str(blocker)]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err and blocker.read_text() == "x"
    assert main(["sweep", ROOT_SMOKE, "--out", str(blocker / "sub")]) == 2
    assert "cannot create the output folder" in capsys.readouterr().err


def test_a_failed_write_leaves_no_temporary_file_and_keeps_the_old_one(tmp_path):
    from liftjax.checkpoints import atomic_write
    from liftjax.errors import UserError

    target = tmp_path / "run.json"
    target.write_text("old")

    def full_disk(path):
        path.write_text("partial")
        raise OSError(28, "No space left on device")

    with pytest.raises(UserError, match="No space left on device"):
        atomic_write(target, full_disk)
    assert target.read_text() == "old" and not (tmp_path / "run.json.tmp").exists()


def test_a_persons_missing_recording_folder_is_refused(tmp_path, capsys):
    """A recording folder that the rest of the sub-dataset has, deleted from one person (or left
    with fewer files): `data info` and sweeps refuse the dataset, naming the person and the folder,
    instead of going on with fewer windows."""
    import shutil

    rng = np.random.default_rng(0)
    root = tmp_path / "MAD"
    for person in ("E0", "E1", "E2"):
        for trial in ("training0", "Test0"):
            folder = root / "EvaluationDataset" / person / trial
            folder.mkdir(parents=True)
            for i in range(7):
                rng.integers(-128, 128, (400, 8)).astype("<i2").tofile(folder / f"classe_{i}.dat")
    assert main(["data", "info", "--data", str(root)]) == 0
    capsys.readouterr()
    (root / "EvaluationDataset" / "E1" / "Test0" / "classe_3.dat").unlink()
    assert main(["data", "info", "--data", str(root)]) == 2
    assert "'eval/E1': recording folder Test0 holds 6 recordings" in capsys.readouterr().err
    shutil.rmtree(root / "EvaluationDataset" / "E1" / "Test0")
    assert main(["data", "info", "--data", str(root)]) == 2
    assert "'eval/E1': recording folder Test0 is missing" in capsys.readouterr().err


@pytest.mark.parametrize(
    "override, message",
    [("teacher=/nonexistent/teacher", "/nonexistent/teacher"), ("batch_size=4000000", "GiB")],
)
def test_the_dry_run_refuses_what_the_run_would(tmp_path, capsys, override, message):
    """A missing teacher checkpoint and a cell too large for the device: the dry run exits 2 as
    the run does, naming it."""
    assert main(["sweep", ROOT_SMOKE, override, "--dry-run"]) == 2
    assert message in capsys.readouterr().err


def test_huge_grids_alias_bombs_and_deep_nesting_are_refused_at_once(tmp_path, capsys):
    """A grid of 10^9 cells, a random search of run_cap 10^9, a YAML alias bomb and a file nested
    thousands deep: each refused in seconds with a message, nothing built; --max-cells lifts the cap."""
    import time

    values = "{values: [" + ", ".join(str(i / 1000) for i in range(1000)) + "]}"
    huge = f"parameters:\n  noise: {values}\n  noise_slope: {values}\n  lr: {values}\n"
    drawn = "method: random\nrun_cap: 1000000000\nparameters:\n  noise: {min: 0.0, max: 1.0}\n"
    bomb = (
        "a: &a [x, x, x, x, x, x, x, x, x]\n"
        + "".join(
            f"{c}: &{c} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]\n"
            for p, c in zip("abcdefgh", "bcdefghi")
        )
        + "parameters: {noise: {values: *i}}\n"
    )
    deep = "parameters: " + "[" * 5000 + "]" * 5000 + "\n"
    cases = {"huge": (huge, "1,000,000,000 cells"), "drawn": (drawn, "1,000,000,000 cells")}
    cases |= {"bomb": (bomb, "YAML aliases"), "deep": (deep, "nested too deeply")}
    for name, (text, message) in cases.items():
        (tmp_path / f"{name}.yaml").write_text(text)
        t0 = time.perf_counter()
        assert main(["sweep", str(tmp_path / f"{name}.yaml"), "--dry-run"]) == 2, name
        assert message in capsys.readouterr().err, name
        assert time.perf_counter() - t0 < 30, name
    small = "parameters:\n  noise: {values: [0.0, 0.5, 1.0]}\n  seed: {values: [1, 2]}\n"
    (tmp_path / "small.yaml").write_text(small)
    assert main(["sweep", str(tmp_path / "small.yaml"), "--dry-run", "--max-cells", "5"]) == 2
    assert "6 cells, more than the 5" in capsys.readouterr().err
    assert main(["sweep", str(tmp_path / "small.yaml"), "--dry-run", "--max-cells", "6"]) == 0


def test_a_full_disk_during_a_checkpoint_write_names_it_and_cleans_up(tmp_path, monkeypatch):
    """orbax failing on a full disk mid-save (its temporary folder already made): a UserError naming
    the checkpoint and the reason, no temporary folder or meta.json left, so the chunk reads as never
    written and is computed again on resume."""
    import errno

    import orbax.checkpoint as ocp

    from liftjax import checkpoints
    from liftjax.errors import UserError

    def full(self, path, *a, **k):
        (path.parent / f"{path.name}.orbax-checkpoint-tmp-123").mkdir()
        raise RuntimeError("save failed") from OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(ocp.StandardCheckpointer, "save", full)
    with pytest.raises(UserError, match=r"cannot write the checkpoint .*c0: No space left on device"):
        checkpoints.write(tmp_path / "c0", {"x": np.zeros(2)}, {"cells": [0]})
    assert list((tmp_path / "c0").iterdir()) == []


@pytest.mark.parametrize(
    "spec, message",
    [
        ("{distribution: normal, mu: 0.5, sigma: -1}", "sigma must be >= 0"),
        ("{distribution: normal, mu: zero, sigma: 1}", "mu must be a finite number"),
        ("{min: 0, max: 100000000000000000000000}", "out of range"),
        ("{distribution: uniform, min: 0.0, max: .inf}", "max must be a finite number"),
        ("{distribution: q_uniform, min: 0.0, max: 1.0, q: -0.1}", "q must be > 0"),
        ("{distribution: uniform, min: [0], max: 1.0}", "min must be a finite number"),
    ],
)
def test_bad_distribution_parameters_are_named(tmp_path, capsys, spec, message):
    (tmp_path / "r.yaml").write_text(f"method: random\nrun_cap: 4\nparameters:\n  noise: {spec}\n")
    assert main(["sweep", str(tmp_path / "r.yaml"), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert message in err and "noise" in err and "Traceback" not in err


def test_a_reformatted_or_deleted_cells_json_gets_a_recovery_message(tmp_path, capsys):
    """cells.json reformatted with the same content resumes (content is compared, not bytes);
    deleted from a folder with results, the run says what is wrong and how to recover."""
    from liftjax.errors import UserError
    from liftjax.sweep import outdir, sweepfile

    sweep = sweepfile.load(ROOT_SMOKE)
    out = tmp_path / "run"
    outdir.claim(out, sweep)
    ident = out / "cells.json"
    ident.write_text(json.dumps(json.loads(ident.read_text()), indent=4))
    outdir.claim(out, sweep)  # the same content: no error
    ident.unlink()
    (out / "results.csv").write_text("cell,session,method,mae,reward\n")
    with pytest.raises(UserError, match="no cells.json .*restore cells.json"):
        outdir.claim(out, sweep)


def test_unwritable_report_and_export_destinations_and_tracker_records(tmp_path, capsys, monkeypatch):
    """report --out whose folder cannot be made, export onto a file system that refuses writes
    (its cleanup refused too): exit 2 naming the place, no traceback; a tracker whose tracking.json
    cannot be written warns and goes on."""
    import os

    from liftjax.sweep import tracking

    cells = grid(noise=[0.0, 1.0], seed=[0, 1], copy_teacher=[False, True])
    fake_results(tmp_path / "ua", cells, sessions=1)
    blocker = tmp_path / "blocker"
    blocker.write_text("x")
    assert main(["report", str(tmp_path / "ua"), "--out", str(blocker / "sub")]) == 2
    err = capsys.readouterr().err
    assert "cannot write the report at" in err and "Traceback" not in err
    real_replace, real_unlink = os.replace, Path.unlink

    def refuse(*a, **k):
        raise OSError(30, "Read-only file system")

    monkeypatch.setattr(os, "replace", refuse)
    monkeypatch.setattr(Path, "unlink", refuse)
    assert main(["export", str(tmp_path / "ua"), "--out", str(tmp_path / "t.csv")]) == 2
    err = capsys.readouterr().err
    assert "Read-only file system" in err and "t.csv" in err and "Traceback" not in err
    monkeypatch.setattr(os, "replace", real_replace)
    monkeypatch.setattr(Path, "unlink", real_unlink)
    t = tracking.Trackers([], tmp_path / "ro", "g")
    warned = []
    monkeypatch.setattr(os, "replace", refuse)
    t.log(0, {}, "lift", [], [], echo=warned.append)
    t.log(1, {}, "lift", [], [], echo=warned.append)
    assert len(warned) == 1 and "the sweep goes on" in warned[0]


@pytest.mark.parametrize(
    "call, values, message",
    [
        ("hparams", {"beta": -1}, "hparams(): beta: -1.0 is out of range"),
        ("hparams", {"lr": -1}, "hparams(): lr: -1.0 is out of range"),
        ("hparams", {"beta": float("nan")}, "hparams(): beta: expected a finite number"),
        ("hparams", {"beta": "fast"}, "hparams(): beta: expected a number, got 'fast'"),
        ("users", {"alpha": [0]}, "users(): alpha: 0.0 is out of range"),
        ("users", {"noise": [0.5, float("nan")]}, "users(): noise: expected a finite number"),
        ("users", {"noise": []}, "users(): noise is empty"),
        ("users", {"nois": [0.5]}, "users(): unknown key(s) ['nois']"),
        ("hparams", {"copy_teacher": [0, 0.5]}, "hparams(): copy_teacher: expected true or false, got 0.5"),
    ],
)
def test_the_api_checks_values_where_they_are_given(call, values, message):
    """api.users / api.hparams check each value as a sweep file's (one schema), at the call."""
    from liftjax import api

    with pytest.raises(UserError) as e:
        getattr(api, call)(**values)
    assert message in str(e.value)
    assert api.users(noise=[0.0, 0.5], noise_slope=0.25)["noise"].tolist() == [0.0, 0.5]
    assert api.hparams(copy_teacher=[0, 1, True])["copy_teacher"].tolist() == [0.0, 1.0, 1.0]
