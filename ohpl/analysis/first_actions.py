"""The first greedy action of OHPL agents at each of the 9 starts (light left, reset seed 0) on three
views: the static view, the moving view (the object floats, no platform) and the moving view with
the static view's platform pixels pasted in; beside each agent's moving success (what ``ohpl
first-actions`` writes and the checks of ``results/first_actions/PREDICTIONS.md``). Also the
platform's pixels against the object's in the static view from M, per object."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ohpl import ACTIONS
from ohpl.analysis import stats
from ohpl.analysis.claims import load_reach_runs
from ohpl.provenance.layout import agent_path
from ohpl.provenance.manifest import atomic_write
from ohpl.proxy.agent import load_agent
from ohpl.proxy.images import to_state
from ohpl.robot import scene as sc
from ohpl.robot.env import ReachEnv

NAMES = [a for a, _ in ACTIONS]
FAILS = 5.0  # % moving success below which an agent fails the moving task (prediction 2)
KEY = ["run", "object", "arch", "seed"]
VIEWS = ("static", "moving", "moving_with_platform")


@dataclass(frozen=True)
class View:
    """One start's hand-eye view, its segmentation and the body ids of the platform (None when
    the object floats) and of the object."""

    image: np.ndarray
    segmentation: np.ndarray
    platform: int | None
    object: int


def views(obj: str) -> dict[tuple[str, str], View]:
    """(mode, start) -> the object's ``View`` from each start, light left."""
    out = {}
    for mode in ("static", "moving"):
        env = ReachEnv(obj, mode)
        for start in sc.STARTS:
            env.reset(seed=0, options={"start": start})
            image = env.render().copy()
            _, seg = env.hand_eye_view(segmentation=True)
            out[mode, start] = View(image, seg, env.scene.platform, env.scene.object)
        env.close()
    return out


def start_views(seen: dict, start: str) -> dict[str, np.ndarray]:
    """The three images of one start (``VIEWS``): the pasted one takes the static view's platform pixels."""
    still, floating = seen["static", start], seen["moving", start].image
    pasted = floating.copy()
    under = still.segmentation == still.platform
    pasted[under] = still.image[under]
    return {"static": still.image, "moving": floating, "moving_with_platform": pasted}


def moving_agents(run: Path) -> pd.DataFrame:
    """One row per OHPL agent of the run's moving reach: its keys, ``moving_success_pct`` and
    ``path``, the agent file checked against the SHA-256 the train stage recorded."""
    runs = load_reach_runs(run)
    scores = stats.agent_scores(runs[(runs["task"] == "moving") & (runs["method"] == "ohpl")])
    recorded = json.loads((run / "train" / "manifest.json").read_text())["weights_sha256"]
    paths = [agent_path(run, "ohpl", o, a, s) for o, a, s in zip(scores["object"], scores["arch"], scores["seed"])]
    for path in paths:
        if not path.is_file():
            raise ValueError(f"{path} is missing: remake it with the run's train stage")
        if hashlib.sha256(path.read_bytes()).hexdigest() != recorded.get(f"train/{path.name}"):
            raise ValueError(f"{path} differs from the SHA-256 its manifest records")
    return scores[["object", "arch", "seed"]].assign(run=run.name, moving_success_pct=100 * scores["score"], path=paths)


def first_action(agent, image: np.ndarray) -> str:
    """The agent's greedy action on one hand-eye view."""
    return NAMES[int(np.argmax(agent.q_values(to_state(image))))]


def first_actions(agents: pd.DataFrame) -> tuple[pd.DataFrame, dict]:
    """One row an agent (``moving_agents``' rows) and start, the first action on each of ``VIEWS``;
    and each object's views from M, static (for ``platform_lines``)."""
    rows, at_m = [], {}
    for obj, of_object in agents.groupby("object", sort=False):
        seen = views(obj)
        at_m[obj] = seen["static", "M"]
        for agent_row in of_object.itertuples():
            agent = load_agent(agent_row.path)
            key = {"run": agent_row.run, "object": obj, "arch": agent_row.arch, "seed": agent_row.seed}
            for start in sc.STARTS:
                images = start_views(seen, start)
                rows.append({**key, "start": start, **{name: first_action(agent, images[name]) for name in VIEWS}})
    return pd.DataFrame(rows), at_m


