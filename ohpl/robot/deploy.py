"""Zero-shot deployment, the robot's evaluation: run a policy (obs 84x84x3 uint8 -> action) in
``ReachEnv``; the proxy's is ``ohpl.evaluate``.

Success ratio ``p`` over ``n`` runs is reported with its standard error ``sqrt(p (1 - p) / n)``
(``ohpl.task.success_stats``), as in the paper's Tables I and II.
"""

from __future__ import annotations

import numpy as np

from ohpl.objects import object_label
from ohpl.robot.env import ReachEnv
from ohpl.robot.sim import LIGHTS
from ohpl.task import STARTS, T_MAX, success_stats
from ohpl.viz import save_gif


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
    return {"success": bool(info["is_success"]), "steps": env.t, "distance": info["distance"],
            "jaccard": info["jaccard"]}


def reach(policy, object="mug", start="M", light="left", moving=False, trials=1, seed=0,
          renderer="auto", robot_urdf=None, gif=None, env: ReachEnv | None = None, progress: bool = False,
          **motion) -> dict:
    """``trials`` episodes from one start and light; ``gif`` saves the first one; ``motion`` as in
    ``reach_runs``."""
    from tqdm.auto import tqdm

    own = env is None
    env = env or ReachEnv(object, "moving" if moving else "static", start, light, renderer, robot_urdf, **motion)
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


def reach_runs(policy, obj, moving=False, trials=1, seed=0, renderer="auto", robot_urdf=None,
               t_max=T_MAX, lights=None, starts=None, progress=None, **motion):
    """Every (light, start, trial) episode of ``policy`` reaching ``obj``: one DataFrame row each
    (the runs the reports pool, ``ohpl.report.pooled``); ``progress()`` is called after each.
    ``motion``: ``start_offset``, ``move_speed``, ``move_range`` of ``ReachEnv`` (defaults: the scene's)."""
    import pandas as pd

    env = ReachEnv(obj, "moving" if moving else "static", renderer=renderer, robot_urdf=robot_urdf, max_steps=t_max,
                   **motion)
    rows = []
    try:
        for light in lights or tuple(LIGHTS):
            for start in starts or STARTS:
                for k in range(int(trials)):
                    ep = run_episode(env, policy, seed + k, {"start": start, "light": light})
                    rows.append({"object": object_label(obj), "light": light, "start": start, "trial": k,
                                 "success": int(ep["success"]), "steps": ep["steps"],
                                 "distance": ep["distance"], "renderer": env.renderer})
                    if progress:
                        progress()
    finally:
        env.close()
    return pd.DataFrame(rows)
