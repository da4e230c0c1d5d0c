"""The RoI's moves and random boxes in ``I`` (paper, Sec. III): the transition ``f(b_t, a_t)`` and
the boxes that contain the target; the env (``ohpl.proxy.env``) and the start boxes
(``ohpl.proxy.starts``) are built on them."""

from __future__ import annotations

import numpy as np

from ohpl import IMAGE_SIZE
from ohpl.proxy.images import MIN_BOX
from ohpl.proxy.task import SUCCESS_JACCARD

SIGMA_RANGE = (0.05, 0.15)


def max_width(image_shape, margin: int) -> int:
    """The widest RoI on an image of ``image_shape`` that may leave it by ``margin`` px a side."""
    return min(IMAGE_SIZE, *image_shape[:2]) + 2 * margin


def transition(box, action: int, sigma: float, image_shape, max_w: int = IMAGE_SIZE, margin: int = 0):
    """Next box after ``action`` with step ratio ``sigma``; the same box if the move is refused
    (it would leave the image grown by ``margin`` on each side)."""
    x, y, w = box
    if action == 4:  # zoom in, centred
        d = max(1, round(sigma * w))
        new = (x + d, y + d, w - 2 * d)
    elif action == 5:  # zoom out: the inverse of zoom in with the same sigma
        d = max(1, round(sigma * w / (1 - 2 * sigma)))
        new = (x - d, y - d, w + 2 * d)
    elif action < 4:
        d = max(1, round(sigma * w))
        dx, dy = ((-d, 0), (d, 0), (0, -d), (0, d))[action]
        new = (x + dx, y + dy, w)
    else:  # no-op
        return box
    nx, ny, nw = new
    h_img, w_img = image_shape[:2]
    outside = nx < -margin or ny < -margin or nx + nw > w_img + margin or ny + nw > h_img + margin
    if outside or nw < MIN_BOX or nw > max_w:
        return box
    return new


def random_box_containing(target, image_shape, rng: np.random.Generator, success_iou: float = SUCCESS_JACCARD,
                          margin: int = 0):
    """A random square box (position and size) inside the image (grown by ``margin`` on each
    side) that contains ``target`` and is
    not already a success (J = (tw / w)^2 <= ``success_iou``), where the image leaves room for one.

    A start that is already a success teaches nothing about localising, and it teaches the no-op
    a +1: an agent trained so stops wherever the view nearly matches, which on the robot is two
    steps short of the target area.
    """
    m = margin
    tx, ty, tw = target[0] + m, target[1] + m, target[2]  # in the grown image
    h_img, w_img = image_shape[0] + 2 * m, image_shape[1] + 2 * m
    side = min(h_img, w_img)
    w_min = int(np.ceil(tw / np.sqrt(success_iou) - 1e-9))
    w_min = w_min if w_min <= side else tw  # a target too large for an unsolved start
    w = int(rng.integers(w_min, side + 1))
    x = int(rng.integers(max(0, tx + tw - w), min(tx, w_img - w) + 1))
    y = int(rng.integers(max(0, ty + tw - w), min(ty, h_img - w) + 1))
    return x - m, y - m, w
