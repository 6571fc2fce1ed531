"""The Myo Armband Dataset (MAD): raw recordings -> 8-channel MAV features with 3-DOF labels.

Layout (see the dataset's README): <root>/PreTrainingDataset/<Person>/training0/classe_<i>.dat
and <root>/EvaluationDataset/<Person>/{training0,Test0,Test1}/classe_<i>.dat, each raw
little-endian int16 with 8 interleaved channels at 200 Hz; gesture class = i % 7.
People are addressed as "pretrain/<Person>" or "eval/<Person>". The two sub-datasets' people of one
name are different people; `by_name` joins them all the same, as the original code does.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np

from liftjax.errors import UserError

N_CHANNELS = 8
N_CLASSES = 7
WINDOW = 200  # samples (1 s at 200 Hz)
HOP = 50  # samples: windows overlap by 150
RECORDING_STRENGTH = 0.8
SUBSETS = {"pretrain": "PreTrainingDataset", "eval": "EvaluationDataset"}
CLASS_NAMES = (
    "neutral",
    "radial deviation",
    "wrist flexion",
    "ulnar deviation",
    "wrist extension",
    "hand close",
    "hand open",
)
# Class -> unit 3-DOF direction: radial/ulnar deviation = +-x, flexion/extension = +-y,
# hand close/open = +-z.
CLASS_DIRECTIONS = np.array(
    [[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float32
)
CLASS_ACTIONS = RECORDING_STRENGTH * CLASS_DIRECTIONS  # (7, 3)


@dataclasses.dataclass(frozen=True)
class Person:
    """One person's windows: features (n, 8) MAV in [0, 1], labels (n,) class ids."""

    name: str
    features: np.ndarray
    labels: np.ndarray

    @property
    def actions(self) -> np.ndarray:
        """(n, 3) continuous action label of each window."""
        return CLASS_ACTIONS[self.labels]

    def windows_per_class(self) -> list[int]:
        return np.bincount(self.labels, minlength=N_CLASSES).tolist()


@dataclasses.dataclass(frozen=True)
class EMGData:
    """People by name, where they came from, and whether they are synthetic."""

    people: dict[str, Person]
    source: str
    synthetic: bool = False

    def select(self, names: list[str]) -> list[Person]:
        missing = [n for n in names if n not in self.people]
        if missing:
            raise UserError(
                f"person {missing[0]!r} not found in {self.source}; known: {', '.join(sorted(self.people))}"
            )
        return [self.people[n] for n in names]

    def info(self) -> dict:
        people = {
            n: {"windows_per_class": p.windows_per_class(), "windows": len(p.labels)} for n, p in self.people.items()
        }
        return {
            "source": self.source,
            "synthetic": self.synthetic,
            "people": people,
            "total_windows": sum(v["windows"] for v in people.values()),
            "window": WINDOW,
            "hop": HOP,
            "feature": "MAV",
            "channels": N_CHANNELS,
        }


PEOPLE_RULES = ("recordings", "names")


def by_name(data: EMGData) -> EMGData:
    """The people as the original code (KilianFt/LIFT, `load_all_mad_datasets`) groups them: every
    recording under one name, in both sub-datasets, is one person (its "Female0" is the pre-training
    set's Female0 and the evaluation set's together). A joined person keeps the evaluation name
    where it has one ("eval/Female0" holds both), else its pre-training name; pre-training rows first."""
    groups: dict[str, list[Person]] = {}
    for n, p in data.people.items():
        groups.setdefault(n.partition("/")[2] or n, []).append(p)
    people = {}
    for parts in groups.values():
        names = [p.name for p in parts]
        name = next((n for n in names if n.startswith("eval/")), names[0])
        parts = sorted(parts, key=lambda p: not p.name.startswith("pretrain/"))
        people[name] = Person(
            name, np.concatenate([p.features for p in parts]), np.concatenate([p.labels for p in parts])
        )
    return EMGData(people, data.source, data.synthetic)


def people(data: EMGData, rule: str) -> EMGData:
    """The dataset's people under `rule`: "recordings" (each sub-dataset's person is one, liftjax's)
    or "names" (`by_name`, the original's)."""
    if rule not in PEOPLE_RULES:
        raise UserError(f"people {rule!r} is not one of {', '.join(PEOPLE_RULES)}")
    return data if rule == "recordings" else by_name(data)


def read_recording(path: Path) -> np.ndarray:
    """(samples, 8) float32 in [-1, 1] from one raw int16 file."""
    return to_unit(read_raw(path))


def to_unit(raw: np.ndarray) -> np.ndarray:
    """The armband's values [-128, 127] -> float32 in [-1, 1]."""
    return (np.asarray(raw, np.float32) + 128.0) / 255.0 * 2.0 - 1.0


