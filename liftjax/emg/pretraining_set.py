"""The pre-training set: recorded windows plus KNN augmentations per person, split by person.

The target user (whose recordings simulate the new user in fine-tuning) is held out
entirely; validation people are held out from training; the feature normaliser's mean and
std come from the training set only. Two rules split the people (`SPLITS`):

- "target": the target (default the first evaluation person) is held out; validation: the last 3
  other evaluation people; everyone else, the other evaluation people included, trains. The split
  depends on the target, so every target needs its own pre-training.
- "shared": no evaluation person pre-trains or validates: validation is the last 3 pre-training
  people, the other pre-training people train. The split is the same for every target, so any
  evaluation person can be the target of one shared pre-training.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from liftjax.emg.dataset import EMGData
from liftjax.emg.simulator import augment, feature_bank
from liftjax.errors import UserError

N_AUGMENT = 1000
N_VALIDATION = 3
SPLITS = ("target", "shared")
# The original code's validation people (its BaseConfig.val_people, Male8 and Female4, by name;
# `preset: original`). The synthetic stand-in has no such people: there the rule's own stand in.
ORIGINAL_VALIDATION = ("eval/Male8", "pretrain/Female4")


@dataclasses.dataclass(frozen=True)
class Normalizer:
    """Per-channel standardisation of MAV features: (x - mean) / std."""

    mean: np.ndarray
    std: np.ndarray

    def __call__(self, x):
        return (x - self.mean) / self.std

    @classmethod
    def fit(cls, x: np.ndarray) -> "Normalizer":
        return cls(x.mean(0).astype(np.float32), np.maximum(x.std(0), 1e-6).astype(np.float32))


@dataclasses.dataclass(frozen=True)
class Split:
    target: str | None  # None: the "shared" rule's split, which no target enters
    validation: list[str]
    train: list[str]


@dataclasses.dataclass(frozen=True)
class PretrainingSet:
    """Raw (unnormalised) features and action labels, with the split and the normaliser."""

    split: Split
    train_x: np.ndarray
    train_y: np.ndarray
    val_x: np.ndarray
    val_y: np.ndarray
    normalizer: Normalizer
    synthetic: bool

    def counts(self) -> dict:
        return {"train": len(self.train_x), "validation": len(self.val_x), "total": len(self.train_x) + len(self.val_x)}


def _evaluation_people(data: EMGData, need: str) -> list[str]:
    evals = [n for n in data.people if n.startswith("eval/")]
    if not evals:
        raise UserError(
            f"{data.source} has no evaluation people (EvaluationDataset/), where {need} come from; add it, "
            f"or name them from: {', '.join(data.people)}"
        )
    return evals


def default_split(
    data: EMGData, target: str | None = None, validation: list[str] | None = None, rule: str = "target"
) -> Split:
    """The people split by `rule` (module docstring); `validation` replaces the rule's validation
    people. Under "target", a dataset without evaluation people needs the target and validation
    named (the defaults would silently move them to pre-training people). Under "shared" the
    target is not part of the split (Split.target None; `targets` lists the people it may be)."""
    if rule not in SPLITS:
        raise UserError(f"split {rule!r} is not one of {', '.join(SPLITS)}")
    if data.synthetic and validation is not None and tuple(validation) == ORIGINAL_VALIDATION:
        validation = None
    names = list(data.people)
    if rule == "shared":
        pre = [n for n in names if not n.startswith("eval/")]
        validation = pre[-N_VALIDATION:] if validation is None else list(validation)
        data.select(validation)
        return Split(None, validation, [n for n in pre if n not in validation])
    if target is None or validation is None:
        evals = _evaluation_people(data, "the target and validation people")
    target = target or evals[0]
    data.select([target])
    if validation is None:
        validation = [n for n in evals if n != target][-N_VALIDATION:]
    data.select(validation)
    if target in validation:
        raise UserError(f"target {target!r} is also a validation person: choose other validation people")
    train = [n for n in names if n != target and n not in validation]
    return Split(target, list(validation), train)


def targets(data: EMGData, rule: str = "target", validation: list[str] | None = None) -> list[str]:
    """The people that may be the target under `rule` (what `target: all` stands for): the
    evaluation people that neither pre-train nor validate (under "target", every evaluation person
    not named in `validation`, each with a split of its own)."""
    evals = _evaluation_people(data, "the targets")
    held = set(default_split(data, None, validation, "shared").train) if rule == "shared" else set()
    return [n for n in evals if n not in held and n not in (validation or ())]


def _person_samples(key, person, n_augment, distribution):
    empty = (np.zeros((0, 8)), np.zeros((0, 3)))
    x, y = augment(key, feature_bank(person), n_augment, distribution) if n_augment else empty
    return (np.concatenate([person.features, np.asarray(x)]), np.concatenate([person.actions, np.asarray(y)]))


def train_rows(data: EMGData, split: Split, n_augment: int = N_AUGMENT) -> int:
    """Rows of `build`'s training set, counted without building it: each training person's
    recorded windows and n_augment augmentations."""
    return sum(len(data.people[n].features) + n_augment for n in split.train)


def build(
    key: jax.Array, data: EMGData, split: Split, n_augment: int = N_AUGMENT, distribution: str = "uniform"
) -> PretrainingSet:
    """The labelled set of a split: each person's recorded windows and n_augment augmentations
    (their actions drawn from `distribution`: simulator.augment), the normaliser fitted on train."""
    keys = dict(zip(data.people, jax.random.split(key, len(data.people))))

    def gather(names):
        parts = [_person_samples(keys[n], data.people[n], n_augment, distribution) for n in names]
        return (
            np.concatenate([p[0] for p in parts]).astype(np.float32),
            np.concatenate([p[1] for p in parts]).astype(np.float32),
        )

    train_x, train_y = gather(split.train)
    val_x, val_y = gather(split.validation)
    return PretrainingSet(split, train_x, train_y, val_x, val_y, Normalizer.fit(train_x), data.synthetic)
