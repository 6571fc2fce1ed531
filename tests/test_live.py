"""The live decoder over Lab Streaming Layer, on this machine only (loopback): windowing as
training does, a replay and a decoder in one process and in two, and bad streams."""

from liftjax.live import stream

stream.local_only()  # before pylsl loads: discovery stays on this machine

import re  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from liftjax import emg  # noqa: E402
from liftjax.cli import main  # noqa: E402
from liftjax.emg import dataset  # noqa: E402
from liftjax.errors import UserError  # noqa: E402
from liftjax.lift.decoder import Decoder  # noqa: E402
from liftjax.lift.losses import LossConfig  # noqa: E402
from liftjax.lift.networks import init_params  # noqa: E402
from liftjax.live import decoding  # noqa: E402
from liftjax.sweep import decoders  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
LOSS = LossConfig(hidden=(16,))


@pytest.fixture(scope="module")
def mad(tmp_path_factory):
    """A tiny raw MAD folder: one evaluation person, 7 recordings of 300 samples."""
    root = tmp_path_factory.mktemp("mad")
    rng = np.random.default_rng(0)
    folder = root / "EvaluationDataset" / "E0" / "training0"
    folder.mkdir(parents=True)
    for i in range(7):
        rng.integers(-128, 128, (300, 8)).astype("<i2").tofile(folder / f"classe_{i}.dat")
    return root


@pytest.fixture(scope="module")
def decoder():
    norm = emg.Normalizer(np.full(8, 0.5, np.float32), np.full(8, 0.2, np.float32))
    return Decoder(init_params(jax.random.PRNGKey(0), LOSS), norm, LOSS, {"checkpoint": "random"})


def _stream_of(mad) -> np.ndarray:
    return np.concatenate([raw for _, raw in stream.recordings(mad, "eval/E0")])


def test_windows_of_a_stream_in_any_chunks_are_the_recordings_windows():
    raw = np.random.default_rng(1).integers(-128, 128, (1234, 8)).astype(np.float32)
    want = dataset.mav_windows(dataset.to_unit(raw))
    w, got, ends, i = stream.Windower(), [], [], 0
    for size in np.random.default_rng(2).integers(1, 120, 100):
        feats, stamps = w.push(raw[i : i + size], np.arange(i, min(i + size, len(raw))))
        got.append(feats), ends.append(stamps)
        i += size
    np.testing.assert_allclose(np.concatenate(got), want, atol=1e-6)
    np.testing.assert_array_equal(np.concatenate(ends), dataset.WINDOW - 1 + dataset.HOP * np.arange(len(want)))


def test_a_replay_decoded_live_gives_the_offline_decoders_actions(mad, decoder):
    """Replay and live decoder in one process: every window of the stream, decoded as the offline
    decoder decodes the same windows, published within a bounded latency."""
    replay = threading.Thread(target=stream.replay, args=(mad, "eval/E0", "t-one", 8.0), daemon=True)
    replay.start()
    res = decoding.decode_stream(decoder, "t-one", stall=1.0, timeout=5)
    replay.join()
    want = dataset.mav_windows(dataset.to_unit(_stream_of(mad)))
    assert res["stalled"] and len(res["actions"]) == len(want)
    np.testing.assert_allclose(res["features"], want, atol=1e-6)  # float32 sums against the recordings' float64
    np.testing.assert_allclose(res["actions"], decoder(res["features"]), atol=1e-6)
    np.testing.assert_allclose(res["actions"], decoder(want), atol=1e-5)
    assert 0 < np.percentile(res["latency_s"], 50) < 0.5


def test_live_run_and_replay_as_two_processes(mad, decoder, tmp_path, capsys):
    """`liftjax live replay` in one process, `liftjax live run` in this one, with a decoder a
    pre-training checkpoint holds; the record holds every window, and a stream that stops ends the
    run with exit 1 and its record written."""
    from liftjax.lift import checkpoint, pretraining

    ckpt = tmp_path / "pre"
    checkpoint.save(
        ckpt,
        pretraining.Pretrained(
            decoder.params, decoder.normalizer, {"loss": pretraining.loss_meta(LOSS), "data": "x", "best_val_mae": 0.0}
        ),
    )
    cmd = [sys.executable, "-m", "liftjax.cli", "live", "replay", "--data", str(mad), "--person", "eval/E0"]
    proc = subprocess.Popen([*cmd, "--stream", "t-two", "--speed", "8"], cwd=ROOT)
    record = tmp_path / "live.npz"
    code = main(["live", "run", str(ckpt), "--stream", "t-two", "--stall", "1", "--record", str(record), "--json"])
    proc.wait(30)
    assert code == 1 and "sent nothing for 1 s" in capsys.readouterr().err
    with np.load(record) as r:
        want = dataset.mav_windows(dataset.to_unit(_stream_of(mad)))
        np.testing.assert_allclose(r["actions"], decoder(want), atol=1e-5)