def read_raw(path: Path) -> np.ndarray:
    """(samples, 8) int16 in the armband's [-128, 127] from one raw file (checked)."""
    size = path.stat().st_size
    if size == 0:
        raise UserError(f"{path}: the recording is empty (0 bytes): restore it from the dataset or remove its folder")
    if size % (2 * N_CHANNELS):
        raise UserError(f"{path}: size {size} bytes is not a multiple of 16 (8 int16 channels)")
    raw = np.fromfile(path, dtype="<i2").reshape(-1, N_CHANNELS)
    if raw.size and (raw.min() < -128 or raw.max() > 127):
        raise UserError(
            f"{path}: values from {raw.min()} to {raw.max()}, outside the Myo armband's [-128, 127]: "
            "not a Myo Armband Dataset recording (damaged?)"
        )
    return raw


def mav_windows(emg: np.ndarray, window: int = WINDOW, hop: int = HOP) -> np.ndarray:
    """Mean absolute value per channel of each window of one recording: (n_windows, 8)."""
    if len(emg) < window:
        return np.zeros((0, emg.shape[1]), np.float32)
    csum = np.concatenate([np.zeros((1, emg.shape[1])), np.cumsum(np.abs(emg), 0, dtype=np.float64)])
    starts = np.arange(0, len(emg) - window + 1, hop)
    return ((csum[starts + window] - csum[starts]) / window).astype(np.float32)


def _class_files(folder: Path) -> list[tuple[int, Path]]:
    files = []
    for f in folder.glob("classe_*.dat"):
        m = re.fullmatch(r"classe_(\d+)\.dat", f.name)
        if m:
            files.append((int(m.group(1)), f))
    return sorted(files)


def recordings(root: Path, name: str) -> list[tuple[int, Path]]:
    """A person's recordings in the dataset's order (sessions, then files): (class id, file)."""
    subset, _, person = name.partition("/")
    if subset not in SUBSETS or not person:
        raise UserError(f"person {name!r}: expected 'pretrain/<Person>' or 'eval/<Person>'")
    pdir = Path(root) / SUBSETS[subset] / person
    if not pdir.is_dir():
        raise UserError(f"person {name!r} not found: no folder {pdir}")
    files = [
        (index % N_CLASSES, f)
        for session in sorted(d for d in pdir.iterdir() if d.is_dir())
        for index, f in _class_files(session)
    ]
    if not files:
        raise UserError(f"person {name!r}: no classe_<i>.dat files under {pdir}")
    return files


def load_person(root: Path, name: str) -> Person:
    """All sessions of one person ("pretrain/Female0", "eval/Male3") as MAV windows."""
    files = recordings(root, name)
    feats, labels = [], []
    for label, f in files:
        w = mav_windows(read_recording(f))
        feats.append(w)
        labels.append(np.full(len(w), label, np.int32))
    p = Person(name, np.concatenate(feats), np.concatenate(labels))
    empty = [CLASS_NAMES[c] for c, n in enumerate(p.windows_per_class()) if n == 0]
    if empty:
        raise UserError(f"person {name!r} ({files[0][1].parents[1]}): class {empty[0]!r} has no windows")
    return p


def _natural(path: Path):
    """Sort key: Male2 before Male10."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name)]


def list_people(root: Path) -> list[str]:
    """Every person in the dataset at root, as "subset/Person" names."""
    root = Path(root)
    if not root.is_dir():
        raise UserError(f"EMG dataset folder not found: {root}")
    names = [
        f"{key}/{d.name}"
        for key, sub in SUBSETS.items()
        if (root / sub).is_dir()
        for d in sorted((root / sub).iterdir(), key=_natural)
        if d.is_dir()
    ]
    if not names:
        raise UserError(f"{root}: no PreTrainingDataset/ or EvaluationDataset/ people found")
    return names


def check(root: str | Path) -> None:
    """Fails (UserError naming the path) unless root is a MAD folder or a feature export."""
    root = Path(root).expanduser()
    if root.suffix == ".npz":
        _require_export(root)
    else:
        list_people(root)


def load(root: str | Path, people: list[str] | None = None) -> EMGData:
    """The MAD at root (all people unless named), or a feature export (.npz) of it."""
    root = Path(root).expanduser()
    if root.suffix == ".npz":
        data = load_export(root)
        return data if people is None else EMGData(dict(zip(people, data.select(people))), data.source)
    everyone = list_people(root)
    check_layout(root, everyone)
    names = people if people is not None else everyone
    return EMGData({n: load_person(root, n) for n in names}, source=str(root))


def _recordings(root: Path, name: str) -> dict[str, int]:
    """A person's recording folders and the classe_<i>.dat files in each."""
    subset, _, person = name.partition("/")
    pdir = root / SUBSETS[subset] / person
    return {d.name: len(_class_files(d)) for d in sorted(pdir.iterdir()) if d.is_dir()}


