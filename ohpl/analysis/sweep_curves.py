"""The sweeps' tables and figures: success against the start offset (per start row) and against the
floating object's speed, per model, with intervals over agents (``ohpl.analysis.stats``), beside the
paper's marks (``ohpl.analysis.paper``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ohpl.analysis import report, stats
from ohpl.analysis.paper import PAPER_BOTTOM, PAPER_SCRATCH_MOVING
from ohpl.provenance.layout import object_label
from ohpl.proxy.defaults import AUGMENTED_ARCHS
from ohpl.proxy.task import START_ROWS
from ohpl.robot.deploy import lights_only
from ohpl.robot.scene import MOVE_SPEED, START_OFFSET

ROWS = START_ROWS  # the offset sweep's panels: top, middle, bottom
ROW_OF = {start: row for row, starts in ROWS.items() for start in starts}
# sweep: (the scene's parameter it sets, its task, its axis label)
SWEEPS = {"offset": ("start_offset", "static", "start offset (m)"),
          "speed": ("move_speed", "moving", "object speed (m per step per axis)")}
SCRATCH_NOTE = (f"Scratch evaluated as trained (offset {START_OFFSET} m, speed {MOVE_SPEED} m/step), "
                "not retrained per offset or speed.")


def curve_table(runs, sweep: str, resamples: int = stats.RESAMPLES, seed: int = 0):
    """Success (%) over agents per model and value (offset sweep: and per start row), with the
    95 % interval over agents and the pooled binomial SE; one row a cell."""
    rows = runs[runs["sweep"] == sweep]
    if len(rows) == 0:
        raise ValueError(f"no {sweep} runs")
    by = ["method", "arch", "value"] + (["row"] if sweep == "offset" else [])
    table = stats.cell_stats(rows.drop(columns=["sweep"]), by, resamples, seed)
    for col in ("mean", "low", "high", "iqm", "iqm_low", "iqm_high", "pooled", "binomial_se"):
        table[col] = 100 * table[col]
    order = {"row": {r: i for i, r in enumerate(ROWS)}, "method": {"scratch": 0, "ohpl": 1},
             "arch": {"base": 0, "full": 1, **{a: 2 + i for i, a in enumerate(AUGMENTED_ARCHS)}}}  # the paper's first
    table = table.sort_values(by, key=lambda c: c.map(order[c.name]) if c.name in order else c, ignore_index=True)
    return table[[*by, "agents", "seeds", "runs", "mean", "low", "high", "pooled", "binomial_se", "flag"]]


def curve_markdown(table, sweep: str) -> str:
    """One line per model (and row), one column per value: mean % [low, high] over agents."""
    keys = ["method", "arch"] + (["row"] if sweep == "offset" else [])
    values = sorted(table["value"].unique())
    lines = ["| " + " | ".join(k.capitalize() for k in keys) + " | " + " | ".join(f"{v:g}" for v in values) + " |",
             "|" + "---|" * (len(keys) + len(values))]
    for key, g in table.groupby(keys, sort=False):
        cells = g.set_index("value")
        names = [report.METHOD_NAMES.get(key[0], key[0]), *key[1:]]
        lines.append("| " + " | ".join(map(str, names)) + " | " + " | ".join(
            f"{cells.loc[v, 'mean']:.1f} [{cells.loc[v, 'low']:.1f}, {cells.loc[v, 'high']:.1f}]"
            if v in cells.index else "—" for v in values) + " |")
    return "\n".join(lines) + "\n"


def _label(method, arch) -> str:
    return f"{report.METHOD_NAMES.get(method, method)}-{arch}"


def model_counts(runs) -> str:
    """Agents and seeds per model, e.g. "OHPL-base 40 agents (5 seeds)"."""
    counts = stats.agent_scores(runs, ["method", "arch"]).groupby(["method", "arch"], sort=False)["seed"].agg(
        ["size", "nunique"])
    return ", ".join(f"{_label(*k)} {a} agents ({s} seed{'s' * (s != 1)})" for k, (a, s) in counts.iterrows())


def scratch_note(frame) -> str:
    """How Scratch is evaluated, where the frame (runs or table) has Scratch rows; else ""."""
    return SCRATCH_NOTE if (frame["method"] == "scratch").any() else ""


def curve_figure(table, sweep: str, lights: int = 3):
    """Success against the sweep's value, one line per model with its 95 % interval over agents
    (runs from the 9 starts under ``lights`` lights), the models side by side at each value, the
    agents of each in the legend; the offset sweep has one panel per start row,
    with the paper's bottom-row range and the default offset marked; the speed sweep marks the
    paper's Scratch moving success."""
    import matplotlib.pyplot as plt  # deferred: matplotlib

    panels = list(ROWS) if sweep == "offset" else [None]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels) + 1.5, 3.6), sharey=True, squeeze=False)
    values = sorted(table["value"].unique())
    dodge = 0.6 * (min(np.diff(values)) if len(values) > 1 else 1.0) / max(table.groupby(["method", "arch"]).ngroups, 1)
    for ax, row in zip(axes[0], panels):
        cells = table if row is None else table[table["row"] == row]
        models = list(cells.groupby(["method", "arch"], sort=False))
        for i, ((method, arch), g) in enumerate(models):
            x = g["value"] + (i - (len(models) - 1) / 2) * dodge  # side by side: no interval hides another
            agents = int(g["agents"].max())
            ax.errorbar(x, g["mean"], yerr=[g["mean"] - g["low"], g["high"] - g["mean"]], fmt="o-", lw=1.2, ms=4,
                        capsize=2, elinewidth=1, label=f"{_label(method, arch)} ({agents} agents)")
        if row == "bottom":
            ax.axhspan(*PAPER_BOTTOM, color="0.5", alpha=0.12, label="paper OHPL-full, B/BL/BR")
        if sweep == "speed":
            ax.axhline(PAPER_SCRATCH_MOVING, color="0.4", ls=":", label="paper Scratch, moving")
        ax.axvline(START_OFFSET if sweep == "offset" else MOVE_SPEED, color="0.6", ls="--", lw=0.8,
                   label="default (Tables I, II)")
        ax.set_title(f"{row} starts" if row else f"moving object, 9 starts x {lights} light{'s' * (lights != 1)}")
        ax.set_xlabel(SWEEPS[sweep][2])
        ax.set_ylim(-2, 102)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("success % (mean over agents, 95 % interval)")
    report.legend_outside(axes[0][-1])
    fig.tight_layout()
    title = f"Success against {SWEEPS[sweep][2].split(' (')[0]}. {scratch_note(table)}"
    fig.suptitle(title.strip(), fontsize=9, y=1.09)
    return fig


