"""The proxy's start boxes, and how far they lie from the goal.

The paper: "We set the initial state to an RoI image that includes the object but with random
position and size of the bounding box" and "the goal in our environment is around 7-15 steps far
away" (Sec. III-D). Two distributions (``START_BOXES``):

- "far" (the default): a random box containing the target (``random_box_containing``), kept when
  its oracle distance lies in ``ohpl.proxy.task.START_STEPS`` (7-15), else drawn again.
- "any": every random box containing the target that is not already a success. Its starts lie
  about 6 oracle steps from the goal, many of them 2-3.

The oracle distance of a box is the number of steps the greedy oracle (the action whose next box
has the highest Jaccard with the target) takes to success at the mean step ratio sigma = 0.1, a
deterministic number. With sigma drawn per step, as in the env, the oracle's steps from a start
spread around it (``oracle_steps``).
"""

from __future__ import annotations

import numpy as np

from ohpl import N_ACTIONS
from ohpl.proxy.boxes import SIGMA_RANGE, max_width, random_box_containing, transition
from ohpl.proxy.defaults import START_BOXES
from ohpl.proxy.images import jaccard
from ohpl.proxy.task import START_STEPS, SUCCESS_JACCARD, T_MAX, is_success

MEAN_SIGMA = float(np.mean(SIGMA_RANGE))
MAX_DRAWS = 10_000  # boxes drawn for one "far" start before the target is declared too large for one


def check_start_box(name) -> str:
    if name not in START_BOXES:
        raise ValueError(f"start_box must be one of {', '.join(START_BOXES)}, got {name!r}")
    return name


def oracle_action(box, target, image_shape, max_w: int, margin: int, sigma: float = MEAN_SIGMA) -> int:
    """The action whose next box at step ratio ``sigma`` has the highest Jaccard with ``target``
    (ties to the lowest index: the no-op, 6, only when nothing helps)."""
    scores = [jaccard(transition(box, a, sigma, image_shape, max_w, margin), target) for a in range(N_ACTIONS)]
    return int(np.argmax(scores))


def _walk(box, target, image_shape, max_w: int, margin: int, sigma, limit: int, success_iou: float) -> int | None:
    """Steps the oracle takes from ``box`` to J above ``success_iou``, the step ratio ``sigma()`` at
    each move; None when it takes more than ``limit``."""
    for t in range(limit + 1):
        if is_success(jaccard(box, target), success_iou):
            return t
        action = oracle_action(box, target, image_shape, max_w, margin)
        box = transition(box, action, sigma(), image_shape, max_w, margin)
    return None


def oracle_distance(box, target, image_shape, max_w: int, margin: int, limit: int = T_MAX,
                    success_iou: float = SUCCESS_JACCARD) -> int | None:
    """Steps the oracle takes from ``box`` to success at the mean step ratio; None past ``limit``."""
    return _walk(box, target, image_shape, max_w, margin, lambda: MEAN_SIGMA, limit, success_iou)


def draw_start(target, image_shape, rng: np.random.Generator, start_box: str, max_w: int, margin: int,
               success_iou: float = SUCCESS_JACCARD):
    """One start box of the named distribution (see the module's docstring), short of ``success_iou``."""
    check_start_box(start_box)
    box = random_box_containing(target, image_shape, rng, success_iou, margin)
    if start_box == "any":
        return box
    lo, hi = START_STEPS
    for _ in range(MAX_DRAWS):
        d = oracle_distance(box, target, image_shape, max_w, margin, hi, success_iou)
        if d is not None and lo <= d <= hi:
            return box
        box = random_box_containing(target, image_shape, rng, success_iou, margin)
    raise ValueError(f"no box containing the target {tuple(target)} lies {lo}-{hi} oracle steps from it in an "
                     f"image of {image_shape[1]}x{image_shape[0]} px (margin {margin}): use the start boxes 'any' "
                     "(--start-box any)")


def oracle_steps(target, image_shape, start_box: str, n: int, seed: int, margin: int = 0) -> np.ndarray:
    """The oracle's steps to success, sigma drawn per step as in the env, from ``n`` seeded starts of
    ``start_box`` (``ohpl.proxy.evaluate.start_boxes``'s); -1 where it never succeeds in ``T_MAX``."""
    max_w = max_width(image_shape, margin)
    rng, sigmas = np.random.default_rng(seed), np.random.default_rng([seed, 1])
    drawn = lambda: float(sigmas.uniform(*SIGMA_RANGE))  # noqa: E731
    walks = [_walk(draw_start(target, image_shape, rng, start_box, max_w, margin), target, image_shape, max_w,
                   margin, drawn, T_MAX, SUCCESS_JACCARD) for _ in range(n)]
    return np.array([-1 if w is None else w for w in walks])