def check_layout(root: Path, names: list[str]) -> None:
    """UserError where a person's recordings fall short of the rest of their sub-dataset: a
    recording folder (training0, Test0, Test1) that the others have is missing, or holds fewer
    classe_<i>.dat files than theirs (a partial copy of the dataset would otherwise load with
    fewer windows and no word)."""
    for subset in SUBSETS:
        people = {n: _recordings(root, n) for n in names if n.startswith(f"{subset}/")}
        if len(people) < 2:
            continue
        folders = sorted({f for r in people.values() for f in r}, key=str)
        for folder in folders:
            counts = [r[folder] for r in people.values() if folder in r]
            usual = max(set(counts), key=counts.count)
            if len(counts) * 2 < len(people):  # a folder most people lack is theirs alone, not a gap
                continue
            for n, r in people.items():
                if folder not in r or r[folder] < usual:
                    what = "is missing" if folder not in r else f"holds {r[folder]} recordings"
                    raise UserError(
                        f"person {n!r}: recording folder {folder} {what}, where the other {subset} people's hold "
                        f"{usual}: the dataset at {root} is incomplete; restore it from a full copy"
                    )


def export(data: EMGData, path: str | Path) -> Path:
    """Saves the MAV features and labels of every person to one .npz (about 1 MB for the MAD).

    Creates path's folder if missing; fails (UserError naming the path) if it cannot be written."""
    path = Path(path).expanduser()
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")  # what numpy writes; the returned path says so
    names = list(data.people)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(
            path,
            names=np.array(names),
            source=np.array(data.source),
            synthetic=np.array(data.synthetic),
            lengths=np.array([len(data.people[n].labels) for n in names]),
            features=np.concatenate([data.people[n].features for n in names]),
            labels=np.concatenate([data.people[n].labels for n in names]),
        )
    except OSError as e:
        blocker = next((p for p in path.parents if p.exists()), None)
        reason = f"{blocker} is not a folder" if blocker is not None and not blocker.is_dir() else e.strerror or e
        raise UserError(f"cannot write the EMG feature export {path}: {reason}") from e
    return path


def _require_export(path: Path) -> None:
    if not path.is_file():
        raise UserError(f"EMG feature export not found: {path}")


def load_export(path: Path) -> EMGData:
    """The people of a feature export, checked: a damaged or foreign file is refused by name."""
    _require_export(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            names, lengths = z["names"].tolist(), np.asarray(z["lengths"])
            feats, labels = np.asarray(z["features"]), np.asarray(z["labels"])
            source, synthetic = str(z["source"]), bool(z["synthetic"])
    except Exception as e:  # numpy raises BadZipFile, EOFError, OSError, ValueError, KeyError ... for a damaged file
        raise UserError(f"{path}: not a liftjax EMG feature export ({type(e).__name__}: {e})") from e
    problem = None
    if not np.issubdtype(feats.dtype, np.number) or np.issubdtype(feats.dtype, np.complexfloating):
        problem = f"features of dtype {feats.dtype}, expected numbers"
    elif len(set(names)) != len(names):
        twice = sorted({n for n in names if names.count(n) > 1})
        problem = (
            f"{len(names)} people's rows under {len(set(names))} names ({', '.join(map(str, twice[:3]))} repeated)"
        )
    elif len(feats) == 0 or (lengths == 0).any():
        empty = [n for n, k in zip(names, lengths) if k == 0]
        problem = f"people without windows ({', '.join(map(str, empty[:3]))})" if empty else "no windows at all"
    elif feats.ndim != 2 or feats.shape[1] != N_CHANNELS or len(labels) != len(feats):
        problem = f"features of shape {feats.shape} and {len(labels)} labels, expected (n, {N_CHANNELS}) and n"
    elif len(names) != len(lengths) or lengths.sum() != len(feats) or (lengths < 0).any():
        problem = f"{len(names)} people with lengths summing to {lengths.sum()} for {len(feats)} windows"
    elif not np.issubdtype(labels.dtype, np.integer) or labels.min(initial=0) < 0 or labels.max(initial=0) >= N_CLASSES:
        problem = f"labels outside the {N_CLASSES} classes 0..{N_CLASSES - 1}"
    elif not np.all(np.isfinite(feats)) or feats.min(initial=0) < 0 or feats.max(initial=0) > 1:
        problem = "features that are not finite MAV values in [0, 1]"
    if problem:
        raise UserError(f"{path}: damaged EMG feature export: {problem}")
    bounds = np.concatenate([[0], np.cumsum(lengths)])
    people = {n: Person(n, feats[a:b], labels[a:b]) for n, a, b in zip(names, bounds[:-1], bounds[1:])}
    return EMGData(people, source=f"{source} (features exported to {path.name})", synthetic=synthetic)
