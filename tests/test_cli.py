"""The command line as a researcher uses it: fast --help/--version, flags in any order, `liftjax
config`, experiment tracking (W&B offline, TensorBoard read back) and `liftjax export`."""

import json
import os
import struct
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from liftjax.cli import command_parser, main

ROOT = Path(__file__).resolve().parents[1]
SMOKE = str(ROOT / "sweeps" / "smoke.yaml")
HEAVY = ("jax", "mujoco", "matplotlib", "scipy", "pandas", "brax", "flax")


def _python(code: str, **kw):
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, **kw)


@pytest.mark.parametrize("flag", ["--version", "--help"])
def test_help_and_version_import_nothing_heavy_and_answer_at_once(flag):
    """They load no JAX, MJX, matplotlib, scipy or pandas,
    and a whole process answers within 2 s."""
    code = (
        "import sys\nfrom liftjax.cli import main\ntry:\n    main([%r])\nexcept SystemExit:\n    pass\n"
        "print('HEAVY', [m for m in %r if m in sys.modules])" % (flag, HEAVY)
    )
    r = _python(code)
    assert r.stdout.strip().splitlines()[-1] == "HEAVY []", r.stdout + r.stderr
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "liftjax.cli", flag], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0 and time.perf_counter() - t0 < 2.0
    assert ("liftjax 0.1.0" in r.stdout) if flag == "--version" else ("config" in r.stdout and "sweep" in r.stdout)


def test_flags_and_overrides_in_any_order(capsys):
    for argv in (
        ["sweep", SMOKE, "--dry-run", "--json", "beta=0.1"],
        ["sweep", "--dry-run", SMOKE, "beta=0.1", "--json"],
        ["sweep", SMOKE, "beta=0.1", "--dry-run", "--json", "--compile-cache", "off"],
    ):
        assert main(argv) == 0, argv
        assert json.loads(capsys.readouterr().out)["axes"]["beta"] == [0.1], argv
    for order in (["--deterministic", "sweep", SMOKE], ["sweep", SMOKE, "--deterministic"]):  # a global flag
        cmd = [sys.executable, "-m", "liftjax.cli", *order, "beta=0.1", "--json", "--dry-run"]
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        assert r.returncode == 0 and json.loads(r.stdout)["axes"]["beta"] == [0.1], r.stderr
    assert main(["sweep", SMOKE, "--dry-run", "beta=0.1", "mi.beta_2=0.3"]) == 2
    assert "'beta' is already set by 'beta=0.1'" in capsys.readouterr().err