def write_outputs(runs, run_dir, preset: str, objects, resamples: int = stats.RESAMPLES,
                  object_set: str | None = None, figures: bool = True) -> tuple[list, dict]:
    """Per sweep present: ``tables/sweep_<sweep>.csv/.md`` and, with ``figures``, ``figures/fig_sweep_<sweep>``
    (stamped with ``object_set``, by default the current one); returns (the files, the Markdown of each table)."""
    outputs, texts = [], {}
    for sweep in [s for s in SWEEPS if (runs["sweep"] == s).any()]:
        table = curve_table(runs, sweep, resamples)
        texts[sweep] = curve_markdown(table, sweep)
        rows = runs[runs["sweep"] == sweep]
        note = (f"{len(objects)} object(s) ({', '.join(object_label(o) for o in objects)}); "
                f"{model_counts(rows)}{lights_only(rows, '; ')}; preset {preset}. Cells: mean success % over "
                f"agents [95 % interval: two-level bootstrap over agents and runs]. {scratch_note(rows)}").strip()
        outputs += report.write_table(table, texts[sweep], Path(run_dir) / "tables", f"sweep_{sweep}",
                                      f"Success against {SWEEPS[sweep][2]}", note, caption="")
        if figures:
            figure = curve_figure(table, sweep, rows["light"].nunique())
            outputs += report.save_figure(figure, run_dir, f"fig_sweep_{sweep}", preset, objects, object_set)
    return outputs, texts
