"""The task's definitions, each in one place: used by both envs, evaluation and the reports.

As panda-gym's ``Task.compute_reward`` and ``Task.is_success``, the reward and the success test
are functions of what was achieved against what was asked, here one number: the Jaccard index
``J`` of the view and the goal view (the proxy: the RoI and the target box in ``I``; the robot:
the camera's view and the goal pose's view at the object's depth).
"""

from __future__ import annotations

import math

import numpy as np

T_MAX = 50  # steps per episode
SUCCESS_JACCARD = 0.8  # success: J above this
ALPHA = 0.5  # the reward's slope below success
START_STEPS = (7, 15)  # the goal's distance from a start, in steps: "around 7-15 steps far away" (Sec. III-D)
STARTS = ("M", "ML", "MR", "T", "TL", "TR", "B", "BL", "BR")  # the 9 start poses, in the paper's order
# Each start's place on the 3x3 grid, (right, up) in units of the start offset (ohpl.robot.scene).
START_GRID = {"M": (0.0, 0.0), "ML": (-1.0, 0.0), "MR": (1.0, 0.0), "T": (0.0, 1.0), "TL": (-1.0, 1.0),
              "TR": (1.0, 1.0), "B": (0.0, -1.0), "BL": (-1.0, -1.0), "BR": (1.0, -1.0)}
START_ROWS = {row: tuple(s for s in STARTS if START_GRID[s][1] == up)
              for row, up in (("top", 1.0), ("middle", 0.0), ("bottom", -1.0))}


def is_success(jaccard, threshold: float = SUCCESS_JACCARD):
    """The success test, ``J > threshold`` (the paper's "above 0.8"), for every evaluation: the
    envs' success, the proxy's evaluation at each overlap threshold, the corruption study.
    Elementwise for an array of Jaccard indices."""
    return jaccard > threshold


def success_column(threshold: float) -> str:
    """The name of a table's column of success at ``threshold`` (``is_success``), in %."""
    return f"success J>{threshold}"


def reward(jaccard: float, threshold: float = SUCCESS_JACCARD, alpha: float = ALPHA) -> float:
    """+1 on success; ``alpha (J - 1)`` for an overlap short of it; -1 for none (paper, Sec. III)."""
    if is_success(jaccard, threshold):
        return 1.0
    if jaccard > 0:
        return alpha * (jaccard - 1.0)
    return -1.0


def standard_error(p: float, n: int) -> float:
    """Binomial standard error ``sqrt(p (1 - p) / n)`` of a success ratio ``p`` over ``n`` runs."""
    if n < 1:
        raise ValueError(f"standard error needs n >= 1, got {n}")
    return float(math.sqrt(p * (1.0 - p) / n))


def success_stats(successes) -> tuple[float, float]:
    """Success ratio of 0/1 (or boolean) outcomes and its standard error; ``(0.0, 0.0)`` for none."""
    s = np.asarray(successes, dtype=float)
    if s.size == 0:
        return 0.0, 0.0
    ratio = float(s.mean())
    return ratio, standard_error(ratio, s.size)
