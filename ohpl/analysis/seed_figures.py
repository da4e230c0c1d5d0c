"""Tables I and II over agents (figures with the paper's values marked, and Markdown/CSV tables),
the seed spread (one dot an agent) and the paired full-minus-base differences.

Each figure function takes reach runs (``ohpl.analysis.claims.load_reach_runs``) and returns a matplotlib
figure; ``save_figures`` writes all of them with ``ohpl.analysis.report.save_figure``, ``write_tables`` the
two tables.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from ohpl.analysis import stats  # noqa: E402
from ohpl.analysis.paper import PAPER_TABLE1, PAPER_TABLE2, TABLE2_OBJECTS  # noqa: E402
from ohpl.analysis.report import METHOD_NAMES, MODELS, STARTS, finish_panels, legend_outside, save_figure  # noqa: E402
from ohpl.provenance.manifest import atomic_write, write_text  # noqa: E402
from ohpl.proxy.defaults import AUG_ARCH  # noqa: E402

COLOURS = {m: f"C{i}" for i, m in enumerate(MODELS + ((METHOD_NAMES["ohpl"], AUG_ARCH),))}  # as the sweeps' lines


def objects_of(runs: pd.DataFrame) -> list[str]:
    """The runs' objects, in Table II's order, then any others."""
    present = list(dict.fromkeys(runs["object"]))
    return [o for o in TABLE2_OBJECTS if o in present] + [o for o in present if o not in TABLE2_OBJECTS]


def _models(runs: pd.DataFrame) -> list[tuple[str, str]]:
    have = {(METHOD_NAMES.get(m, m), a) for m, a in zip(runs["method"], runs["arch"])}
    return [m for m in MODELS if m in have] + sorted(have - set(MODELS))


def _model_rows(frame: pd.DataFrame, model) -> pd.DataFrame:
    method = {v: k for k, v in METHOD_NAMES.items()}.get(model[0], model[0])
    return frame[(frame["method"] == method) & (frame["arch"] == model[1])]


def _by_seed(frame: pd.DataFrame, objects, centre: float, width: float) -> np.ndarray:
    """x of each row: its object's slot at ``centre``, spread over ``width`` by seed so no dot hides another."""
    rank = frame.groupby("object", sort=False)["seed"].rank(method="first").to_numpy() - 1
    count = frame.groupby("object", sort=False)["seed"].transform("size").to_numpy()
    base = np.array([objects.index(o) for o in frame["object"]], dtype=float) + centre
    return base + (rank - (count - 1) / 2) * width / np.maximum(count, 1)


def _tasks(runs: pd.DataFrame) -> list[str]:
    if "task" not in runs.columns:
        raise ValueError("the runs frame lacks column task (static or moving)")
    tasks = [t for t in ("static", "moving") if (runs["task"] == t).any()]
    if not tasks:
        raise ValueError("no static or moving runs to plot")
    return tasks


def _task(runs: pd.DataFrame, task: str) -> pd.DataFrame:
    rows = runs[runs["task"] == task] if "task" in runs.columns else runs
    if len(rows) == 0:
        raise ValueError(f"no {task} runs to plot")
    return rows


def table_figure(runs: pd.DataFrame, column: str, columns, paper: dict, title: str,
                 resamples: int = stats.RESAMPLES, seed: int = 0):
    """Success % per ``column`` value and model: mean over agents with its 95 % interval (filled
    marker and bar; an open circle where every agent scored the same, so the bootstrap has no
    spread to show), the paper's value (open diamond just right of it); the agents a cell in the legend."""
    cells = stats.cell_stats(runs, ["method", "arch", column], resamples, seed)
    models = _models(runs)
    fig, ax = plt.subplots(figsize=(1.0 * len(columns) + 2.5, 3.8))
    width = 0.8 / max(len(models), 1)
    for i, model in enumerate(models):
        c = _model_rows(cells, model).set_index(column).reindex(list(columns))
        x = np.arange(len(columns)) + (i - (len(models) - 1) / 2) * width
        err = np.vstack([c["mean"] - c["low"], c["high"] - c["mean"]]) * 100
        lo, hi = int(c["agents"].min()), int(c["agents"].max())
        count = f"{hi} agent{'s' * (hi > 1)}" if lo == hi else f"{lo}-{hi} agents"
        ax.errorbar(x, 100 * c["mean"], yerr=err, fmt="o", ms=4, capsize=2, color=COLOURS.get(model),
                    label=f"{model[0]}-{model[1]} ({count} a cell)")
        alike = (c["low"] == c["high"]).to_numpy()  # every agent scored the same: no spread to resample
        ax.plot(x[alike], 100 * c["mean"][alike], "o", ms=7, mfc="white", color=COLOURS.get(model), zorder=3)
        ref = [paper.get(model, {}).get(col, (np.nan,))[0] for col in columns]
        ax.plot(x + width / 3, ref, "D", ms=5, mfc="none", color=COLOURS.get(model))
    ax.plot([], [], "D", ms=5, mfc="none", color="0.3", label="paper")
    ax.plot([], [], "o", ms=7, mfc="white", color="0.3", label="every agent alike: an interval of no\nwidth, not certainty")
    ax.set_xticks(np.arange(len(columns)), [str(c) for c in columns])
    ax.set_ylim(-3, 103)
    ax.set_ylabel("success % (mean over agents, 95 % CI)")
    ax.set_title(title, fontsize=10)
    legend_outside(ax)
    fig.tight_layout(rect=(0, 0.03, 1, 0.95))
    return fig


