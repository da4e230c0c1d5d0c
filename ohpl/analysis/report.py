"""Tables and figures of the study: Table I (static) and Table II (moving) with the paper's numbers
beside ours, learning-curve smoothing, and one figure-saving helper that stamps every figure.

Success ratios are pooled over every run of a cell and reported with the standard error
``sqrt(p (1 - p) / n)`` (``ohpl.proxy.task.success_stats``), as in the paper: Table I pools 8 objects x
3 lights per start (n = 24), Table II pools 3 lights x 9 starts x 3 trials per object (n = 81).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ohpl.analysis import stats
from ohpl.analysis.paper import PAPER_TABLE1, PAPER_TABLE2, TABLE2_OBJECTS
from ohpl.provenance.layout import object_label
from ohpl.provenance.manifest import atomic_write, write_text
from ohpl.proxy.task import STARTS, success_stats

MODELS = (("Scratch", "base"), ("Scratch", "full"), ("OHPL", "base"), ("OHPL", "full"))
METHOD_NAMES = {"scratch": "Scratch", "ohpl": "OHPL"}


# -- numbers -----------------------------------------------------------------------------------------

def running_success(success, window: int = 30) -> np.ndarray:
    """Success averaged over the past ``window`` episodes (fewer at the start), as in Fig. 3."""
    s = np.asarray(success, dtype=float)
    if s.size == 0:
        return s
    c = np.concatenate([[0.0], np.cumsum(s)])
    idx = np.arange(1, s.size + 1)
    lo = np.maximum(0, idx - window)
    return (c[idx] - c[lo]) / (idx - lo)


def pooled(df, by):
    """Success ratio, n and SE per group of ``by`` over the rows (one row per run, ``success`` 0/1)."""
    rows = [(*key, *success_stats(g.to_numpy()), len(g)) for key, g in df.groupby(list(by), sort=False)["success"]]
    return pd.DataFrame(rows, columns=[*by, "success", "se", "n"])[[*by, "success", "n", "se"]]


def _model_key(method, arch):
    return (METHOD_NAMES.get(str(method).lower(), str(method)), arch)


def _cell(p, se):
    return "—" if p is None or (isinstance(p, float) and np.isnan(p)) else f"{p:.1f} ({se:.1f})"


def table(runs, column: str, columns, paper: dict):
    """Long table (method, arch, ``column``, n, success %, SE %, paper success %, paper SE %) and its
    Markdown with our row above the paper's for each model."""
    cells = pooled(runs, ["method", "arch", column])
    rows = []
    for method, arch in MODELS:
        for col in columns:
            hit = cells[(cells["method"].map(lambda m: _model_key(m, arch)[0]) == method)
                        & (cells["arch"] == arch) & (cells[column] == col)]
            ours = (100 * hit["success"].iloc[0], 100 * hit["se"].iloc[0], int(hit["n"].iloc[0])) if len(hit) else (
                np.nan, np.nan, 0)
            ref = paper.get((method, arch), {}).get(col, (np.nan, np.nan))
            rows.append({"method": method, "arch": arch, column: col, "n": ours[2], "success": ours[0], "se": ours[1],
                         "paper_success": ref[0], "paper_se": ref[1]})
    long = pd.DataFrame(rows)
    long = long[long.groupby(["method", "arch"])["n"].transform("sum") > 0].reset_index(drop=True)
    head = "| Method | Arch. | Source | " + " | ".join(map(str, columns)) + " |"
    lines = [head, "|" + "---|" * (3 + len(columns))]
    for (method, arch), grp in long.groupby(["method", "arch"], sort=False):
        g = grp.set_index(column)
        ours = [_cell(g.loc[c, "success"], g.loc[c, "se"]) + (f" n={g.loc[c, 'n']}" if g.loc[c, "n"] else "")
                for c in columns]
        ref = [_cell(g.loc[c, "paper_success"], g.loc[c, "paper_se"]) for c in columns]
        lines.append(f"| {method} | {arch} | ours | " + " | ".join(ours) + " |")
        lines.append("| | | paper | " + " | ".join(ref) + " |")
    return long, "\n".join(lines) + "\n"


