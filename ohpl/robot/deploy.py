"""Zero-shot deployment, the robot's evaluation: run a policy (obs 84x84x3 uint8 -> action) on a
robot; the proxy's is ``ohpl.proxy.evaluate``.

The deploy loop (``deploy``) uses a robot through three methods only (``Robot``), so a real arm and
camera plug in by implementing them:

- ``observe() -> image``: the hand-eye camera's RGB image, (H, W, 3) uint8 (360x360 in the study;
  the state is its resize to 84x84, ``ohpl.proxy.images.to_state``, as in training);
- ``move(action) -> None``: one of the 7 actions of ``ohpl.ACTIONS`` (robot names: move left,
  right, up, down, forward, backward, stop: 0.02 m in the camera's frame in the study);
- ``reached() -> bool``: the gripper is in the target area.

``PyBulletRobot`` implements them over ``ReachEnv``; ``ReplayRobot`` replays recorded images (a
fake camera, for testing a deployment without an arm).

Success ratio ``p`` over ``n`` runs is reported with its standard error ``sqrt(p (1 - p) / n)``
(``ohpl.proxy.task.success_stats``), as in the paper's Tables I and II.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from tqdm.auto import tqdm

from ohpl import ACTIONS
from ohpl.provenance.layout import object_label
from ohpl.proxy.env import draw_boxes
from ohpl.proxy.images import to_state
from ohpl.proxy.task import STARTS, T_MAX, success_stats
from ohpl.proxy.viz import TARGET_COLOUR, caption, save_gif
from ohpl.robot.capture import target_box
from ohpl.robot.env import ReachEnv
from ohpl.robot.sim import LIGHTS


class Robot(Protocol):
    """What the deploy loop needs of a robot with a hand-eye camera."""

    def observe(self) -> np.ndarray: ...

    def move(self, action: int) -> None: ...

    def reached(self) -> bool: ...


def deploy(policy, robot: Robot, t_max: int = T_MAX, on_step=None) -> dict:
    """Observe, act, move until ``robot.reached()`` or ``t_max`` moves; ``on_step(t, action)`` is
    called before each move and once at the end (action None). Returns success, steps, actions."""
    actions = []
    reached = False
    while not reached and len(actions) < t_max:
        action = int(policy(to_state(robot.observe())))
        if on_step is not None:
            on_step(len(actions), action)
        robot.move(action)
        actions.append(action)
        reached = bool(robot.reached())
    if on_step is not None:
        on_step(len(actions), None)
    return {"success": reached, "steps": len(actions), "actions": actions}


class PyBulletRobot:
    """``Robot`` over the simulated workspace: ``env`` (a ``ReachEnv``) as reset by its owner, and
    ``info``, the reset's; then the last step's (distance to the goal, view Jaccard)."""

    def __init__(self, env: ReachEnv, info: dict):
        self.env, self.info = env, info

    def observe(self) -> np.ndarray:
        return self.env.render()

    def move(self, action: int) -> None:
        self.info = self.env.step(action)[4]

    def reached(self) -> bool:
        return bool(self.info["is_success"])


class ReplayRobot:
    """A fake camera: ``observe`` gives the recorded ``images`` one per move (the last one again
    after the end); ``reached`` is True after ``reached_after`` moves (never when None); ``moves``
    keeps the actions it was given."""

    def __init__(self, images, reached_after: int | None = None):
        self.images, self.reached_after, self.moves = list(images), reached_after, []
        if not self.images:
            raise ValueError("ReplayRobot needs at least one image")

    def observe(self) -> np.ndarray:
        return self.images[min(len(self.moves), len(self.images) - 1)]

    def move(self, action: int) -> None:
        self.moves.append(int(action))

    def reached(self) -> bool:
        return self.reached_after is not None and len(self.moves) >= self.reached_after


def reach_frame(env: ReachEnv, info: dict, t: int, action: int | None) -> np.ndarray:
    """The workspace beside the hand-eye view with the goal view's box (green), above the step, the
    action about to be taken, the view Jaccard J and the distance to the goal."""
    hand_eye = draw_boxes(env.render(), [target_box(env)], [TARGET_COLOUR])
    return caption(np.hstack([env.workspace_view(), hand_eye]),
                   f"t={t}  next: {ACTIONS[action][1] if action is not None else 'done'}  J={info['jaccard']:.2f}  "
                   f"distance {info['distance']:.3f} m", "right: hand-eye view, green: the goal view's box")


def run_episode(env: ReachEnv, policy, seed=None, options=None, frames=None) -> dict:
    """One episode in ``env`` through ``deploy``; appends workspace | hand-eye frames to ``frames``
    when given."""
    robot = PyBulletRobot(env, env.reset(seed=seed, options=options)[1])

    def record(t, action):
        frames.append(reach_frame(env, robot.info, t, action))

    deploy(policy, robot, env.max_steps, record if frames is not None else None)
    info = robot.info
    return {"success": bool(info["is_success"]), "steps": env.t, "distance": info["distance"],
            "jaccard": info["jaccard"]}


@dataclass(frozen=True)
class ReachTrials:
    """``trials`` episodes from one start under one light, seeded ``seed``, ``seed + 1``, ..."""

    start: str = "M"
    light: str = "left"
    trials: int = 1
    seed: int = 0


def reach(policy, env: ReachEnv, trials: ReachTrials = ReachTrials(), gif=None, progress: bool = False) -> dict:
    """``trials``' episodes of ``policy`` in ``env`` (its object, mode, renderer and motion);
    ``gif`` saves the first one; ``progress``: a progress bar."""
    where = {"start": trials.start, "light": trials.light}
    episodes, frames = [], [] if gif else None
    for k in tqdm(range(int(trials.trials)), desc="reach", unit="episode", disable=not progress):
        episodes.append(run_episode(env, policy, trials.seed + k, where, frames if k == 0 else None))
    if gif:
        save_gif(gif, frames, fps=5)
    ratio, se = success_stats([e["success"] for e in episodes])
    return {"object": env.scene.spec.name, "object_set": env.scene.spec.source, **where, "mode": env.mode,
            "trials": len(episodes), "success_ratio": ratio, "se": se,
            "mean_steps": float(np.mean([e["steps"] for e in episodes])), "renderer": env.renderer,
            "episodes": episodes}


def check_lights(lights) -> tuple[str, ...] | None:
    """Reach runs' lights: None (every light of ``ohpl.robot.sim.LIGHTS``) or distinct names of them."""
    if lights is None:
        return None
    if isinstance(lights, str) or not lights or len(set(lights)) != len(lights) or set(lights) - set(LIGHTS):
        raise ValueError(f"lights must be null or a list of distinct names from {', '.join(LIGHTS)}, got {lights!r}")
    return None if len(lights) == len(LIGHTS) else tuple(lights)  # every light: the default's runs and cache keys