def table1_figure(runs: pd.DataFrame, **kw):
    """Table I over agents: static success per start."""
    return table_figure(_task(runs, "static"), "start", STARTS, PAPER_TABLE1,
                        "Table I over agents: static reach, per start", **kw)


def table2_figure(runs: pd.DataFrame, **kw):
    """Table II over agents: moving success per object."""
    moving = _task(runs, "moving")
    return table_figure(moving, "object", objects_of(moving), PAPER_TABLE2,
                        "Table II over agents: moving reach, per object", **kw)


def seed_spread_figure(runs: pd.DataFrame):
    """One dot per agent (its success over all its runs), per object and model; static and moving
    side by side, a bar at each model's mean over seeds."""
    tasks = _tasks(runs)
    objects, models = objects_of(runs), _models(runs)
    fig, axes = plt.subplots(1, len(tasks), figsize=(6.5 * len(tasks), 3.9), squeeze=False, sharey=True)
    width = 0.8 / len(models)
    for ax, task in zip(axes[0], tasks):
        scores = stats.agent_scores(runs[runs["task"] == task])
        for i, model in enumerate(models):
            s = _model_rows(scores, model)
            pos = _by_seed(s, objects, (i - (len(models) - 1) / 2) * width, width)
            ax.scatter(pos, 100 * s["score"], s=14, color=COLOURS.get(model), alpha=0.8,
                       label=f"{model[0]}-{model[1]} ({len(s)} agents, {s['seed'].nunique()} seeds)", zorder=3)
            for obj, mean in s.groupby("object", sort=False)["score"].mean().items():
                x = objects.index(obj) + (i - (len(models) - 1) / 2) * width
                ax.hlines(100 * mean, x - width / 2, x + width / 2, color=COLOURS.get(model), lw=1)
        ax.set_xticks(np.arange(len(objects)), objects, fontsize=8)
        for x in np.arange(len(objects) - 1) + 0.5:
            ax.axvline(x, color="0.9", lw=0.8)
        ax.set_ylim(-3, 103)
        ax.set_title(f"{task} reach: one dot per agent (seed), bar = mean over seeds", fontsize=9)
    return finish_panels(fig, axes, "agent's success %")


def differences_figure(runs: pd.DataFrame, resamples: int = stats.RESAMPLES, seed: int = 0):
    """OHPL full minus base, paired by object and seed: one dot per pair per object, and the mean
    over pairs with its 95 % interval at the right ("all"); static and moving side by side."""
    ohpl = runs[runs["method"] == "ohpl"]
    if len(ohpl) == 0:
        raise ValueError("no OHPL runs to plot")
    tasks = _tasks(ohpl)
    terms = [(1.0, {"arch": "full"}), (-1.0, {"arch": "base"})]
    objects = objects_of(ohpl)
    fig, axes = plt.subplots(1, len(tasks), figsize=(6.0 * len(tasks), 3.6), squeeze=False, sharey=True)
    for ax, task in zip(axes[0], tasks):
        rows = ohpl[ohpl["task"] == task]
        pairs, _ = stats.pair_scores(rows, terms)
        x = _by_seed(pairs, objects, 0.0, 0.6)
        ax.scatter(x, 100 * pairs["diff"], s=16, color="C3", alpha=0.8, zorder=3, label="one (object, seed) pair")
        per = pairs.groupby("object", sort=False)["diff"].mean()
        ax.scatter([objects.index(o) for o in per.index], 100 * per, marker="_", s=200, color="k", zorder=4,
                   label="object mean")
        res = stats.paired_contrast(rows, terms, resamples=resamples, seed=seed).iloc[0]
        ax.errorbar([len(objects)], [100 * res["mean"]], yerr=[[100 * (res["mean"] - res["low"])],
                                                               [100 * (res["high"] - res["mean"])]],
                    fmt="s", color="k", capsize=3, label=f"mean over {res['pairs']} pairs, 95 % CI")
        ax.axhline(0, color="0.5", lw=0.8)
        ax.set_xticks(np.arange(len(objects) + 1), objects + ["all"], fontsize=8)
        ax.set_ylim(-105, 105)
        ax.set_title(f"{task} reach: OHPL full - base, paired by object and seed", fontsize=9)
    return finish_panels(fig, axes, "success difference (pp)")


