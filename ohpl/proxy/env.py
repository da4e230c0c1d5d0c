"""The proxy task: sequential object localisation in one image (paper, Sec. III).

A square RoI ``b = (x, y, w)`` moves over the image ``I``; the state is the RoI resized to 84x84x3.
Actions (in ``ohpl.ACTIONS`` order): shift left, right, up, down by ``sigma*w``; zoom in
(``w' = w(1 - 2 sigma)``, centred) and zoom out (its inverse); no-op. ``sigma ~ U[0.05, 0.15]`` is
drawn every step. A move that would leave ``I`` or give ``w' < 20`` or ``w' > 360`` is refused.
With ``margin`` m > 0 the RoI may leave ``I`` by up to m pixels on each side (and grow to
360 + 2m); outside ``I`` the image is mirrored. The robot's off-axis and farther views are such
RoIs: a start 0.08 m to the side shifts ``I`` by 34 px, the region's back wall zooms it out to 376.
Reward and success: ``ohpl.proxy.task`` (+1 if J > 0.8; 0.5 (J - 1) if 0 < J <= 0.8; -1 if J = 0).
Terminated at J > 0.8, truncated at ``t_max`` steps (``T_MAX`` = 50).
``augment`` (training only): each episode's image is ``I`` or, by the env's RNG, ``I`` with its
surround painted over (``ohpl.proxy.augment``); states are cut from that episode's image.
"""

from __future__ import annotations

import cv2
import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ohpl import N_ACTIONS, STATE_SIZE
from ohpl.proxy.augment import episode_image, settings
from ohpl.proxy.boxes import SIGMA_RANGE, max_width, transition
from ohpl.proxy.defaults import DEFAULT_START_BOX
from ohpl.proxy.images import check_box, check_image, jaccard, to_state
from ohpl.proxy.starts import check_start_box, draw_start
from ohpl.proxy.task import SUCCESS_JACCARD, T_MAX, is_success, reward

TRAIN_MARGIN = 60  # px: the task's margin (trainer and env default), the robot's views beyond I


class LocalisationEnv(gym.Env):
    """Gymnasium env over one HxWx3 uint8 image and a target box ``(x, y, w)``.

    ``reset(options={"box": (x, y, w)})`` starts from a given box; otherwise the start box is drawn
    from ``start_box``'s distribution (``ohpl.proxy.starts``: "far", 7-15 oracle steps from the
    goal, the default; "any", every box containing the target). ``terminate_on_success=False`` runs full ``t_max`` rollouts (evaluation).
    ``margin``: how far (pixels) the RoI may leave the image, see the module's docstring; the
    default is the trainer's (``TRAIN_MARGIN``), so a hand-built env is the task ``ohpl train``
    learns; 0 is the paper's proxy (the RoI stays inside ``I``), which evaluation uses.
    ``info["is_success"]``: J above ``success_iou``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, image, target_box, t_max: int = T_MAX, sigma_range=SIGMA_RANGE,
                 success_iou: float = SUCCESS_JACCARD, terminate_on_success: bool = True,
                 render_mode: str | None = None, margin: int = TRAIN_MARGIN, augment=None,
                 start_box: str = DEFAULT_START_BOX):
        self.image = check_image(image)
        self.target = check_box(target_box, self.image.shape)
        if isinstance(margin, bool) or not float(margin).is_integer() or not 0 <= margin <= min(self.image.shape[:2]) - 1:
            raise ValueError(f"margin must be an integer in [0, {min(self.image.shape[:2]) - 1}] pixels, got {margin!r}")
        self.margin = int(margin)
        self.augment = settings(augment)
        self.start_box = check_start_box(start_box)
        self._use(self.image)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unknown render_mode {render_mode!r}; valid: rgb_array")
        if t_max < 1:
            raise ValueError(f"t_max must be at least 1, got {t_max}")
        lo, hi = sigma_range
        if not 0 < lo <= hi < 0.5:
            raise ValueError(f"sigma_range must satisfy 0 < low <= high < 0.5, got {sigma_range}")
        self.t_max, self.sigma_range, self.success_iou = t_max, (lo, hi), success_iou
        self.terminate_on_success = terminate_on_success
        self.render_mode = render_mode
        self.max_w = max_width(self.image.shape, self.margin)
        self.observation_space = spaces.Box(0, 255, (STATE_SIZE, STATE_SIZE, 3), np.uint8)
        self.action_space = spaces.Discrete(N_ACTIONS)
        self.box = self.target
        self.t = 0

    def _use(self, image: np.ndarray) -> None:
        """States are cut from ``image`` (``I`` or an augmented copy), grown by the margin."""
        if image is getattr(self, "_source", None):
            return
        self._source, m = image, self.margin
        self._grown = cv2.copyMakeBorder(image, m, m, m, m, cv2.BORDER_REFLECT_101) if m else image
        self._grown_f32 = self._grown.astype(np.float32)
        self._last = None  # (box, state) of the last state cut, from this image

    def _info(self, iou: float) -> dict:
        return {"box": self.box, "jaccard": iou, "t": self.t, "is_success": is_success(iou, self.success_iou)}

    def state(self) -> np.ndarray:
        """The RoI resized to 84x84x3; the last one again (a copy) when neither box nor image changed
        (the no-op, a refused move)."""
        if self._last is None or self._last[0] != self.box:
            x, y, w = self.box
            self._last = self.box, to_state(self._grown, (x + self.margin, y + self.margin, w), self._grown_f32)
        return self._last[1].copy()

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if self.augment is not None:
            self._use(episode_image(self.image, self.target, self.augment, self.np_random))
        box, m = (options or {}).get("box"), self.margin
        self.box = check_box(box, self.image.shape, m) if box is not None else draw_start(
            self.target, self.image.shape, self.np_random, self.start_box, self.max_w, m, self.success_iou)
        self.t = 0
        return self.state(), self._info(jaccard(self.box, self.target))

    def step(self, action):
        if isinstance(action, np.ndarray) and action.shape == ():
            action = action.item()
        if isinstance(action, bool) or not isinstance(action, (int, np.integer)) or not 0 <= action < N_ACTIONS:
            raise ValueError(f"action must be an integer in [0, {N_ACTIONS}), got {action!r}")
        sigma = float(self.np_random.uniform(*self.sigma_range))
        self.box = transition(self.box, int(action), sigma, self.image.shape, self.max_w, self.margin)
        self.t += 1
        iou = jaccard(self.box, self.target)
        terminated = self.terminate_on_success and is_success(iou, self.success_iou)
        truncated = not terminated and self.t >= self.t_max
        return self.state(), reward(iou, self.success_iou), terminated, truncated, self._info(iou)

    def render(self):
        """``I`` with the target (yellow) and the RoI (orange)."""
        return draw_boxes(self.image, [self.target, self.box], [(255, 220, 0), (255, 120, 0)])


def draw_boxes(image: np.ndarray, boxes, colours, thickness: int = 2) -> np.ndarray:
    out = image.copy()
    for (x, y, w), colour in zip(boxes, colours):
        cv2.rectangle(out, (int(x), int(y)), (int(x + w - 1), int(y + w - 1)), tuple(int(c) for c in colour), thickness)
    return out