def test_config_prints_each_key_with_its_default_and_help(capsys):
    assert main(["config", SMOKE, "beta=0.25"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"{SMOKE}: 4 cells")
    assert "* beta" in out and "(default 0.5)" in out and "teacher-term weight beta" in out
    assert main(["config", "noise=0.5", "--json"]) == 0
    keys = json.loads(capsys.readouterr().out)["keys"]
    assert keys["noise"]["values"] == [0.5] and keys["noise"]["traced"] and keys["noise"]["default"] == 0.0
    assert keys["episode_length"] == {
        "values": [100],
        "default": 100,
        "traced": False,
        "help": "FetchReach episode length during sessions",
    }
    assert main(["config", SMOKE, "--cell", "4"]) == 2
    assert "has cells 0 to 3" in capsys.readouterr().err


def _tensorboard_scalars(folder: Path) -> dict:
    """{tag: [(step, value), ...]} from a folder's TensorBoard event files (TFRecord framing:
    length u64, its crc u32, the Event proto, its crc u32)."""
    from tensorboardX.proto import event_pb2

    out: dict = {}
    for path in sorted(folder.glob("events.out.tfevents.*")):
        data = path.read_bytes()
        i = 0
        while i < len(data):
            (n,) = struct.unpack("<Q", data[i : i + 8])
            event = event_pb2.Event.FromString(data[i + 12 : i + 12 + n])
            i += 12 + n + 4
            for v in event.summary.value:
                out.setdefault(v.tag, []).append((event.step, v.simple_value))
    return out


def _wandb_records(run_file: Path) -> list:
    """The records of an offline W&B run file (LevelDB log framing: a 7-byte file header, then
    32 KiB blocks of records, each a crc u32, a length u16 and a type u8: full, first, middle, last)."""
    from wandb.proto import wandb_internal_pb2

    data, pos, block, parts, out = run_file.read_bytes(), 7, 32768, b"", []
    while pos + 7 <= len(data):
        if block - pos % block < 7:  # a block's tail too short for a header is padding
            pos += block - pos % block
            continue
        _, length, kind = struct.unpack("<IHB", data[pos : pos + 7])
        chunk, pos = data[pos + 7 : pos + 7 + length], pos + 7 + length
        if kind in (1, 2):
            parts = chunk
        elif kind in (3, 4):
            parts += chunk
        if kind in (1, 4):
            out.append(wandb_internal_pb2.Record.FromString(parts))
    return out


def _wandb_summary(run_file: Path) -> dict:
    """The run's final summary as W&B builds it: every summary update in the file, in order."""
    summary = {}
    for record in _wandb_records(run_file):
        if record.WhichOneof("record_type") == "summary":
            for item in record.summary.update:
                summary[item.key or ".".join(item.nested_key)] = json.loads(item.value_json)
    return summary


def _wandb_history(run_file: Path) -> list[dict]:
    rows = []
    for record in _wandb_records(run_file):
        if record.WhichOneof("record_type") == "history":
            rows.append(
                {item.key or ".".join(item.nested_key): json.loads(item.value_json) for item in record.history.item}
            )
    return rows


def test_wandb_summary_is_the_validation_and_a_cut_off_run_leaves_no_orphan(tmp_path):
    """A cell's W&B run (offline) read back: its history holds the sessions, its summary the
    validation rollout (not the last session's). A process killed while it logged leaves a run
    folder behind; logging the cell again (the resume) replaces it: one folder, whole."""
    from liftjax.sweep import tracking

    rows = [
        {"session": 0, "mae": 0.3, "reward": -0.05, "loss": 1.0},
        {"session": 1, "mae": 0.2, "reward": -0.04, "loss": 0.5},
        {"session": "val", "mae": 0.25, "reward": -0.045, "loss": None},
    ]
    (tmp_path / "cells.json").write_text("[]")
    cut = (
        "import os, wandb\nfrom liftjax.sweep import tracking\n"
        "wandb.Run.log = lambda *a, **k: os._exit(9)\n"
        f"tracking.Trackers(['wandb'], {str(tmp_path)!r}, 'g').log(0, {{'noise': 0.0}}, 'lift', {rows!r}, "
        "['mae', 'reward', 'loss'])"
    )
    env = {**os.environ, "WANDB_MODE": "offline"}
    assert _python(cut, env=env).returncode == 9
    run_id = tracking.Trackers([], tmp_path, "g").run_id(0)
    assert len(list((tmp_path / "wandb").glob(f"offline-run-*-{run_id}"))) == 1  # the orphan
    os.environ["WANDB_MODE"] = "offline"
    try:
        tracking.Trackers(["wandb"], tmp_path, "g").log(0, {"noise": 0.0}, "lift", rows, ["mae", "reward", "loss"])
    finally:
        del os.environ["WANDB_MODE"]
    folders = list((tmp_path / "wandb").glob("offline-run-*"))
    assert len(folders) == 1 and folders[0].name.endswith(run_id)
    run_file = next(folders[0].glob("run-*.wandb"))
    history = _wandb_history(run_file)
    assert [(h["_step"], h["mae"], h["encoder_mae"]) for h in history] == [(0, 0.3, 0.3), (1, 0.2, 0.2)]
    summary = _wandb_summary(run_file)
    assert summary["mae"] == summary["encoder_mae"] == 0.25 and summary["reward"] == -0.045
    assert json.loads((tmp_path / "tracking.json").read_text())["wandb"] == [0]


@pytest.mark.slow
def test_tracking_logs_each_cell_once_and_export_gives_one_row_per_cell(tmp_path):
    """--log wandb (offline: W&B's files) and --log tensorboard (event files read back): one run
    per cell, its sessions as steps under liftjax's names and the original's, the validation as
    the summary; a rerun logs nothing twice; `liftjax export` makes the runs table."""
    tiny = tmp_path / "tiny.yaml"
    tiny.write_text(
        "parameters: {noise: {values: [0.0, 1.0]}, hidden: {value: [16]}, pretrain_epochs: {value: 1},"
        " n_augment: {value: 20}, episode_length: {value: 50}, n_sessions: {value: 2},"
        " samples_per_session: {value: 100}, max_steps: {value: 4}, batch_size: {value: 16}, n_negatives: {value: 4}}"
    )
    out = tmp_path / "run"
    env = {**os.environ, "WANDB_MODE": "offline"}
    args = ["sweep", str(tiny), "--out", str(out), "--track", "wandb", "--log", "tensorboard"]
    r = subprocess.run([sys.executable, "-m", "liftjax.cli", *args], capture_output=True, text=True, cwd=ROOT, env=env)
    assert r.returncode == 0, r.stderr
    assert f"upload them: wandb sync {out}/wandb/offline-run-*" in r.stdout
    assert f"view them: tensorboard --logdir {out}/tensorboard" in r.stdout
    assert json.loads((out / "tracking.json").read_text()) == {"wandb": [0, 1], "tensorboard": [0, 1]}
    runs = sorted((out / "wandb").glob("offline-run-*/run-*.wandb"))
    assert len(runs) == 2
    blob = runs[0].read_bytes() + runs[1].read_bytes()
    for text in (b"noise=0,lift", b"noise=1,lift", b"encoder_mae", b"encoder_reward", b"teacher_mae", b"train/loss"):
        assert text in blob, text
    assert b"synthetic (no EMG dataset configured)" in blob  # the config's data: what it ran on, not null
    df = pd.read_csv(out / "results.csv")
    val_mae = df[df["session"].astype(str) == "val"].set_index("cell")["mae"]
    summaries = sorted((_wandb_summary(r) for r in runs), key=lambda s: s["b_actual"])
    assert [s["mae"] for s in summaries] == pytest.approx(list(val_mae), rel=1e-6)  # the validation, as export says
    for cell in (0, 1):
        scalars = _tensorboard_scalars(out / "tensorboard" / f"noise={float(cell):g},lift")
        rows = df[df["cell"] == cell].set_index(df[df["cell"] == cell]["session"].astype(str))
        # the step axis is the gradient steps so far: session 1's rollout after session 0's 4 steps
        assert [s for s, _ in scalars["mae"]] == [0, 4] and scalars["encoder_mae"] == scalars["mae"]
        assert [s for s, _ in scalars["session"]] == [0, 4] and [v for _, v in scalars["session"]] == [0, 1]
        # the training curves within each session (one point each here: 4 steps, curve_every 100)
        assert [s for s, _ in scalars["train/loss"]] == [4, 8] and [s for s, _ in scalars["train/mae"]] == [4, 8]
        assert all(0 <= v < 2 for _, v in scalars["train/mae"])
        assert scalars["mae"][1][1] == pytest.approx(rows.loc["1", "mae"], rel=1e-6)
        assert scalars["val/encoder_mae"][0][1] == pytest.approx(rows.loc["val", "mae"], rel=1e-6)
        hparams = _tensorboard_scalars(out / "tensorboard" / f"noise={float(cell):g},lift" / "hparams")
        assert hparams["hparam/mae"][0][1] == pytest.approx(rows.loc["val", "mae"], rel=1e-6)  # the HParams tab
    # TensorBoard itself (installed by the [log] and [test] extras) reads the same scalars
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    board = EventAccumulator(str(out / "tensorboard" / "noise=0,lift")).Reload()
    assert [e.step for e in board.Scalars("mae")] == [0, 4]
    # the same command again: the sweep resumes, nothing is logged twice
    r = subprocess.run([sys.executable, "-m", "liftjax.cli", *args], capture_output=True, text=True, cwd=ROOT, env=env)
    assert r.returncode == 0, r.stderr
    assert len(list((out / "wandb").glob("offline-run-*"))) == 2
    assert len(list((out / "tensorboard" / "noise=0,lift").glob("events.out.tfevents.*"))) == 1

    assert main(["export", str(out)]) == 0
    table = pd.read_csv(out / "cells.csv")
    # one name per cell: the export's rows are named as the tracked runs are
    assert list(table["name"]) == ["noise=0,lift", "noise=1,lift"] and list(table["config.noise"]) == [0.0, 1.0]
    val = df[df["session"].astype(str) == "val"].set_index("cell")
    assert list(table["summary.encoder_mae"]) == pytest.approx(list(val["mae"]))
    assert list(table["summary.steps"]) == [8, 8] and "mae.session_0" in table
    assert main(["export", str(out), "--out", str(tmp_path / "cells.parquet")]) == 0
    assert len(pd.read_parquet(tmp_path / "cells.parquet")) == 2
    assert main(["export", str(out), "--out", str(tmp_path / "cells.txt")]) == 2


@pytest.mark.parametrize("command", ["sweep", "config", "report", "export", "decode", "teacher", "data", "demo"])
def test_help_loads_no_jax(command):
    """Every subcommand's `--help` builds its parser without importing JAX, pandas or matplotlib
    (it answers at once); only the subcommands that compile list the global compile flags."""
    from liftjax.cli import COMPILING

    help_text = command_parser(command).format_help()
    assert ("--compile-cache" in help_text) == (command in COMPILING), help_text
    heavy = "[m for m in ('jax', 'pandas', 'matplotlib') if m in sys.modules]"
    code = f"import sys; from liftjax.cli import command_parser; command_parser({command!r}); print({heavy})"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0 and r.stdout.strip() == "[]", (r.stdout, r.stderr)


def test_a_runs_timeline_puts_each_sessions_curve_between_its_rollouts():
    """tracking.timeline: the rows at the gradient steps before each session's training, the
    curve's points (one per curve_every steps, the last at the session's end) between them, NaN
    points (past a session's steps) left out, a point and the next rollout at one step merged."""
    import numpy as np

    from liftjax.sweep import tracking

    rows = [
        {"session": 0, "mae": 0.3, "steps": 5},
        {"session": 1, "mae": 0.2, "steps": 3},
        {"session": "val", "mae": 0.1},
    ]
    curves = {"curve_loss": np.array([[1.0, 0.9, 0.8], [0.7, 0.6, np.nan]])}
    events = tracking.timeline(rows, ["mae"], curves, curve_every=2)
    assert [step for step, _ in events] == [0, 2, 4, 5, 7, 8]
    assert events[0][1] == {"mae": 0.3, "encoder_mae": 0.3, "session": 0}
    assert events[3][1] == {"train/loss": 0.8, "mae": 0.2, "encoder_mae": 0.2, "session": 1}  # merged at step 5
    assert [v.get("train/loss") for _, v in events[4:]] == [0.7, 0.6]
