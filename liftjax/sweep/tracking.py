"""Experiment tracking: each cell of a sweep as one run in Weights & Biases or TensorBoard.

`liftjax sweep FILE --track wandb` (or `tensorboard`, or both) logs every cell as a run of its own,
grouped by the sweep (the output folder's name): config = the resolved cell (its method, and
the EMG data it ran on), the step axis the cell's gradient steps so far: each session's rollout
metrics under liftjax's names and the original's (`encoder_mae`, `encoder_reward`) at the steps
before its training, the training curves within each session (`train/loss`, `train/mi`, ...,
`train/mae`: a point per `curve_every` steps, copied to the host once per chunk), and the
validation rollout as the run's summary, as the original's sweeps read it (their `metric:` is
`encoder_mae` or `encoder_reward`).

W&B: offline unless a login is configured (WANDB_API_KEY or `wandb login`); W&B's own
WANDB_MODE wins over both; runs go to OUT/wandb (`wandb sync OUT/wandb/offline-run-*` uploads
offline runs later); W&B's console lines are silenced (WANDB_SILENT=false shows them).
TensorBoard: event files in OUT/tensorboard/<run name> (`tensorboard --logdir OUT/tensorboard`), the
cell's keys and its validation metrics through the HParams plugin (its tab compares cells).
A run is named by the cell's swept values and method (`noise=0.5,seed=123,lift`) in both trackers.
A cell is logged once: OUT/tracking.json lists the cells each tracker has logged, so a resumed
sweep logs only the cells it computes or had not logged.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

from liftjax.errors import UserError
from liftjax.lift.finetune import CURVE
from liftjax.sweep.columns import ROLLOUT_METRICS

KINDS = ("wandb", "tensorboard")
# the original's names for liftjax's metrics (its sweeps' `metric:` names)
ORIGINAL_NAMES = {"mae": "encoder_mae", "reward": "encoder_reward"}


def wandb_mode() -> str:
    """WANDB_MODE if set, else online with a configured login, else offline."""
    if os.environ.get("WANDB_MODE"):
        return os.environ["WANDB_MODE"]
    if os.environ.get("WANDB_API_KEY"):
        return "online"
    netrc = Path(os.environ.get("NETRC", Path.home() / ".netrc"))
    try:
        return "online" if "api.wandb.ai" in netrc.read_text() else "offline"
    except OSError:
        return "offline"


def where(kinds, out: Path, project: str) -> list[str]:
    """What a tracked run says at its end: where each tracker's runs went, and the command that
    uploads (W&B offline) or shows (TensorBoard) them."""
    lines = []
    if "wandb" in kinds:
        mode = wandb_mode()
        if mode == "offline":
            lines.append(f"W&B runs (offline) in {out}/wandb; upload them: wandb sync {out}/wandb/offline-run-*")
        else:
            lines.append(f"W&B runs ({mode}) in project {project!r}; their local files in {out}/wandb")
    if "tensorboard" in kinds:
        lines.append(f"TensorBoard runs in {out}/tensorboard; view them: tensorboard --logdir {out}/tensorboard")
    return lines


def _metrics(row: dict, metric_names: list[str]) -> dict:
    out = {k: row[k] for k in metric_names if k in row and row[k] == row[k]}  # NaN (a metric not computed) left out
    out.update({ORIGINAL_NAMES[k]: out[k] for k in ORIGINAL_NAMES if k in out})
    return out


def timeline(rows: list[dict], metric_names: list[str], curves: dict, curve_every: int) -> list[tuple[int, dict]]:
    """What a run logs, as (step, metrics) in step order; the step is the cell's gradient steps
    so far. Session s's row (its rollout's metrics, and `session`) at the steps before its
    training; each point p of its training curves (`train/K`) at p's last step, min((p + 1) x
    curve_every, the session's steps) further on; metrics of one step in one entry. Rows without
    `steps` (nothing trained) step by session."""
    events: dict[int, dict] = {}
    done = 0
    for s, row in enumerate(rows[:-1]):
        trained = int(row["steps"]) if "steps" in row and row["steps"] == row["steps"] else None
        at = done if trained is not None else s
        events.setdefault(at, {}).update({**_metrics(row, metric_names), "session": s})
        for name, values in curves.items():
            for p, v in enumerate(values[s] if trained else ()):
                if v == v:  # NaN: past the session's steps
                    point = done + min((p + 1) * curve_every, trained)
                    events.setdefault(point, {})[f"train/{name.removeprefix(CURVE)}"] = float(v)
        done += trained or 0
    return sorted(events.items())


def _short(value) -> str:
    return f"{value:g}" if isinstance(value, float) else json.dumps(value) if isinstance(value, list) else str(value)


def swept_keys(axes: dict, cells: list[dict]) -> tuple[str, ...]:
    """The keys of `axes` whose value differs between `cells`, in the axes' order: what a run's
    name shows."""
    return tuple(k for k in axes if len({json.dumps(c.get(k), default=str) for c in cells}) > 1)


def run_name(cell_id: int, cell: dict, method: str, swept) -> str:
    """A cell's one name, in W&B, TensorBoard and `liftjax export`: its swept values and its method
    (`noise=0.5,seed=123,lift`); the cell number where nothing else is swept."""
    parts = [f"{k}={_short(cell[k])}" for k in swept if k in cell and k != "copy_teacher"]
    return ",".join(parts + [method]) if parts else f"cell{cell_id},{method}"


class Trackers:
    """The chosen trackers of one sweep output folder; `log(cell_id, cell, rows)` logs one cell."""

    def __init__(self, kinds: list[str], out: Path, group: str, project: str = "liftjax", swept: tuple = ()):
        bad = [k for k in kinds if k not in KINDS]
        if bad:
            raise UserError(f"--track {bad[0]!r}: expected one of {', '.join(KINDS)}")
        self.kinds, self.out, self.group, self.project = list(dict.fromkeys(kinds)), Path(out), group, project
        self.swept = list(swept)
        self._record = self.out / "tracking.json"
        self._record_warned = False
        self._logged = {k: set() for k in KINDS}
        if self._record.is_file():
            try:
                self._logged.update({k: set(v) for k, v in json.loads(self._record.read_text()).items()})
            except (ValueError, AttributeError, TypeError):
                pass  # a damaged record: cells may be logged again, never lost
        self._modules = {}
        for kind in self.kinds:
            try:
                self._modules[kind] = __import__("wandb" if kind == "wandb" else "tensorboardX")
            except ImportError as e:
                package = "wandb" if kind == "wandb" else "tensorboardX"
                raise UserError(
                    f"--track {kind} needs the {package} package: pip install {package} (or liftjax[log])"
                ) from e

    def log(
        self,
        cell_id: int,
        cell: dict,
        method: str,
        rows: list[dict],
        metric_names: list[str],
        echo=print,
        data=None,
        curves: dict | None = None,
        curve_every: int = 1,
    ) -> None:
        """The cell's session rows (in order, the validation last) as one run per tracker; `data`:
        what EMG data it ran on (the pre-training's source), the config's `data` where given;
        `curves`: its training curves (finetune's curve_K, (rounds, points) each, a point per
        `curve_every` steps). A tracker that fails is warned about and left out for the rest of the
        run (the results are unaffected; a rerun with --track logs the cells it missed)."""
        config = {**cell, "method": method, "cell": cell_id, **({"data": data} if data is not None else {})}
        events = timeline(rows, metric_names, curves or {}, curve_every)
        rollout = [m for m in metric_names if m in ROLLOUT_METRICS]
        summary = _metrics(rows[-1], rollout) if rows else {}  # the validation
        for kind in list(self.kinds):
            if cell_id in self._logged[kind]:
                continue
            try:
                write = self._wandb if kind == "wandb" else self._tensorboard
                write(cell_id, cell, method, config, events, summary)
            except Exception as e:  # a tracker's own failure (network, disk) never stops the sweep
                echo(
                    f"--track {kind} failed at cell {cell_id} ({type(e).__name__}: {e}); results.csv is unaffected, "
                    f"logging to {kind} stops here; rerun with --track {kind} to log the cells it missed"
                )
                self.kinds.remove(kind)
                continue
            self._logged[kind].add(cell_id)
        from liftjax.checkpoints import atomic_write

        record = {k: sorted(v) for k, v in self._logged.items()}
        try:
            atomic_write(self._record, lambda p: p.write_text(json.dumps(record)))
        except UserError as e:  # the record only spares a resume from logging a cell twice
            if not self._record_warned:
                echo(f"{e}: the sweep goes on; a resumed sweep may log these cells again")
                self._record_warned = True

    def name(self, cell_id: int, cell: dict, method: str) -> str:
        """The run's name (run_name)."""
        return run_name(cell_id, cell, method, self.swept)

    def run_id(self, cell_id: int) -> str:
        """The cell's W&B run id: the same in every invocation into this folder, so a run cut off by a
        kill is resumed (online) or replaced (offline), never left beside a second one."""
        ident = self.out / "cells.json"
        stamp = ident.stat().st_mtime_ns if ident.is_file() else 0
        return hashlib.sha256(f"{self.out.resolve()}:{stamp}:{cell_id}".encode()).hexdigest()[:16]

    def _wandb(self, cell_id, cell, method, config, events, summary) -> None:
        wandb = self._modules["wandb"]
        run_id, mode = self.run_id(cell_id), wandb_mode()
        if mode == "offline":  # an attempt cut off before it finished (the cell is not in tracking.json)
            for orphan in (self.out / "wandb").glob(f"offline-run-*-{run_id}"):
                shutil.rmtree(orphan, ignore_errors=True)
        run = wandb.init(
            project=self.project,
            group=self.group,
            name=self.name(cell_id, cell, method),
            id=run_id,
            resume="allow",
            job_type=method,
            config=config,
            dir=str(self.out),
            mode=mode,
            reinit="create_new",
            settings=wandb.Settings(silent=os.environ.get("WANDB_SILENT", "true").lower() != "false"),
        )
        for step, values in events:  # committed one by one: a pending last row would overwrite the summary below
            run.log(values, step=step, commit=True)
        run.summary.update(summary)
        run.finish()

    def _tensorboard(self, cell_id, cell, method, config, events, summary) -> None:
        writer = self._modules["tensorboard"].SummaryWriter(
            str(self.out / "tensorboard" / self.name(cell_id, cell, method))
        )
        try:
            writer.add_text("config", json.dumps(config, default=str))
            hparams = {k: v if isinstance(v, (int, float, str, bool)) else json.dumps(v) for k, v in config.items()}
            writer.add_hparams(
                hparams,
                {f"hparam/{k}": float(v) for k, v in summary.items()},
                name="hparams",
            )
            for step, values in events:
                for name, value in values.items():
                    writer.add_scalar(name, value, step)
            last = events[-1][0] if events else 0
            for name, value in summary.items():
                writer.add_scalar(f"val/{name}", value, last)
        finally:
            writer.close()
