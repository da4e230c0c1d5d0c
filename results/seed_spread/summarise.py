"""The seed spread of the OHPL agents: ``summary.csv`` and the figures REPRODUCTION.md quotes.

Reads the per-run CSVs (one row an episode): seed 0 from the paper run
(``results/paper_seed0/{static,moving}_reach/runs.csv``, method ``ohpl``), every other seed from
``results/seed_spread/<object>_<arch>_s<seed>_<mode>.csv``. Writes ``summary.csv`` (one row per
agent and mode) and prints the pooled, per-seed and paired figures, and the first-action figures
from ``first_actions.csv``.

    python results/seed_spread/summarise.py          # rewrite summary.csv, print the figures
    python results/seed_spread/summarise.py --check  # compare with the committed summary.csv instead

Run from the repository root; needs only pandas.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pandas as pd

HERE = Path(__file__).resolve().parent
PAPER = HERE.parent / "paper_seed0"
OBJECTS = ["baseball", "cup-H", "cup-J", "rubiks", "apple", "mug", "can", "cracker"]
MODES = ["static", "moving"]
BOTTOM = ["B", "BL", "BR"]
RUN_FILE = re.compile(r"(?P<object>.+)_(?P<arch>base|full)_s(?P<seed>\d+)_(?P<mode>static|moving)\.csv")


def runs() -> pd.DataFrame:
    """Every OHPL reach run, with its agent's object, arch, seed and mode."""
    frames = []
    for mode in MODES:
        paper = pd.read_csv(PAPER / f"{mode}_reach" / "runs.csv")
        frames.append(paper[paper["method"] == "ohpl"].assign(seed=0, mode=mode))
    for path in sorted(HERE.glob("*_s*_*.csv")):
        m = RUN_FILE.fullmatch(path.name)
        if m:
            frames.append(pd.read_csv(path).assign(object=m["object"], arch=m["arch"],
                                                   seed=int(m["seed"]), mode=m["mode"]))
    return pd.concat(frames, ignore_index=True)


def summary(r: pd.DataFrame) -> pd.DataFrame:
    """One row per agent and mode: successes, runs, success % (one decimal)."""
    s = r.groupby(["object", "arch", "seed", "mode"])["success"].agg(successes="sum", runs="size").reset_index()
    s["success_pct"] = (100 * s["successes"] / s["runs"]).round(1)
    s["object"] = pd.Categorical(s["object"], OBJECTS, ordered=True)
    s["mode"] = pd.Categorical(s["mode"], MODES, ordered=True)
    s = s.sort_values(["object", "arch", "seed", "mode"]).reset_index(drop=True)
    s["object"], s["mode"] = s["object"].astype(str), s["mode"].astype(str)
    return s


def pct(successes, runs) -> str:
    return f"{100 * successes / runs:.1f}"


