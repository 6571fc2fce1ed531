"""EMG loading, features, augmentation and the simulator (issue: EMG data)."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from liftjax import emg
from liftjax.emg import dataset, pretraining_set
from liftjax.emg.simulator import EPSILON, neighbour_weights
from liftjax.errors import UserError

MAD = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "MyoArmbandDataset"
needs_mad = pytest.mark.skipif(not MAD.is_dir(), reason=f"Myo Armband Dataset not at {MAD}")
KEY = jax.random.PRNGKey(0)


@pytest.fixture(scope="module")
def mad():
    return emg.load(MAD)


def numpy_mav(path: Path) -> np.ndarray:
    """Independent reference: scale with np.interp as the original, loop over windows.

    (libemg's FeatureExtractor, which the original used, requires numpy < 2 and cannot be
    installed beside this project's JAX stack, so this numpy computation stands in for it.)"""
    x = np.interp(np.fromfile(path, np.int16).reshape(-1, 8).astype(np.float64), (-128, 127), (-1, 1))
    return np.array([np.abs(x[s : s + 200]).mean(0) for s in range(0, len(x) - 199, 50)])


@needs_mad
def test_counts_and_windowing(mad):
    assert len(mad.people) == 40 and not mad.synthetic
    p = mad.people["pretrain/Female0"]
    files = sorted((MAD / "PreTrainingDataset/Female0/training0").glob("classe_*.dat"))
    per_file = [(np.fromfile(f, np.int16).size // 8 - 200) // 50 + 1 for f in files]
    assert len(p.labels) == sum(per_file)  # windows never span two files
    e = mad.people["eval/Male3"]  # three sessions: training0, Test0, Test1
    n_eval = sum(
        (np.fromfile(f, np.int16).size // 8 - 200) // 50 + 1
        for s in ("training0", "Test0", "Test1")
        for f in (MAD / "EvaluationDataset/Male3" / s).glob("classe_*.dat")
    )
    assert len(e.labels) == n_eval
    info = mad.info()
    assert info["total_windows"] == sum(v["windows"] for v in info["people"].values())


@needs_mad
def test_features_match_numpy(mad):
    p = mad.people["pretrain/Male4"]
    folder = MAD / "PreTrainingDataset/Male4/training0"
    files = sorted(folder.glob("classe_*.dat"), key=lambda f: int(f.stem.split("_")[1]))
    ref = np.concatenate([numpy_mav(f) for f in files])
    np.testing.assert_allclose(p.features, ref, rtol=1e-5, atol=1e-6)
    assert p.features.shape[1] == 8 and p.features.min() >= 0 and p.features.max() <= 1


@needs_mad
def test_labels(mad):
    p = mad.people["pretrain/Female0"]
    folder = MAD / "PreTrainingDataset/Female0/training0"
    files = sorted(folder.glob("classe_*.dat"), key=lambda f: int(f.stem.split("_")[1]))
    expect = np.concatenate([np.full(len(numpy_mav(f)), int(f.stem.split("_")[1]) % 7) for f in files])
    np.testing.assert_array_equal(p.labels, expect)
    np.testing.assert_allclose(p.actions[p.labels == 2], np.tile([0, 0.8, 0], (np.sum(p.labels == 2), 1)))
    np.testing.assert_allclose(p.actions[p.labels == 6], np.tile([0, 0, -0.8], (np.sum(p.labels == 6), 1)))
    # rest is quieter than movement on average
    assert p.features[p.labels == 0].mean() < p.features[p.labels != 0].mean() / 3


def _fake_mad(tmp_path, n_samples=400, bad=None):
    folder = tmp_path / "MAD" / "PreTrainingDataset" / "P0" / "training0"
    folder.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i in range(7):
        n = 100 if bad == "short" and i == 3 else n_samples
        rng.integers(-128, 128, (n, 8)).astype("<i2").tofile(folder / f"classe_{i}.dat")
    if bad == "size":
        (folder / "classe_1.dat").write_bytes(b"\x00" * 17)
    return tmp_path / "MAD"


def test_error_cases(tmp_path):
    with pytest.raises(UserError, match="folder not found: .*nowhere"):
        emg.load(tmp_path / "nowhere")
    root = _fake_mad(tmp_path / "a")
    data = emg.load(root)
    assert data.info()["people"]["pretrain/P0"]["windows"] == 7 * 5
    with pytest.raises(UserError, match="'eval/Nobody' not found"):
        dataset.load(root, ["eval/Nobody"])
    with pytest.raises(UserError, match="'pretrain/Ghost' not found"):
        data.select(["pretrain/Ghost"])
    with pytest.raises(UserError, match=r"classe_1\.dat: size 17 bytes is not a multiple of 16"):
        emg.load(_fake_mad(tmp_path / "b", bad="size"))
    with pytest.raises(UserError, match="'ulnar deviation' has no windows"):
        emg.load(_fake_mad(tmp_path / "c", bad="short"))


def test_cli_errors_exit_2(tmp_path, capsys):
    from liftjax.cli import main

    assert main(["data", "info", "--data", str(tmp_path / "missing")]) == 2
    assert "missing" in capsys.readouterr().err


def test_interpolation_at_class_actions_returns_recordings():
    person = emg.synthetic.synthetic_person("pretrain/S", 1)
    bank = emg.feature_bank(person)
    for c in range(7):
        actions = jnp.tile(jnp.asarray(emg.CLASS_ACTIONS[c]), (50, 1))
        x = np.asarray(emg.simulate(jax.random.PRNGKey(c), bank, actions))
        recs = person.features[person.labels == c]
        # every simulated vector is (to the 1e-5 weight of the others) one of class c's windows
        dist = np.abs(x[:, None, :] - recs[None]).max(-1).min(-1)
        assert dist.max() < 1e-4 * 0.5 + 1e-5


def test_interpolation_weights_between_classes():
    a = jnp.array([[0.4, 0.2, 0.0]])
    classes, w = neighbour_weights(a)
    d = np.linalg.norm(np.asarray(a)[0] - emg.CLASS_ACTIONS, axis=1)
    nearest = np.argsort(d)[:3]
    assert set(np.asarray(classes[0]).tolist()) == set(nearest.tolist())
    expect = 1 / (d[np.asarray(classes[0])] + EPSILON)
    np.testing.assert_allclose(w[0], expect / expect.sum(), rtol=1e-5)
    # and the feature is that weighted sum of one recording per neighbour class
    person = emg.synthetic.synthetic_person("pretrain/S", 2)
    bank = emg.FeatureBank(
        jnp.asarray(np.stack([np.full((3, 8), c, np.float32) for c in range(7)])), jnp.full((7,), 3, jnp.int32)
    )
    x = emg.simulate(KEY, bank, a)
    np.testing.assert_allclose(x[0], np.full(8, float((w[0] * classes[0]).sum())), rtol=1e-5)
    del person


def test_simulator_vmaps_over_users():
    people = [emg.synthetic.synthetic_person(f"eval/S{i}", i) for i in range(3)]
    banks = emg.stack_banks([emg.feature_bank(p, n_max=80) for p in people])
    actions = jax.random.uniform(KEY, (3, 100, 3), minval=-1, maxval=1)
    keys = jax.random.split(KEY, 3)
    batched = jax.jit(jax.vmap(emg.simulate))(keys, banks, actions)
    for i in range(3):
        single = emg.simulate(keys[i], emg.feature_bank(people[i], n_max=80), actions[i])
        np.testing.assert_allclose(batched[i], single, rtol=1e-6)
    assert batched.shape == (3, 100, 8)


def test_synthetic_dataset_and_pretraining_set():
    data = emg.load(None)
    assert data.synthetic and "synthetic" in data.source
    split = pretraining_set.default_split(data)
    assert split.target not in split.train and len(split.validation) == 3
    assert not set(split.validation) & set(split.train)
    s = pretraining_set.build(KEY, data, split, n_augment=100)
    n_train = sum(len(data.people[n].labels) + 100 for n in split.train)
    assert s.counts()["train"] == n_train and s.synthetic
    np.testing.assert_allclose(s.normalizer(s.train_x).mean(0), 0, atol=1e-4)
    assert np.abs(s.train_y).max() <= 1.0


@needs_mad
def test_real_pretraining_set_counts(mad):
    split = pretraining_set.default_split(mad)
    assert split.target == "eval/Female0" and split.validation == ["eval/Male13", "eval/Male14", "eval/Male15"]
    s = pretraining_set.build(KEY, mad, split)
    n = {
        k: sum(len(mad.people[p].labels) + 1000 for p in v)
        for k, v in (("train", split.train), ("validation", split.validation))
    }
    assert s.counts()["train"] == n["train"] and s.counts()["validation"] == n["validation"]


def test_people_by_name_join_both_sub_datasets_recordings():
    """people: names (the original's load_all_mad_datasets): a name's recordings in both
    sub-datasets are one person, under its evaluation name, pre-training rows first; a name in one
    sub-dataset only keeps its own; recordings leaves the data as it is; a bad rule is named."""
    data = emg.load(None)
    joined = dataset.people(data, "names")
    assert dataset.people(data, "recordings") is data
    pre, ev, both = data.people["pretrain/Synth0"], data.people["eval/Synth0"], joined.people["eval/Synth0"]
    assert "pretrain/Synth0" not in joined.people and both.name == "eval/Synth0"
    np.testing.assert_array_equal(both.features, np.concatenate([pre.features, ev.features]))
    np.testing.assert_array_equal(both.labels, np.concatenate([pre.labels, ev.labels]))
    np.testing.assert_array_equal(joined.people["pretrain/Synth9"].features, data.people["pretrain/Synth9"].features)
    assert len(joined.people) == len({n.partition("/")[2] for n in data.people})
    with pytest.raises(UserError, match="people 'all' is not one of recordings, names"):
        dataset.people(data, "all")