def test_a_replay_names_its_channels_and_units_in_the_stream_description(mad):
    """The replay's EMG outlet and its labels outlet, as a reader on the network sees them: each
    channel's label, unit and type in XDF's channels/channel layout."""
    lsl = stream.pylsl()
    replay = threading.Thread(target=stream.replay, args=(mad, "eval/E0", "t-desc", 8.0), daemon=True)
    replay.start()
    seen = {}
    for name in ("t-desc", "t-desc-labels"):
        inlet = lsl.StreamInlet(lsl.resolve_byprop("name", name, 1, 5)[0])
        ch, labels = inlet.info(timeout=5).desc().child("channels").child("channel"), []
        while not ch.empty():
            labels.append((ch.child_value("label"), ch.child_value("unit"), ch.child_value("type")))
            ch = ch.next_sibling()
        seen[name] = labels
        inlet.open_stream(timeout=5)
    replay.join()
    assert seen["t-desc"] == [(f"EMG{i}", "Myo raw units [-128, 127]", "EMG") for i in range(1, 9)]
    assert [label for label, _, _ in seen["t-desc-labels"]] == ["class"]


def test_a_decoders_pretraining_data_is_known_and_synthetic_named():
    norm = emg.Normalizer(np.zeros(8, np.float32), np.ones(8, np.float32))
    made = lambda meta: Decoder({}, norm, LOSS, {"checkpoint": "c", **meta})  # noqa: E731
    assert made({"synthetic": True, "data": "synthetic (no EMG dataset configured)"}).pretrained_on == "synthetic"
    assert made({"synthetic": False, "data": "/d/MAD"}).pretrained_on == "/d/MAD"
    assert made({"config": {"data": None}}).pretrained_on == "synthetic"
    assert made({"config": {"data": "/d/MAD"}}).warn_if_synthetic("x") is None
    assert "c was pre-trained on synthetic EMG" in made({"config": {"data": None}}).warn_if_synthetic("the stream 's'")


def test_bad_streams_and_a_decoder_of_another_size_are_refused(decoder, tmp_path):
    lsl = stream.pylsl()
    four = lsl.StreamOutlet(lsl.StreamInfo("t-four", "EMG", 4, 200, lsl.cf_float32, "t-four"))
    slow = lsl.StreamOutlet(lsl.StreamInfo("t-slow", "EMG", 8, 100, lsl.cf_float32, "t-slow"))
    with pytest.raises(UserError, match="has 4 channels"):
        decoding.open_inlet("t-four", 5)
    with pytest.raises(UserError, match="runs at 100 Hz"):
        decoding.open_inlet("t-slow", 5)
    with pytest.raises(UserError, match="no LSL stream named 't-none'"):
        decoding.open_inlet("t-none", 0.5)
    del four, slow
    path = decoders.chunk_path(tmp_path, 0, 0)
    params = jax.tree_util.tree_map(lambda a: np.asarray(a)[None, None], decoder.params)
    decoders.save_chunk(path, [0], [{"noise": 0.0}], params, [decoder.normalizer], [0], LossConfig(hidden=(32,)))
    with pytest.raises(UserError, match="cannot restore"):
        decoders.load(tmp_path, 0)
    assert (path / "meta.json").is_file()  # nothing lost


@pytest.mark.slow
def test_session_updates_between_blocks_swap_the_decoder_and_save_each_version(mad, tmp_path, capsys):
    """`--session-samples 15` on a stream of 39 windows: two LIFT session updates, each swapped in
    while the stream goes on (each window decoded by the version then in use, as that version's
    saved checkpoint decodes it), every version saved and loadable."""
    from conftest import TINY

    (tmp_path / "tiny.yaml").write_text(TINY)
    out = tmp_path / "run"
    assert main(["sweep", str(tmp_path / "tiny.yaml"), "--out", str(out), "--save", "last-decoders"]) == 0
    cmd = [sys.executable, "-m", "liftjax.cli", "live", "replay", "--data", str(mad), "--person", "eval/E0"]
    proc = subprocess.Popen([*cmd, "--stream", "t-sessions", "--speed", "4"], cwd=ROOT)
    record, versions = tmp_path / "live.npz", tmp_path / "versions"
    argv = ["live", "run", str(out), "--cell", "1", "--stream", "t-sessions", "--stall", "1", "--record", str(record)]
    code = main([*argv, "--session-samples", "15", "--save-dir", str(versions)])
    proc.wait(30)
    said = capsys.readouterr()
    assert code == 1 and "session update 2: " in said.err
    assert "pre-trained on synthetic EMG" in said.err  # the tiny sweep's decoder, on a recorded stream
    assert re.search(r"windows_per_s: \d+\.\d{3}\n", said.out)  # the summary rounded
    saved = [decoders.open_decoder(versions / f"version_{k}") for k in range(3)]
    assert saved[0].meta["config"]["noise"] == 1.0 and saved[2].meta["live_version"] == 2
    with np.load(record) as r:
        assert len(r["actions"]) == len(dataset.mav_windows(dataset.to_unit(_stream_of(mad))))
        assert r["version"][0] == 0 and r["version"][-1] >= 1 and (np.diff(r["version"]) >= 0).all()
        for k in np.unique(r["version"]):
            mine = r["version"] == k
            np.testing.assert_allclose(r["actions"][mine], saved[k](r["features"][mine]), atol=1e-6)
        assert not np.allclose(saved[0](r["features"]), saved[2](r["features"]))
