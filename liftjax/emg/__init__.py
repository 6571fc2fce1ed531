"""EMG data: the Myo Armband Dataset, MAV features, KNN augmentation and the EMG simulator.

Its names load on first use (liftjax/_lazy.py): importing `liftjax.emg.cli` imports no JAX."""

from __future__ import annotations

from pathlib import Path

from liftjax._lazy import exports

__getattr__ = exports(
    __name__,
    {
        "CLASS_ACTIONS": "dataset",
        "EMGData": "dataset",
        "Person": "dataset",
        "Normalizer": "pretraining_set",
        "PretrainingSet": "pretraining_set",
        "Split": "pretraining_set",
        "FeatureBank": "simulator",
        "augment": "simulator",
        "feature_bank": "simulator",
        "simulate": "simulator",
        "stack_banks": "simulator",
    },
)


def load(path: str | Path | None = None):
    """The MAD at `path` (an EMGData); with no path, the synthetic dataset (which says so in `.source`)."""
    from liftjax.emg import dataset, synthetic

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