def lights_only(runs, sep: str) -> str:
    """``sep`` and "light(s) X only" when ``runs`` were made under some of the lights, else "" (for
    the tables' notes)."""
    used = sorted(set(runs["light"]))
    return "" if len(used) == len(LIGHTS) else f"{sep}light(s) {', '.join(used)} only"


@dataclass(frozen=True)
class ReachSpec:
    """How a policy's reach runs are made: ``trials`` episodes per light and start (seeds ``seed``,
    ``seed + 1``, ...), the renderer, the arm's URDF (None: the UR5e + 2F-85), the step limit, and
    the lights and starts (None: every one)."""

    trials: int = 1
    seed: int = 0
    renderer: str = "auto"
    robot_urdf: str | None = None
    t_max: int = T_MAX
    lights: tuple[str, ...] | None = None
    starts: tuple[str, ...] | None = None

    def __post_init__(self):
        object.__setattr__(self, "lights", check_lights(self.lights))

    def key(self) -> dict:
        """What a cache key of these runs holds (lights only when some are chosen, so runs cached
        under every light keep their keys)."""
        return {"trials": self.trials, "seed": self.seed, "renderer": self.renderer, "robot_urdf": self.robot_urdf,
                "t_max": self.t_max, **({} if self.lights is None else {"lights": list(self.lights)})}


def reach_runs(policy, obj, spec: ReachSpec = ReachSpec(), moving=False, progress=None, **motion):
    """Every (light, start, trial) episode of ``policy`` reaching ``obj``: one DataFrame row each
    (the runs the reports pool, ``ohpl.analysis.report.pooled``); ``progress()`` is called after each.
    ``motion``: ``start_offset``, ``move_speed``, ``move_range`` of ``ReachEnv`` (defaults: the scene's)."""
    import pandas as pd  # deferred: pandas is slow to import, and a single reach (``reach``) needs none

    env = ReachEnv(obj, "moving" if moving else "static", renderer=spec.renderer, robot_urdf=spec.robot_urdf,
                   max_steps=spec.t_max, **motion)
    rows = []
    try:
        for light in spec.lights or tuple(LIGHTS):
            for start in spec.starts or STARTS:
                for k in range(int(spec.trials)):
                    ep = run_episode(env, policy, spec.seed + k, {"start": start, "light": light})
                    rows.append({"object": object_label(obj), "light": light, "start": start, "trial": k,
                                 "success": int(ep["success"]), "steps": ep["steps"],
                                 "distance": ep["distance"], "renderer": env.renderer})
                    if progress:
                        progress()
    finally:
        env.close()
    return pd.DataFrame(rows)
