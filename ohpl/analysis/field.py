"""The models in the field's terms (rliable, Agarwal et al. 2021): the probability that an agent of
one model scores above an agent of another on the same object, P(X > Y), and performance profiles
(the fraction of agents above each success level), static and moving; a table and two figures.

Models are OHPL's archs (base, full, and every arch beyond the paper's: OHPL-aug and the
augmentation baselines) and Scratch (both archs as one model). Each comparison is stratified by
object: every agent of X against every agent of Y of the same object, then the mean over objects.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ohpl.analysis import stats
from ohpl.analysis.report import finish_panels, markdown_table, save_figure, write_frame

PAPER_ARCHS = ("base", "full")
SCRATCH = ("scratch", None)  # Scratch's two archs as one model
PROFILE_LEVELS = np.linspace(0.0, 1.0, 101)


def model_name(model) -> str:
    method, arch = model
    return "Scratch" if method == "scratch" else f"OHPL-{arch}"


def models(runs: pd.DataFrame) -> list[tuple]:
    """The models present: OHPL's archs, the paper's first, then Scratch."""
    ohpl = set(runs.loc[runs["method"] == "ohpl", "arch"])
    archs = [a for a in PAPER_ARCHS if a in ohpl] + sorted(ohpl - set(PAPER_ARCHS))
    return [("ohpl", a) for a in archs] + ([SCRATCH] if (runs["method"] == "scratch").any() else [])


def pairs(present) -> list[tuple]:
    """(X, Y): OHPL-full against OHPL-base, OHPL-full against Scratch, and every arch beyond the
    paper's against OHPL-full and against Scratch, where both are present."""
    beyond = [m for m in present if m[0] == "ohpl" and m[1] not in PAPER_ARCHS]
    wanted = [(("ohpl", "full"), ("ohpl", "base")), (("ohpl", "full"), SCRATCH)]
    wanted += [(x, y) for x in beyond for y in (("ohpl", "full"), SCRATCH)]
    return [(x, y) for x, y in wanted if x in present and y in present]


def _scores(runs: pd.DataFrame, model, task: str) -> pd.DataFrame:
    method, arch = model
    rows = runs[(runs["task"] == task) & (runs["method"] == method)]
    if arch is not None:
        rows = rows[rows["arch"] == arch]
    return stats.agent_scores(rows)


def improvement_table(runs: pd.DataFrame, resamples: int = stats.RESAMPLES, seed: int = 0) -> pd.DataFrame:
    """One row per task and pair of models: P(X > Y) with its 95 % interval, and the agents of each."""
    rows = []
    for task in [t for t in ("static", "moving") if (runs["task"] == t).any()]:
        for x, y in pairs(models(runs[runs["task"] == task])):
            a, b = _scores(runs, x, task), _scores(runs, y, task)
            p = stats.probability_of_improvement(a, b, ("object",), resamples, seed)
            rows.append({"task": task, "x": model_name(x), "y": model_name(y), "p": p["p"], "low": p["low"],
                         "high": p["high"], "objects": p["strata"], "agents_x": len(a), "agents_y": len(b)})
    return pd.DataFrame(rows)


def improvement_figure(table: pd.DataFrame):
    """P(X > Y) with its interval, one line per pair, a panel per task; 0.5: neither is better."""
    import matplotlib.pyplot as plt  # deferred: matplotlib

    tasks = list(dict.fromkeys(table["task"]))
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.6 * len(tasks), 0.45 * table.groupby("task").size().max() + 1.4),
                             squeeze=False, sharey=True)
    for ax, task in zip(axes[0], tasks):
        g = table[table["task"] == task].reset_index(drop=True)
        y = np.arange(len(g))[::-1]
        ax.errorbar(g["p"], y, xerr=[g["p"] - g["low"], g["high"] - g["p"]], fmt="o", color="k", capsize=3)
        ax.axvline(0.5, color="0.5", ls="--", lw=0.8)
        ax.set_yticks(y, [f"{r.x} > {r.y} ({r.agents_x} vs {r.agents_y} agents)" for r in g.itertuples()], fontsize=8)
        ax.set_xlim(0, 1)
        ax.set_xlabel("P(X > Y), same object (95 % interval)")
        ax.set_title(f"{task} reach", fontsize=10)
        ax.grid(alpha=0.3, axis="x")
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    return fig


def profile_figure(runs: pd.DataFrame, resamples: int = stats.RESAMPLES, seed: int = 0):
    """Performance profiles: the fraction of agents whose success is above each level, per model
    (with its 95 % interval over agents as a band), a panel per task."""
    import matplotlib.pyplot as plt  # deferred: matplotlib

    tasks = [t for t in ("static", "moving") if (runs["task"] == t).any()]
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.6 * len(tasks) + 1.8, 3.4), squeeze=False, sharey=True)
    for ax, task in zip(axes[0], tasks):
        for model in models(runs[runs["task"] == task]):
            s = _scores(runs, model, task)
            prof = stats.performance_profile(s["score"], PROFILE_LEVELS, resamples, seed)
            line, = ax.plot(100 * prof["threshold"], prof["fraction"], label=f"{model_name(model)} ({len(s)} agents)")
            ax.fill_between(100 * prof["threshold"], prof["low"], prof["high"], color=line.get_color(), alpha=0.15,
                            lw=0)
        ax.set_xlabel("success level (%)")
        ax.set_title(f"{task} reach", fontsize=10)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    return finish_panels(fig, axes, "fraction of agents above the level", rect=(0, 0.05, 1, 1))


NOTE = ("P(X > Y): the chance that an agent of X scores above an agent of Y of the same object (ties count "
        "half), averaged over the objects both have; interval: 95 % bootstrap of each side's agents and "
        "runs within every object (rliable's probability of improvement, over agents). Scratch: both archs.")


def write_field(runs: pd.DataFrame, out_dir, preset: str, objects, object_set: str | None = None,
                figure_dir=None) -> list[Path]:
    """``<out_dir>/probability_of_improvement.csv`` and ``.md``; with ``figure_dir``, the
    ``probability_of_improvement`` and ``performance_profile`` figures in ``<figure_dir>/figures/``."""
    table = improvement_table(runs)
    if table.empty:
        return []
    text = f"# Probability of improvement\n\n{NOTE}\n\n{markdown_table(table.round(3))}\n"
    paths = write_frame(table, text, out_dir, "probability_of_improvement", "%.4f")
    if figure_dir is not None:
        paths += save_figure(improvement_figure(table), figure_dir, "probability_of_improvement", preset, objects,
                             object_set)
        paths += save_figure(profile_figure(runs), figure_dir, "performance_profile", preset, objects, object_set)
    return paths
