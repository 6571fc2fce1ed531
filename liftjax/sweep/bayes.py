"""Bayesian search in rounds: optuna's TPE sampler proposes N cells, liftjax runs them as one sweep.

A sweep file of `method: bayes` (W&B's format: `metric: {name, goal}`, `run_cap`, parameters as
`values`, `value`, `min`/`max` or a `distribution`) is searched round by round: the sampler
(seeded by the file's text) proposes N cells, they run as one vectorised sweep in OUT/rounds/rK
(resumable like any), their metric is told to the sampler, and so on until run_cap cells have
run. OUT/search.json records each round's proposals and values: a killed search replays them
(the same seed and history give the same proposals, which it checks) and resumes its last round.
After each round the trials so far are written to an optuna storage (OUT/study.db, SQLite, or any
URL given), the study named after OUT, for optuna-dashboard and optuna.visualization; search.json,
not the storage, is what a resumed search replays. The best cell, its value and parameters are in
search.json's "best".
OUT/results.csv holds every round's rows, cells numbered across the rounds, with `round` (0, 1,
..., as the folders rounds/r0, r1, ...) and `round_cell` (the cell's number in its round's folder).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd

from liftjax.checkpoints import atomic_write
from liftjax.errors import UserError

RECORD = "search.json"
STUDY_DB = "study.db"
_SCALARS = (type(None), bool, int, float, str)  # what optuna stores as a categorical choice


def _distributions(search: dict, by_value: bool = False) -> dict:
    """Each searched key's optuna distribution; a categorical one's choices are the values' indices
    (what the sampler proposes: a value may be a list), or with `by_value` the values as the storage
    keeps them (_stored)."""
    import optuna

    out = {}
    for key, p in search["params"].items():
        if p["kind"] == "categorical":
            choices = [_stored(v) for v in p["values"]] if by_value else list(range(len(p["values"])))
            out[key] = optuna.distributions.CategoricalDistribution(choices)
        elif p["kind"] == "int":
            out[key] = optuna.distributions.IntDistribution(int(p["low"]), int(p["high"]))
        else:
            out[key] = optuna.distributions.FloatDistribution(float(p["low"]), float(p["high"]), log=p["log"])
    return out


def _value(p: dict, x):
    """A trial's parameter as the cell's value."""
    if p["kind"] == "categorical":
        return p["values"][x]
    if p["kind"] == "int":
        return int(x)
    if p["q"]:
        return float(round(x / p["q"]) * p["q"])
    return float(x)


def storage_url(out: Path, storage: str | None) -> str:
    """The optuna storage a search writes its trials to: `storage`, or OUT/study.db."""
    return storage or f"sqlite:///{(Path(out) / STUDY_DB).resolve()}"


def _stored(value):
    """A parameter's value as the storage keeps it (a categorical list value as its JSON text)."""
    return value if isinstance(value, _SCALARS) else json.dumps(value)


def write_storage(search: dict, record: dict, storage: str, name: str) -> None:
    """The trials of `record`'s rounds as the study `name` in `storage` (rewritten whole, so a
    resumed search leaves each trial once): parameters as the cells ran them, the metric as the
    value (a non-finite one: a failed trial), the cell and round as user attributes."""
    import optuna

    try:
        optuna.delete_study(study_name=name, storage=storage)
    except KeyError:
        pass
    except Exception as e:  # a URL optuna cannot open: name it
        raise UserError(f"optuna storage {storage!r}: {e}") from None
    dists = _distributions(search, by_value=True)
    st = optuna.create_study(storage=storage, study_name=name, direction=search["goal"])
    trials = []
    for r, done in enumerate(record["rounds"]):
        for c, (proposal, value) in enumerate(zip(done["proposals"], done["values"], strict=True)):
            ok = math.isfinite(value)
            trials.append(
                optuna.trial.create_trial(
                    params={k: _stored(proposal[k]) for k in dists},
                    distributions=dists,
                    value=value if ok else None,
                    state=optuna.trial.TrialState.COMPLETE if ok else optuna.trial.TrialState.FAIL,
                    user_attrs={"round": r, "cell": _first_cell(record["rounds"], r) + c},
                )
            )
    st.add_trials(trials)


def study(search: dict, round_size: int):
    """A seeded TPE study: the first round drawn at random, each later round from the results
    before it (constant liar: a round's proposals differ from each other)."""
    try:
        import optuna
    except ImportError:
        raise UserError("method 'bayes' needs optuna: pip install 'liftjax[bayes]'") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(seed=search["seed"], n_startup_trials=round_size, constant_liar=True)
    return optuna.create_study(direction=search["goal"], sampler=sampler)