def summary(actions: pd.DataFrame, agents: pd.DataFrame) -> pd.DataFrame:
    """One row an agent: the starts choosing ``zoom_in`` on each view, and its moving success."""
    zoom = lambda col: (col == "zoom_in").sum()  # noqa: E731
    counts = actions.groupby(KEY, sort=False).agg(static_zoom_in=("static", zoom), moving_zoom_in=("moving", zoom),
                                                  pasted_zoom_in=("moving_with_platform", zoom)).reset_index()
    return counts.merge(agents.drop(columns="path"), on=KEY)


def prediction_lines(actions: pd.DataFrame, table: pd.DataFrame) -> list[str]:
    """The checks of the four predictions (``PREDICTIONS.md``)."""
    paper = actions["arch"].isin(["base", "full"])
    same = actions.loc[paper, "moving_with_platform"] == actions.loc[paper, "static"]
    ba = table[table["arch"].isin(["base", "full"])]
    never, fails = ba[ba["moving_zoom_in"] == 0], ba[ba["moving_success_pct"] < FAILS]
    shown = ba.loc[never.index.union(fails.index), ["object", "arch", "seed", "moving_zoom_in", "static_zoom_in",
                                                    "pasted_zoom_in", "moving_success_pct"]]
    r = np.corrcoef(ba["moving_zoom_in"], ba["moving_success_pct"])[0, 1]
    aug = table[table["arch"] == "aug"]
    lines = [f"1. pasted view gives the static view's action: {same.sum()} of {len(same)} agent-starts "
             f"({100 * same.mean():.1f} %)",
             f"2. agents with no zoom_in on the moving view: {len(never)}; failing the moving task (< {FAILS:g} %): "
             f"{len(fails)}; in both: {len(never.index.intersection(fails.index))}",
             shown.to_string(index=False),
             f"3. Pearson r (moving zoom_in starts, moving success) over {len(ba)} agents: {r:.2f}",
             f"4. OHPL-aug agents with no zoom_in on the moving view: {(aug['moving_zoom_in'] == 0).sum()} of "
             f"{len(aug)}"]
    if len(aug):
        lines.append(aug[["object", "seed", "moving_zoom_in", "static_zoom_in", "moving_success_pct"]]
                     .to_string(index=False))
    return lines


def platform_lines(at_m: dict[str, View]) -> list[str]:
    """Per object, the object's and the platform's pixels in the static view from M and their ratio:
    whether the platform's share of ``I`` tells the objects whose agents fail floating objects."""
    lines = []
    for obj, view in at_m.items():
        n_obj, n_plat = (int((view.segmentation == body).sum()) for body in (view.object, view.platform))
        lines.append(f"{obj}: object {n_obj} px, platform {n_plat} px, platform / object {n_plat / n_obj:.1f}")
    return lines


def write_first_actions(run_dirs, out_dir) -> tuple[list[Path], list[str]]:
    """``<out_dir>/first_actions.csv`` (one row an agent and start) and ``summary.csv`` (one row an
    agent) of every OHPL agent of the runs' moving reach; returns (the files, the checks' and the
    platform's lines)."""
    agents = pd.concat([moving_agents(Path(run)) for run in run_dirs], ignore_index=True)
    actions, at_m = first_actions(agents)
    table = summary(actions, agents)
    out = Path(out_dir)
    paths = [atomic_write(out / "first_actions.csv", lambda tmp: actions.to_csv(tmp, index=False)),
             atomic_write(out / "summary.csv", lambda tmp: table.to_csv(tmp, index=False, float_format="%.2f"))]
    return paths, prediction_lines(actions, table) + platform_lines(at_m)
