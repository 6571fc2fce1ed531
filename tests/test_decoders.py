"""Saved fine-tuned decoders: `liftjax sweep --save decoders`, `api.load_decoder`, `api.evaluate`,
`liftjax decode`, and their resume."""

import shutil

import numpy as np
import pandas as pd
import pytest

from liftjax import api, emg
from liftjax.cli import main
from liftjax.errors import UserError


@pytest.fixture(scope="module")
def saved(tiny_saved):
    """TINY run with every session's decoders saved, two chunks of two cells (conftest's)."""
    return tiny_saved[:2]


@pytest.mark.slow
def test_a_saved_decoder_reproduces_its_cells_validation(saved):
    """Reloaded, the last session's decoder rolled out with the cell's user and key gives the
    cell's validation MAE and reward in results.csv; every session is kept, and they differ."""
    _, out = saved
    val = pd.read_csv(out / "results.csv").query("session == 'val'").set_index("cell")
    for cell in (0, 3):
        stats = api.evaluate(out, cell=cell)
        assert stats["mae"] == pytest.approx(val.loc[cell, "mae"], abs=1e-5)
        assert stats["reward"] == pytest.approx(val.loc[cell, "reward"], abs=1e-5)
    last, first = api.load_decoder(out, cell=3), api.load_decoder(out, cell=3, session=0)
    assert (last.meta["session"], first.meta["session"]) == (1, 0)
    assert last.meta["config"]["noise"] == 1.0 and last.meta["config"]["seed"] == 2
    x = emg.load().people["eval/Synth0"].features[:5]
    assert last(x).shape == (5, 3) and np.abs(last(x)).max() <= 1.0
    assert not np.allclose(last(x), first(x))
    mode = np.tanh(last.distribution(x).distribution.loc)  # the squashed Normal's mode
    np.testing.assert_allclose(last(x), mode, atol=1e-6)
    with pytest.raises(UserError, match="session 4 is not saved"):
        api.load_decoder(out, cell=3, session=4)
    with pytest.raises(UserError, match="cell 9: no saved decoder"):
        api.load_decoder(out, cell=9)


@pytest.mark.slow
def test_decode_writes_the_decoders_actions_and_their_mae(saved, capsys):
    root, out = saved
    person = emg.load().people["eval/Synth0"]
    rows = np.concatenate([person.features, person.actions], axis=1)[:40]
    csv = root / "features.csv"
    np.savetxt(csv, rows, delimiter=",", header=",".join([f"x{i}" for i in range(8)] + ["y0", "y1", "y2"]))
    assert main(["decode", str(out), "--cell", "1", "--data", str(csv), "--out", str(root / "actions.csv")]) == 0
    actions = pd.read_csv(root / "actions.csv")
    expected = api.load_decoder(out, cell=1)(rows[:, :8])
    np.testing.assert_allclose(actions[["a0", "a1", "a2"]].to_numpy(), expected, atol=1e-6)
    mae = float(np.mean(np.abs(expected - rows[:, 8:])))
    assert f"MAE against the labels {mae:.5f}" in capsys.readouterr().err
    assert main(["decode", str(out), "--cell", "1", "--data", "synthetic", "--person", "eval/Synth0"]) == 0
    assert "476 rows decoded" in capsys.readouterr().err
    pretrained = next((out / "pretrained").iterdir())
    assert main(["decode", str(pretrained), "--data", str(csv)]) == 0
    nan = rows[:12, :8].copy()
    nan[[3, 7], 2] = [np.nan, np.inf]
    np.save(root / "nan.npy", nan)
    np.save(root / "wide.npy", rows[:4])
    for argv, message in (
        (["decode", str(out), "--cell", "1", "--data", str(root / "nan.npy")], "(NaN or inf) in row(s) 3, 7"),
        (["decode", str(out), "--cell", "1", "--data", str(root / "wide.npy")], "shape (rows, 8), got (4, 11)"),
        (["decode", str(out), "--data", str(csv)], "name the cell with --cell"),
        (["decode", str(out), "--cell", "1", "--data", str(root / "none.csv")], "no such file"),
        (["decode", str(out), "--cell", "1", "--data", str(root / "tiny.yaml")], "expected a .npy, .npz or .csv"),
        (["decode", str(root), "--cell", "1", "--data", str(csv)], "neither a sweep folder"),
    ):
        assert main(argv) == 2, argv
        assert message in capsys.readouterr().err, argv


@pytest.mark.slow
def test_a_chunk_without_its_decoders_is_computed_again_and_a_damaged_one_is_named(saved, tmp_path, capsys):
    """A resume with --save finds a chunk whose decoders are missing (a kill between the two writes,
    or a first run without --save) and computes it again; results.csv stays the same. A damaged
    decoder checkpoint is a UserError naming it."""
    root, out = saved
    run = tmp_path / "run"
    shutil.copytree(out, run)
    shutil.rmtree(run / "decoders" / "p0_c1")
    before = pd.read_csv(run / "results.csv")
    assert main(["sweep", str(root / "tiny.yaml"), "--out", str(run), "--chunk", "2", "--save", "decoders"]) == 0
    captured = capsys.readouterr()
    assert "no saved decoders in" in captured.out + captured.err
    pd.testing.assert_frame_equal(pd.read_csv(run / "results.csv"), before)
    for cell in (2, 3):
        np.testing.assert_allclose(
            api.load_decoder(run, cell=cell).params["decoder"]["params"]["mlp"]["out"]["kernel"],
            api.load_decoder(out, cell=cell).params["decoder"]["params"]["mlp"]["out"]["kernel"],
            atol=1e-6,
        )
    for f in (run / "decoders" / "p0_c0" / "params").rglob("*"):
        if f.is_file() and f.stat().st_size > 0:
            f.write_bytes(b"\x00garbage" * 8)
    with pytest.raises(UserError, match="p0_c0"):
        api.load_decoder(run, cell=0)
