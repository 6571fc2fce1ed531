"""The Python entry point: fine-tune a batch of user types from a notebook, in one compiled call.

    from liftjax import api

    setup = api.Setup(n_sessions=2, samples_per_session=200, max_steps=50)  # any static sweep key
    users = api.users(noise=[0.0, 0.5, 1.0], noise_slope=0.25)  # by the sweep's names, broadcast
    metrics = setup.finetune(users, api.hparams(beta=0.5, lam=0.5), seeds=[0, 1, 2])
    metrics["mae"]  # (3 users, n_sessions + 1): intent MAE per session, the validation last

`Setup` takes the keys a sweep file takes (liftjax.sweep.schema.KEYS; `liftjax config` lists
them) except the traced ones, which `users` and `hparams` give per cell. It loads the data and
the teacher and pre-trains the decoder once (cached under `cache`, as a sweep caches it), and
compiles the batched fine-tuning on the first call for each batch size. `results(DIR)` reads a
sweep's results.csv into pandas.

A sweep run with `--save decoders` keeps each cell's fine-tuned decoder:

    decoder = api.load_decoder("runs/smoke", cell=1)  # after the last session
    decoder(features)                # raw MAV features (n, 8) -> actions (n, 3), the mode
    decoder.distribution(features)   # Q(a|x), a distrax distribution
    api.evaluate("runs/smoke", cell=1)["mae"]  # its validation rollout again: results.csv's val MAE
"""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np

from liftjax.errors import UserError
from liftjax.keys import specs
from liftjax.lift.decoder import Decoder
from liftjax.lift.finetune import HParams, SimUser, make_rollout, validation_key
from liftjax.sweep import decoders, pretrained, programs, schema

__all__ = ["Setup", "evaluate", "hparams", "load_decoder", "results", "users"]


def _columns(caller: str, cls, values: dict) -> dict:
    """values by the sweep's names of cls's key fields, as float32 arrays, each element checked as a
    sweep file's value is (schema.check: type, finiteness, bounds); unknown names and empty lists refused."""
    names = [spec["name"] or f.name for f, spec in specs(cls)]
    unknown = set(values) - set(names)
    if unknown:
        raise UserError(f"{caller}(): unknown key(s) {sorted(unknown)}; it takes {names}")
    out = {}
    for k, v in values.items():
        flat = [x.item() if isinstance(x, np.generic) else x for x in np.ravel(np.asarray(v, dtype=object))]
        if not flat:
            raise UserError(f"{caller}(): {k} is empty")
        if schema.KEYS[k].kind is bool:  # a flag: true/false, or 0/1 as an array holds it
            flat = [bool(x) if isinstance(x, (int, float)) and x in (0, 1) else x for x in flat]
        try:
            out[k] = np.asarray([schema.check(k, x) for x in flat], np.float32).reshape(np.shape(v))
        except UserError as e:
            raise UserError(f"{caller}(): {e}") from None
    return out


def users(**values) -> dict:
    """User types by the sweep's key names (noise = b, noise_slope = k, alpha), scalars or
    lists, broadcast to one length; the others at their defaults."""
    return _columns("users", SimUser, values)


def hparams(**values) -> dict:
    """The traced hyperparameters (HParams' fields: beta, lam, copy_teacher, lr), scalars or
    lists broadcast to the users; the others at their defaults."""
    return _columns("hparams", HParams, values)


class Setup:
    """Everything the cells of one shape share: data, teacher, pre-trained decoder, and the
    compiled batched fine-tuning."""

    def __init__(self, cache: str | Path = "runs/api", **static):
        traced = set(static) & set(schema.TRACED)
        if traced:
            raise UserError(f"Setup(): {sorted(traced)} vary per cell: give them to users() or hparams()")
        self.cell = schema.resolve(static)
        if self.cell["target"] == "all":
            raise UserError("Setup(): target: all stands for many people; a Setup fine-tunes for one (a sweep: all)")
        programs.expand_targets([self.cell])  # a target the split does not allow is refused, with the valid ones
        self.prepared = programs.prepare(programs.program(0, [0], [self.cell]), [self.cell])  # checks it first
        self.start, pre = pretrained.load_or_train(self.prepared, Path(cache), echo=lambda msg: None)
        self.pretrained = pre.meta
        self._compiled = jax.jit(self.prepared.batched)

    def finetune(self, users: dict, hparams: dict | None = None, seeds=0) -> dict:
        """Metrics (numpy, a leading axis over the cells, then n_sessions + 1 rounds: see
        liftjax.lift.finetune) of each user type under its hyperparameters and seed."""
        columns = {**users, **(hparams or {}), "seed": np.asarray(seeds)}
        n = max(int(np.size(v)) for v in columns.values())
        try:
            columns = {k: np.broadcast_to(v, (n,)) for k, v in columns.items()}
        except ValueError as e:
            raise UserError(f"finetune(): users, hparams and seeds must broadcast to one length ({e})") from e
        cells = [{**self.cell, **{k: v[i].item() for k, v in columns.items()}} for i in range(n)]
        for c in cells:
            for k in columns:
                c[k] = schema.check(k, bool(c[k]) if schema.KEYS[k].kind is bool else c[k])
        keys, user, hp = programs.cell_inputs(cells, self.prepared.bank, self.prepared.people)
        out = self._compiled(keys, user, hp, self.start)
        return {k: np.asarray(v) for k, v in jax.device_get(out).items()}


def results(sweep_dir: str | Path):
    """A sweep's results.csv as a pandas DataFrame (one row per cell and session; incomplete rows
    of a cut-off write left out)."""
    from liftjax.report.build import read_results

    return read_results(sweep_dir)


def load_decoder(sweep_dir: str | Path, cell: int, session: int = -1) -> Decoder:
    """Cell `cell`'s fine-tuned decoder after session `session` (0-based; -1: the last saved), from a
    sweep run with `--save decoders` (or `last-decoders`): a callable from raw MAV features (..., 8)
    to actions (..., 3), with `.distribution(features)`, `.normalizer`, `.params` and `.meta` (the
    cell's config)."""
    return decoders.load(sweep_dir, cell, session)


def evaluate(sweep_dir: str | Path, cell: int, session: int = -1, seed: int | None = None, **user) -> dict:
    """A rollout of cell `cell`'s saved decoder (after `session`) with the cell's simulated user, as the
    sweep's validation rolled out: with the cell's seed and user this is its validation round again
    (results.csv's `val` row, up to float rounding). `seed` and `user` (noise, noise_slope, alpha)
    change the draw or the user type. Returns the rollout's mae, reward and teacher_mae as floats."""
    decoder = decoders.load(sweep_dir, cell, session)
    config = {**decoder.meta["config"], **{k: float(v) for k, v in _columns("evaluate", SimUser, user).items()}}
    if seed is not None:
        config["seed"] = int(seed)
    prepared = programs.prepare(programs.program(0, [0], [config]), [config])
    keys, cells, _ = prepared.inputs
    one = SimUser(bank=prepared.bank, person=cells.person[0], b=cells.b[0], k=cells.k[0], alpha=cells.alpha[0])
    cfg = prepared.program.finetune
    rollout = make_rollout(cfg, prepared.teacher)
    _, stats = jax.jit(rollout)(validation_key(keys[0], cfg), decoder.params, one.replace(bank=one.own_bank()))
    return {k: float(v) for k, v in stats.items()}
