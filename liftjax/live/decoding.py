"""A decoder on a live EMG stream: LSL inlet -> windows (liftjax.live.stream.Windower) -> the
decoder's actions -> an LSL outlet of 3 channels, each action stamped with its window's last sample.

`decode_stream(decoder, source, ...)` returns what it did: the windows' features, the actions and
the latency of each (publish time minus the window's last sample's time, on LSL's clock; on one
machine the replay's stamps are that clock's), and why it stopped.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from liftjax.emg import dataset
from liftjax.errors import UserError
from liftjax.live import stream
from liftjax.live.stream import RATE, Windower, pylsl

ACTION_CHANNELS = 3
ACTION_LABELS = ("a0", "a1", "a2")  # the decoded 3-DOF action: radial/ulnar, flexion/extension, close/open
ACTION_UNIT = "normalised action [-1, 1]"


def open_inlet(source: str, timeout: float):
    """The inlet of the LSL stream named `source`, after checking it is 8 channels at 200 Hz."""
    lsl = pylsl()
    found = lsl.resolve_byprop("name", source, 1, timeout)
    if not found:
        raise UserError(
            f"no LSL stream named {source!r} within {timeout:g} s: is its source running "
            "(`liftjax live replay ...`, or the armband's LSL app) on this network?"
        )
    info = found[0]
    if info.channel_count() != dataset.N_CHANNELS:
        raise UserError(
            f"LSL stream {source!r} has {info.channel_count()} channels; the decoder takes the Myo armband's "
            f"{dataset.N_CHANNELS} EMG channels"
        )
    if abs(info.nominal_srate() - RATE) > 1e-6:
        raise UserError(
            f"LSL stream {source!r} runs at {info.nominal_srate():g} Hz; the decoder was trained on windows of "
            f"{dataset.WINDOW} samples at {RATE:g} Hz (resample the stream to {RATE:g} Hz)"
        )
    inlet = lsl.StreamInlet(info, max_buflen=60, recover=False)  # a closed source ends the run (LostError)
    inlet.open_stream(timeout)
    return inlet


def decode_stream(
    decoder,
    source: str,
    out_name: str = "liftjax-actions",
    windows: int | None = None,
    duration: float | None = None,
    timeout: float = 10.0,
    stall: float = 2.0,
    session_samples: int | None = None,
    save_dir: Path | None = None,
    echo=lambda msg: None,
) -> dict:
    """Decodes `source` until `windows` windows or `duration` s (whichever first), or until it sends
    nothing for `stall` s (`stopped` then says so). Returns features (n, 8), actions (n, 3),
    stamps (n,), latency_s (n,), version (n,: the decoder version that decoded each window),
    stopped (why, in words), stalled (the stream went quiet) and versions (the updates).

    `session_samples` N: every N windows, one LIFT session update on them (liftjax.live.sessions)
    runs in the background while the stream goes on with the decoder in use; the updated decoder
    is swapped in when it is done, and saved to save_dir/version_K (version_0: the one it started with)."""
    lsl = pylsl()
    from pylsl.util import LostError

    decoder(np.zeros((1, dataset.N_CHANNELS), np.float32))  # compiled before the first window
    sessions = _Sessions(decoder, session_samples, save_dir, echo) if session_samples else None  # compiled too
    inlet = open_inlet(source, timeout)
    info = lsl.StreamInfo(out_name, "Control", ACTION_CHANNELS, lsl.IRREGULAR_RATE, lsl.cf_float32, out_name)
    out = lsl.StreamOutlet(stream.describe(info, ACTION_LABELS, ACTION_UNIT, "Control"))
    windower = Windower()
    feats, actions, stamps, latency, used = [], [], [], [], []
    start = last = time.perf_counter()
    stopped, stalled = None, False
    while stopped is None:
        if sessions is not None:
            decoder = sessions.current(decoder)
        try:
            chunk, chunk_stamps = inlet.pull_chunk(timeout=0.02)
        except LostError:
            stopped, stalled = f"stream {source!r} was closed by its source", True
            break
        now = time.perf_counter()
        if not chunk_stamps:
            if now - last > stall:
                stopped, stalled = f"stream {source!r} sent nothing for {stall:g} s", True
            continue
        last = now
        for x, t in zip(*windower.push(chunk, chunk_stamps)):
            a = decoder(x[None])[0]
            out.push_sample(a.tolist(), t)
            latency.append(lsl.local_clock() - t)
            feats.append(x), actions.append(a), stamps.append(t)
            if sessions is not None:
                used.append(sessions.version)
                sessions.record(decoder, x, a)
        if windows is not None and len(actions) >= windows:
            stopped = f"{windows} windows decoded"
        elif duration is not None and now - start >= duration:
            stopped = f"{duration:g} s elapsed"
    if not stalled:
        inlet.close_stream()
    if sessions is not None:
        sessions.finish()
    return {
        "version": np.asarray(used if sessions is not None else [0] * len(actions), np.int32),
        "versions": sessions.versions if sessions is not None else [],
        "features": np.asarray(feats, np.float32).reshape(-1, dataset.N_CHANNELS),
        "actions": np.asarray(actions, np.float32).reshape(-1, ACTION_CHANNELS),
        "stamps": np.asarray(stamps),
        "latency_s": np.asarray(latency),
        "stopped": stopped,
        "stalled": stalled,
        "seconds": time.perf_counter() - start,
    }


class _Sessions:
    """The blocks of a live run and their LIFT updates, one at a time in a background thread."""

    def __init__(self, decoder, block: int, save_dir: Path | None, echo):
        from liftjax.live.sessions import Environment, SessionUpdate, save_version

        self.update = SessionUpdate(decoder, block)
        config = decoder.meta["config"]
        self.env = Environment(config["robot"], config["episode_length"], config["seed"])
        self.save, self.save_dir, self.echo = save_version, save_dir, echo
        self.block, self.x, self.obs = block, [], []
        self.version, self.versions, self.thread, self.ready = 0, [], None, None
        if save_dir is not None:
            self.versions.append({"version": 0, "path": str(save_version(save_dir, 0, decoder, {}))})

    def record(self, decoder, x, action) -> None:
        self.x.append(decoder.normalizer(x)), self.obs.append(self.env.act(action))
        if len(self.x) >= self.block and self.thread is None:
            x, obs, self.x, self.obs = np.asarray(self.x[: self.block]), np.asarray(self.obs[: self.block]), [], []
            self.thread = threading.Thread(target=self._run, args=(decoder, x, obs), daemon=True)
            self.thread.start()

    def _run(self, decoder, x, obs) -> None:
        try:
            self.ready = self.update.run(decoder, x, obs)
        except Exception as e:  # reported by `current`; the stream goes on with the decoder in use
            self.ready = (None, {"error": f"{type(e).__name__}: {e}"})

    def current(self, decoder):
        """The decoder to use now: the updated one once its update has finished (saved first)."""
        if self.ready is None:
            return decoder
        new, info = self.ready
        self.ready, self.thread = None, None
        if new is None:
            self.echo(f"session update {self.version + 1} failed ({info['error']}): the decoder in use is kept")
            return decoder
        self.version += 1
        entry = {"version": self.version, **info}
        if self.save_dir is not None:
            entry["path"] = str(self.save(self.save_dir, self.version, new, info))
        self.versions.append(entry)
        kept = " (diverged: the decoder in use is kept)" if info["diverged"] else ""
        self.echo(
            f"session update {self.version}: {self.update.steps} steps on {self.block} windows in "
            f"{info['seconds']:.1f} s, loss {info['loss']:.4f}{kept}"
        )
        return new

    def finish(self) -> None:
        """An update still running when the stream ends is waited for (and saved), not lost."""
        if self.thread is not None:
            self.thread.join()
            self.current(None)