def metric_column(search: dict, mode: str, columns) -> str:
    """The results.csv column of the search's metric (the original's names mapped); UserError
    naming the columns there are."""
    from liftjax.sweep.tracking import ORIGINAL_NAMES

    name = search["metric"]
    if mode == "finetune":
        name = {v: k for k, v in ORIGINAL_NAMES.items()}.get(name, name)
    if name not in columns:
        raise UserError(
            f"metric {search['metric']!r} is not a result of this sweep (its columns: {', '.join(columns)})"
        )
    return name


def round_values(results: pd.DataFrame, search: dict, mode: str) -> list[float]:
    """Each cell's metric in one round's results.csv (the validation row of a fine-tuning cell)."""
    column = metric_column(search, mode, results.columns)
    val = results[results["session"].astype(str) == "val"].sort_values("cell")
    return [float(v) for v in val[column]]


def _round_size(sweep, round_size: int | None) -> int:
    """Cells per round: `round_size`, or as many as fit half of one device (the engine's chunk
    sizing, for the file's fixed keys at their defaults otherwise), at most run_cap."""
    from liftjax.sweep import compiling, schema

    run_cap = sweep.search["run_cap"]
    if round_size is None:
        import jax

        cell = schema.resolve({k: v[0] for k, v in sweep.axes.items() if len(v) == 1})
        round_size = min(run_cap, compiling.chunk_size(cell, run_cap, jax.device_count(), None))
    if round_size < 1:
        raise UserError("--round must be at least 1")
    return round_size


def _ask(st, dists: dict, search: dict, n: int) -> tuple[list, list[dict]]:
    """(n trials asked of the study, their proposals as cells' values)."""
    trials = [st.ask(dists) for _ in range(n)]
    return trials, [{k: _value(search["params"][k], t.params[k]) for k in dists} for t in trials]


def _tell(st, trials: list, values: list[float]) -> None:
    """Each trial's value to the study; a non-finite one (a diverged cell) as a failed trial."""
    import optuna

    for t, v in zip(trials, values, strict=True):
        if math.isfinite(v):
            st.tell(t, v)
        else:
            st.tell(t, state=optuna.trial.TrialState.FAIL)


def next_round(search: dict, round_size: int, history: list[dict]) -> list[dict]:
    """The proposals of the round after `history` (each {"proposals", "values"} of a round run):
    what `search` asks once it has told the sampler those results."""
    st, dists = study(search, round_size), _distributions(search)
    for done in history:
        _tell(st, _ask(st, dists, search, len(done["proposals"]))[0], done["values"])
    left = search["run_cap"] - sum(len(d["proposals"]) for d in history)
    return _ask(st, dists, search, min(round_size, left))[1]


def plan(sweep, round_size: int | None = None) -> dict:
    """The search's plan (--dry-run): rounds, cells per round, the space, and the first round's
    programs (its proposals are drawn at random, so known before anything runs)."""
    from liftjax.sweep import sweepfile

    s = sweep.search
    n = _round_size(sweep, round_size)
    proposals = next_round(s, n, [])
    first = sweepfile.load(sweep.source, list(sweep.overrides), proposals=proposals, run_cap=sweep.run_cap)
    space = {}
    for k, p in s["params"].items():
        if p["kind"] == "categorical":
            space[k] = f"one of {p['values']}"
        else:
            space[k] = (
                f"{p['kind']} in [{p['low']}, {p['high']}]"
                + (" (log)" if p["log"] else "")
                + (f" step {p['q']}" if p["q"] else "")
            )
    return {
        "metric": s["metric"],
        "goal": s["goal"],
        "run_cap": s["run_cap"],
        "round": n,
        "rounds": math.ceil(s["run_cap"] / n),
        "mode": sweep.mode,
        "space": space,
        "first_round": proposals,
        "first_round_programs": len(first.programs),
        "notes": sweep.notes,
    }


