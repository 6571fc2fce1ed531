"""examples/ run as a user runs them (docs/api.md)."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TINY = (
    "parameters: {noise: {values: [0.0, 1.0]}, copy_teacher: {values: [false, true]}, hidden: {value: [16]},"
    " pretrain_epochs: {value: 1}, n_augment: {value: 20}, episode_length: {value: 50}, n_sessions: {value: 1},"
    " samples_per_session: {value: 100}, max_steps: {value: 4}, batch_size: {value: 16}, n_negatives: {value: 4}}"
)


def _run(*args, cwd):
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=cwd, timeout=600)


@pytest.mark.slow
def test_finetune_users_example(tmp_path):
    r = _run(str(ROOT / "examples" / "finetune_users.py"), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    lines = [line for line in r.stdout.splitlines() if line.startswith("b = ")]
    assert len(lines) == 6 and sum("copy-the-teacher" in line for line in lines) == 3
    assert all(len(line.split(":")[-1].split()) == 3 for line in lines)  # 2 sessions and the validation


@pytest.mark.slow
def test_read_results_example(tmp_path):
    (tmp_path / "tiny.yaml").write_text(TINY)
    r = _run("-m", "liftjax.cli", "sweep", "tiny.yaml", "--out", "runs/tiny", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = _run(str(ROOT / "examples" / "read_results.py"), "runs/tiny", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "copy_teacher" in r.stdout and "lift" in r.stdout and "1.0" in r.stdout
