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
from conftest import FAST_COMPILE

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
    return {**os.environ, "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices} {FAST_COMPILE}"}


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
    # one process of 4 devices beside two of 2, the two killed (process 1 once the first chunk is
    # saved, then process 0) and restarted: the restarted pair's rows are the one process's
    one = tmp_path / "one"
    reference = _sweep(grid, one, devices=4)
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
    _wait(_both(grid, killed) + [reference])
    _same(killed, one)
    assert sorted(p.name for p in killed.iterdir() if p.suffix == ".json") == ["cells.json", "run.json"]
    chunks = json.loads((killed / "run.json").read_text())["timings"]["programs"][0]["chunks"]
    assert any(c.get("resumed") for c in chunks) and not all(c.get("resumed") for c in chunks)


PRETRAIN = """
program: scripts/pretrain_mi.py
parameters:
  pretrain:
    parameters:
      lr: {values: [0.001, 0.003]}
      epochs: {value: 1}
      num_augmentation: {value: 20}
      batch_size: {value: 64}
  encoder: {parameters: {hidden_size: {value: 16}, n_layers: {value: 1}}}
  pretrain_eval_samples: {value: 50}
  episode_length: {value: 50}
  seed: {values: [0, 1]}
"""  # 4 pre-training cells: 2 chunks of 2, one cell per device


@pytest.mark.slow
def test_a_pretraining_sweep_over_two_processes_equals_one(tmp_path):
    """A pre-training sweep runs over processes as a fine-tuning one does (the one engine): the same
    rows as one process of 2 devices, its decoders saved and its cells tracked by the primary."""
    grid = tmp_path / "pre.yaml"
    grid.write_text(PRETRAIN)
    one, two = tmp_path / "one", tmp_path / "two"
    port = _port()
    flags = lambda i: ("--coordinator", f"127.0.0.1:{port}", "--num-processes", "2", "--process-id", str(i))  # noqa: E731
    kept = ("--save", "last-decoders", "--track", "tensorboard")
    procs = [_sweep(grid, one, "--chunk", "2", devices=2)]
    procs += [_sweep(grid, two, "--chunk", "2", *kept, *flags(i), devices=1) for i in (0, 1)]
    _wait(procs)
    x, y = pd.read_csv(one / "results.csv"), pd.read_csv(two / "results.csv")
    assert len(x) == len(y) == 4 and set(y["method"]) == {"pretrain"}
    for col in ("val_mae", "encoder_mae", "encoder_reward"):
        assert (x[col] - y[col]).abs().max() <= 1e-6, col
    assert sorted(p.name for p in (two / "decoders").iterdir()) == ["p0_c0", "p0_c1"]
    assert json.loads((two / "tracking.json").read_text())["tensorboard"] == [0, 1, 2, 3]


@pytest.mark.parametrize(
    "args, env, message",
    [
        ((None, 2, 1), {}, "need the coordinator"),
        (("localhost:1", 0, None), {}, "expected at least 1"),
        (("localhost:1", -2, None), {}, "expected at least 1"),
        (("localhost:1", 2, 2), {}, r"expected 0 \.\.\. 1"),
        (("localhost", 2, 0), {}, "expected HOST:PORT"),
        (
            (None, None, None),
            {"LIFTJAX_NUM_PROCESSES": "two", "LIFTJAX_COORDINATOR": "localhost:1"},
            "expected an integer",
        ),
    ],
)
def test_bad_multi_process_flags_are_refused(monkeypatch, args, env, message):
    """A process count or id without a coordinator (it would run alone as the primary), a count
    below 1, an id out of range, a coordinator without a port, a non-integer variable: a UserError
    before the runtime is touched."""
    from liftjax.errors import UserError
    from liftjax.sweep import distributed

    for k, v in env.items():
        monkeypatch.setenv(k, v)
    with pytest.raises(UserError, match=message):
        distributed.initialize(*args)


def test_a_process_without_a_coordinator_exits_2_before_writing(tmp_path):
    """The command line: `--num-processes 2 --process-id 1` alone exits 2 with the message, nothing written."""
    (tmp_path / "g.yaml").write_text(GRID)
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "liftjax.cli", "sweep", str(tmp_path / "g.yaml"), "--out", str(out)]
        + ["--num-processes", "2", "--process-id", "1"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert proc.returncode == 2 and "need the coordinator" in proc.stderr and "Traceback" not in proc.stderr
    assert not out.exists()


@pytest.mark.parametrize("host", ["127.0.0.1", "no-such-host.invalid"])
def test_a_coordinator_that_never_answers_times_out_with_a_message(tmp_path, host):
    """Process 1 of 2 whose coordinator never starts, or whose host does not resolve: it says what
    it waits for, and after --init-timeout exits 2 naming it, nothing written."""
    (tmp_path / "g.yaml").write_text(GRID)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # free once closed: nobody listens there
    out = tmp_path / "out"
    cmd = ["sweep", str(tmp_path / "g.yaml"), "--out", str(out), "--coordinator", f"{host}:{port}"]
    cmd += ["--num-processes", "2", "--process-id", "1", "--init-timeout", "5"]
    t0 = time.time()
    proc = subprocess.run(
        [sys.executable, "-m", "liftjax.cli", *cmd], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert f"waiting for 2 processes at {host}" in proc.stderr and "could not join" in proc.stderr
    assert time.time() - t0 < 90 and not out.exists()


def test_a_coordinator_port_in_use_is_refused(tmp_path):
    """Process 0 whose --coordinator port is taken on this machine: exit 2 naming the port."""
    (tmp_path / "g.yaml").write_text(GRID)
    with socket.socket() as s:
        s.bind(("", 0))
        s.listen()
        port = s.getsockname()[1]
        cmd = ["sweep", str(tmp_path / "g.yaml"), "--out", str(tmp_path / "out"), "--coordinator", f"127.0.0.1:{port}"]
        cmd += ["--num-processes", "2", "--process-id", "0"]
        proc = subprocess.run(
            [sys.executable, "-m", "liftjax.cli", *cmd], capture_output=True, text=True, cwd=ROOT, timeout=120
        )
    assert proc.returncode == 2 and f"port {port} is in use" in proc.stderr, proc.stderr[-2000:]
