"""Robot-side performance figures for ``ohpl bench``."""

from __future__ import annotations

import time

from ohpl.robot.env import ReachEnv


def _ms(fn, n: int) -> float:
    fn()  # warm up
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n * 1000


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
                moves = iter([4, 5] * n + [4])  # forward and back: stays in the region
                out["robot_step_ms"] = _ms(lambda: env.step(next(moves)), n)
                out["robot_step_renderer"] = env.renderer
                t = time.perf_counter()
                env.reset(seed=0)
                for k in range(50):  # a full T_max episode
                    env.step(k % 4)
                out["robot_episode_s"] = time.perf_counter() - t
        finally:
            env.close()
    return out
