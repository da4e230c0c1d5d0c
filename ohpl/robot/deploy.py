"""Zero-shot deployment: run a policy (obs 84x84x3 uint8 -> action) in ``ReachEnv``.

Success ratio ``p`` over ``n`` runs is reported with its standard error ``sqrt(p (1 - p) / n)``,
as in the paper's Tables I and II.
"""

from __future__ import annotations

import math

import numpy as np

from ohpl.robot import scene as sc
from ohpl.robot.env import ReachEnv
from ohpl.robot.sim import LIGHTS
from ohpl.viz import save_gif


def success_stats(successes) -> tuple[float, float]:
    n = len(successes)
    ratio = float(np.mean(successes)) if n else 0.0
    return ratio, math.sqrt(ratio * (1 - ratio) / n) if n else 0.0


def run_episode(env: ReachEnv, policy, seed=None, options=None, frames=None) -> dict:
    """One episode; appends workspace | hand-eye frames to ``frames`` when given."""
    obs, info = env.reset(seed=seed, options=options)
    done = False
    while not done:
        if frames is not None:
            frames.append(np.hstack([env.workspace_view(), env.render()]))
        obs, _, terminated, truncated, info = env.step(int(policy(obs)))
        done = terminated or truncated
    if frames is not None:
        frames.append(np.hstack([env.workspace_view(), env.render()]))
    return {"success": bool(info["success"]), "steps": env.t, "distance": info["distance"],
            "jaccard": info["jaccard"]}


def reach(policy, object="mug", start="M", light="left", moving=False, trials=1, seed=0,
          renderer="auto", robot_urdf=None, gif=None, env: ReachEnv | None = None, progress: bool = False) -> dict:
    """``trials`` episodes from one start and light; ``gif`` saves the first one."""
    from tqdm.auto import tqdm

    own = env is None
    env = env or ReachEnv(object, "moving" if moving else "static", start, light, renderer, robot_urdf)
    try:
        episodes, frames = [], [] if gif else None
        for k in tqdm(range(int(trials)), desc="reach", unit="episode", disable=not progress):
            episodes.append(run_episode(env, policy, seed + k, {"start": start, "light": light},
                                        frames if k == 0 else None))
        if gif:
            save_gif(gif, frames, fps=5)
        ratio, se = success_stats([e["success"] for e in episodes])
        return {"object": env.scene.spec.name, "start": start, "light": light,
                "mode": env.mode, "trials": len(episodes), "success_ratio": ratio, "se": se,
                "mean_steps": float(np.mean([e["steps"] for e in episodes])),
                "renderer": env.renderer, "episodes": episodes}
    finally:
        if own:
            env.close()


def reach_grid(policy, objects, lights=tuple(LIGHTS), starts=tuple(sc.STARTS), trials=1, moving=False,
               seed=0, renderer="auto", robot_urdf=None, progress: bool = True):
    """The paper's study grid; one DataFrame row per (object, light, start).

    ``policy`` is a callable, or a dict mapping each object to its own policy (one agent per object)."""
    import pandas as pd
    from tqdm.auto import tqdm

    bar = tqdm(total=len(objects) * len(lights) * len(starts), desc="reach grid", unit="cell", disable=not progress)
    rows = []
    for obj in objects:
        pol = policy[obj] if isinstance(policy, dict) else policy
        env = ReachEnv(obj, "moving" if moving else "static", renderer=renderer, robot_urdf=robot_urdf)
        try:
            for light in lights:
                for start in starts:
                    res = reach(pol, obj, start, light, moving, trials, seed, env=env)
                    res.pop("episodes")
                    rows.append(res)
                    bar.update()
        finally:
            env.close()
    bar.close()
    return pd.DataFrame(rows)
