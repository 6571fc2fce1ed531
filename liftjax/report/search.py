"""The report's section of a Bayesian search (a folder with search.json): the optimisation history
and the parameters' importances (fANOVA), drawn by optuna from the study the search wrote."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

from liftjax.report import figures

HISTORY = "search_history.png"
IMPORTANCES = "search_importances.png"


def _study(rdir: Path):
    """The search's optuna study: at the storage search.json names, else the folder's study.db
    (a moved folder); None where neither opens."""
    import optuna

    from liftjax.sweep import bayes

    record = json.loads((rdir / bayes.RECORD).read_text())
    where = record.get("storage")
    if not where:
        return None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    for url in (where["url"], bayes.storage_url(rdir, None)):
        try:
            return optuna.load_study(study_name=where["study"], storage=url)
        except Exception:  # a storage gone or moved: the next place, else no section
            continue
    return None


def section(rdir: Path, out: Path, footer: str = "") -> tuple[str, str, list[str]] | None:
    """(title, text, figure files written in `out`) for a search's folder; None for any other."""
    from liftjax.sweep import bayes

    if not (rdir / bayes.RECORD).is_file():
        return None
    try:
        import optuna.visualization.matplotlib as plots
    except ImportError:
        return None
    study = _study(rdir)
    if study is None:
        return None
    files = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # optuna marks its matplotlib plots experimental
        ax = plots.plot_optimization_history(study)
        figures.save(ax.figure, out / HISTORY, footer)
        files.append(HISTORY)
        try:
            ax = plots.plot_param_importances(study)
        except (RuntimeError, ValueError):  # too few finished trials, or one searched value
            pass
        else:
            figures.save(ax.figure, out / IMPORTANCES, footer)
            files.append(IMPORTANCES)
    text = (
        f"The search's {len(study.trials)} trials (optuna study {study.study_name!r}): the metric by trial with "
        "the best so far, and each searched key's importance (fANOVA)"
        + ("" if IMPORTANCES in files else "; importances need two finished trials and a key that varies")
        + "."
    )
    return "Search", text, files
