"""How different each start's view is from ``I``, and success against it.

Per capture and start (under the training light), from the capture's test images
(``<run>/capture/<object>/test/``): the goal box's shift in px against ``I``'s target box, and the
view difference: the mean absolute difference (0-255, per pixel and channel) between the 84x84
state of the start view around its goal box and that of ``I`` around its target box, each box
grown to ``CONTEXT`` times its side about its centre (the object and what surrounds it, as the
agent sees them before it zooms in; the mirrored border where the box leaves the image). 0 at M,
whose view is ``I``. Success per start is the static success over each model's agents.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from ohpl.analysis import stats
from ohpl.analysis.report import finish_panels, markdown_table, save_figure, write_frame
from ohpl.analysis.seed_figures import COLOURS, METHOD_NAMES, objects_of
from ohpl.proxy.images import load_image, to_state
from ohpl.proxy.task import START_ROWS

CONTEXT = 3.0  # the view around a goal box: this many box sides
LIGHT = "left"  # the training image's light
ROW_OF = {start: row for row, starts in START_ROWS.items() for start in starts}
ROW_MARKERS = {"top": "^", "middle": "o", "bottom": "v"}


def context_state(image: np.ndarray, box) -> np.ndarray:
    """The 84x84 state of ``box`` grown to ``CONTEXT`` sides about its centre (mirrored borders)."""
    x, y, w = box
    side = int(round(CONTEXT * w))
    pad = side
    grown = cv2.copyMakeBorder(image, pad, pad, pad, pad, cv2.BORDER_REFLECT_101)
    cx, cy = x + w / 2, y + w / 2
    return to_state(grown, (int(round(cx - side / 2)) + pad, int(round(cy - side / 2)) + pad, side))


def view_table(run_dirs) -> pd.DataFrame:
    """One row per capture and start: ``shift_px`` and ``view_difference`` (see the module)."""
    rows, seen = [], set()
    for d in map(Path, run_dirs):
        for cap in sorted((d / "capture").glob("*/test/boxes.json")):
            obj = cap.parent.parent.name
            if obj in seen:
                continue
            seen.add(obj)
            boxes = json.loads(cap.read_text())
            target = json.loads((cap.parent.parent / "target.json").read_text())
            reference = context_state(load_image(cap.parent.parent / "image.png"), [target[k] for k in "xyw"])
            for name, b in boxes.items():
                start, light = name.rsplit("_", 1)
                if light != LIGHT:
                    continue
                box = [b[k] for k in "xyw"]
                view = context_state(load_image(cap.parent / f"{name}.png"), box)
                shift = float(np.hypot(box[0] - target["x"], box[1] - target["y"]))
                rows.append({"object": obj, "start": start, "row": ROW_OF[start], "shift_px": shift,
                             "view_difference": float(np.abs(view.astype(float) - reference).mean())})
    return pd.DataFrame(rows)


def success_by_start(runs: pd.DataFrame, resamples: int = stats.RESAMPLES) -> pd.DataFrame:
    """Static success per model, object and start, over the model's agents, in %."""
    static = runs[runs["task"] == "static"] if "task" in runs.columns else runs
    cells = stats.cell_stats(static, ["method", "arch", "object", "start"], resamples)
    return cells.assign(success=100 * cells["mean"])[["method", "arch", "object", "start", "agents", "success"]]


def view_figure(views: pd.DataFrame, success: pd.DataFrame):
    """Static success of each model at each (object, start) against the start's view difference;
    marker: the start's row (top, middle, bottom)."""
    import matplotlib.pyplot as plt  # deferred: matplotlib

    data = success.merge(views, on=["object", "start"])
    models = list(dict.fromkeys(zip(data["method"], data["arch"])))
    fig, axes = plt.subplots(1, len(models), figsize=(3.2 * len(models) + 1.0, 3.2), squeeze=False, sharey=True)
    for ax, (method, arch) in zip(axes[0], models):
        g = data[(data["method"] == method) & (data["arch"] == arch)]
        name = (METHOD_NAMES.get(method, method), arch)
        for row, marker in ROW_MARKERS.items():
            r = g[g["row"] == row]
            ax.scatter(r["view_difference"], r["success"], marker=marker, s=18, alpha=0.7, color=COLOURS.get(name),
                       label=f"{row} starts")
        ax.set_title(f"{name[0]}-{arch} ({int(g['agents'].max())} agents a cell)", fontsize=9)
        ax.set_xlabel("view difference from I (mean |px|)", fontsize=8)
        ax.set_ylim(-3, 103)
        ax.grid(alpha=0.3)
    return finish_panels(fig, axes, "static success % (mean over agents)", rect=(0, 0.05, 1, 1))


NOTE = (f"Per capture and start under the {LIGHT} light: the goal box's shift against I's target box (px), "
        f"and the view difference, the mean absolute difference (0-255) between the 84x84 states of the "
        f"start view and of I around their goal boxes grown to {CONTEXT:g} sides. Per start row: the mean, "
        "min and max over the captures' starts of the row.")


def write_view_difference(run_dirs, runs: pd.DataFrame, out_dir, preset: str, object_set: str | None = None,
                          figure_dir=None) -> list[Path]:
    """``<out_dir>/view_difference.csv`` and ``.md`` and, with ``figure_dir``,
    ``<figure_dir>/figures/view_difference``; nothing without the captures' test images."""
    views = view_table(run_dirs)
    if views.empty:
        return []
    summary = views.groupby("row", sort=False)["view_difference"].agg(["mean", "min", "max"]).reset_index()
    text = (f"# How different each start's view is from I\n\n{NOTE}\n\n{markdown_table(summary.round(2))}\n"
            f"{markdown_table(views.round(2))}")
    paths = write_frame(views, text, out_dir, "view_difference", "%.3f")
    if figure_dir is not None:
        fig = view_figure(views, success_by_start(runs))
        paths += save_figure(fig, figure_dir, "view_difference", preset, objects_of(runs), object_set)
    return paths
