"""The paper run's figures that REPRODUCTION.md quotes, recomputed from the committed run folder.

    python results/paper_numbers.py

Reads ``results/paper_seed0/`` only (reach runs, corruption runs, training histories, tables, stage
timings) and prints one block per claim, table and figure. Run from the repository root; needs
only pandas.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

RUN = Path(__file__).resolve().parent / "paper_seed0"
OBJECTS = ["baseball", "cup-H", "cup-J", "rubiks", "apple", "mug", "can", "cracker"]
STARTS = ["M", "ML", "MR", "T", "TL", "TR", "B", "BL", "BR"]
MODELS = [("scratch", "base"), ("scratch", "full"), ("ohpl", "base"), ("ohpl", "full")]


def reach(mode: str) -> pd.DataFrame:
    return pd.read_csv(RUN / f"{mode}_reach" / "runs.csv")


def model_rows(runs: pd.DataFrame, table: pd.DataFrame, method: str, arch: str):
    """One model's runs and its rows of the published table."""
    return (runs[(runs["method"] == method) & (runs["arch"] == arch)],
            table[(table["method"].str.lower() == method) & (table["arch"] == arch)])


def table_one() -> None:
    runs, table = reach("static"), pd.read_csv(RUN / "tables" / "table1_static.csv")
    print("Table I (static): pooled success % over 8 objects x 3 lights x 9 starts; cells at or above the paper")
    for method, arch in MODELS:
        r, t = model_rows(runs, table, method, arch)
        per_object = r.groupby("object")["success"].mean().reindex(OBJECTS) * 100
        print(f"  {method} {arch}: {100 * r['success'].mean():.1f} ({len(r)} runs), paper mean over starts "
              f"{t['paper_success'].mean():.1f}; at or above the paper in {(t['success'] >= t['paper_success']).sum()} "
              f"of 9 starts; per object {', '.join(f'{o} {v:.1f}' for o, v in per_object.items())}")
    o, ot = runs[runs["method"] == "ohpl"], table[table["method"] == "OHPL"]
    bottom, t_bottom = o["start"].isin(["B", "BL", "BR"]), ot["start"].isin(["B", "BL", "BR"])
    for arch in ("base", "full"):
        a, ta = o["arch"] == arch, ot["arch"] == arch
        print(f"  ohpl {arch}: bottom starts {100 * o[a & bottom]['success'].mean():.1f} "
              f"(paper {ot[ta & t_bottom]['paper_success'].mean():.1f}), middle and top "
              f"{100 * o[a & ~bottom]['success'].mean():.1f} (paper {ot[ta & ~t_bottom]['paper_success'].mean():.1f})")


def table_two() -> None:
    runs, table = reach("moving"), pd.read_csv(RUN / "tables" / "table2_moving.csv")
    print("Table II (moving): mean success % over the 8 objects (81 runs each); objects at or above the paper")
    for method, arch in MODELS:
        r, t = model_rows(runs, table, method, arch)
        print(f"  {method} {arch}: {100 * r.groupby('object')['success'].mean().mean():.1f} "
              f"(paper {t['paper_success'].mean():.1f}); at or above the paper for "
              f"{(t['success'] >= t['paper_success']).sum()} of 8")
    b = runs[runs["object"] == "baseball"]
    dist = b.groupby(["method", "arch"])["distance"].mean()
    print("  baseball, mean final distance to the target area (m): "
          + ", ".join(f"{m} {a} {d:.2f}" for (m, a), d in dist.items()))


def scratch_curves() -> None:
    print("Fig. 3 (Scratch): successes per 100 episodes; steps; the agent's wall time")
    total = 0.0
    for obj in OBJECTS:
        for arch in ("base", "full"):
            h = pd.read_csv(RUN / "scratch" / f"{obj}_{arch}.history.csv")
            per100 = h.groupby(h["episode"] // 100)["success"].sum().astype(int).tolist()
            total += h["wall_s"].iloc[-1]
            print(f"  {obj} {arch}: {', '.join(map(str, per100))}; {h['steps'].sum():,} steps; {h['wall_s'].iloc[-1]:,.0f} s")
    print(f"  agent time in all: {total:,.0f} s")


def corruption() -> None:
    c = pd.concat(pd.read_csv(p) for p in sorted((RUN / "corruption").glob("*.csv")))
    s = c.groupby(["threshold", "condition", "arch"])["hit"].mean().unstack("arch") * 100
    print("Fig. 5 (corruption): success % over 8 objects x 9 starts x 10 trials")
    for threshold in (0.8, 0.9):
        t = s.loc[threshold]
        print(f"  threshold {threshold}: base {t['base'].min():.1f}-{t['base'].max():.1f}, "
              f"full {t['full'].min():.1f}-{t['full'].max():.1f}; "
              + ", ".join(f"{cond} {row['base']:.1f}/{row['full']:.1f}" for cond, row in t.iterrows()) + " (base/full)")


def proxy() -> None:
    p = pd.read_csv(RUN / "tables" / "proxy_localisation.csv")
    share = pd.read_csv(RUN / "tables" / "parameter_share.csv").set_index("arch")
    steps = p["mean_steps_to_J>0.8"]
    print(f"Proxy: success J>=0.8 {p['success J>=0.8'].min():g}-{p['success J>=0.8'].max():g} % over 16 agents; "
          f"mean steps to J>0.8 {steps.min():.2f}-{steps.max():.2f}; training {p['train_wall_s'].min():.0f}-"
          f"{p['train_wall_s'].max():.0f} s per agent")
    full = share.loc["full"]
    print(f"Dynamic filter: {int(full['filter'])} of {int(full['total']):,} parameters, "
          f"{100 * full['filter'] / full['total']:.3f} % (paper 0.01 %)")


def wall_times() -> None:
    t = json.loads((RUN / "timings.json").read_text())
    print("Stage wall times recorded by the stage markers (s): " + ", ".join(f"{k} {v:,.1f}" for k, v in t.items()))


if __name__ == "__main__":
    for block in (proxy, table_one, table_two, scratch_curves, corruption, wall_times):
        block()
