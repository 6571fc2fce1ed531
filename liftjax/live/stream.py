"""EMG over Lab Streaming Layer (pylsl): windowing a live signal as training does, and replaying a
person's recordings as a stream.

Stream format (what `replay` publishes and `liftjax.live.decoding` reads): 8 float32 channels at
200 Hz in the Myo armband's raw units, [-128, 127], as the Myo Armband Dataset's files hold them;
`Windower` maps them to [-1, 1] with `emg.dataset.to_unit`, as training reads its recordings, and
takes the MAV of 200-sample windows every 50 samples, as `emg.dataset.mav_windows` does, so the
features equal the offline ones.

LSL finds streams by multicast on the local network. `local_only()` writes a liblsl configuration
that keeps discovery on this machine (loopback), for tests and demos; set LSLAPICFG yourself to
reach an armband on another host.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

from liftjax.emg import dataset
from liftjax.errors import UserError

RATE = 200.0  # Hz, the Myo armband's EMG rate
EMG_TYPE = "EMG"
EMG_CHANNELS = tuple(f"EMG{i + 1}" for i in range(dataset.N_CHANNELS))
EMG_UNIT = "Myo raw units [-128, 127]"


def describe(info, labels, unit: str, kind: str):
    """`info` (a pylsl StreamInfo) with each channel's label, unit and type in its description,
    as XDF's channel metadata has them (what LabRecorder and readers of XDF show); returns it."""
    channels = info.desc().append_child("channels")
    for label in labels:
        ch = channels.append_child("channel")
        ch.append_child_value("label", label)
        ch.append_child_value("unit", unit)
        ch.append_child_value("type", kind)
    return info


LOCAL_CONFIG = """[ports]
IPv6 = disable
[multicast]
ResolveScope = machine
MachineAddresses = {127.0.0.1}
LinkAddresses = {}
SiteAddresses = {}
OrganizationAddresses = {}
GlobalAddresses = {}
[lab]
KnownPeers = {127.0.0.1}
[log]
level = -3
"""


def local_only() -> Path:
    """Points liblsl (LSLAPICFG, read when pylsl first loads) at a configuration that resolves streams
    on this machine only; returns the file. Call it before importing pylsl."""
    path = Path(tempfile.gettempdir()) / "liftjax_lsl_local.cfg"
    path.write_text(LOCAL_CONFIG)
    os.environ["LSLAPICFG"] = str(path)
    return path


def pylsl():
    """The pylsl module, or a UserError saying how to install it."""
    try:
        import pylsl as lsl
    except (ImportError, RuntimeError) as e:  # RuntimeError: pylsl found no liblsl
        raise UserError(f"the live decoder needs pylsl (with its liblsl): pip install pylsl, or liftjax[live] ({e})")
    return lsl


class Windower:
    """Samples in, MAV features out: every HOP-th sample from the WINDOW-th on closes a window, as
    `emg.dataset.mav_windows` cuts one recording. `push(samples (n, 8), stamps (n,))` returns
    (features (m, 8), the stamp of each window's last sample (m,))."""

    def __init__(self, window: int = dataset.WINDOW, hop: int = dataset.HOP):
        self.window, self.hop = window, hop
        self.buffer = np.zeros((0, dataset.N_CHANNELS), np.float32)
        self.stamps = np.zeros(0)
        self.seen = 0  # samples pushed so far

    def push(self, samples, stamps) -> tuple[np.ndarray, np.ndarray]:
        samples = np.asarray(samples, np.float32).reshape(-1, dataset.N_CHANNELS)
        self.buffer = np.concatenate([self.buffer, dataset.to_unit(samples)])[-(self.window + len(samples)) :]
        self.stamps = np.concatenate([self.stamps, np.asarray(stamps, np.float64)])[-len(self.buffer) :]
        first, self.seen = self.seen, self.seen + len(samples)
        # windows end at sample indices window - 1 + k * hop (0-based, over the whole stream)
        ends = [e for e in range(first, self.seen) if e >= self.window - 1 and (e - self.window + 1) % self.hop == 0]
        offset = self.seen - len(self.buffer)  # stream index of buffer[0]
        feats = [np.abs(self.buffer[e - offset - self.window + 1 : e - offset + 1]).mean(0) for e in ends]
        out = np.asarray(feats, np.float32).reshape(-1, dataset.N_CHANNELS)
        return out, np.asarray([self.stamps[e - offset] for e in ends])


def recordings(root, person: str) -> list[tuple[int, np.ndarray]]:
    """A person's raw recordings in the dataset's order: (class id, samples (n, 8) in armband units)."""
    if not Path(root).is_dir():
        raise UserError(f"--data {root}: not a folder (a replay needs the raw MyoArmbandDataset)")
    return [(label, dataset.read_raw(f).astype(np.float32)) for label, f in dataset.recordings(root, person)]


def replay(
    root,
    person: str,
    name: str = "liftjax-replay",
    speed: float = 1.0,
    chunk: int = 10,
    wait: float = 30.0,
    linger: float = 3.0,
    echo=print,
) -> int:
    """Streams the person's recordings, one after another, as an LSL outlet `name` at `speed` x 200
    Hz (chunks of `chunk` samples, each stamped at its samples' time), from when a reader has
    connected (or after `wait` s), and keeps the outlet open `linger` s after the last sample (a
    closed outlet drops what its readers have not pulled yet); returns the samples sent. A second
    stream `name`-labels carries each sample's class id (the recording's)."""
    lsl = pylsl()
    parts = recordings(root, person)
    info = lsl.StreamInfo(name, EMG_TYPE, dataset.N_CHANNELS, RATE, lsl.cf_float32, f"liftjax-{person}")
    info = describe(info, EMG_CHANNELS, EMG_UNIT, EMG_TYPE)
    marks = lsl.StreamInfo(f"{name}-labels", "Markers", 1, RATE, lsl.cf_int32, f"{name}-labels")
    labels = lsl.StreamOutlet(describe(marks, ["class"], "class id (0 rest ... 6 hand open)", "Markers"))
    outlet = lsl.StreamOutlet(info, chunk)
    samples = np.concatenate([raw for _, raw in parts])
    classes = np.concatenate([np.full(len(raw), c, np.int32) for c, raw in parts])
    echo(f"replaying {person} ({len(samples):,} samples, {len(samples) / RATE:.0f} s at {speed:g}x) as {name!r}")
    if not outlet.wait_for_consumers(wait):
        echo(f"no reader connected within {wait:g} s: streaming anyway")
    dt = chunk / (RATE * speed)
    start = time.perf_counter()
    for i in range(0, len(samples), chunk):
        wait = start + (i // chunk) * dt - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        now = lsl.local_clock()
        block = samples[i : i + chunk]
        stamps = now - (len(block) - 1 - np.arange(len(block))) / (RATE * speed)
        outlet.push_chunk(block.tolist(), stamps.tolist())
        labels.push_chunk(classes[i : i + chunk, None].tolist(), stamps.tolist())
    time.sleep(linger)
    return len(samples)
