"""``ReachEnv``: the reaching task as a gymnasium env (composes Sim, Arm and Scene).

Observation: the 360x360 hand-eye render through ``ohpl.proxy.images.to_state`` (84x84x3 uint8),
the same pipeline as the proxy's state. Actions: the 7 of ``ohpl.ACTIONS`` move the camera
0.02 m in its own frame (left, right, up, down, forward, backward, stop); a move that would leave
the reachable region leaves the robot where it is, as the proxy keeps a box that would leave ``I``.
Reward and success: the proxy's (``ohpl.proxy.task.reward`` and ``is_success``), with the view Jaccard
``J`` (see ``scene``): +1 if J > 0.8, 0.5 (J - 1) if 0 < J <= 0.8, -1 if J = 0. Terminated on
success (the camera in the target area; ``info["is_success"]``, alias ``info["success"]``),
truncated at ``T_MAX`` = 50 steps. ``start_offset`` (m, the off-axis distance of the 8 outer starts)
and ``move_speed`` / ``move_range`` (m per step, m: the floating object's motion) are the sweeps'
parameters (``ohpl.robot.scene.check_motion`` gives their limits).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from ohpl import ACTIONS, IMAGE_SIZE, STATE_SIZE
from ohpl.proxy.images import to_state
from ohpl.robot import scene as sc
from ohpl.robot.arm import REST_POSE, quat_from_matrix
from ohpl.robot.camera import Intrinsics, view_matrix
from ohpl.robot.sim import LIGHTS, RENDERERS, Sim, check_choice
from ohpl.proxy.task import T_MAX, is_success, reward

_MOVES = {  # robot action -> (right, up, forward) in steps
    "move_left": (-1, 0, 0), "move_right": (1, 0, 0), "move_up": (0, 1, 0), "move_down": (0, -1, 0),
    "move_forward": (0, 0, 1), "move_backward": (0, 0, -1), "stop": (0, 0, 0),
}
MOVES = np.array([sc.camera_offset(*_MOVES[robot]) * sc.STEP for _, robot in ACTIONS])


class ReachEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, object="mug", mode="static", start="M", light="left", renderer="auto",
                 robot_urdf=None, gripper_link=None, max_steps: int = T_MAX, render_mode=None,
                 intrinsics: Intrinsics = Intrinsics(), start_offset: float = sc.START_OFFSET,
                 move_speed: float = sc.MOVE_SPEED, move_range=sc.MOVE_RANGE):
        check_choice("mode", mode, sc.MODES)
        sc.check_motion(start_offset, move_speed, move_range)  # before a simulator starts
        check_choice("light", light, tuple(LIGHTS))
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unknown render_mode {render_mode!r}; valid: rgb_array")
        self.render_mode, self.mode, self.light, self.max_steps = render_mode, mode, light, int(max_steps)
        check_choice("renderer", renderer, RENDERERS)
        if renderer == "egl" and not Sim.egl_possible():
            raise ValueError(Sim.egl_unavailable())
        self._scene_in = lambda sim: sc.Scene(sim, object, mode, robot_urdf, gripper_link, intrinsics,
                                              start_offset, move_speed, move_range)
        self._pending = None if renderer == "tiny" else renderer  # EGL starts at the first reset or render
        self.sim = Sim("tiny")
        try:
            self.scene = self._scene_in(self.sim)
            self.start = start
            self.scene.start_position(start)  # refuses unknown or unreachable starts now
        except Exception:
            self.sim.close()
            raise
        self.observation_space = gym.spaces.Box(0, 255, (STATE_SIZE, STATE_SIZE, 3), np.uint8)
        self.action_space = gym.spaces.Discrete(len(ACTIONS))
        self._projection = intrinsics.projection()
        self._image = None

    @property
    def renderer(self) -> str:
        """What draws the images: ``egl`` or ``tiny``."""
        self._start_renderer()
        return self.sim.renderer

    def _start_renderer(self) -> None:
        """The scene is built in a TinyRenderer client for the checks at construction; the renderer
        asked for starts at the first reset, render or read of ``renderer``, with the scene rebuilt
        in its client. A process that only builds the env, as ``AsyncVectorEnv`` does before it forks
        its workers, so starts no EGL, and the workers can (``ohpl.robot.sim``)."""
        wanted, self._pending = self._pending, None
        if wanted is None or not Sim.egl_possible():
            if wanted == "egl":
                raise ValueError(Sim.egl_unavailable())
            return
        sim = Sim(wanted)
        if sim.renderer == "tiny":  # auto: the plugin did not load
            sim.close()
            return
        try:
            scene = self._scene_in(sim)
        except Exception:
            sim.close()
            raise
        self.sim.close()
        self.sim, self.scene = sim, scene

    # -- gymnasium API ---------------------------------------------------------------------
    def reset(self, *, seed=None, options=None):
        """Options ``start`` and ``light`` switch the start pose and light without rebuilding."""
        super().reset(seed=seed)
        self._start_renderer()
        options = options or {}
        light = options.get("light", self.light)
        check_choice("light", light, tuple(LIGHTS))
        start = self.scene.start_position(options.get("start", self.start))
        self.start, self.light = options.get("start", self.start), light
        if self.mode == "moving":
            self.scene.reset_object()
        self.scene.arm.set_joints(REST_POSE)
        self.ik_error = self.scene.arm.move_camera(start, sc.CAMERA_ROTATION, refinements=30)
        self.command = start
        self.t = 0
        return self._observe(), self._info()

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f"action must be an integer in [0, {len(ACTIONS)}), got {action!r}")
        target = self.command + MOVES[int(action)]
        if MOVES[int(action)].any() and self.scene.in_region(target):
            self.ik_error = self.scene.arm.move_camera(target, sc.CAMERA_ROTATION)
            self.command = target
        if self.mode == "moving":
            self.scene.move_object(self.np_random)
        self.t += 1
        obs, info = self._observe(), self._info()
        done = info["is_success"]
        return obs, reward(info["jaccard"]), done, self.t >= self.max_steps and not done, info

    def render(self):
        """The last 360x360 hand-eye image."""
        return self._image

    def close(self):
        self.sim.close()

    # -- views -----------------------------------------------------------------------------
    def hand_eye_view(self, light=None, segmentation=False):
        self._start_renderer()
        pos, rot = self.scene.arm.camera_pose()
        return self.sim.render(IMAGE_SIZE, IMAGE_SIZE, view_matrix(rot, pos), self._projection,
                               light or self.light, segmentation)

    def workspace_view(self, width=360, height=360):
        self._start_renderer()
        return self.scene.workspace_view(width, height, self.light)

    def _observe(self):
        self._image = self.hand_eye_view()
        return to_state(self._image)

    def _info(self):
        pos, rot = self.scene.arm.camera_pose()
        goal = self.scene.goal_position()
        j = self.scene.view_jaccard(pos)
        success = is_success(j)
        return {
            "ee_position": pos, "ee_orientation": np.array(quat_from_matrix(rot)),
            "object_position": self.scene.object_centre(), "goal_position": goal,
            "distance": float(np.linalg.norm(pos - goal)), "jaccard": j,
            "is_success": success, "success": success, "ik_error": self.ik_error, "step": self.t,
        }