def static_table(runs):
    """Table I: success per start, pooled over objects, lights and trials."""
    return table(runs, "start", STARTS, PAPER_TABLE1)


def moving_table(runs):
    """Table II: success per object, pooled over lights, starts and trials."""
    objects = list(dict.fromkeys(runs["object"]))
    order = [o for o in TABLE2_OBJECTS if o in objects] + [o for o in objects if o not in TABLE2_OBJECTS]
    return table(runs, "object", order, PAPER_TABLE2)


PAPER_CAPTION = "Cells: success % (SE %) over the n runs pooled; ours above, the paper's below."
SUCCESS_CAPTION = "Cells: success % (SE %)."


def default_caption(long) -> str | None:
    """What the cells of a table made from ``long`` are: the success captions for the frames of
    ``table`` and ``pooled``; None (the columns name them) for any other."""
    columns = set(long.columns)
    if {"paper_success", "paper_se"} <= columns:
        return PAPER_CAPTION
    return SUCCESS_CAPTION if {"success", "se"} <= columns else None


def write_table(long, markdown: str, out_dir, name: str, title: str = "", note: str = "",
                caption: str | None = None) -> list[Path]:
    """``<out_dir>/<name>.csv`` and ``<name>.md`` (atomic). The Markdown's header: ``title``,
    then ``caption`` (what the cells are; by default ``default_caption(long)``, "" for none)."""
    caption = default_caption(long) if caption is None else caption
    text = (f"# {title}\n\n" if title else "") + (f"{caption}\n\n" if caption else "") + markdown
    return write_frame(long, text + (f"\n{note}\n" if note else ""), out_dir, name)


def write_frame(frame, text: str, out_dir, name: str, float_format: str = "%.2f") -> list[Path]:
    """``<out_dir>/<name>.csv`` (``frame``, floats as ``float_format``) and ``<name>.md`` (``text``), atomic."""
    out_dir = Path(out_dir)
    csv = atomic_write(out_dir / f"{name}.csv", lambda tmp: frame.to_csv(tmp, index=False, float_format=float_format))
    return [csv, write_text(out_dir / f"{name}.md", text)]


# -- figures --------------------------------------------------------------------------------------------

def stamp_text(preset: str, objects, object_set: str | None = None) -> tuple[str, str | None]:
    """The figure's footer: the object set used and, for a smoke preset, a warning label."""
    from ohpl.robot.objects import object_set as current_set  # deferred: pybullet

    names = ", ".join(object_label(str(o)) for o in objects)
    footer = f"object set: {object_set or current_set()} ({names}) | preset: {preset}"
    warn = None if preset == "paper" else f"{str(preset).upper()} SMOKE RUN — not paper scale"
    return footer, warn


def legend_outside(ax) -> None:
    """The axes' legend beside them, to the right, in small type."""
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)


def finish_panels(fig, axes, ylabel: str, rect=(0, 0.03, 1, 0.95)):
    """A row of panels: ``ylabel`` on the first, the legend beside the last, laid out in ``rect``."""
    axes[0, 0].set_ylabel(ylabel)
    legend_outside(axes[0, -1])
    fig.tight_layout(rect=rect)
    return fig


