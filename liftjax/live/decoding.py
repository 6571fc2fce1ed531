"""A decoder on a live EMG stream: LSL inlet -> windows (liftjax.live.stream.Windower) -> the
decoder's actions -> an LSL outlet of 3 channels, each action stamped with its window's last sample.

`decode_stream(decoder, source, ...)` returns what it did: the windows' features, the actions and
the latency of each (publish time minus the window's last sample's time, on LSL's clock; on one
machine the replay's stamps are that clock's), and why it stopped.
"""

from __future__ import annotations

import time

import numpy as np

from liftjax.emg import dataset
from liftjax.errors import UserError
from liftjax.live.stream import RATE, Windower, pylsl

ACTION_CHANNELS = 3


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
    inlet = lsl.StreamInlet(info, max_buflen=60)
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
) -> dict:
    """Decodes `source` until `windows` windows or `duration` s (whichever first), or until it sends
    nothing for `stall` s (`stopped` then says so). Returns features (n, 8), actions (n, 3),
    stamps (n,), latency_s (n,), stopped (why, in words) and stalled (the stream went quiet)."""
    lsl = pylsl()
    inlet = open_inlet(source, timeout)
    out = lsl.StreamOutlet(
        lsl.StreamInfo(out_name, "Control", ACTION_CHANNELS, lsl.IRREGULAR_RATE, lsl.cf_float32, out_name)
    )
    decoder(np.zeros((1, dataset.N_CHANNELS), np.float32))  # compiled before the first window
    windower = Windower()
    feats, actions, stamps, latency = [], [], [], []
    start = last = time.perf_counter()
    stopped, stalled = None, False
    while stopped is None:
        chunk, chunk_stamps = inlet.pull_chunk(timeout=0.02)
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
        if windows is not None and len(actions) >= windows:
            stopped = f"{windows} windows decoded"
        elif duration is not None and now - start >= duration:
            stopped = f"{duration:g} s elapsed"
    inlet.close_stream()
    return {
        "features": np.asarray(feats, np.float32).reshape(-1, dataset.N_CHANNELS),
        "actions": np.asarray(actions, np.float32).reshape(-1, ACTION_CHANNELS),
        "stamps": np.asarray(stamps),
        "latency_s": np.asarray(latency),
        "stopped": stopped,
        "stalled": stalled,
        "seconds": time.perf_counter() - start,
    }
