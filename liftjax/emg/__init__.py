"""EMG data: the Myo Armband Dataset, MAV features, KNN augmentation and the EMG simulator."""

from __future__ import annotations

from pathlib import Path

from liftjax.emg import dataset, synthetic
from liftjax.emg.dataset import CLASS_ACTIONS, EMGData, Person
from liftjax.emg.pretraining_set import Normalizer, PretrainingSet, Split
from liftjax.emg.simulator import FeatureBank, augment, feature_bank, simulate, stack_banks


def load(path: str | Path | None = None) -> EMGData:
    """The MAD at `path`; with no path, the synthetic dataset (which says so in `.source`)."""
    return synthetic.load() if path is None else dataset.load(path)


__all__ = [
    "CLASS_ACTIONS",
    "EMGData",
    "FeatureBank",
    "Normalizer",
    "Person",
    "PretrainingSet",
    "Split",
    "augment",
    "feature_bank",
    "load",
    "simulate",
    "stack_banks",
]
