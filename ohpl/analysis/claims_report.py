"""The claims, Tables I and II over agents and the sweep curves of one or more run folders read
together, so that the models of several runs sit side by side (OHPL-aug's run beside the paper
run's, say): what ``ohpl claims`` writes."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from ohpl.analysis import claims, seed_figures, sweep_curves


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


def sweep_rows(run_dirs) -> pd.DataFrame | None:
    """The sweeps' runs of every folder that has them, else None."""
    files = [p for d in run_dirs if (p := Path(d) / "sweeps" / "runs.csv").is_file()]
    return pd.concat(map(pd.read_csv, files), ignore_index=True) if files else None


def write_claims_report(run_dirs, out_dir, figures: bool = True) -> tuple[pd.DataFrame, list[Path]]:
    """``<out_dir>/claims``, ``table1_over_agents`` and ``table2_over_agents`` (.csv, .md) of the runs
    read together, and where the folders have a sweeps stage its tables (``tables/sweep_*``); with
    ``figures``, the figures of both under ``figures/``. Returns (the reach runs, the files written)."""
    run_dirs = [Path(d) for d in run_dirs]
    runs = claims.load_reach_runs(run_dirs)
    out_dir = Path(out_dir)
    paths = claims.write_claims(claims.claims_table(runs, proxy_rows(run_dirs)), out_dir)
    paths += seed_figures.write_tables(runs, out_dir)
    set_name = object_set(run_dirs) if figures else None
    if figures:
        paths += seed_figures.save_figures(runs, out_dir, "paper", set_name)
    swept = sweep_rows(run_dirs)
    if swept is not None:
        paths += sweep_curves.write_outputs(swept, out_dir, "paper", list(dict.fromkeys(swept["object"])),
                                            object_set=set_name, figures=figures)[0]
    return runs, paths
