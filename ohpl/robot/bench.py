"""Robot-side performance figures for ``ohpl bench``: renders, steps, episodes, and the parts of
one Scratch step with the levers that could make it cheaper."""

from __future__ import annotations

import threading
import time

import numpy as np

from ohpl import STATE_SIZE
from ohpl.proxy.images import to_state
from ohpl.robot import scene as sc
from ohpl.robot.camera import view_matrix
from ohpl.robot.env import MOVES, ReachEnv
from ohpl.robot.objects import available_objects, object_set
from ohpl.robot.sim import LIGHTS
from ohpl.proxy.task import STARTS, T_MAX

FORWARD, BACKWARD = 4, 5  # the action indices that move the camera along its axis


def _ms(fn, n: int) -> float:
    fn()  # warm up
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n * 1000


def reach_episode_s(env: ReachEnv) -> float:
    """Seconds for one full T_max episode of fixed moves (left, right, up, down in turn)."""
    t = time.perf_counter()
    env.reset(seed=0)
    for k in range(T_MAX):
        env.step(k % 4)
    return time.perf_counter() - t


def robot_bench(object="mug", n: int = 10) -> dict:
    """360x360 render ms (egl and tiny), one robot step ms (IK + render), one reach episode s."""
    out = {}
    for renderer in ("egl", "tiny"):
        try:
            env = ReachEnv(object, renderer=renderer)
        except ValueError:
            out[f"robot_render_ms_{renderer}"] = None
            continue
        try:
            env.reset(seed=0)
            out[f"robot_render_ms_{renderer}"] = _ms(env.hand_eye_view, n)
            if renderer == "egl" or "robot_step_ms" not in out:
                moves = iter([FORWARD, BACKWARD] * n + [FORWARD])  # forward and back: stays in the region
                out["robot_step_ms"] = _ms(lambda: env.step(next(moves)), n)
                out["robot_step_renderer"] = env.renderer
                out["robot_episode_s"] = reach_episode_s(env)
        finally:
            env.close()
    return out


def _small_view(env: ReachEnv, light=None) -> np.ndarray:
    """The hand-eye view rendered straight at the state's size (84x84)."""
    pos, rot = env.scene.arm.camera_pose()
    return env.sim.render(STATE_SIZE, STATE_SIZE, view_matrix(rot, pos), env._projection, light or env.light)


def step_parts(env: ReachEnv, n: int = 20) -> dict:
    """One robot step's parts (ms): the IK move, the 360x360 render, the observation
    (``to_state``), the whole ``env.step``; and the IK solves per 0.02 m move."""
    env.reset(seed=0)
    arm, moves = env.scene.arm, iter([FORWARD, BACKWARD] * (n + 1))
    solves = []

    def ik():
        env.command = env.command + MOVES[next(moves)]
        arm.move_camera(env.command, sc.CAMERA_ROTATION)
        solves.append(arm.solves)

    out = {"scratch_ik_ms": _ms(ik, n), "scratch_ik_solves_per_move": float(np.mean(solves))}
    image = env.hand_eye_view()
    out["scratch_render_ms"] = _ms(env.hand_eye_view, n)
    out["scratch_observation_ms"] = _ms(lambda: to_state(image), 10 * n)
    out["scratch_render_84_ms"] = _ms(lambda: _small_view(env), n)
    steps = iter([FORWARD, BACKWARD] * (n + 1))
    out["scratch_env_step_ms"] = _ms(lambda: env.step(next(steps)), n)
    return out


def overlap(env: ReachEnv, update, n: int = 10) -> dict:
    """A render and a DQN update one after the other against the two at once (the update in a
    second thread): ms per pair each way. The overlap helps only where pybullet and PyTorch let
    go of the GIL while they work."""
    env.reset(seed=0)
    sequential = _ms(lambda: (env.hand_eye_view(), update()), n)

    def together():
        worker = threading.Thread(target=update)
        worker.start()
        env.hand_eye_view()
        worker.join()

    both = _ms(together, n)
    return {"overlap_sequential_ms": sequential, "overlap_threaded_ms": both, "overlap_speedup": sequential / both}


def small_render_difference(objects=None, renderer: str = "egl") -> dict:
    """The 84x84 observation rendered straight at 84x84 against the 360x360 render through
    ``to_state`` (INTER_AREA), over the 9 starts x 3 lights of each object: the mean and max
    absolute pixel difference (0-255) per object and overall, and the share of identical bytes."""
    objects = list(objects or available_objects())
    out, diffs = {"small_render_object_set": object_set()}, []
    for obj in objects:
        env = ReachEnv(obj, renderer=renderer)
        try:
            own = []
            for light in LIGHTS:
                for start in STARTS:
                    env.reset(seed=0, options={"start": start, "light": light})
                    d = np.abs(to_state(env.hand_eye_view()).astype(np.int16) - _small_view(env).astype(np.int16))
                    own.append(d)
            own = np.stack(own)
            out[f"small_render_{obj}_mean"], out[f"small_render_{obj}_max"] = float(own.mean()), int(own.max())
            diffs.append(own)
        finally:
            env.close()
    every = np.concatenate(diffs)
    out.update(small_render_views=len(every), small_render_mean=float(every.mean()), small_render_max=int(every.max()),
               small_render_identical_share=float((every == 0).mean()))
    return out
