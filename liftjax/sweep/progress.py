"""A sweep's progress in cell-steps (each cell's Adam steps, summed over the cells), with an ETA.

On a terminal a tqdm bar; otherwise (a log file, CI) plain lines, at most one every
`PLAIN_EVERY` seconds and one per finished chunk, with no carriage returns. By default it moves
once per chunk; `liftjax sweep --progress steps` also moves it every `finetune.PROGRESS_EVERY`
gradient steps from inside the compiled program (a host callback: such a program is left out
of JAX's persistent compilation cache, so it compiles afresh on every run).
"""

from __future__ import annotations

import sys
import threading
import time

from tqdm import tqdm

PLAIN_EVERY = 10.0  # seconds between plain progress lines
MODES = ("chunks", "steps")


def _duration(seconds: float) -> str:
    seconds = max(0, int(seconds))
    return f"{seconds // 3600}h{seconds // 60 % 60:02d}m" if seconds >= 3600 else f"{seconds // 60}m{seconds % 60:02d}s"


class Progress:
    """total: the sweep's cell-steps; done: those already computed (resumed chunks)."""

    def __init__(self, total: int, done: int = 0, stream=None, quiet: bool = False):
        self.total, self.done, self.quiet = max(1, total), done, quiet
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty() and not quiet
        self._t0, self._last_line, self._lock = time.perf_counter(), 0.0, threading.Lock()
        self._chunk = None  # (cells, steps of each round, cell-steps before the chunk)
        self._base_done = done
        self.bar = (
            tqdm(
                total=self.total,
                initial=done,
                unit="step",
                unit_scale=True,
                desc="sweep",
                file=self.stream,
                dynamic_ncols=True,
                smoothing=0.1,
            )
            if self.tty
            else None
        )

    def chunk_started(self, cells: int, round_steps: list[int]) -> None:
        with self._lock:
            self._chunk = (cells, list(round_steps), self.done)

    def steps(self, round_index, step) -> None:
        """From the compiled program (every PROGRESS_EVERY steps): the running chunk's round and step."""
        with self._lock:
            if self._chunk is None:
                return
            cells, rounds, before = self._chunk
            r = int(round_index)
            self._set(before + cells * (sum(rounds[:r]) + min(int(step), rounds[r] if r < len(rounds) else 0)))

    def chunk_done(self, cells: int, cell_steps: int) -> None:
        with self._lock:
            start = self._chunk[2] if self._chunk is not None else self.done
            self._chunk = None
            self._set(start + cell_steps, force=True)

    def _set(self, done: int, force: bool = False) -> None:
        done = min(max(done, self.done), self.total)
        if self.bar is not None:
            self.bar.update(done - self.done)
        self.done = done
        now = time.perf_counter()
        if self.bar is None and not self.quiet and (force or now - self._last_line >= PLAIN_EVERY):
            self._last_line = now
            elapsed = now - self._t0
            rate = (done - self._base_done) / elapsed if elapsed > 0 else 0.0
            eta = f", ETA {_duration((self.total - done) / rate)}" if rate > 0 and done < self.total else ""
            print(
                f"sweep: {done / self.total:.0%} ({done:,} of {self.total:,} cell-steps), "
                f"{_duration(elapsed)} elapsed{eta}",
                file=self.stream,
                flush=True,
            )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
