"""The target person as a traced axis (split: shared): padded banks, one program for many people,
and the people a split lets a sweep evaluate on."""

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest
from conftest import TINY

from liftjax import emg
from liftjax.cli import main
from liftjax.emg import pretraining_set
from liftjax.emg.dataset import EMGData, Person
from liftjax.lift.finetune import SimUser

ROOT = Path(__file__).resolve().parents[1]
KEY = jax.random.PRNGKey(0)
SWEEP = TINY.replace("program: train.py\nmetric: {name: mae}\n", "").replace(
    "  seed: {values: [1, 2]}\n",
    "  split: {value: shared}\n  data: {value: DATA}\n  seed: {values: [1]}\n  target: TARGET\n",
)


def _uneven_people() -> EMGData:
    """The synthetic stand-in with eval/Synth2 keeping only every third window: banks of unequal size."""
    data = emg.load(None)
    p = data.people["eval/Synth2"]
    people = dict(data.people, **{"eval/Synth2": Person(p.name, p.features[::3], p.labels[::3])})
    return EMGData(people, "synthetic, eval/Synth2 thinned", synthetic=True)


@pytest.fixture(scope="module")
def uneven(tmp_path_factory):
    return emg.dataset.export(_uneven_people(), tmp_path_factory.mktemp("data") / "uneven.npz")


def test_shared_split_never_pretrains_or_validates_on_an_evaluation_person():
    data = emg.load(None)
    split = pretraining_set.default_split(data, rule="shared")
    assert split.target is None and len(split.validation) == 3
    assert not any(n.startswith("eval/") for n in split.train + split.validation)
    assert not set(split.train) & set(split.validation)
    assert pretraining_set.targets(data, "shared") == [n for n in data.people if n.startswith("eval/")]


def test_a_padded_bank_never_yields_a_padded_row():
    """Two people's banks stacked to one shape, the padding set to NaN: no draw through a user's
    `person` index touches it (every simulated feature is finite), and each person's draws are the
    ones its own unpadded bank gives."""
    data = _uneven_people()
    people = [data.people["eval/Synth1"], data.people["eval/Synth2"]]
    n_max = max(max(p.windows_per_class()) for p in people)
    stacked = emg.stack_banks([emg.feature_bank(p, n_max) for p in people])
    counts = np.asarray(stacked.counts)
    assert counts[1].max() < n_max  # eval/Synth2 is padded
    rows = np.arange(n_max)[None, None, :, None]
    poisoned = stacked.replace(features=jnp.where(rows < counts[:, :, None, None], stacked.features, jnp.nan))
    actions = jax.random.uniform(KEY, (4000, 3), minval=-1, maxval=1)

    def draw(person, key):
        return emg.simulate(key, SimUser(bank=poisoned, person=person).own_bank(), actions)

    keys = jax.random.split(KEY, 8)
    for person in (0, 1):
        x = jax.jit(jax.vmap(draw, in_axes=(None, 0)))(person, keys)
        assert bool(jnp.all(jnp.isfinite(x))), f"person {person} drew a padded row"
        own = emg.simulate(keys[0], emg.feature_bank(people[person]), actions)
        np.testing.assert_array_equal(np.asarray(x[0]), np.asarray(own))


@pytest.mark.slow
def test_a_grid_over_two_people_equals_the_two_single_person_runs(uneven, tmp_path, capsys):
    """One program over two target people (one of them with a padded bank), cell for cell equal to
    two runs with one target each; the chunks mix the people."""
    runs = {}
    for name, target in (
        ("grid", "{values: [eval/Synth1, eval/Synth2]}"),
        ("one", "{value: eval/Synth1}"),
        ("two", "{value: eval/Synth2}"),
    ):
        path = tmp_path / f"{name}.yaml"
        path.write_text(SWEEP.replace("DATA", str(uneven)).replace("TARGET", target))
        out = tmp_path / name
        assert main(["sweep", str(path), "--out", str(out), "--chunk", "2"]) == 0, capsys.readouterr().err
        runs[name] = out
    plan = json.loads((runs["grid"] / "run.json").read_text())
    assert len(plan["programs"]) == 1 and plan["programs"][0]["targets"] == ["eval/Synth1", "eval/Synth2"]
    grid = pd.read_csv(runs["grid"] / "results.csv")
    assert "target" in grid.columns and grid["cell"].nunique() == 4
    # one pre-training, shared: the same cache hash in every run
    assert {p.name for r in runs.values() for p in (r / "pretrained").iterdir()} == {
        p.name for p in (runs["one"] / "pretrained").iterdir()
    }
    num = [c for c in grid.select_dtypes("number").columns if c != "cell"]
    for name, person in (("one", "eval/Synth1"), ("two", "eval/Synth2")):
        single = pd.read_csv(runs[name] / "results.csv")
        part = grid[grid["target"] == person].reset_index(drop=True)
        assert len(part) == len(single)
        pd.testing.assert_frame_equal(part[num], single[num], check_exact=True)


def test_target_all_and_bad_people_are_checked_before_anything_runs(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["config", "split=shared", "target=all", "--json"]) == 0
    targets = json.loads(capsys.readouterr().out)["keys"]["target"]["values"]
    assert targets == [f"eval/Synth{i}" for i in range(4)]
    for bad in ("eval/Nobody", "pretrain/Synth0"):  # unknown; a pre-training person under split: shared
        assert (
            main(["sweep", str(ROOT / "sweeps" / "smoke.yaml"), "split=shared", f"target={bad}", "--out", str(out)])
            == 2
        )
        err = capsys.readouterr().err
        assert f"target {bad!r}" in err, err
        assert "valid: eval/Synth0, eval/Synth1, eval/Synth2, eval/Synth3 (or all)" in err
        assert not out.exists()


def test_a_null_target_is_the_splits_default_person_wherever_it_comes_in_the_program():
    """Under split: shared, `target: null` is the first valid person (eval/Synth0) even in a program
    whose first cell names another, and each cell draws from its own person's bank."""
    from liftjax.sweep import programs, schema

    cells = [schema.resolve({"split": "shared", "target": t, "hidden": [16]}) for t in ("eval/Synth2", None)]
    (prog,) = programs.plan(cells)
    prepared = programs.prepare(prog, cells)
    _, user, _ = prepared.inputs
    assert prepared.people == ["eval/Synth2", "eval/Synth0"]
    assert user.person.tolist() == [0, 1] and prepared.bank.features.shape[0] == 2