def report(s: pd.DataFrame) -> None:
    """Print the figures quoted in REPRODUCTION.md ("Claims", "Seed spread")."""
    three = s[s["seed"] <= 2]
    print("Pooled over the 8 objects and seeds 0-2 (success %; sum of successes / sum of runs):")
    for mode in MODES:
        for arch in ("base", "full"):
            c = three[(three["mode"] == mode) & (three["arch"] == arch)]
            per_seed = " / ".join(pct(g["successes"].sum(), g["runs"].sum()) for _, g in c.groupby("seed"))
            print(f"  {mode:6s} {arch}: {pct(c['successes'].sum(), c['runs'].sum())}  (seeds 0 / 1 / 2: {per_seed})")
    print("Paired by object and seed (24 pairs), full against base:")
    for mode in MODES:
        p = three[three["mode"] == mode].pivot_table(index=["object", "seed"], columns="arch", values="successes")
        print(f"  {mode:6s}: full ahead {(p['full'] > p['base']).sum()}, base ahead {(p['base'] > p['full']).sum()}, "
              f"tied {(p['full'] == p['base']).sum()}")
    print("Per object, seeds 0 / 1 / 2 and pooled (success %):")
    for mode in MODES:
        for arch in ("base", "full"):
            cells = []
            for obj in OBJECTS:
                c = three[(three["object"] == obj) & (three["arch"] == arch) & (three["mode"] == mode)]
                cells.append(f"{obj} {' / '.join(f'{v:g}' for v in c['success_pct'])} ({pct(c['successes'].sum(), c['runs'].sum())})")
            print(f"  {mode} {arch}: " + "; ".join(cells))
    for mode in MODES:
        spread = three[three["mode"] == mode].groupby(["object", "arch"])["success_pct"].agg(["min", "max"])
        widest = (spread["max"] - spread["min"]).idxmax()
        print(f"Widest seed spread of one object and arch, {mode}: {' '.join(widest)}, "
              f"{spread.loc[widest, 'min']:g} to {spread.loc[widest, 'max']:g} %")
    print("OHPL-full, five seeds (success % per seed; all five pooled):")
    five = s[(s["arch"] == "full") & s["object"].isin(["mug", "cracker"])]
    for (obj, mode), c in five.groupby(["object", "mode"], sort=False):
        print(f"  {obj} {mode}: {' / '.join(f'{v:g}' for v in c['success_pct'])}; "
              f"{c['successes'].sum()} / {c['runs'].sum()} = {pct(c['successes'].sum(), c['runs'].sum())}")


def first_actions(s: pd.DataFrame) -> None:
    """Print the floating-object figures from ``first_actions.csv`` (written by ``first_actions.py``)."""
    r = pd.read_csv(HERE / "first_actions.csv")
    zoom_in = lambda x: int((x == "zoom_in").sum())  # noqa: E731
    g = r.groupby(["object", "arch", "seed"]).agg(moving=("moving", zoom_in), static=("static", zoom_in),
                                                  pasted=("moving_with_platform", zoom_in)).reset_index()
    g = g.merge(s[s["mode"] == "moving"][["object", "arch", "seed", "success_pct"]])
    never, some = g[g["moving"] == 0], g[g["moving"] > 0]
    print("First greedy actions (first_actions.csv), light left, 9 starts per agent:")
    print(f"  pasted platform gives the static view's action: {(r['static'] == r['moving_with_platform']).sum()} of {len(r)}")
    print(f"  {len(never)} agents never choose zoom in on the moving view: "
          + ", ".join(f"{o} {a} s{n} ({p:g} %)" for o, a, n, p in never[["object", "arch", "seed", "success_pct"]].values)
          + f"; on the static view they choose it from {never['static'].min()}-{never['static'].max()} starts")
    print(f"  the other {len(some)} choose it from {some['moving'].min()}-{some['moving'].max()} starts and reach "
          f"{some['success_pct'].min():g}-{some['success_pct'].max():g} % moving; Pearson r (zoom-in starts, moving success) "
          f"over all {len(g)}: {g['moving'].corr(g['success_pct']):.2f}")


def by_start(r: pd.DataFrame) -> None:
    """Print static success at the bottom starts against the middle and top ones, seeds 0-2."""
    st = r[(r["mode"] == "static") & (r["seed"] <= 2)]
    bottom = st["start"].isin(BOTTOM)
    print("Static, seeds 0-2, bottom starts (B, BL, BR) against middle and top (success %):")
    for arch in ("base", "full"):
        a = st["arch"] == arch
        print(f"  {arch}: bottom {100 * st[a & bottom]['success'].mean():.1f}, "
              f"middle and top {100 * st[a & ~bottom]['success'].mean():.1f}")


def main(argv) -> int:
    r = runs()
    s = summary(r)
    out = HERE / "summary.csv"
    if "--check" in argv:
        committed = pd.read_csv(out)
        same = committed.shape == s.shape and (committed.astype(str).values == s.astype(str).values).all()
        print("summary.csv reproduced exactly" if same else "summary.csv differs from the runs")
        if not same:
            print(pd.concat([committed, s]).drop_duplicates(keep=False).to_string())
            return 1
    else:
        s.to_csv(out, index=False)
    report(s)
    by_start(r)
    first_actions(s)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