def save_figures(runs: pd.DataFrame, out_dir, preset: str, object_set: str | None = None, **kw) -> list:
    """Write the four figures to ``<out_dir>/figures/`` (png and pdf, stamped with ``object_set``,
    by default the current one); the full-minus-base differences only when the runs have OHPL agents
    of both archs (not OHPL-aug's run on its own)."""
    objects = objects_of(runs)
    figures = {"table1_over_agents": table1_figure(runs, **kw), "table2_over_agents": table2_figure(runs, **kw),
               "seed_spread": seed_spread_figure(runs)}
    if {"base", "full"} <= set(runs.loc[runs["method"] == "ohpl", "arch"]):
        figures["full_minus_base"] = differences_figure(runs, **kw)
    return [p for name, fig in figures.items() for p in save_figure(fig, out_dir, name, preset, objects, object_set)]


ALL = "all"  # the column of every run of the model: each agent's success over them, then the mean over agents
TABLE_NOTE = ("Cells: mean success % over agents [95 % two-level bootstrap interval] (number of agents); "
              "IQM: interquartile mean over agents; binomial SE: the paper's sqrt(p(1-p)/n) over the pooled "
              "runs, which treats one agent's runs as independent. Paper: success % (SE %) as printed. "
              "Column all: every run of the model (each agent's success over all of its runs, then the mean "
              "over agents); the paper's is the mean of its row.")


def table_over_agents(runs: pd.DataFrame, task: str, resamples: int = stats.RESAMPLES, seed: int = 0):
    """Table I (``task="static"``, per start) or II (``"moving"``, per object) over agents: the long
    frame (``ohpl.analysis.stats.cell_stats`` columns in %, plus the paper's) and its Markdown, ours
    above the paper's."""
    rows = _task(runs, task)
    column, columns, paper = (("start", list(STARTS), PAPER_TABLE1) if task == "static"
                              else ("object", objects_of(rows), PAPER_TABLE2))
    cells = pd.concat([stats.cell_stats(rows, ["method", "arch", column], resamples, seed),
                       stats.cell_stats(rows, ["method", "arch"], resamples, seed).assign(**{column: ALL})])
    columns = [*columns, ALL]
    lines = ["| Method | Arch. | Source | " + " | ".join(columns) + " |", "|" + "---|" * (3 + len(columns))]
    long = []
    for model in _models(rows):
        c = _model_rows(cells, model).set_index(column).reindex(columns)
        ref = [paper.get(model, {}).get(col, (np.nan, np.nan)) for col in columns[:-1]]
        ref.append((np.mean([m for m, _ in ref]), np.nan) if model in paper else (np.nan, np.nan))
        pct = c[["mean", "low", "high", "iqm", "pooled", "binomial_se"]] * 100
        long.append(pct.assign(method=model[0], arch=model[1], agents=c["agents"], seeds=c["seeds"], flag=c["flag"],
                               paper_success=[r[0] for r in ref], paper_se=[r[1] for r in ref]).reset_index())
        lines.append(f"| {model[0]} | {model[1]} | ours | " + " | ".join(
            "—" if pd.isna(r["mean"]) else f"{r['mean']:.1f} [{r['low']:.1f}, {r['high']:.1f}] ({int(r['agents'])})"
            for _, r in c.assign(**pct).iterrows()) + " |")
        lines.append("| | | IQM; binomial SE | " + " | ".join(
            "—" if pd.isna(r["iqm"]) else f"{r['iqm']:.1f}; {r['binomial_se']:.1f}"
            for _, r in pct.iterrows()) + " |")
        lines.append("| | | paper | " + " | ".join("—" if np.isnan(m) else f"{m:.1f}" if np.isnan(se) else
                                                    f"{m:.1f} ({se:.1f})" for m, se in ref) + " |")
    order = ["method", "arch", column, "agents", "seeds"]
    long = pd.concat(long, ignore_index=True)
    return long[order + [c for c in long.columns if c not in order]], "\n".join(lines) + "\n"


def write_tables(runs: pd.DataFrame, out_dir, **kw) -> list:
    """``<out_dir>/table1_over_agents`` and ``table2_over_agents`` (.csv and .md) for the tasks present."""
    paths = []
    for task, name, title in (("static", "table1_over_agents", "Table I over agents: static reach, per start"),
                              ("moving", "table2_over_agents", "Table II over agents: moving reach, per object")):
        if task not in _tasks(runs):
            continue
        long, md = table_over_agents(runs, task, **kw)
        paths.append(atomic_write(Path(out_dir) / f"{name}.csv",
                                  lambda tmp, long=long: long.to_csv(tmp, index=False, float_format="%.2f")))
        paths.append(write_text(Path(out_dir) / f"{name}.md", f"# {title}\n\n{TABLE_NOTE}\n\n{md}"))
    return paths