def save_figure(fig, run_dir, name: str, preset: str, objects, object_set: str | None = None) -> list[Path]:
    """Stamp ``fig`` and write ``<run_dir>/figures/<name>.png`` and ``.pdf`` atomically."""
    import matplotlib.pyplot as plt  # deferred: matplotlib

    footer, warn = stamp_text(preset, objects, object_set)
    fig.text(0.01, 0.005, footer, fontsize=7, color="0.3", ha="left", va="bottom")
    if warn:
        fig.text(0.5, 0.995, warn, fontsize=11, color="red", weight="bold", ha="center", va="top",
                 bbox={"facecolor": "white", "edgecolor": "red", "alpha": 0.85})
    out = Path(run_dir) / "figures"
    paths = []
    for ext, metadata in (("png", {"Description": footer}),  # the footer, readable by a program too
                          ("pdf", {"CreationDate": None, "Subject": footer})):  # no date: a re-run's PDF is the same
        paths.append(atomic_write(out / f"{name}.{ext}", lambda tmp, ext=ext, metadata=metadata: fig.savefig(
            tmp, format=ext, dpi=150, bbox_inches="tight", metadata=metadata)))
    plt.close(fig)
    return paths


def montage_figure(capture_dirs, titles):
    """Fig. 6: each object's goal view above, its ``I`` below."""
    import matplotlib.pyplot as plt  # deferred: matplotlib

    from ohpl.proxy.images import load_image  # deferred: OpenCV

    fig, axes = plt.subplots(2, len(capture_dirs), figsize=(1.9 * len(capture_dirs) + 0.6, 4.2), squeeze=False)
    for col, (d, title) in enumerate(zip(capture_dirs, titles)):
        for row, name in enumerate(("object.png", "image.png")):
            axes[row, col].imshow(load_image(Path(d) / name))
            axes[row, col].set_xticks([]), axes[row, col].set_yticks([])
        axes[0, col].set_title(title, fontsize=9)
    axes[0, 0].set_ylabel("goal view")
    axes[1, 0].set_ylabel(r"$\mathcal{I}$ (M, lit left)")
    fig.tight_layout(rect=(0, 0.03, 1, 0.95))
    return fig


def views_figure(capture_dirs, titles, starts=("BL", "BR", "TL", "TR"), light="left"):
    """Fig. 7: hand-eye views from the given starts, one row per object."""
    import matplotlib.pyplot as plt  # deferred: matplotlib

    from ohpl.proxy.images import load_image  # deferred: OpenCV

    fig, axes = plt.subplots(len(capture_dirs), len(starts), figsize=(2.0 * len(starts), 2.1 * len(capture_dirs) + 0.5),
                             squeeze=False)
    for r, (d, title) in enumerate(zip(capture_dirs, titles)):
        for c, s in enumerate(starts):
            axes[r, c].imshow(load_image(Path(d) / "test" / f"{s}_{light}.png"))
            axes[r, c].set_xticks([]), axes[r, c].set_yticks([])
            if r == 0:
                axes[r, c].set_title(s)
        axes[r, 0].set_ylabel(title)
    fig.tight_layout(rect=(0, 0.03, 1, 0.95))
    return fig


