"""The paper's figures from a sweep's results.csv (seed means, 95% t-intervals clipped at the
metric's bound, each with its n)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib import patheffects  # noqa: E402
from scipy import stats  # noqa: E402

METRICS = {
    "mae": ("intent MAE", "MAE of decoded vs intended action (action units)"),
    "reward": ("reward", "mean reward per step (−m to goal)"),
}


def validation(df: pd.DataFrame) -> pd.DataFrame:
    """The rows of the validation rollouts (session "val")."""
    return df[df["session"].astype(str) == "val"]


FORMATS = (".png", ".svg", ".pdf")  # every figure is written in each


def ci95(values: pd.Series) -> float:
    """Half-width of the 95% t-interval of the mean; NaN for a single value (no interval: shown as
    "n=1")."""
    n = values.count()
    if n < 2:
        return float("nan")
    return float(stats.t.ppf(0.975, n - 1) * values.std(ddof=1) / np.sqrt(n))


# Where a metric cannot go (an MAE is never negative, a reward never positive): a t-interval of few
# seeds that crosses the bound is clipped there, and the figures say so.
BOUNDS = {"mae": (0.0, np.inf), "teacher_mae": (0.0, np.inf), "reward": (-np.inf, 0.0)}


def summarise(df: pd.DataFrame, by: list[str], metric: str) -> pd.DataFrame:
    """Per group of `by`: mean, ci95 (the t-interval's half-width), n, and the interval's ends
    low/high clipped to the metric's BOUNDS (NaN where n = 1)."""
    g = df.groupby(by)[metric]
    t = pd.DataFrame({"mean": g.mean(), "ci95": g.apply(ci95), "n": g.count()}).reset_index()
    lo, hi = BOUNDS.get(metric, (-np.inf, np.inf))
    return t.assign(low=(t["mean"] - t["ci95"]).clip(lower=lo), high=(t["mean"] + t["ci95"]).clip(upper=hi))


def save(fig, path, footer: str = "") -> None:
    """The figure as PNG (for the report's pages) and as SVG and PDF beside it (for papers);
    `footer`: a line of provenance (data, sweep file, device, commit, date) along its bottom edge."""
    from pathlib import Path

    if footer:
        fig.tight_layout(rect=(0, 0.04, 1, 1))  # room for the line below the axes
        fig.text(0.005, 0.005, footer, fontsize=6, color="0.35", ha="left", va="bottom")
    for suffix in FORMATS:
        fig.savefig(Path(path).with_suffix(suffix), dpi=150)
    plt.close(fig)


def number(v: float) -> str:
    """v with enough decimals that a small value (a reward gain of 0.0004) is not printed as 0.000:
    3 decimals from 0.01 up, else 2 significant digits."""
    if not np.isfinite(v) or v == 0 or abs(v) >= 0.01:
        return f"{v:.3f}"
    return f"{v:.2g}" if abs(v) >= 1e-4 else f"{v:.1e}"


def _cell_text(mean: float, ci: float, n, low=None, high=None) -> str:
    """The mean, its interval (± the half-width, or [low, high] where a bound clipped it) and n."""
    count = f"\nn={int(n)}" if n is not None and np.isfinite(n) else ""
    if not np.isfinite(ci):
        return number(mean) + count
    if low is not None and not (np.isclose(low, mean - ci) and np.isclose(high, mean + ci)):
        return f"{number(mean)}\n[{number(low)}, {number(high)}]{count}"
    return f"{number(mean)}\n±{number(ci)}{count}"


def _heatmap(
    ax, table: pd.DataFrame, rows: str, cols: str, title: str, cbar: str, cmap: str, center=False, limits=None
):
    """Means over rows x cols with each cell's interval, or its count where it has none. `center`:
    a diverging scale centred on 0; `limits`: (vmin, vmax) shared with other panels."""
    piv = table.pivot(index=rows, columns=cols, values="mean").sort_index(ascending=False)
    ci = table.pivot(index=rows, columns=cols, values="ci95").reindex_like(piv)
    count = table.pivot(index=rows, columns=cols, values="n").reindex_like(piv) if "n" in table else None
    ends = [
        table.pivot(index=rows, columns=cols, values=e).reindex_like(piv) if e in table else None
        for e in ("low", "high")
    ]
    vmin, vmax = limits if limits is not None else (None, None)
    if center:
        vmax = np.nanmax(np.abs(piv.values)) or 1.0
        vmin = -vmax
    im = ax.imshow(piv.values, cmap=cmap, aspect="auto", vmin=vmin, vmax=vmax)
    ax.set_xticks(range(len(piv.columns)), [f"{c:g}" for c in piv.columns])
    ax.set_yticks(range(len(piv.index)), [f"{r:g}" for r in piv.index])
    for i in range(piv.shape[0]):
        for j in range(piv.shape[1]):
            if np.isfinite(piv.values[i, j]):
                ax.text(
                    j,
                    i,
                    _cell_text(
                        piv.values[i, j],
                        ci.values[i, j],
                        None if count is None else count.values[i, j],
                        *(None if e is None else e.values[i, j] for e in ends),
                    ),
                    ha="center",
                    va="center",
                    fontsize=9,
                    path_effects=[patheffects.withStroke(linewidth=2, foreground="white")],
                )
    ax.set_title(title, fontsize=12)
    ax.tick_params(labelsize=10)
    plt.colorbar(im, ax=ax, label=cbar, shrink=0.85)


def method_heatmaps(df: pd.DataFrame, metric: str, alpha: float, path, footer: str = "") -> None:
    """Copy-the-teacher, LIFT and the improvement over noise b x slope k (Fig. 3/6/7)."""
    val = validation(df)[lambda v: v["alpha"] == alpha]
    name, unit = METRICS[metric]
    fig, axes = plt.subplots(1, 3, figsize=(18, 5.4))
    tables = {m: summarise(val[val["method"] == m], ["noise", "noise_slope"], metric) for m in ("copy_teacher", "lift")}
    means = pd.concat([t["mean"] for t in tables.values()])
    limits = (float(means.min()), float(means.max()))  # one colour scale for both methods' panels
    for ax, m, title in zip(axes, ("copy_teacher", "lift"), ("copy-the-teacher", "LIFT")):
        _heatmap(
            ax,
            tables[m],
            "noise",
            "noise_slope",
            f"{title}: {name} (α = {alpha:g})",
            unit,
            "viridis_r" if metric == "mae" else "viridis",
            limits=limits,
        )
    # improvement per seed pair: baseline - LIFT for MAE (positive = LIFT better), LIFT - baseline for reward
    key = ["noise", "noise_slope", "seed"]
    paired = val.pivot_table(index=key, columns="method", values=metric).dropna().reset_index()
    sign = 1.0 if metric == "mae" else -1.0
    paired["gain"] = sign * (paired["copy_teacher"] - paired["lift"])
    _heatmap(
        axes[2],
        summarise(paired, ["noise", "noise_slope"], "gain"),
        "noise",
        "noise_slope",
        f"improvement of LIFT (α = {alpha:g})",
        f"{name} gain (positive = LIFT better)",
        "RdBu",
        center=True,
    )
    for ax in axes:
        ax.set_xlabel("noise slope k")
        ax.set_ylabel("noise bias b")
    fig.tight_layout()
    save(fig, path, footer)


def session_index(df: pd.DataFrame) -> pd.Series:
    """Each row's session as a number: 0 ... n-1 for the sessions' rollouts, n for the validation
    (the rollout after the last training, as the paper's Fig. 8 numbers its last point)."""
    n_sess = int(pd.to_numeric(df["session"], errors="coerce").max()) + 1
    return df["session"].map(lambda s: n_sess if str(s) == "val" else int(s))


def sessions_plot(df: pd.DataFrame, path, footer: str = "") -> None:
    """MAE and reward against session for each noise b, LIFT vs copy-the-teacher (Fig. 8): the mean
    over k and alpha within each seed, then over seeds, with the interval over the seeds."""
    d = df.assign(session_n=session_index(df))
    n_sess = int(pd.to_numeric(d["session"], errors="coerce").max()) + 1
    fig, axes = plt.subplots(1, 2, figsize=(14, 5.2))
    colors = plt.cm.plasma(np.linspace(0, 0.85, d["noise"].nunique()))
    for ax, metric in zip(axes, ("mae", "reward")):
        for color, (b, sub) in zip(colors, d.groupby("noise")):
            for method, style in (("lift", "-"), ("copy_teacher", "--")):
                mine = sub[sub["method"] == method]  # seed means first: the seeds are the independent unit
                t = summarise(mine.groupby(["session_n", "seed"])[metric].mean().reset_index(), ["session_n"], metric)
                if len(t):
                    ax.errorbar(
                        t["session_n"],
                        t["mean"],
                        yerr=np.nan_to_num([t["mean"] - t["low"], t["high"] - t["mean"]]),  # clipped at the bound
                        ls=style,
                        color=color,
                        marker="o",
                        ms=3,
                        capsize=2,
                        label=f"b={b:g} {'LIFT' if method == 'lift' else 'copy'}",
                    )
        ax.set_xticks(range(n_sess + 1), [str(i) for i in range(n_sess)] + ["val"])
        ax.set_xlabel("session (rollout before that session's training; val = after the last)")
        ax.set_ylabel(METRICS[metric][1])
        ax.set_title(
            f"{METRICS[metric][0]} over sessions (solid LIFT, dashed copy-the-teacher; "
            f"± 95% t-interval, n = {d['seed'].nunique()} seeds)",
            fontsize=10,
        )
    axes[1].legend(fontsize=9, ncol=2)
    fig.tight_layout()
    save(fig, path, footer)


def beta_lambda_heatmap(df: pd.DataFrame, path, footer: str = "") -> None:
    """Validation MAE over teacher weight beta x pre-training weight lambda (Fig. 2)."""
    val = validation(df)[lambda v: v["method"] == "lift"]
    fig, ax = plt.subplots(figsize=(8.5, 6))
    _heatmap(
        ax,
        summarise(val, ["beta", "lam"], "mae"),
        "beta",
        "lam",
        "LIFT intent MAE over β × λ",
        METRICS["mae"][1],
        "viridis_r",
    )
    ax.set_xlabel("pre-training weight λ")
    ax.set_ylabel("teacher weight β")
    fig.tight_layout()
    save(fig, path, footer)


def user_model_plots(rows: list[dict], path, footer: str = "") -> None:
    """Reward, action magnitude and user-teacher MAE over believed b x k (Fig. 4/5)."""
    t = pd.DataFrame(rows)
    fig, axes = plt.subplots(1, 3, figsize=(18, 5.4))
    for ax, (col, title, unit) in zip(
        axes,
        [
            ("return", "return under true noise", "episode return (−m·steps)"),
            ("action_magnitude", "mean action magnitude", "mean |a| (action units)"),
            ("teacher_mae", "MAE of user vs teacher modes", "MAE (action units)"),
        ],
    ):
        tab = t.rename(columns={col: "mean"}).assign(ci95=float("nan"))  # means over episodes: no seeds
        _heatmap(ax, tab, "b", "k", title, unit, "viridis")
        ax.set_xlabel("believed noise slope k")
        ax.set_ylabel("believed noise bias b")
    fig.tight_layout()
    save(fig, path, footer)


def person_gains(df: pd.DataFrame, path, footer: str = "") -> None:
    """LIFT's validation-MAE gain over copy-the-teacher per target person and believed noise b:
    the seed mean with its 95% t-interval (a sweep over people)."""
    val = validation(df)
    wide = val.pivot_table(
        index=["target", "noise", "noise_slope", "alpha", "seed"], columns="method", values="mae"
    ).dropna()
    gain = (wide["copy_teacher"] - wide["lift"]).rename("gain").reset_index()
    per_seed = gain.groupby(["target", "noise", "seed"])["gain"].mean().reset_index()
    table = summarise(per_seed, ["target", "noise"], "gain")
    people = table.groupby("target")["mean"].mean().sort_values(ascending=False).index.tolist()
    bs = sorted(table["noise"].unique())
    fig, ax = plt.subplots(figsize=(max(6.0, 0.45 * len(people) + 2), 4.2))
    width = 0.8 / len(bs)
    for j, b in enumerate(bs):
        t = table[table["noise"] == b].set_index("target").reindex(people)
        x = np.arange(len(people)) + (j - (len(bs) - 1) / 2) * width
        err = np.nan_to_num(t["ci95"].to_numpy())
        ax.errorbar(x, t["mean"], yerr=err, fmt="o", ms=4, capsize=2, label=f"b = {b:g}")
    ax.axhline(0, color="0.4", lw=0.8)
    ax.set_xticks(np.arange(len(people)), [p.split("/")[-1] for p in people], rotation=60, ha="right")
    ax.set_ylabel("MAE gain (copy-the-teacher − LIFT)", fontsize=11)
    ax.set_title(
        f"LIFT's gain per person (seed means ± 95% t-interval, n = {per_seed['seed'].nunique()} seeds)", fontsize=12
    )
    ax.legend(fontsize=9)
    fig.tight_layout()
    save(fig, path, footer)
