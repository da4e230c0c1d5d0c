"""The figures of a paper-preset run that REPRODUCTION.md quotes, recomputed from its committed folder.

    python results/paper_numbers.py                            # the paper run, results/paper/
    python results/paper_numbers.py --run results/paper_seed0  # the one-seed run

Prints one block per figure: the proxy agents and the filter's parameter share, Tables I and II as
mean success over agents, the Scratch learning curves, the corruption study, and the compute the
agents' histories record. The tables with intervals over agents and the claims are
``results/claims.py``'s. Run from the repository root.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import pandas as pd

from ohpl.proxy.agent_files import SUFFIX as RECORD
from ohpl.analysis.claims import BOTTOM, load_reach_runs
from ohpl.analysis.report import TABLE2_OBJECTS as OBJECTS

HERE = Path(__file__).resolve().parent
MODELS = [("scratch", "base"), ("scratch", "full"), ("ohpl", "base"), ("ohpl", "full")]
AGENT = ["object", "seed"]


def span(values, fmt: str = ".1f") -> str:
    return f"{min(values):{fmt}}-{max(values):{fmt}}"


def named(path: Path, suffix: str) -> dict:
    """Object, arch and seed from a stage file's name (``mug_full_s2`` or the one-seed ``mug_full``)."""
    m = re.fullmatch(r"(?P<object>.+?)(?:_(?P<arch>base|full))?(?:_s(?P<seed>\d+))?", path.name[: -len(suffix)])
    return {"object": m["object"], "arch": m["arch"], "seed": int(m["seed"] or 0)}


def with_seed(frame: pd.DataFrame) -> pd.DataFrame:
    return frame if "seed" in frame.columns else frame.assign(seed=0)


def proxy(run: Path) -> None:
    p = with_seed(pd.read_csv(run / "tables" / "proxy_localisation.csv"))
    share = pd.read_csv(run / "tables" / "parameter_share.csv").set_index("arch").loc["full"]
    print(f"Proxy, {len(p)} agents: success J>=0.8 {span(p['success J>=0.8'], 'g')} % (mean "
          f"{p['success J>=0.8'].mean():.1f}), J>=0.9 {span(p['success J>=0.9'], 'g')} %; mean steps to J>0.8 "
          f"{span(p['mean_steps_to_J>0.8'], '.2f')}")
    for arch, a in p.groupby("arch"):
        print(f"  {arch}: training {a['train_wall_s'].mean():.0f} s per agent ({span(a['train_wall_s'], '.0f')}), "
              f"{a['train_wall_s'].sum():,.0f} s in all")
    print(f"Dynamic filter: {int(share['filter'])} of {int(share['total']):,} parameters, "
          f"{100 * share['filter'] / share['total']:.3f} % (paper 0.01 %)")


def model_runs(run: Path, runs: pd.DataFrame, mode: str, paper: str):
    """Each model's runs of one task, with its rows of the run's published table."""
    runs, table = runs[runs["task"] == mode], pd.read_csv(run / "tables" / paper)
    for method, arch in MODELS:
        r = runs[(runs["method"] == method) & (runs["arch"] == arch)]
        if len(r):
            yield method, arch, r, table[(table["method"].str.lower() == method) & (table["arch"] == arch)]


def table_one(run: Path, runs: pd.DataFrame) -> None:
    print("Table I (static): mean success % over agents; the paper's mean over starts")
    for method, arch, r, t in model_runs(run, runs, "static", "table1_static.csv"):
        agents = r.groupby(AGENT)["success"].mean() * 100
        bottom = r[r["start"].isin(BOTTOM)].groupby(AGENT)["success"].mean().mean() * 100
        others = r[~r["start"].isin(BOTTOM)].groupby(AGENT)["success"].mean().mean() * 100
        print(f"  {method} {arch}, {len(agents)} agents: {agents.mean():.1f} (paper {t['paper_success'].mean():.1f}); "
              f"bottom starts {bottom:.1f}, middle and top {others:.1f}; agents below 95 %: "
              + (", ".join(f"{o} s{s} {v:.1f}" for (o, s), v in agents[agents < 95].items()) or "none"))


def table_two(run: Path, runs: pd.DataFrame) -> None:
    print("Table II (moving): mean success % over agents; per object, min-max over its agents")
    for method, arch, r, t in model_runs(run, runs, "moving", "table2_moving.csv"):
        agents = r.groupby(AGENT)["success"].mean() * 100
        per_object = agents.groupby(level="object").agg(["min", "max"]).reindex(OBJECTS).dropna()
        print(f"  {method} {arch}, {len(agents)} agents: {agents.mean():.1f} (paper {t['paper_success'].mean():.1f}); "
              + ", ".join(f"{o} {row['min']:.1f}-{row['max']:.1f}" for o, row in per_object.iterrows()))


def scratch_curves(run: Path) -> None:
    """The histories of the run's finished Scratch agents: those with their file or record here (a
    history left by an agent whose weights and record are not is not the run's)."""
    histories = [p for p in sorted((run / "scratch").glob("*.history.csv")) if ".partial." not in p.name]
    paths = [p for p in histories if any(p.with_name(p.name.replace(".history.csv", end)).is_file()
                                         for end in (".pt", RECORD))]
    if not paths:
        return
    agents = pd.DataFrame([named(p, ".history.csv") | {"history": pd.read_csv(p)} for p in paths])
    per100 = pd.DataFrame([h.groupby(h["episode"] // 100)["success"].sum() for h in agents["history"]])
    left = len(histories) - len(paths)
    left = f" ({left} histories without an agent file or record left out)" if left else ""
    print(f"Fig. 3 (Scratch), {len(agents)} agents{left}: successes per 100 episodes, min-max over agents: "
          + ", ".join(span(per100[c], "d") for c in per100.columns))
    print(f"  steps per agent {span([h['steps'].sum() for h in agents['history']], ',d')}")
    agents["wall_s"] = [h["wall_s"].iloc[-1] for h in agents["history"]]
    for arch, a in agents.groupby("arch"):
        print(f"  {arch}: {len(a)} agents, {span(a['wall_s'], ',.0f')} s each, {a['wall_s'].sum():,.0f} s in all")


def corruption(run: Path) -> None:
    c = pd.concat(pd.read_csv(p).assign(seed=named(p, ".csv")["seed"]) for p in sorted((run / "corruption").glob("*.csv")))
    s = c.groupby(["threshold", "condition", "arch", *AGENT])["hit"].mean().groupby(
        ["threshold", "condition", "arch"]).mean().unstack("arch") * 100
    print("Fig. 5 (corruption): mean success % over agents, base/full")
    for threshold in (0.8, 0.9):
        t = s.loc[threshold]
        print(f"  threshold {threshold}: base {span(t['base'])}, full {span(t['full'])}; "
              + ", ".join(f"{cond} {row['base']:.1f}/{row['full']:.1f}" for cond, row in t.iterrows()))


def wall_times(run: Path) -> None:
    t = json.loads((run / "timings.json").read_text())
    print("Stage wall times of the run's last invocation (timings.json, s): "
          + ", ".join(f"{k} {v:,.1f}" for k, v in t.items()))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, default=HERE / "paper", help="a paper-preset run folder")
    run = parser.parse_args(argv).run
    runs = load_reach_runs(run)
    proxy(run)
    table_one(run, runs)
    table_two(run, runs)
    for block in (scratch_curves, corruption, wall_times):
        block(run)


if __name__ == "__main__":
    main()
