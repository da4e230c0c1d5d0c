"""First greedy action of every OHPL agent of one or more runs at each of the 9 starts (light left),
on three views: the static view, the moving view (no platform) and the moving view with the static
view's platform pixels pasted in; beside each agent's moving success in its run.

    OHPL_YCB_DIR=... python results/first_actions.py --runs results/paper results/paper_aug --out results/first_actions

Reads every OHPL agent of the runs' moving reach, ``<run>/train/OBJ_ARCH_sN.pt``, checked against the
SHA-256 in ``<run>/train/manifest.json`` (weights beyond seed 0 are not committed: remake them with the
run's stage), and its moving success from the run's reach runs. Writes ``<out>/first_actions.csv`` (one row an
agent and start) and ``<out>/summary.csv`` (one row an agent), and prints the checks of
``results/first_actions/PREDICTIONS.md``.
"""

import argparse
import hashlib
import json
from pathlib import Path

import numpy as np
import pandas as pd

from ohpl import ACTIONS
from ohpl.analysis import claims, stats
from ohpl.provenance.layout import agent_path
from ohpl.proxy.agent import load_agent
from ohpl.proxy.images import to_state
from ohpl.robot import scene as sc
from ohpl.robot.env import ReachEnv

NAMES = [a for a, _ in ACTIONS]
FAILS = 5.0  # % moving success below which an agent fails the moving task (prediction 2)


def views(obj: str) -> dict:
    """(mode, start) -> (the hand-eye view, its segmentation, the platform's body id)."""
    out = {}
    for mode in ("static", "moving"):
        env = ReachEnv(obj, mode)
        for start in sc.STARTS:
            env.reset(seed=0, options={"start": start})
            image = env.render().copy()
            _, seg = env.hand_eye_view(segmentation=True)
            out[mode, start] = (image, seg, env.scene.platform)
        env.close()
    return out


def moving_agents(run: Path) -> pd.DataFrame:
    """One row per OHPL agent of the run's moving reach: its keys, ``moving_success_pct`` and
    ``path``, the agent file checked against the SHA-256 the train stage recorded."""
    runs = claims.load_reach_runs(run)
    scores = stats.agent_scores(runs[(runs["task"] == "moving") & (runs["method"] == "ohpl")])
    recorded = json.loads((run / "train" / "manifest.json").read_text())["weights_sha256"]
    paths = [agent_path(run, "ohpl", o, a, s) for o, a, s in zip(scores["object"], scores["arch"], scores["seed"])]
    for path in paths:
        if hashlib.sha256(path.read_bytes()).hexdigest() != recorded[f"train/{path.name}"]:
            raise SystemExit(f"{path} differs from the SHA-256 its manifest records")
    return scores[["object", "arch", "seed"]].assign(run=run.name, moving_success_pct=100 * scores["score"], path=paths)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", nargs="+", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    agents = pd.concat([moving_agents(run) for run in args.runs], ignore_index=True)
    rows = []
    for obj, of_object in agents.groupby("object", sort=False):
        seen = views(obj)
        for agent_row in of_object.itertuples():
            agent = load_agent(agent_row.path)
            key = {"run": agent_row.run, "object": obj, "arch": agent_row.arch, "seed": agent_row.seed}
            for start in sc.STARTS:
                (still, seg, platform), (floating, _, _) = seen["static", start], seen["moving", start]
                pasted = floating.copy()
                under = seg == platform
                pasted[under] = still[under]
                rows.append({**key, "start": start, **{name: NAMES[int(np.argmax(agent.q_values(to_state(im))))]
                                                       for name, im in (("static", still), ("moving", floating),
                                                                        ("moving_with_platform", pasted))}})
    runs = pd.DataFrame(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    runs.to_csv(args.out / "first_actions.csv", index=False)
    zoom = lambda col: (col == "zoom_in").sum()  # noqa: E731
    summary = runs.groupby(["run", "object", "arch", "seed"], sort=False).agg(
        static_zoom_in=("static", zoom), moving_zoom_in=("moving", zoom),
        pasted_zoom_in=("moving_with_platform", zoom)).reset_index()
    summary = summary.merge(agents.drop(columns="path"), on=["run", "object", "arch", "seed"])
    summary.to_csv(args.out / "summary.csv", index=False, float_format="%.2f")
    report(runs, summary)


def report(runs: pd.DataFrame, summary: pd.DataFrame) -> None:
    paper = runs["arch"].isin(["base", "full"])
    same = (runs.loc[paper, "moving_with_platform"] == runs.loc[paper, "static"])
    print(f"1. pasted view gives the static view's action: {same.sum()} of {len(same)} agent-starts "
          f"({100 * same.mean():.1f} %)")
    ba = summary[summary["arch"].isin(["base", "full"])]
    never, fails = ba[ba["moving_zoom_in"] == 0], ba[ba["moving_success_pct"] < FAILS]
    print(f"2. agents with no zoom_in on the moving view: {len(never)}; failing the moving task (< {FAILS:g} %): "
          f"{len(fails)}; in both: {len(never.index.intersection(fails.index))}")
    print(ba.loc[never.index.union(fails.index), ["object", "arch", "seed", "moving_zoom_in", "static_zoom_in",
                                                   "pasted_zoom_in", "moving_success_pct"]].to_string(index=False))
    r = np.corrcoef(ba["moving_zoom_in"], ba["moving_success_pct"])[0, 1]
    print(f"3. Pearson r (moving zoom_in starts, moving success) over {len(ba)} agents: {r:.2f}")
    aug = summary[summary["arch"] == "aug"]
    print(f"4. OHPL-aug agents with no zoom_in on the moving view: {(aug['moving_zoom_in'] == 0).sum()} of {len(aug)}")
    if len(aug):
        print(aug[["object", "seed", "moving_zoom_in", "static_zoom_in", "moving_success_pct"]].to_string(index=False))


if __name__ == "__main__":
    main()
