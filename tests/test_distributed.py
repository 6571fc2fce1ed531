"""One sweep over 2 processes x 2 CPU devices on localhost (JAX's distributed runtime, gloo
collectives), against one process with 4 devices; a kill of one process mid-run, then a restart
of both, resumes to the same results (docs/scale-out.md)."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
GRID = """
parameters:
  seed: {values: [1, 2, 3]}
  noise: {values: [0.0, 0.25, 0.5, 0.75, 1.0, 0.1, 0.2, 0.3]}
  hidden: {value: [16]}
  pretrain_epochs: {value: 1}
  n_augment: {value: 20}
  episode_length: {value: 50}
  n_sessions: {value: 2}
  samples_per_session: {value: 100}
  max_steps: {value: 8}
  epochs: {value: 1}
  batch_size: {value: 16}
  n_negatives: {value: 4}
"""  # 24 cells: 6 chunks of 4, one cell per device


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(devices: int) -> dict:
    return {**os.environ, "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}"}


def _sweep(file, out, *extra, devices):
    cmd = [sys.executable, "-m", "liftjax.cli", "sweep", str(file), "--out", str(out), "--chunk", "4", *extra]
    return subprocess.Popen(cmd, cwd=ROOT, env=_env(devices), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _both(file, out):
    port = _port()
    flags = lambda i: ("--coordinator", f"127.0.0.1:{port}", "--num-processes", "2", "--process-id", str(i))  # noqa: E731
    return [_sweep(file, out, *flags(i), devices=2) for i in (0, 1)]


def _wait(procs, timeout=600):
    outs = [p.communicate(timeout=timeout) for p in procs]
    for p, (_, err) in zip(procs, outs):
        assert p.returncode == 0, err[-3000:]


def _same(a: Path, b: Path) -> None:
    x, y = pd.read_csv(a / "results.csv"), pd.read_csv(b / "results.csv")
    assert list(x.columns) == list(y.columns) and len(x) == len(y) == 24 * 3
    for col in ("mae", "reward", "teacher_mae", "loss"):
        assert (x[col] - y[col]).abs().max() <= 1e-6, col


@pytest.mark.slow
def test_two_processes_equal_one_and_resume_after_a_kill(tmp_path):
    grid = tmp_path / "grid.yaml"
    grid.write_text(GRID)
    one = tmp_path / "one"
    _wait([_sweep(grid, one, devices=4)])

    two = tmp_path / "two"
    _wait(_both(grid, two))
    _same(two, one)
    assert sorted(p.name for p in two.iterdir() if p.suffix == ".json") == ["cells.json", "run.json"]

    # a kill of process 1 once the first chunk is saved, then of process 0, then a restart of both
    killed = tmp_path / "killed"
    procs = _both(grid, killed)
    first = killed / "chunks" / "p0_c0" / "meta.json"
    deadline = time.time() + 300
    while not first.exists() and time.time() < deadline and procs[0].poll() is None:
        time.sleep(0.02)
    assert first.exists(), procs[0].communicate()[1][-3000:]
    procs[1].send_signal(signal.SIGKILL)
    time.sleep(1.0)
    procs[0].send_signal(signal.SIGKILL)
    for p in procs:
        p.communicate()
    _wait(_both(grid, killed))
    _same(killed, one)
    chunks = json.loads((killed / "run.json").read_text())["timings"]["programs"][0]["chunks"]
    assert any(c.get("resumed") for c in chunks) and not all(c.get("resumed") for c in chunks)
