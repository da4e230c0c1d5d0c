"""The figures of a paper-preset run that REPRODUCTION.md quotes, recomputed from its folder: the
proxy agents and the filter's parameter share, Tables I and II as mean success over agents, the
Scratch learning curves, the corruption study and the compute the agents' histories record (what
``ohpl numbers`` prints). The tables with intervals over agents and the claims are
``ohpl.analysis.claims_report``'s."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from ohpl.analysis import stats
from ohpl.analysis.claims import load_reach_runs
from ohpl.analysis.paper import BOTTOM, TABLE2_OBJECTS
from ohpl.proxy.task import success_column
from ohpl.provenance.layout import (history_agent_path, parse_agent_name, parse_corruption_name,
                                    record_path)

MODELS = [("scratch", "base"), ("scratch", "full"), ("ohpl", "base"), ("ohpl", "full")]


def span(values, fmt: str = ".1f") -> str:
    """``min-max`` of ``values``."""
    return f"{min(values):{fmt}}-{max(values):{fmt}}"


def _seeded(frame: pd.DataFrame) -> pd.DataFrame:
    return frame if "seed" in frame.columns else frame.assign(seed=0)


def _success(proxy: pd.DataFrame, threshold: float) -> str:
    """The proxy table's success at ``threshold``, named as its column: tables made before the
    success test was one (``is_success``, J > t) counted J >= t, in columns ``success J>=<t>``."""
    name = success_column(threshold)
    name = name if name in proxy.columns else f"success J>={threshold:g}"
    return f"{name.removeprefix('success ')} {span(proxy[name], 'g')} % (mean {proxy[name].mean():.1f})"


def proxy_lines(run: Path) -> list[str]:
    """The proxy agents' success and steps, their training time per arch, the filter's parameter share."""
    p = _seeded(pd.read_csv(run / "tables" / "proxy_localisation.csv"))
    share = pd.read_csv(run / "tables" / "parameter_share.csv").set_index("arch").loc["full"]
    lines = [f"Proxy, {len(p)} agents: success {_success(p, 0.8)}, {_success(p, 0.9)}; "
             f"mean steps to J>0.8 {span(p['mean_steps_to_J>0.8'], '.2f')}"]
    lines += [f"  {arch}: training {a['train_wall_s'].mean():.0f} s per agent ({span(a['train_wall_s'], '.0f')}), "
              f"{a['train_wall_s'].sum():,.0f} s in all" for arch, a in p.groupby("arch")]
    lines.append(f"Dynamic filter: {int(share['filter'])} of {int(share['total']):,} parameters, "
                 f"{100 * share['filter'] / share['total']:.3f} % (paper 0.01 %)")
    return lines


def _model_runs(run: Path, runs: pd.DataFrame, task: str, table: str):
    """Each model's runs of one task, with its rows of the run's paper-style table."""
    runs, paper = runs[runs["task"] == task], pd.read_csv(run / "tables" / table)
    for method, arch in MODELS:
        r = runs[(runs["method"] == method) & (runs["arch"] == arch)]
        if len(r):
            yield method, arch, r, paper[(paper["method"].str.lower() == method) & (paper["arch"] == arch)]


def _mean_over_agents(runs: pd.DataFrame) -> float:
    return 100 * stats.agent_scores(runs)["score"].mean()


def table_one_lines(run: Path, runs: pd.DataFrame) -> list[str]:
    """Table I per model: the mean over agents, at the bottom starts and the others, the agents below 95 %."""
    lines = ["Table I (static): mean success % over agents; the paper's mean over starts"]
    for method, arch, r, t in _model_runs(run, runs, "static", "table1_static.csv"):
        agents = stats.agent_scores(r)
        low = agents[100 * agents["score"] < 95].sort_values(["object", "seed"])
        bottom = r["start"].isin(BOTTOM)
        below = ", ".join(f"{o} s{s} {100 * v:.1f}" for o, s, v in zip(low["object"], low["seed"], low["score"]))
        lines.append(f"  {method} {arch}, {len(agents)} agents: {100 * agents['score'].mean():.1f} (paper "
                     f"{t['paper_success'].mean():.1f}); bottom starts {_mean_over_agents(r[bottom]):.1f}, middle and "
                     f"top {_mean_over_agents(r[~bottom]):.1f}; agents below 95 %: {below or 'none'}")
    return lines


def table_two_lines(run: Path, runs: pd.DataFrame) -> list[str]:
    """Table II per model: the mean over agents and each object's range over its agents."""
    lines = ["Table II (moving): mean success % over agents; per object, min-max over its agents"]
    for method, arch, r, t in _model_runs(run, runs, "moving", "table2_moving.csv"):
        agents = stats.agent_scores(r)
        per_object = (100 * agents.groupby("object")["score"].agg(["min", "max"])).reindex(TABLE2_OBJECTS).dropna()
        lines.append(f"  {method} {arch}, {len(agents)} agents: {100 * agents['score'].mean():.1f} (paper "
                     f"{t['paper_success'].mean():.1f}); "
                     + ", ".join(f"{o} {row['min']:.1f}-{row['max']:.1f}" for o, row in per_object.iterrows()))
    return lines


