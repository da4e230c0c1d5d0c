"""The Scratch baseline: the same DQN trained in the robot workspace (paper, Sec. IV-A).

1000 uniformly random steps first, then eps-greedy; the reachable region of ``ReachEnv`` is the
explorable region (a move that would leave it is refused). Reward: +1 on success plus an
intrinsic term from the camera's distance to the goal pose, ``0.1 (d_prev - d) / 0.02``
(+0.1 for a step straight towards it). Each episode starts from one of the 9 starts under one of
the 3 lights, drawn at random. T_max = 50.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym

from ohpl.provenance.code_digest import module_digest
from ohpl.proxy.agent import Agent, DQNConfig, RunOptions, run_dqn
from ohpl.robot.env import ReachEnv
from ohpl.proxy.task import STARTS
from ohpl.robot.scene import SCENE, STEP
from ohpl.robot.sim import LIGHTS

RANDOM_STEPS = 1000
INTRINSIC_SCALE = 0.1


class ScratchReward(gym.Wrapper):
    """+1 on success, plus ``INTRINSIC_SCALE`` per step's worth of progress towards the goal pose."""

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._distance = info["distance"]
        return obs, info

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)
        reward = float(info["success"]) + INTRINSIC_SCALE * (self._distance - info["distance"]) / STEP
        self._distance = info["distance"]
        return obs, reward, terminated, truncated, info


def random_start(rng) -> dict:
    return {"start": list(STARTS)[rng.integers(len(STARTS))], "light": list(LIGHTS)[rng.integers(len(LIGHTS))]}


def scratch_task(object, robot_urdf=None, random_steps: int = RANDOM_STEPS) -> dict:
    """What a Scratch checkpoint was trained on, and the digest of the code that trains it; an agent
    of another task, scene or code is not resumed."""
    return {"kind": "scratch", "object": str(object), "robot_urdf": str(robot_urdf), "random_steps": random_steps,
            "scene": SCENE, "code": module_digest("ohpl.robot.scratch")}


@dataclass(frozen=True)
class ScratchSetup:
    """The workspace a Scratch agent trains in: the renderer, the arm's URDF (None: the UR5e +
    2F-85) and the uniformly random steps before eps-greedy."""

    renderer: str = "auto"
    robot_urdf: str | None = None
    random_steps: int = RANDOM_STEPS


def train_scratch(object: str, config: DQNConfig, out, setup: ScratchSetup = ScratchSetup(), progress: bool = True,
                  resume: bool = False, device="cpu") -> Agent:
    """Train a Scratch agent (``config.arch``) for ``object`` in ``ReachEnv`` (static mode); resumable
    like ``train``. ``device``: where the networks train (``ohpl.proxy.agent.resolve_device``);
    rendering stays on the CPU."""
    env = ReachEnv(object, mode="static", renderer=setup.renderer, robot_urdf=setup.robot_urdf, max_steps=config.t_max)
    try:
        task = scratch_task(object, setup.robot_urdf, setup.random_steps)
        options = RunOptions(resume=resume, progress=progress, extra_metadata={"renderer": env.renderer},
                             device=device)
        return run_dqn(ScratchReward(env), task, config, out, options, setup.random_steps, random_start)
    finally:
        env.close()
