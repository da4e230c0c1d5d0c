"""The claims, Tables I and II over agents and the sweep curves of one or more run folders read
together, so that the models of several runs sit side by side (OHPL-aug's run beside the paper
run's, say), and how far the proxy's start boxes lie from the goal in their captures: what
``ohpl claims`` writes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from ohpl import IMAGE_SIZE
from ohpl.analysis import claims, field, report, seed_figures, sweep_curves, view_difference
from ohpl.analysis.paper import TABLE2_OBJECTS
from ohpl.provenance.layout import object_label, parse_agent_name
from ohpl.proxy.agent import LEGACY_START_BOX
from ohpl.proxy.defaults import AUGMENTED_ARCHS
from ohpl.proxy.images import parse_box
from ohpl.proxy.starts import START_BOXES, oracle_steps

ORACLE_STARTS = 1000  # seeded start boxes per capture and distribution
CAPTURE_SHAPE = (IMAGE_SIZE, IMAGE_SIZE, 3)  # every capture's I


def proxy_rows(run_dirs) -> pd.DataFrame | None:
    """The proxy table of every folder that has one (a table without seeds is seed 0's), else None."""
    frames = [pd.read_csv(p) for d in run_dirs if (p := Path(d) / "tables" / "proxy_localisation.csv").is_file()]
    frames = [f if "seed" in f.columns else f.assign(seed=0) for f in frames]
    return pd.concat(frames, ignore_index=True) if frames else None


def object_set(run_dirs) -> str:
    """The object set the runs were made with, as their reach stages' manifests record it."""
    found = {json.loads(m.read_text())["object_set"] for d in run_dirs for m in Path(d).glob("*_reach/manifest.json")}
    if len(found) != 1:
        raise ValueError(f"the runs must share one object set, found {', '.join(sorted(found)) or 'none'}")
    return found.pop()


def run_start_box(run_dir) -> str:
    """The start boxes a run's proxy agents were trained and evaluated with (its train stage's manifest)."""
    params = json.loads((Path(run_dir) / "train" / "manifest.json").read_text())["params"]
    return params.get("start_box", LEGACY_START_BOX)


def oracle_rows(run_dirs, starts: int = ORACLE_STARTS, seed: int = 0) -> pd.DataFrame | None:
    """The oracle's steps to success (``ohpl.proxy.starts.oracle_steps``; -1: never) from ``starts``
    seeded start boxes of every distribution, on the paper's proxy, for each capture of the
    folders (one row a start: object, start_box, start, steps); None when no folder has captures."""
    boxes = {}
    for d in map(Path, run_dirs):
        for target in sorted((d / "capture").glob("*/target.json")):
            boxes.setdefault(target.parent.name, parse_box(str(target)))
    rows = [pd.DataFrame({"object": obj, "start_box": kind, "start": range(starts),
                          "steps": oracle_steps(box, CAPTURE_SHAPE, kind, starts, seed)})
            for obj, box in boxes.items() for kind in START_BOXES]
    return pd.concat(rows, ignore_index=True) if rows else None


def oracle_summary(rows: pd.DataFrame) -> pd.DataFrame:
    """Per capture and distribution: starts, the mean and 5, 50, 95 % points of the oracle's steps
    over those that succeed, their maximum, and how many never succeed."""
    out = []
    for (obj, kind), g in rows.groupby(["object", "start_box"], sort=False):
        done = g.loc[g["steps"] >= 0, "steps"].to_numpy()
        p5, p50, p95 = np.percentile(done, [5, 50, 95]) if done.size else (np.nan,) * 3
        out.append({"object": obj, "start_box": kind, "starts": len(g), "mean": done.mean() if done.size else np.nan,
                    "p5": p5, "p50": p50, "p95": p95, "max": done.max() if done.size else np.nan,
                    "never": int((g["steps"] < 0).sum())})
    return pd.DataFrame(out)


def write_oracle_table(rows: pd.DataFrame, out_dir) -> list[Path]:
    """``<out_dir>/oracle_steps.csv`` and ``.md``: ``oracle_summary`` of ``rows``."""
    table = oracle_summary(rows)
    text = ("# The oracle's steps to success from the proxy's start boxes\n\n"
            f"Per capture, {int(table['starts'].iloc[0])} seeded start boxes of each distribution "
            "(`ohpl.proxy.starts`: far, the boxes 7-15 oracle steps from the goal at the mean step ratio; any, every "
            "box containing the target), the RoI inside I, the step ratio drawn every step as in the env.\n\n"
            + report.markdown_table(table.round(2)) + "\n")
    return report.write_frame(table, text, out_dir, "oracle_steps", "%.3f")


def oracle_of_runs(run_dirs) -> tuple[pd.DataFrame | None, pd.DataFrame | None]:
    """``oracle_rows`` of the folders, and those of the start boxes their agents were trained with
    (claim g); (None, None) without captures."""
    run_dirs = [Path(d) for d in run_dirs]
    kinds = {run_start_box(d) for d in run_dirs if (d / "train" / "manifest.json").is_file()}
    if len(kinds) > 1:
        raise ValueError(f"runs read together must share one start-box distribution, found {', '.join(sorted(kinds))}")
    oracle = oracle_rows(run_dirs)
    return oracle, None if oracle is None or not kinds else oracle[oracle["start_box"] == kinds.pop()]


CURVES = {"train": "proxy_learning_curves", "scratch": "fig3_scratch_learning_curves"}  # stage -> figure
CURVE_WINDOW = 30  # episodes in the running average, as the notebooks' default


def learning_curves(run_dirs, stage: str) -> dict:
    """``{object: {arch: [history of each seed]}}`` of the ``stage`` (train or scratch) histories in
    the folders, objects in the paper's order (``ohpl.analysis.report.curves_figure``'s input)."""
    found = {}
    for d in map(Path, run_dirs):
        for path in sorted((d / stage).glob("*.history.csv")):
            meta = parse_agent_name(path.name)
            if meta:
                found.setdefault(meta["object"], {}).setdefault(meta["arch"], []).append(pd.read_csv(path))
    order = [o for o in TABLE2_OBJECTS if o in found] + sorted(set(found) - set(TABLE2_OBJECTS))
    rank = {arch: i for i, arch in enumerate(("base", "full", *AUGMENTED_ARCHS))}  # the paper's archs first
    return {object_label(o): dict(sorted(found[o].items(), key=lambda kv: (rank.get(kv[0], len(rank)), kv[0])))
            for o in order}


def write_learning_curves(run_dirs, out_dir, preset: str, set_name: str | None) -> list[Path]:
    """The proxy's and Scratch's learning curves over every seed of the folders (``CURVES``)."""
    paths = []
    for stage, name in CURVES.items():
        curves = learning_curves(run_dirs, stage)
        if curves:
            figure = report.curves_figure(curves, CURVE_WINDOW)
            paths += report.save_figure(figure, out_dir, name, preset, list(curves), set_name)
    return paths


def sweep_rows(run_dirs) -> pd.DataFrame | None:
    """The sweeps' runs of every folder that has them, else None."""
    files = [p for d in run_dirs if (p := Path(d) / "sweeps" / "runs.csv").is_file()]
    return pd.concat(map(pd.read_csv, files), ignore_index=True) if files else None


def write_claims_report(run_dirs, out_dir, figures: bool = True) -> tuple[pd.DataFrame, list[Path]]:
    """``<out_dir>/claims``, ``table1_over_agents`` and ``table2_over_agents`` (.csv, .md) of the runs
    read together, and where the folders have a sweeps stage its tables (``tables/sweep_*``); with
    ``figures``, the figures of both and the learning curves under ``figures/``. Returns (the reach runs, the files written)."""
    run_dirs = [Path(d) for d in run_dirs]
    runs = claims.load_reach_runs(run_dirs)
    out_dir = Path(out_dir)
    oracle, used = oracle_of_runs(run_dirs)
    paths = claims.write_claims(claims.claims_table(runs, proxy_rows(run_dirs), oracle=used), out_dir)
    paths += write_oracle_table(oracle, out_dir) if oracle is not None else []
    paths += seed_figures.write_tables(runs, out_dir)
    set_name = object_set(run_dirs) if figures else None
    if figures:
        paths += seed_figures.save_figures(runs, out_dir, "paper", set_name)
        paths += write_learning_curves(run_dirs, out_dir, "paper", set_name)
    figure_dir = out_dir if figures else None
    paths += field.write_field(runs, out_dir, "paper", seed_figures.objects_of(runs), set_name, figure_dir)
    paths += view_difference.write_view_difference(run_dirs, runs, out_dir, "paper", set_name, figure_dir)
    swept = sweep_rows(run_dirs)
    if swept is not None:
        paths += sweep_curves.write_outputs(swept, out_dir, "paper", list(dict.fromkeys(swept["object"])),
                                            object_set=set_name, figures=figures)[0]
    return runs, paths
