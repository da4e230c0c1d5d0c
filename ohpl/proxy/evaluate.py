"""Evaluation of localisation policies on the proxy: full-length rollouts from seeded start boxes.

One rollout of ``t_max`` steps with no early stop gives the success at every overlap threshold
(max Jaccard over the rollout above the threshold, ``ohpl.proxy.task.is_success``), reported as a success ratio with standard error
``sqrt(p (1 - p) / n)`` (``ohpl.proxy.task.success_stats``). The paper's proxy keeps the RoI inside
``I``: evaluation runs with ``margin=0`` unless told otherwise. The robot's evaluation is
``ohpl.robot.deploy``.
"""

from __future__ import annotations

import numpy as np

from ohpl import N_ACTIONS
from ohpl.proxy.boxes import max_width
from ohpl.proxy.defaults import DEFAULT_START_BOX
from ohpl.proxy.env import LocalisationEnv
from ohpl.proxy.starts import draw_start, oracle_action
from ohpl.proxy.task import T_MAX, is_success, success_stats

THRESHOLDS = (0.5, 0.6, 0.7, 0.8, 0.9)
POLICIES = ("oracle", "random")


def start_boxes(image_shape, target_box, n: int, seed: int, start_box: str = DEFAULT_START_BOX) -> list[tuple[int, int, int]]:
    """``n`` seeded start boxes of ``start_box``'s distribution (``ohpl.proxy.starts``) inside the
    image (the paper's proxy), drawn as the env's own resets draw them."""
    rng = np.random.default_rng(seed)
    return [draw_start(target_box, image_shape, rng, start_box, max_width(image_shape, 0), 0) for _ in range(n)]


class OraclePolicy:
    """Greedy reference: the action whose next box has the highest Jaccard at the mean step ratio."""

    def __init__(self, env: LocalisationEnv):
        self.env = env

    def __call__(self, obs, info) -> int:
        env = self.env
        return oracle_action(info["box"], env.target, env.image.shape, env.max_w, env.margin)


class RandomPolicy:
    def __init__(self, seed: int = 0):
        self.rng = np.random.default_rng(seed)

    def __call__(self, obs, info) -> int:
        return int(self.rng.integers(N_ACTIONS))


def make_policy(name: str, env: LocalisationEnv, seed: int = 0):
    if name == "oracle":
        return OraclePolicy(env)
    if name == "random":
        return RandomPolicy(seed)
    raise ValueError(f"policy must be one of {', '.join(POLICIES)}, got {name!r}")


def rollout(env: LocalisationEnv, policy, start_box, seed: int, keep_states: bool = False) -> dict:
    """Run ``t_max`` steps from ``start_box`` whatever happens; returns boxes, Jaccards and max J."""
    if env.terminate_on_success:
        raise ValueError("rollout needs an env built with terminate_on_success=False")
    obs, info = env.reset(seed=seed, options={"box": start_box})
    boxes, ious, states = [info["box"]], [info["jaccard"]], [obs] if keep_states else None
    for _ in range(env.t_max):
        obs, _, _, _, info = env.step(policy(obs, info))
        boxes.append(info["box"])
        ious.append(info["jaccard"])
        if keep_states:
            states.append(obs)
    ious_arr = np.asarray(ious)
    hits = np.flatnonzero(is_success(ious_arr, env.success_iou))
    return {"boxes": boxes, "jaccards": ious, "max_jaccard": float(ious_arr.max()),
            "steps_to_success": int(hits[0]) if hits.size else None, "states": states}


def localise(policy, image, target_box, trials: int = 100, seed: int = 0, t_max: int = T_MAX,
             start_box: str = DEFAULT_START_BOX) -> dict:
    """Success at each of ``THRESHOLDS`` (with SE) over ``trials`` seeded start boxes of ``start_box``'s
    distribution, on the paper's proxy (the RoI inside ``I``: ``margin=0``)."""
    if trials < 1:
        raise ValueError(f"trials must be at least 1, got {trials}")
    env = LocalisationEnv(image, target_box, t_max=t_max, terminate_on_success=False, margin=0, start_box=start_box)
    if isinstance(policy, str):
        policy = make_policy(policy, env, seed)
    starts = start_boxes(env.image.shape, env.target, trials, seed, start_box)
    runs = [rollout(env, policy, box, seed + i) for i, box in enumerate(starts)]
    return summarise([r["max_jaccard"] for r in runs], [r["steps_to_success"] for r in runs])


def summarise(max_jaccards, steps_to_success, thresholds=THRESHOLDS) -> dict:
    m = np.asarray(max_jaccards)
    n = len(m)
    success = {f"{t:.1f}": dict(zip(("success", "se"), success_stats(is_success(m, t)))) for t in thresholds}
    steps = [s for s in steps_to_success if s is not None]
    return {"trials": n, "success": success, "mean_max_jaccard": float(m.mean()),
            "mean_steps_to_success": float(np.mean(steps)) if steps else None}