def scratch_histories(run: Path) -> tuple[list[Path], int]:
    """The histories of the run's finished Scratch agents (their weights or record here: a history
    whose agent has neither is not the run's), and how many histories were left out."""
    histories = [p for p in sorted((run / "scratch").glob("*.history.csv")) if parse_agent_name(p.name)]
    kept = [p for p in histories if history_agent_path(p).is_file() or record_path(history_agent_path(p)).is_file()]
    return kept, len(histories) - len(kept)


def scratch_lines(run: Path) -> list[str]:
    """Fig. 3: successes per 100 episodes over the Scratch agents, their steps and training time."""
    paths, left = scratch_histories(run)
    if not paths:
        return []
    agents = pd.DataFrame([parse_agent_name(p.name) | {"history": pd.read_csv(p)} for p in paths])
    per100 = pd.DataFrame([h.groupby(h["episode"] // 100)["success"].sum() for h in agents["history"]])
    left = f" ({left} histories without an agent file or record left out)" if left else ""
    lines = [f"Fig. 3 (Scratch), {len(agents)} agents{left}: successes per 100 episodes, min-max over agents: "
             + ", ".join(span(per100[c], "d") for c in per100.columns),
             f"  steps per agent {span([h['steps'].sum() for h in agents['history']], ',d')}"]
    agents["wall_s"] = [h["wall_s"].iloc[-1] for h in agents["history"]]
    lines += [f"  {arch}: {len(a)} agents, {span(a['wall_s'], ',.0f')} s each, {a['wall_s'].sum():,.0f} s in all"
              for arch, a in agents.groupby("arch")]
    return lines


def corruption_lines(run: Path) -> list[str]:
    """Fig. 5: mean success over agents per threshold, condition and arch."""
    files = {p: parse_corruption_name(p.name) for p in sorted((run / "corruption").glob("*.csv"))}
    if not files:
        return []
    c = pd.concat(pd.read_csv(p).assign(seed=int(f["seed"] or 0)) for p, f in files.items() if f)
    agents = stats.agent_scores(c.rename(columns={"hit": "success"}), ["threshold", "condition"])
    s = agents.groupby(["threshold", "condition", "arch"])["score"].mean().unstack("arch") * 100
    lines = ["Fig. 5 (corruption): mean success % over agents, base/full"]
    for threshold in (0.8, 0.9):
        t = s.loc[threshold]
        lines.append(f"  threshold {threshold}: base {span(t['base'])}, full {span(t['full'])}; "
                     + ", ".join(f"{cond} {row['base']:.1f}/{row['full']:.1f}" for cond, row in t.iterrows()))
    return lines


def wall_time_lines(run: Path) -> list[str]:
    """The stage wall times of the run's last invocation (``timings.json``)."""
    t = json.loads((run / "timings.json").read_text())
    return ["Stage wall times of the run's last invocation (timings.json, s): "
            + ", ".join(f"{k} {v:,.1f}" for k, v in t.items())]


def run_numbers(run) -> list[str]:
    """Every block's lines for the run folder ``run``."""
    run = Path(run)
    if not (run / "tables" / "proxy_localisation.csv").is_file():
        raise ValueError(f"{run}: no tables/proxy_localisation.csv (is it a paper-preset run folder?)")
    runs = load_reach_runs(run)
    return (proxy_lines(run) + table_one_lines(run, runs) + table_two_lines(run, runs) + scratch_lines(run)
            + corruption_lines(run) + wall_time_lines(run))