def search(sweep, out: Path, run_round, round_size: int | None = None, echo=print, storage: str | None = None) -> dict:
    """Runs (or resumes) a Bayesian search. sweep: sweepfile.load's Sweep of a bayes file (no
    cells); run_round(round_sweep, folder): runs one round's Sweep into its folder (the engine);
    round_size: cells per round (default: what fits one device, as the engine sizes a chunk);
    storage: the optuna storage URL the trials go to (default OUT/study.db). Returns the record
    (OUT/search.json), its "best" the best cell's value, round, cell and parameters."""
    from liftjax.sweep import outdir, sweepfile

    out = Path(out)
    s = sweep.search
    run_cap = s["run_cap"]
    round_size = _round_size(sweep, round_size)
    identity = {"text": sweep.text, "overrides": list(sweep.overrides), "run_cap": run_cap, "round": round_size}
    record = _claim(out, identity, {"name": s["metric"], "goal": s["goal"]})
    handle = outdir.lock(out)
    storage = storage_url(out, storage)
    record["storage"] = {"url": storage, "study": out.resolve().name}
    try:
        st = study(s, round_size)
        dists = _distributions(s)
        frames = []
        for r in range(math.ceil(run_cap / round_size)):
            n = min(round_size, run_cap - r * round_size)
            trials, proposals = _ask(st, dists, s, n)
            done = record["rounds"][r] if r < len(record["rounds"]) else None
            if done is not None and done["proposals"] != proposals:
                raise UserError(f"{out}: round {r}'s proposals differ from those recorded; choose another --out")
            folder = out / "rounds" / f"r{r}"
            if done is None:
                echo(f"round {r} (rounds/r{r}): {n} cells ({', '.join(sorted(dists))} proposed)")
                overrides = list(sweep.overrides)
                run_round(sweepfile.load(sweep.source, overrides, proposals=proposals, run_cap=sweep.run_cap), folder)
                values = round_values(pd.read_csv(folder / "results.csv"), s, sweep.mode)
                record["rounds"].append({"proposals": proposals, "values": values})
                atomic_write(out / RECORD, lambda p: p.write_text(json.dumps(record, indent=1) + "\n"))
            _tell(st, trials, record["rounds"][r]["values"])
            if r == len(record["rounds"]) - 1:  # each round run now; a replay writes once, at its last round
                write_storage(s, {"rounds": record["rounds"][: r + 1]}, storage, record["storage"]["study"])
            frames.append(_round_rows(pd.read_csv(folder / "results.csv"), r, record["rounds"]))
            _write_results(out, frames)
        values = [(v, r, c) for r, done in enumerate(record["rounds"]) for c, v in enumerate(done["values"])]
        finite = [x for x in values if math.isfinite(x[0])]  # every cell diverged: no best
        pick = min if s["goal"] == "minimize" else max
        best = pick(finite, key=lambda x: x[0]) if finite else None
        record["best"] = (
            None
            if best is None
            else {
                "value": best[0],
                "round": best[1],
                "cell": _first_cell(record["rounds"], best[1]) + best[2],
                "params": record["rounds"][best[1]]["proposals"][best[2]],
            }
        )
        atomic_write(out / RECORD, lambda p: p.write_text(json.dumps(record, indent=1) + "\n"))
        return record
    finally:
        handle.close()


def _claim(out: Path, identity: dict, metric: dict) -> dict:
    """The search's record in `out` (a new one for a new folder); UserError for a folder of another."""
    path = out / RECORD
    if path.is_file():
        try:
            record = json.loads(path.read_text())
        except ValueError as e:
            raise UserError(f"{path} is damaged ({e}); choose another --out") from None
        if record.get("identity") != identity:
            raise UserError(f"{out} holds another search (its {RECORD} names another file, overrides or --round)")
        return record
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UserError(f"{out} exists and is not a liftjax search folder; choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    record = {"identity": identity, "metric": metric, "rounds": []}
    atomic_write(path, lambda p: p.write_text(json.dumps(record, indent=1) + "\n"))
    return record


def _first_cell(rounds: list[dict], r: int) -> int:
    """The search's cell number of round r's first cell (cells are numbered across the rounds)."""
    return sum(len(done["values"]) for done in rounds[:r])


def _round_rows(df: pd.DataFrame, r: int, rounds: list[dict]) -> pd.DataFrame:
    """Round r's rows in the search's results.csv: `cell` numbered across the rounds (so a cell
    and session identify a row, as in any sweep's), `round` and the round's own `round_cell`."""
    return df.assign(round=r, round_cell=df["cell"], cell=df["cell"] + _first_cell(rounds, r))


def _write_results(out: Path, frames: list) -> None:
    table = pd.concat(frames, ignore_index=True)
    atomic_write(out / "results.csv", lambda p: table.to_csv(p, index=False))
