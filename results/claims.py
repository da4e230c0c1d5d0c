"""The paper's claims, Tables I and II over agents and the sweep curves, from one or more run folders
taken together, so that models of several runs sit side by side (OHPL-aug's run beside the paper
run's models, say). Writes the claims table, the tables over agents, the seed-spread and
paired-difference figures and, where the folders have a sweeps stage, its curves.

    python results/claims.py      # the paper run and OHPL-aug's, into results/claims_with_aug/
    python results/claims.py --runs results/paper_seed0 results/seed_spread --out results/claims

The second reads the one-seed run (seed 0 of every model) and the OHPL seeds of
results/seed_spread/ (1-2 of every object and arch, 3-4 of OHPL-full for the mug and the cracker
box) into results/claims/.
"""

import argparse
import json
from pathlib import Path

import pandas as pd

from ohpl.analysis import claims, seed_figures
from ohpl.study import sweeps

HERE = Path(__file__).resolve().parent
DEFAULT_RUNS = [HERE / "paper", HERE / "paper_aug"]


def proxy_rows(run_dirs) -> pd.DataFrame | None:
    """The proxy table of every folder that has one (a table without seeds is seed 0's)."""
    frames = [pd.read_csv(p) for d in run_dirs if (p := Path(d) / "tables" / "proxy_localisation.csv").is_file()]
    frames = [f if "seed" in f.columns else f.assign(seed=0) for f in frames]
    return pd.concat(frames, ignore_index=True) if frames else None


def object_set(run_dirs) -> str:
    """The object set the runs were made with, as their reach stages' manifests record it."""
    found = {json.loads(m.read_text())["object_set"] for d in run_dirs
             for m in Path(d).glob("*_reach/manifest.json")}
    if len(found) != 1:
        raise SystemExit(f"the runs must share one object set, found {sorted(found) or 'none'}")
    return found.pop()


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", nargs="+", type=Path, default=DEFAULT_RUNS, help="run folders to read together")
    parser.add_argument("--out", type=Path, default=HERE / "claims_with_aug", help="where the tables and figures go")
    args = parser.parse_args(argv)
    runs = claims.load_reach_runs(args.runs)
    args.out.mkdir(parents=True, exist_ok=True)
    claims.write_claims(claims.claims_table(runs, proxy_rows(args.runs)), args.out)
    seed_figures.write_tables(runs, args.out)
    set_name = object_set(args.runs)
    seed_figures.save_figures(runs, args.out, "paper", set_name)
    sweep_files = [p for d in args.runs if (p := Path(d) / "sweeps" / "runs.csv").is_file()]
    if sweep_files:
        swept = pd.concat(map(pd.read_csv, sweep_files), ignore_index=True)
        sweeps.write_outputs(swept, args.out, "paper", list(dict.fromkeys(swept["object"])), object_set=set_name)
    counts = runs.groupby(["method", "arch"])["seed"].nunique()
    print(f"{len(runs)} episodes; seeds per model: {counts.to_dict()}; written to {args.out}")


if __name__ == "__main__":
    main()