def curves_figure(histories: dict, window: int = 30, ylabel: str = "success rate", ncols: int = 4):
    """One panel per object, a line per arch: success averaged over the past ``window`` episodes;
    with several seeds, the mean over seeds and a band from the lowest to the highest seed.

    ``histories``: ``{object: {arch: DataFrame with a 'success' column, or a list of them (one a seed)}}``."""
    import matplotlib.pyplot as plt  # deferred: matplotlib

    n = len(histories)
    ncols = min(ncols, n)
    nrows = int(np.ceil(n / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(2.6 * ncols + 0.4, 2.2 * nrows + 0.7), squeeze=False, sharey=True)
    for ax, (obj, per_arch) in zip(axes.flat, histories.items()):
        for arch, hists in per_arch.items():
            hists = [hists] if isinstance(hists, pd.DataFrame) else list(hists)
            length = min(len(h) for h in hists)
            curves = np.stack([running_success(h["success"], window)[:length] for h in hists])
            label = arch if len(hists) == 1 else f"{arch} ({len(hists)} seeds)"
            line, = ax.plot(np.arange(length), curves.mean(axis=0), label=label)
            if len(hists) > 1:
                ax.fill_between(np.arange(length), curves.min(axis=0), curves.max(axis=0), color=line.get_color(),
                                alpha=0.2, lw=0)
        ax.set_title(obj, fontsize=9)
        ax.set_ylim(0, 1.02)
        ax.set_xlabel("episode", fontsize=8)
    for ax in axes.flat[n:]:
        ax.set_axis_off()
    for ax in axes[:, 0]:
        ax.set_ylabel(f"{ylabel}\n(past {window} ep.)", fontsize=8)
    axes.flat[0].legend(fontsize=7)
    fig.tight_layout(rect=(0, 0.03, 1, 0.94))
    return fig


ARCH_STYLES = {"base": "--", "full": "-"}


def zoomed_ylim(low: float, floor: float = 0.0, step: float = 0.05, min_span: float = 0.1) -> tuple[float, float]:
    """A success axis from just below ``low`` (the lowest point, error bar included), rounded down
    to ``step`` and never below ``floor``, to just above 1; at least ``min_span`` tall."""
    bottom = max(floor, np.floor((low - step / 4) / step) * step)
    return float(min(bottom, 1.0 - min_span)), 1.0 + min_span / 10


def corruption_cells(results, resamples: int | None = None):
    """Fig. 5's cells: per (arch, condition, threshold) the mean success over agents with its 95 %
    interval, and the pooled binomial SE (``ohpl.analysis.stats.cell_stats``; a run's success is ``hit``)."""
    return stats.cell_stats(results.rename(columns={"hit": "success"}), ["arch", "condition", "threshold"],
                            resamples or stats.RESAMPLES)


def corruption_figure(results, panels=None, floor: float = 0.0, resamples: int | None = None):
    """Fig. 5: success against the overlap threshold, one panel per corruption kind, base dashed,
    full solid, a colour per condition, error bars the 95 % interval over agents; the y axis zoomed
    to the data (``zoomed_ylim``, never below ``floor``). ``results``: a frame from ``ohpl.proxy.corruption.run``."""
    import matplotlib.pyplot as plt  # deferred: matplotlib
    from matplotlib.lines import Line2D  # deferred: matplotlib

    panels = panels or {"Gaussian blur": ["original", "blur 7", "blur 15"],
                        "Gaussian noise": ["original", "noise 10", "noise 20"],
                        "Illumination": ["original", "light right", "light above"]}
    shown = results[results["condition"].isin({c for conds in panels.values() for c in conds})]
    cells = corruption_cells(shown, resamples) if len(shown) else None
    fig, axes = plt.subplots(1, len(panels), figsize=(4.0 * len(panels), 4.0), squeeze=False, sharey=True)
    styles = [Line2D([], [], color="0.2", ls=ls, label=f"OHPL-{a}") for a, ls in ARCH_STYLES.items()
              if a in set(shown["arch"])]  # line style: arch; colour: condition
    for ax, (title, conds) in zip(axes[0], panels.items()):
        labels = []
        for i, cond in enumerate(conds):
            for arch, style in ARCH_STYLES.items():
                d = cells[(cells["arch"] == arch) & (cells["condition"] == cond)].sort_values("threshold") \
                    if cells is not None else []
                if len(d):
                    ax.errorbar(d["threshold"], d["mean"], yerr=[d["mean"] - d["low"], d["high"] - d["mean"]],
                                ls=style, color=f"C{i}", marker="o", ms=3, capsize=2)
            label = "light left (original)" if title == "Illumination" and cond == "original" else cond
            labels.append(Line2D([], [], color=f"C{i}", marker="o", ms=5, ls="none", label=label))
        ax.legend(handles=styles + labels, fontsize=7, loc="lower left")
        ax.set_title(title)
        ax.set_xlabel("overlap threshold")
        ax.grid(alpha=0.3)
    if cells is not None:
        axes[0, 0].set_ylim(*zoomed_ylim(float(cells["low"].min()), floor))
    axes[0, 0].set_ylabel("success ratio (mean over agents, 95 % interval)")
    fig.tight_layout(rect=(0, 0.03, 1, 0.93))
    return fig


def localisation_figure(image, run: dict, n_states: int = 8):
    """Fig. 4: (a) the boxes of one rollout on ``I``, dark blue to yellow, up to the first success
    (plus one step); (b) the input states along it."""
    import matplotlib.pyplot as plt  # deferred: matplotlib

    from ohpl.proxy.viz import plot_episode  # deferred: OpenCV

    end = len(run["boxes"]) if run.get("steps_to_success") is None else run["steps_to_success"] + 2
    boxes, states = run["boxes"][:end], run["states"][:end]
    n = min(n_states, len(states))
    rows, cols = (2, (n + 1) // 2) if n > 4 else (1, n)
    fig = plt.figure(figsize=(3.4 + 1.4 * cols, 3.9), layout="constrained")
    fig.get_layout_engine().set(rect=(0, 0.04, 1, 0.9))  # room for save_figure's footer and label
    left, right = fig.subfigures(1, 2, width_ratios=(3.4, 1.4 * cols))
    ax_image = left.subplots()
    grid = right.subplots(rows, cols, squeeze=False)
    for ax in grid.flat[n:]:
        ax.set_axis_off()
    plot_episode(ax_image, list(grid.flat[:n]), image, boxes, states)
    left.suptitle(f"(a) boxes over {len(boxes) - 1} steps", fontsize=9)
    right.suptitle("(b) input states", fontsize=9)
    return fig


def attention_figure(agent, states, titles=None):
    """What the dynamic filter keeps: each state, its attention map (mean over channels) and the
    filtered state that the Q-network sees."""
    import matplotlib.pyplot as plt  # deferred: matplotlib
    import torch  # deferred: PyTorch

    from ohpl.proxy.network import INPUT_CENTRE, QNetwork  # deferred: PyTorch

    if agent.net.filter is None:
        raise ValueError("the attention figure needs an agent with the dynamic filter (arch full)")
    x = QNetwork.prepare(torch.from_numpy(np.stack(states)))
    with torch.inference_mode():
        att = agent.net.filter.attention(x)
    kept = (x * att + INPUT_CENTRE).permute(0, 2, 3, 1).numpy()  # attenuated pixels turn mid-grey
    att = att.mean(1).numpy()
    fig, axes = plt.subplots(3, len(states), figsize=(1.8 * len(states) + 1.0, 6.0), squeeze=False)
    for i, s in enumerate(states):
        axes[0, i].imshow(s)
        im = axes[1, i].imshow(att[i], cmap="magma", vmin=0, vmax=1)
        axes[2, i].imshow(np.clip(kept[i], 0, 1))
        axes[0, i].set_title(titles[i] if titles else f"state {i}", fontsize=8)
        for ax in axes[:, i]:
            ax.set_xticks([]), ax.set_yticks([])
    for ax, label in zip(axes[:, 0], ("state", "attention", "state x attention")):
        ax.set_ylabel(label, fontsize=8)
    fig.colorbar(im, ax=axes[1, :].tolist(), fraction=0.02)
    fig.suptitle("dynamic filter: attention (mean over RGB maps)", y=0.95, fontsize=9)
    return fig


def markdown_table(df, floatfmt: str = "{:.4g}", caption: str = "") -> str:
    """A plain Markdown table of ``df`` (no extra dependency), after ``caption`` (what its cells
    are) when given; ``write_table`` writes its own caption, so leave this one empty there."""
    def fmt(v):
        return floatfmt.format(v) if isinstance(v, float) else str(v)

    cols = [str(c) for c in df.columns]
    lines = ([caption, ""] if caption else []) + ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(fmt(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join(lines) + "\n"
