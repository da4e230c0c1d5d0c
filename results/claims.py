"""The paper's claims over the agents committed today: seed 0 of every model (results/paper_seed0/) and
the OHPL seeds of results/seed_spread/ (1-2 of every object and arch, 3-4 of OHPL-full for the mug
and the cracker box). Writes results/claims/: the claims table, Tables I and II over agents, and
the seed-spread and paired-difference figures.

    python results/claims.py
"""

from pathlib import Path

import pandas as pd

from ohpl import claims, seed_figures

HERE = Path(__file__).resolve().parent
OUT = HERE / "claims"


def main() -> None:
    runs = claims.load_reach_runs([HERE / "paper_seed0", HERE / "seed_spread"])
    proxy = pd.read_csv(HERE / "paper_seed0" / "tables" / "proxy_localisation.csv").assign(seed=0)
    table = claims.claims_table(runs, proxy)
    OUT.mkdir(exist_ok=True)
    claims.write_claims(table, OUT)
    seed_figures.write_tables(runs, OUT)
    seed_figures.save_figures(runs, OUT, "paper")
    counts = runs.groupby(["method", "arch"])["seed"].nunique()
    print(f"{len(runs)} episodes; seeds per model: {counts.to_dict()}; written to {OUT}")


if __name__ == "__main__":
    main()
