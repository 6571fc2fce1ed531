"""A synthetic MAD-shaped dataset, used only when no dataset path is configured.

Each synthetic person mixes the 3 DOF into the 8 channels with non-negative weights (one
muscle pattern per movement direction): a pattern shared by everyone, perturbed per person
(log-normal gains, std 0.4 in log space: inter-user variability that fine-tuning can correct),
on top of a resting level, with multiplicative log-normal noise per window: MAV magnitudes like
the real armband's (rest ~0.01, active ~0.05-0.35). Window counts per class match a MAD
pre-training person (4 repetitions of ~17).
"""

from __future__ import annotations

import numpy as np

from liftjax.emg.dataset import CLASS_DIRECTIONS, N_CHANNELS, N_CLASSES, EMGData, Person

SOURCE = "synthetic (no EMG dataset configured)"
WINDOWS_PER_CLASS = 68
PEOPLE = [f"pretrain/Synth{i}" for i in range(10)] + [f"eval/Synth{i}" for i in range(4)]


PERSON_SPREAD = 0.4


def shared_patterns(seed: int = 0) -> np.ndarray:
    """(6 directions, 8 channels): each movement activates a few channels strongly."""
    return np.random.default_rng(seed).gamma(0.6, 0.12, (6, N_CHANNELS))


def synthetic_person(name: str, seed: int, base: np.ndarray | None = None) -> Person:
    rng = np.random.default_rng(seed)
    base = shared_patterns() if base is None else base
    rest = rng.uniform(0.005, 0.02, N_CHANNELS)
    patterns = base * rng.lognormal(0.0, PERSON_SPREAD, base.shape)
    feats, labels = [], []
    for c in range(N_CLASSES):
        d = CLASS_DIRECTIONS[c]
        drive = np.concatenate([np.maximum(d, 0), np.maximum(-d, 0)]) @ patterns
        level = rest + drive
        noise = rng.lognormal(0.0, 0.25, (WINDOWS_PER_CLASS, N_CHANNELS))
        feats.append((level * noise).clip(0, 1).astype(np.float32))
        labels.append(np.full(WINDOWS_PER_CLASS, c, np.int32))
    return Person(name, np.concatenate(feats), np.concatenate(labels))


def load(seed: int = 0) -> EMGData:
    base = shared_patterns(seed)
    people = {n: synthetic_person(n, seed * 1000 + i + 1, base) for i, n in enumerate(PEOPLE)}
    return EMGData(people, source=SOURCE, synthetic=True)
