"""Sweep files, the grid engine, resume after a kill, and the sharded path (issues: sweep, multi-GPU)."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from conftest import FAST_COMPILE, TINY

from liftjax import compile_cache
from liftjax.cli import main
from liftjax.errors import UserError
from liftjax.sweep import original, sweepfile

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    path = tmp_path_factory.mktemp("sweeps") / "tiny.yaml"
    path.write_text(TINY)
    return path


def run_main(capsys, *args) -> tuple[int, str]:
    """`liftjax ARGS` in this process, as run_cli in its own (a program compiled earlier in this
    worker is reused: compiling's memo): (exit status, what it printed)."""
    capsys.readouterr()
    rc = main([str(a) for a in args])
    said = capsys.readouterr()
    return rc, said.out + said.err


def run_cli(*args, env=None, cwd=ROOT, **kw):
    return subprocess.run(
        [sys.executable, "-m", "liftjax.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        **kw,
    )


def test_parse_wandb_format_and_aliases():
    grid, notes = sweepfile.parse(TINY)
    axes = grid.axes
    assert axes["seed"] == [1, 2] and axes["n_sessions"] == [2] and axes["n_negatives"] == [4]
    assert any(n.startswith("program:") for n in notes) and any(n.startswith("metric:") for n in notes)
    cells = sweepfile.cells(grid)
    assert len(cells) == 4 and cells[1]["noise"] == 1.0 and cells[2]["seed"] == 2


def test_shipped_sweeps():
    for name, n in (("user_adaptation", 400), ("teacher_importance", 120)):
        assert len(sweepfile.load(ROOT / "sweeps" / f"{name}.yaml").cells) == n
    cells = sweepfile.load(ROOT / "sweeps" / "user_adaptation.yaml").cells
    assert {c["copy_teacher"] for c in cells} == {False, True} and {c["alpha"] for c in cells} == {1.0, 3.0}


@pytest.mark.parametrize(
    "text, message",
    [
        ("parameters: {noize: {values: [1]}}", "unknown parameter 'noize'; did you mean 'noise'"),
        ("parameters: {mi: {parameters: {beta2: {value: 1}}}}", "did you mean 'mi.beta_2'"),
        ("parameters: {noise: {values: []}}", "noise: 'values' is empty"),
        ("parameters: {noise: {values: [fast]}}", "noise: expected a number, got 'fast'"),
        ("parameters: {n_sessions: {value: 2.5}}", "n_sessions: expected an integer"),
        ("method: random\nparameters: {}", "needs run_cap"),
        ("method: bayes\nparameters: {}", "method 'bayes' needs run_cap"),
        ("parameters: {noise: {distribution: uniform}}", "distributions need method: random"),
        ("parameters: {mi: {parameters: {beta_1: {value: 0.5}}}}", "'mi.beta_1': the original's fine-tuning InfoNCE"),
        ("parameters: {use_wandb: {value: true}}", "'use_wandb': logging is a flag here"),
        ("parameters: [1, 2", "not valid YAML"),
        ("parameters: {noise: {value: 1, values: [1, 2]}}", "noise: both 'value' and 'values' given"),
        ("parameters: {mi: {parameters: {beta_2: {value: 1, values: [1]}}}}", "mi.beta_2: both 'value' and 'values'"),
    ],
)
def test_bad_sweep_files(text, message):
    with pytest.raises(UserError, match=message):
        sweepfile.cells(sweepfile.parse(text)[0])


def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("parameters: {noise: {values: []}}")
    out = tmp_path / "out"
    assert main(["sweep", str(bad), "--out", str(out)]) == 2
    assert "'values' is empty" in capsys.readouterr().err and not out.exists()
    assert main(["sweep", str(tmp_path / "missing.yaml")]) == 2
    good = tmp_path / "good.yaml"
    good.write_text("parameters: {noise: {value: 0.0}}")
    assert main(["sweep", str(good), "n_sessions=two", "--out", str(out)]) == 2
    assert main(["sweep", str(good), "batch_size=100000000", "--out", str(out)]) == 2
    assert "even at chunk 1" in capsys.readouterr().err and not out.exists()
    assert main(["sweep", str(good), "data=missing_export.npz", "--out", str(out)]) == 2
    assert "EMG feature export not found: missing_export.npz" in capsys.readouterr().err and not out.exists()
    assert main(["sweep", str(good), "critic_kernel=fused", "hidden=[64,32]", "--out", str(out)]) == 2
    assert "power-of-two" in capsys.readouterr().err and not out.exists()
    # a drifting b that starts outside the range it drifts within would be clipped: refused
    assert main(["sweep", str(good), "noise=2.0", "noise_drift=[0.0, 0.1]", "--out", str(out)]) == 2
    assert "noise = 2.0 lies outside noise_range [0.0, 1.0]" in capsys.readouterr().err and not out.exists()


def test_feature_export_is_a_valid_data_path(tmp_path):
    from liftjax import emg
    from liftjax.sweep import programs, schema

    path = emg.dataset.export(emg.load(None), tmp_path / "features.npz")
    programs.plan([schema.resolve({"data": str(path)})])  # no error: the sweep would run on it


def test_data_export_makes_its_folder_and_names_an_unwritable_path(tmp_path, capsys):
    from liftjax import emg

    src = emg.dataset.export(emg.load(None), tmp_path / "src.npz")
    out = tmp_path / "new" / "dir" / "features.npz"
    assert main(["data", "export", "--data", str(src), "--out", str(out)]) == 0 and out.is_file()
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert main(["data", "export", "--data", str(src), "--out", str(blocker / "x.npz")]) != 0
    err = capsys.readouterr().err
    assert str(blocker / "x.npz") in err and f"{blocker} is not a folder" in err
    assert blocker.read_text() == "not a folder"


def test_dry_run_json_splits_programs(tiny, capsys):
    assert main(["sweep", str(tiny), "--dry-run", "--json"]) == 0
    plan = json.loads(capsys.readouterr().out)
    assert plan["cells"] == 4 and len(plan["programs"]) == 1
    assert plan["programs"][0]["vmapped_axes"] == ["noise", "seed"]
    # a shape-changing axis splits the grid into programs
    assert main(["sweep", str(tiny), "n_negatives=3", "--dry-run", "--json"]) == 0
    assert main(["sweep", str(tiny), "--dry-run", "--json"]) == 0
    two = tiny.with_name("two.yaml")
    two.write_text(TINY.replace("hidden: {value: [16]}", "hidden: {values: [[16], [8]]}"))
    capsys.readouterr()
    assert main(["sweep", str(two), "--dry-run", "--json"]) == 0
    plan = json.loads(capsys.readouterr().out)
    assert plan["cells"] == 8 and [p["cells"] for p in plan["programs"]] == [4, 4]
    # a small grid keeps both methods in one program (a second compile would cost more than it saves)
    both = tiny.with_name("both.yaml")
    both.write_text(TINY + "      only_copy_teacher: {values: [false, true]}\n")
    capsys.readouterr()
    assert main(["sweep", str(both), "--dry-run", "--json"]) == 0
    plan = json.loads(capsys.readouterr().out)
    assert [(p["method"], p["cells"]) for p in plan["programs"]] == [("both", 8)]


REAL_DATA = ROOT.parent / "shared" / "data" / "MyoArmbandDataset"


def test_original_preset_sets_each_key_and_given_keys_win():
    from liftjax.sweep import schema

    cell = schema.resolve({"preset": "original"})
    assert {k: cell[k] for k in schema.PRESETS["original"]} == {
        "sample_intent": False,
        "episode_length": 50,
        "pretrain_kl_weight": 0.1,
        "copy_teacher_entropy": "over_beta",
        "alpha_apply_range": [0.0, 3.0],
        "schedule": "upsampled",
        "teacher": "original",
        "dropout": 0.1,
        "rollout_dropout": True,
        "people": "names",
        "validation": ["eval/Male8", "pretrain/Female4"],
        "pretrain_lr": 1e-3,
        "pretrain_batch_size": 512,
        "pretrain_select": "last",
    }
    default = schema.resolve({})
    assert all(default[k] != v for k, v in schema.PRESETS["original"].items() if k != "schedule")
    assert schema.loss_config(cell).dropout == 0.1 and schema.pretrain_config(cell).select == "last"
    assert schema.resolve({"preset": "original", "sample_intent": True})["sample_intent"] is True
    assert schema.loss_config(cell).pt_weights == (1.0, 0.1, 1.0)
    assert schema.finetune_config(cell).alpha_apply_range == (0.0, 3.0)
    with pytest.raises(UserError, match="preset: 'paper' is not one of liftjax, original"):
        schema.resolve({"preset": "paper"})
    grid, _ = sweepfile.parse("parameters: {pretrain: {parameters: {beta_2: {value: 0.1}}}}")
    assert grid == sweepfile.Grid({"pretrain_kl_weight": [0.1]})


@pytest.mark.parametrize("path", sorted((ROOT / "sweeps").glob("*.yaml")), ids=lambda p: p.stem)
def test_every_shipped_sweep_file_plans(path, capsys):
    """Each file under sweeps/ reads and plans as shipped (a dry run, on the synthetic stand-in),
    in the mode its name promises."""
    assert main(["sweep", str(path), "--dry-run", "--json"]) == 0
    plan = json.loads(capsys.readouterr().out)
    assert plan["cells"] > 0 and plan["programs"]
    assert plan["mode"] == ("pretrain" if path.stem == "pretraining" else "finetune")
    if path.stem == "pretraining":  # the paper's encoder over lr x dropout x 4 seeds, one vmapped program
        assert plan["cells"] == 16 and len(plan["programs"]) == 1


@pytest.mark.skipif(not REAL_DATA.is_dir(), reason="needs ../shared/data/MyoArmbandDataset")
def test_shipped_paper_sweeps_train_the_originals_steps(capsys):
    """With the real data, user_adaptation trains 2000 steps after each of its 5 sessions and
    teacher_importance 20 epochs over the upsampled set in its one session: 20 x ceil(53,541 / 256)
    under preset: original (its people by name and its validation people), 5,100 under liftjax's."""
    for name, steps, rows, extra in (
        ("user_adaptation", [2000] * 5, 53_541, []),
        ("user_adaptation_sampled", [2000] * 5, 53_541, []),
        ("teacher_importance", [4200], 53_541, []),
        ("teacher_importance", [5100], 65_179, ["preset=liftjax", "pretrain_kl_weight=0.1"]),
        ("every_person", [2000] * 5, 27_623, []),
    ):
        cmd = ["sweep", str(ROOT / "sweeps" / f"{name}.yaml"), f"data={REAL_DATA}", *extra, "--dry-run", "--json"]
        assert main(cmd) == 0
        plan = json.loads(capsys.readouterr().out)
        assert all(p["steps_per_session"] == steps and p["pretraining_rows"] == rows for p in plan["programs"]), name
        if name == "every_person":  # all 18 evaluation people, each a target of the shared pre-training
            people = sorted(f"eval/{p.name}" for p in (REAL_DATA / "EvaluationDataset").iterdir())
            assert len(people) == 18 and all(sorted(p["targets"]) == people for p in plan["programs"])


def test_paper_sized_copy_teacher_cells_get_their_own_program():
    from liftjax.sweep import programs, schema

    cells = [schema.resolve({"copy_teacher": m, "seed": s}) for s in (0, 1) for m in (False, True)]
    assert [(p.method, p.cells) for p in programs.plan(cells)] == [("lift", [0, 2]), ("copy_teacher", [1, 3])]
    small = [dict(c, max_steps=1) for c in cells]
    assert [(p.method, p.cells) for p in programs.plan(small)] == [("both", [0, 1, 2, 3])]


@pytest.fixture(scope="module")
def reference(tiny, tmp_path_factory):
    """An uninterrupted run, chunk 1, one device."""
    out = tmp_path_factory.mktemp("ref") / "run"
    r = run_cli("sweep", str(tiny), "--out", str(out), "--chunk", "1")
    assert r.returncode == 0, r.stderr
    return out


@pytest.mark.slow
def test_results_and_run_json(reference):
    df = pd.read_csv(reference / "results.csv")
    assert len(df) == 4 * 3  # cells x (2 sessions + val)
    assert set(df["session"].astype(str)) == {"0", "1", "val"}
    for col in (
        "seed",
        "noise",
        "method",
        "mae",
        "reward",
        "teacher_mae",
        "loss",
        "mi",
        "kl",
        "sl",
        "diverged",
        "steps",
    ):
        assert col in df.columns, col
    # the Adam updates each session applied, counted by the optimiser: max_steps (8) binds
    assert (df["steps"] == df["session"].astype(str).map(lambda s: 0 if s == "val" else 8)).all()
    assert df["mae"].between(0, 2).all() and not df["diverged"].any()
    val = df["session"].astype(str) == "val"
    assert df.loc[val, ["loss", "kl", "sl"]].isna().all().all() and df.loc[~val, ["loss", "kl"]].notna().all().all()
    run = json.loads((reference / "run.json").read_text())
    assert run["cells"] == 4 and "jax" in run["versions"] and run["devices"] and run["timings"]["total_s"] > 0
    assert (reference / "sweep.yaml").read_text() == TINY


@pytest.mark.slow
def test_compile_cache_reused_and_a_corrupt_entry_recompiled(tiny, reference, tmp_path):
    """A second run with the same cache loads its compiled program (no new entry); with that entry
    corrupt it compiles again, with JAX's warning. The results never change. (The reference run
    used the session's cache, conftest.py; JAX keys entries by the cache directory too. The runs
    reuse its pre-trained decoder, so only the fine-tuning program compiles.)"""
    assert json.loads((reference / "run.json").read_text())["compile_cache"] == os.environ[compile_cache.ENV]
    cache = tmp_path / "xla"
    entries = lambda: {p.name: p.stat().st_size for p in cache.glob("jit_finetune*")}  # noqa: E731
    for run in ("first", "second", "corrupt"):
        r = run_cli(
            "--compile-cache",
            str(cache),
            "sweep",
            str(tiny),
            "--out",
            str(tmp_path / run),
            "--chunk",
            "1",
            "--reuse-pretrained",
            str(reference),
        )
        assert r.returncode == 0, r.stderr
        pd.testing.assert_frame_equal(
            pd.read_csv(tmp_path / run / "results.csv"), pd.read_csv(reference / "results.csv")
        )
        said = r.stdout + r.stderr  # the compile is announced, and a cache hit named
        timings = json.loads((tmp_path / run / "run.json").read_text())["timings"]["programs"][0]
        assert "program 0 (1 of 1): compiled in" in said
        assert ("(from the compilation cache)" in said) == timings["compile_cached"] == (run == "second")
        if run == "first":
            stored = entries()
            assert len(stored) == 1
        elif run == "second":
            assert entries() == stored and "Error reading" not in r.stderr
            for name in stored:
                (cache / name).write_bytes(b"not an executable")
        else:
            assert "Error reading persistent compilation cache entry for 'jit_finetune'" in r.stderr


def _interrupt(tiny, out, after: str, sig, stderr=subprocess.DEVNULL):
    """The sweep `tiny` in chunks of one cell into `out`, sent `sig` once chunk `after` is saved."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "liftjax.cli", "sweep", str(tiny), "--out", str(out), "--chunk", "1"],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=stderr,
        text=True,
    )
    deadline = time.time() + 600
    while not (out / "chunks" / after / "meta.json").exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.2)
    proc.send_signal(sig)
    return proc


@pytest.mark.slow
def test_kill_and_resume_loses_nothing(tiny, reference, tmp_path):
    out = tmp_path / "killed"
    _interrupt(tiny, out, "p0_c1", signal.SIGKILL).wait()
    done = sorted(p.name for p in (out / "chunks").iterdir() if (p / "meta.json").exists())
    assert 1 <= len(done) < 4, done
    r = run_cli("sweep", str(tiny), "--out", str(out), "--chunk", "1")
    assert r.returncode == 0, r.stderr
    pd.testing.assert_frame_equal(pd.read_csv(out / "results.csv"), pd.read_csv(reference / "results.csv"))
    run = json.loads((out / "run.json").read_text())
    assert sum(c.get("resumed", False) for c in run["timings"]["programs"][0]["chunks"]) == len(done)


@pytest.mark.slow
def test_resume_from_a_relative_home_or_symlinked_out_recomputes_nothing(
    tiny, reference, tmp_path, capsys, monkeypatch
):
    """The same finished run named four ways (relative to the working folder, under ~, through a
    symbolic link, absolute): each rerun resumes every chunk, computes none again, and keeps
    results.csv whole; a --reuse-pretrained that names no sweep folder is refused."""
    run = tmp_path / "run"
    shutil.copytree(reference, run)
    (tmp_path / "link").symlink_to(run, target_is_directory=True)
    monkeypatch.setenv("HOME", str(tmp_path))
    for out, cwd in (("run", tmp_path), ("~/run", ROOT), (str(tmp_path / "link"), ROOT), (str(run), ROOT)):
        monkeypatch.chdir(cwd)
        rc, said = run_main(capsys, "sweep", tiny, "--out", out, "--chunk", "1")
        assert rc == 0, said
        assert "computing it again" not in said, out
        chunks = json.loads((run / "run.json").read_text())["timings"]["programs"][0]["chunks"]
        assert len(chunks) == 4 and all(c.get("resumed") for c in chunks), out
        pd.testing.assert_frame_equal(pd.read_csv(run / "results.csv"), pd.read_csv(reference / "results.csv"))
    # a rerun from the relative path killed a while in: nothing finished is lost (it rewrote results.csv
    # from its first recomputed chunk before, and a kill then left a third of the rows)
    proc = subprocess.Popen(
        [sys.executable, "-m", "liftjax.cli", "sweep", str(tiny), "--out", "run", "--chunk", "1"],
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        proc.wait(timeout=25)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    pd.testing.assert_frame_equal(pd.read_csv(run / "results.csv"), pd.read_csv(reference / "results.csv"))
    (tmp_path / "plain").write_text("x")
    for bad, what in ((tmp_path / "missing", "does not exist"), (tmp_path / "plain", "is not a folder")):
        rc, said = run_main(capsys, "sweep", tiny, "--out", run, "--chunk", "1", "--reuse-pretrained", bad)
        assert rc == 2 and what in said, said


@pytest.mark.slow
def test_ctrl_c_says_what_it_kept_in_one_line(tiny, tmp_path):
    """SIGINT mid-run: no traceback, one line naming the chunks kept and how to resume, exit 130."""
    proc = _interrupt(tiny, tmp_path / "interrupted", "p0_c0", signal.SIGINT, stderr=subprocess.PIPE)
    err = proc.communicate(timeout=300)[1]
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if "interrupted" in line]
    assert len(lines) == 1 and "finished chunk(s) kept in" in lines[0] and "rerun the same command" in lines[0]


@pytest.mark.slow
def test_damaged_chunk_is_computed_again(tiny, reference, tmp_path, capsys):
    """A chunk whose arrays are damaged (or whose meta.json is cut short) is computed again on
    resume, and the finished results are the uninterrupted run's; results.csv is never cut."""
    run = tmp_path / "run"
    shutil.copytree(reference, run)
    for f in (run / "chunks" / "p0_c1" / "params").rglob("*"):
        if f.is_file() and f.stat().st_size > 0:
            f.write_bytes(b"\x00garbage" * 8)
    (run / "chunks" / "p0_c2" / "meta.json").write_text('{"cells": [2')
    rc, said = run_main(capsys, "sweep", tiny, "--out", run, "--chunk", "1")
    assert rc == 0, said
    assert "computing it again" in said
    pd.testing.assert_frame_equal(pd.read_csv(run / "results.csv"), pd.read_csv(reference / "results.csv"))


@pytest.mark.slow
def test_a_chunk_holding_another_chunks_arrays_is_computed_again(tiny, reference, tmp_path, capsys):
    """Two chunks' params folders swapped, each meta.json kept: the arrays name their cells, so
    both are computed again on resume, and the results are the uninterrupted run's."""
    run = tmp_path / "run"
    shutil.copytree(reference, run)
    a, b = run / "chunks" / "p0_c1" / "params", run / "chunks" / "p0_c2" / "params"
    a.rename(run / "swap")
    b.rename(a)
    (run / "swap").rename(b)
    rc, said = run_main(capsys, "sweep", tiny, "--out", run, "--chunk", "1")
    assert rc == 0, said
    assert said.count("not its own: computing it again") == 2
    pd.testing.assert_frame_equal(pd.read_csv(run / "results.csv"), pd.read_csv(reference / "results.csv"))


@pytest.mark.slow
def test_reuse_pretrained_from_another_run(tiny, reference, tmp_path, capsys):
    out = tmp_path / "reused"
    rc, said = run_main(capsys, "sweep", tiny, "--out", out, "--chunk", "4", "--reuse-pretrained", reference)
    assert rc == 0, said
    assert f"pre-trained decoder loaded from {reference}" in said
    assert not (out / "pretrained").exists()
    run = json.loads((out / "run.json").read_text())
    assert run["timings"]["programs"][0]["pretrained"]["cache"].startswith(str(reference))


@pytest.mark.slow
def test_other_sweep_into_same_dir_refused(reference, tmp_path, capsys):
    other = tmp_path / "other.yaml"
    other.write_text(TINY.replace("[0.0, 1.0]", "[0.5]"))
    rc, said = run_main(capsys, "sweep", other, "--out", reference)
    assert rc == 2 and "different sweep" in said


@pytest.mark.slow
def test_sharded_over_4_devices_matches_one(tiny, tmp_path):
    """The 4-device run also takes --deterministic, which keeps the user's XLA_FLAGS (the device count)."""
    outs = {}
    for n in (1, 4):
        outs[n] = tmp_path / f"dev{n}"
        r = run_cli(
            *(["--deterministic"] if n == 4 else []),
            "sweep",
            str(tiny),
            "--out",
            str(outs[n]),
            "--chunk",
            "4",
            env={"XLA_FLAGS": f"--xla_force_host_platform_device_count={n} {FAST_COMPILE}"},
        )
        assert r.returncode == 0, r.stderr
    run1, run4 = (json.loads((outs[n] / "run.json").read_text()) for n in (1, 4))
    assert len(run4["devices"]) == 4 and run4["deterministic"] and not run1["deterministic"]
    a, b = (pd.read_csv(outs[n] / "results.csv") for n in (1, 4))
    num = a.select_dtypes("number").columns
    # same cells, same keys: equal up to float reassociation across the shards
    pd.testing.assert_frame_equal(a[num], b[num], rtol=1e-4, atol=1e-5)


def test_dry_run_says_why_the_synthetic_stand_in_trains_fewer_steps(capsys):
    """On the synthetic stand-in (8,856 pre-training rows under preset: original) the upsampled
    schedule reaches 20 x ceil(8,856 / 256) = 700 steps, not max_steps (800 after the last session,
    whose 10,000 aggregated samples outnumber them): the dry run says so."""
    assert main(["sweep", str(ROOT / "sweeps" / "user_adaptation.yaml"), "--dry-run", "--json"]) == 0
    plan = json.loads(capsys.readouterr().out)
    want = [700] * 4 + [800]
    assert all(p["steps_per_session"] == want and "synthetic stand-in" in p["note"] for p in plan["programs"])


def test_docs_key_table_is_the_schema():
    """docs/sweeps.md's key table lists every key of the schema, with its default, whether it is
    traced, and its help, in the schema's order."""
    from liftjax.sweep import schema

    text = (ROOT / "docs" / "sweeps.md").read_text()
    rows = [line for line in text.splitlines() if line.startswith("| `")]
    table = {row.split("|")[1].strip(" `"): [c.strip() for c in row.split("|")[1:-1]] for row in rows}
    assert list(table)[: len(schema.KEYS)] == list(schema.KEYS)
    for name, k in schema.KEYS.items():
        _, _, default, traced, meaning = table[name]
        assert (default, traced == "yes", meaning) == (f"`{k.default!r}`", name in schema.TRACED, k.help), name


def test_a_traced_hyperparameter_is_its_field():
    """What docs/sweeps.md's "Adding a hyperparameter" promises: a `key` field on HParams is a
    sweep key (default, kind, bounds, help) and a per-cell float32 array under vmap, with nothing
    else written for it."""
    import jax
    from flax import struct

    from liftjax.keys import key
    from liftjax.lift.finetune import HParams, batch_axes
    from liftjax.sweep import schema

    @struct.dataclass
    class Extended(HParams):
        gamma: jax.Array = key(0.25, "weight of a new term", low=0.0)

    spec = schema._keys(Extended)["gamma"]
    assert (spec.default, spec.kind, spec.bounds, spec.help) == (0.25, float, (0.0, None), "weight of a new term")
    cells = [{**schema.resolve({"beta": b}), "gamma": g} for b, g in ((0.1, 0.5), (0.2, 1.5))]
    hp = schema.traced(Extended, cells)
    doubled = jax.vmap(lambda h: 2 * h.gamma + h.beta, in_axes=(batch_axes(0, None)[2],))(hp)
    assert doubled.tolist() == pytest.approx([1.1, 3.2])


def test_the_originals_file_kinds_run_or_are_refused_with_every_reason():
    """The shapes of the original's six files: its iterative and one-session scripts run (train_mi.py:
    one session); its pre-training scripts make a pre-training sweep; a file's problems are named in
    one message, each hint naming a key that means the same or none."""
    iterative = "program: scripts/train_mi_iter.py\nparameters: {mi: {parameters: {num_sessions: {value: 3}}}}"
    grid, notes = sweepfile.parse(iterative)
    assert grid.axes["n_sessions"] == [3] and "program: 'scripts/train_mi_iter.py'" in notes
    one = "program: LIFT/scripts/train_mi.py\nparameters: {mi: {parameters: {only_copy_teacher: {value: true}}}}"
    grid, notes = sweepfile.parse(one)
    assert sweepfile.cells(grid)[0]["n_sessions"] == 1 and any("n_sessions = 1" in n for n in notes)
    with pytest.raises(UserError, match="runs n_sessions = 1; the file asks mi.num_sessions: \\[5\\]"):
        sweepfile.parse("program: train_mi.py\nparameters: {mi: {parameters: {num_sessions: {value: 5}}}}")
    grid, notes = sweepfile.parse(
        "program: scripts/pretrain.py\nparameters: {encoder: {parameters: {n_layers: {value: 2}}}}"
    )
    assert grid.mode == "pretrain" and grid.axes["pretrain_loss"] == ["bc"] and grid.axes["n_layers"] == [2]
    bad = """
program: scripts/pretrain_mi.py
method: bayes
run_cap: 4
parameters:
  pretrain: {parameters: {lr: {distribution: normal, mu: 0.0, sigma: 1.0}}}
  mi: {parameters: {beta_1: {value: 0.5}, beta_2: {values: [0.1, 0.5]}}}
  encoder: {parameters: {activation: {values: [relu, silu]}}}
"""
    with pytest.raises(UserError) as e:
        sweepfile.parse(bad, "pretrain_mi.yaml")
    text = str(e.value)
    assert text.startswith("pretrain_mi.yaml: 4 problems:")
    for part in (
        "needs metric",
        "'mi.beta_1'",
        "'encoder.activation': liftjax's decoder and critic are SiLU MLPs",
    ):
        assert part in text, part
    assert "did you mean" not in text


def test_random_search_draws_run_cap_cells_reproducibly_and_a_grid_run_cap_keeps_the_first():
    text = """
method: random
run_cap: 6
parameters:
  beta: {distribution: log_uniform_values, min: 0.01, max: 1.0}
  noise: {values: [0.0, 0.5, 1.0]}
  seed: {distribution: int_uniform, min: 1, max: 9}
  lam: {value: 0.25}
"""
    grid, _ = sweepfile.parse(text)
    cells = sweepfile.cells(grid)
    assert len(cells) == 6 and cells == sweepfile.cells(sweepfile.parse(text)[0])  # same draws again
    assert all(0.01 <= c["beta"] <= 1.0 and c["noise"] in (0.0, 0.5, 1.0) and 1 <= c["seed"] <= 9 for c in cells)
    assert {c["lam"] for c in cells} == {0.25} and len({c["beta"] for c in cells}) == 6
    fixed = sweepfile.cells(sweepfile.apply_overrides(grid, ["noise=0.75"]))
    assert [c["noise"] for c in fixed] == [0.75] * 6 and [c["beta"] for c in fixed] == [c["beta"] for c in cells]
    with pytest.raises(UserError, match="beta \\(beta: -1.0 is out of range|beta: -1.0 is out of range"):
        sweepfile.parse("method: random\nrun_cap: 2\nparameters: {beta: {values: [-1.0]}}")
    grid, notes = sweepfile.parse("run_cap: 3\nparameters: {noise: {values: [0.0, 0.5]}, seed: {values: [1, 2]}}")
    assert [(c["noise"], c["seed"]) for c in sweepfile.cells(grid)] == [(0.0, 1), (0.0, 2), (0.5, 1)]
    assert any("first 3 of its 4 cells" in n for n in notes)


def test_hints_name_a_key_that_means_the_same_or_none():
    for name, hint in (("noize", "'noise'"), ("mi.beta2", "'mi.beta_2'"), ("alpha_aply_range", "'alpha_apply_range'")):
        with pytest.raises(UserError, match=f"did you mean {hint}"):
            original.canonical(name)
    for name in ("nope", "mi.beta_7", "pretrain.beta_4", "encoder.noise"):
        with pytest.raises(UserError) as e:
            original.canonical(name)
        assert "did you mean" not in str(e.value), name


def test_new_pretraining_keys_at_their_defaults_keep_the_pretraining_hash():
    """people, pretrain_select, dropout, augment_distribution and pretrain_loss enter the
    pre-training hash only off their defaults: a cell that leaves them there hashes as before they
    existed (its cached pre-training is reused)."""
    import hashlib

    from liftjax.sweep import programs, schema

    cell = schema.resolve({})
    later = ("people", "pretrain_select", "dropout", "augment_distribution", "pretrain_loss")
    assert set(schema.PRETRAIN_KEYS_OFF_DEFAULT) == set(later)
    old_keys = [k for k in schema.PRETRAIN_KEYS if k not in later]
    blob = json.dumps({k: cell[k] for k in old_keys}, sort_keys=True)
    assert programs.pretrain_hash(cell) == hashlib.sha256(blob.encode()).hexdigest()[:12]
    changed = (("people", "names"), ("pretrain_select", "last"), ("dropout", 0.1), ("augment_distribution", "normal"))
    for k, v in (*changed, ("pretrain_loss", "bc")):
        assert programs.pretrain_hash({**cell, k: v}) != programs.pretrain_hash(cell)


def test_comma_separated_overrides_replace_an_axis_with_several_values(capsys):
    """key=v1,v2 (Hydra's multirun syntax) replaces or adds a grid axis with those values; commas
    inside brackets stay one value; `liftjax config` shows the result; an empty value is refused."""
    given = ["seed=1001,123", "noise=0,0.5,1", "hidden=[32,32]"]
    grid = sweepfile.apply_overrides(sweepfile.Grid({"seed": [0]}), given)
    assert grid.axes == {"seed": [1001, 123], "noise": [0, 0.5, 1], "hidden": [[32, 32]]}
    assert len(sweepfile.cells(grid)) == 6
    smoke = str(ROOT / "sweeps" / "smoke.yaml")
    assert main(["config", smoke, "seed=1001,123", "noise=0,0.5,1"]) == 0
    out = capsys.readouterr().out
    assert "12 cells" in out and "2 values: [1001, 123]" in out and "3 values: [0.0, 0.5, 1.0]" in out
    with pytest.raises(UserError, match="an empty value between commas"):
        sweepfile.apply_overrides(sweepfile.Grid(), ["seed=1,,2"])


def test_the_dry_run_states_the_cost(capsys):
    """--dry-run --json: cell-steps, critic FLOPs, memory per cell and chunk size per program, and
    an end-to-end estimate per measured device (liftjax/sweep/rates.json, package data), each naming
    the run its rates come from; the text names the device at hand's, or says there is none."""
    assert main(["sweep", str(ROOT / "sweeps" / "smoke.yaml"), "--dry-run", "--json"]) == 0
    plan = json.loads(capsys.readouterr().out)
    assert plan["cell_steps"] == 4 * 900 and plan["critic_flops"] > 0
    assert all(p["bytes_per_cell"] > 0 and p["chunk"] >= 1 for p in plan["programs"])
    assert plan["estimates"] and all(e["end_to_end_s"] > 0 and e["source"]["run"] for e in plan["estimates"])
    assert main(["sweep", str(ROOT / "sweeps" / "smoke.yaml"), "--dry-run"]) == 0
    assert "estimate: no measured run on cpu (measured: NVIDIA H200" in capsys.readouterr().out
    assert main(["sweep", str(ROOT / "sweeps" / "smoke.yaml"), "--dry-run", "--all-devices"]) == 0
    assert "estimate on NVIDIA H200: ~" in capsys.readouterr().out


SHARED_RESULTS = ROOT.parent / "shared" / "results"


@pytest.mark.skipif(
    not (REAL_DATA.is_dir() and SHARED_RESULTS.is_dir()), reason="needs ../shared/data and ../shared/results"
)
def test_the_estimates_are_within_a_quarter_of_the_measured_h200_runs(capsys):
    """The dry run's H200 end-to-end estimate against every H200 run measured end to end: the
    two of ../shared/results (its user_adaptation gave the rates) and this repository's two."""
    ti = json.loads(
        (
            SHARED_RESULTS
            / "teacher_importance_1e0e0d3_h200"
            / "sweep_throughput_teacher_importance_mgpu_paper-gpu.json"
        ).read_text()
    )
    runs = [
        (
            "user_adaptation",
            [],
            json.loads((SHARED_RESULTS / "user_adaptation_1e0e0d3_h200" / "run.json").read_text())["timings"][
                "total_s"
            ],
        ),
        ("teacher_importance", [], ti["vectorised"]["wall_s"]),
        (
            "every_person",
            [],
            json.loads((ROOT / "docs" / "results" / "every_person_run.json").read_text())["timings"]["total_s"],
        ),
        (
            "user_adaptation_small",
            ["teacher=original"],
            json.loads((ROOT / "docs" / "results" / "user_adaptation_small_run.json").read_text())["timings"][
                "total_s"
            ],
        ),
    ]
    for name, extra, measured in runs:
        cmd = ["sweep", str(ROOT / "sweeps" / f"{name}.yaml"), f"data={REAL_DATA}", *extra, "--dry-run", "--json"]
        assert main(cmd) == 0
        (h200,) = [e for e in json.loads(capsys.readouterr().out)["estimates"] if e["device"] == "NVIDIA H200"]
        assert abs(h200["end_to_end_s"] / measured - 1) <= 0.25, (name, h200["end_to_end_s"], measured)


def test_a_program_counts_its_pretraining_rows_without_building_the_set():
    """Program.pretraining_rows (counted: each training person's windows and n_augment) is the
    row count of the labelled set the pre-training builds, for both splits."""
    from liftjax.sweep import programs, schema

    for split in ("target", "shared"):
        cell = schema.resolve({"split": split, "n_augment": 7, "hidden": [16]})
        (prog,) = programs.plan([cell])
        assert prog.pretraining_rows == len(programs.labelled_set(cell).train_x) > 0
        assert prog.steps == prog.finetune.session_steps(prog.pretraining_rows)
