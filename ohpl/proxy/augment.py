"""OHPL-aug: the proxy's image augmentation, so that an agent cannot steer by what surrounds the
object in ``I``. Still one image: every augmented state is made from ``I`` and its target box.

Why: ``I`` shows the object on its grey platform, and an agent may localise the platform (a large
high-contrast shape below the box) instead of the object; the floating task removes the platform,
and such an agent fails it. Here, at the start of a training episode, with probability
``probability`` the episode's image is ``I`` with its surround painted over:

- Region painted: a ring of ``ring`` box widths around the target box, below the box a column as
  wide as the ring down to the image's bottom edge (where the platform is: ``surround_mask``), and
  inside the box's lower half the platform's top (``support_mask``: the pixels joined to the box's
  bottom edge whose colour runs on smoothly from the colour just below the box). The rest of the
  box, the object and the view the agent must match, is kept.
- Fill, one drawn per episode: ``colour`` (one random RGB), ``noise`` (a random RGB grid of 2-24
  cells a side, upsampled bilinearly: blobs and gradients), or ``image`` (another part of ``I``: ``I``
  with the box replaced by the strip above it (no second object), flipped and shifted by a
  random offset, reflected at its edges).
- Photometric change of the whole image (object included): contrast x U[0.7, 1.3] about the mean,
  brightness + U[-30, 30], a gain of U[0.85, 1.15] per channel.

Plain episodes (probability ``1 - probability``) see ``I`` unchanged. Draws use the env's own RNG,
which the trainer seeds and checkpoints, so the same seed gives the same agent and a resumed
training the same one as an uninterrupted one. The settings, normalised by ``settings``, are part
of the agent's task (``ohpl.proxy.agent.localisation_task``): an augmented agent is never taken for a
plain one. Evaluation (``ohpl.proxy.evaluate``) never augments.
"""

from __future__ import annotations

import cv2
import numpy as np

VERSION = "ohpl-augment/1"
FILLS = ("colour", "noise", "image")
PLATFORM_TOLERANCE = 6  # colour step (0-255 per channel) between neighbours on the platform
DEFAULTS = {"probability": 0.5, "ring": 0.5, "fills": list(FILLS), "contrast": 0.3, "brightness": 30.0,
            "channel_gain": 0.15}


def settings(augment) -> dict | None:
    """The augmentation's full settings: ``None``/``False`` for none, ``True`` or ``{}`` for the
    defaults, a dict to override some (unknown keys and out-of-range values refused)."""
    if augment is None or augment is False:
        return None
    given = {} if augment is True else augment
    if not isinstance(given, dict):
        raise ValueError(f"augment must be true, false or a mapping of settings, got {augment!r}")
    unknown = sorted(set(given) - set(DEFAULTS) - {"version"})
    if unknown:
        raise ValueError(f"unknown augment setting(s) {', '.join(unknown)}; known: {', '.join(DEFAULTS)}")
    out = {**DEFAULTS, **{k: v for k, v in given.items() if k != "version"}}
    out["fills"] = [str(f) for f in out["fills"]]
    for key in ("probability", "ring", "contrast", "brightness", "channel_gain"):
        out[key] = float(out[key])
    if not 0 < out["probability"] <= 1:
        raise ValueError(f"augment probability must be in (0, 1], got {out['probability']}")
    if not out["fills"] or any(f not in FILLS for f in out["fills"]):
        raise ValueError(f"augment fills must be a non-empty list of {', '.join(FILLS)}, got {out['fills']}")
    if not (0 <= out["ring"] <= 3 and 0 <= out["contrast"] < 1 and 0 <= out["brightness"] <= 128
            and 0 <= out["channel_gain"] < 1):
        raise ValueError("augment needs ring in [0, 3], contrast and channel_gain in [0, 1), brightness in [0, 128]")
    if str(given.get("version", VERSION)) != VERSION:
        raise ValueError(f"augment version {given['version']!r} is not this code's ({VERSION})")
    return {"version": VERSION, **out}


def surround_mask(shape, box, ring: float) -> np.ndarray:
    """True where the surround is: the ring around ``box`` and the column below it."""
    h, w = shape[:2]
    x, y, s = box
    r = int(round(ring * s))
    mask = np.zeros((h, w), bool)
    x0, x1, y0 = max(0, x - r), min(w, x + s + r), max(0, y - r)
    mask[y0:min(h, y + s + r), x0:x1] = True
    mask[y:h, x0:x1] = True  # under the object: the platform's column
    mask[max(0, y):y + s, max(0, x):x + s] = False
    return mask


def support_mask(image: np.ndarray, box, tolerance: int = PLATFORM_TOLERANCE) -> np.ndarray:
    """True on what holds the object up inside the box's lower half: the pixels joined to the
    box's bottom edge whose colour steps by at most ``tolerance`` from pixel to pixel, starting from
    the colour just below the box (the platform, in ``I``), at seeds within ``tolerance`` of it."""
    h, w = image.shape[:2]
    x, y, s = (int(v) for v in box)
    mask = np.zeros((h, w), bool)
    below = image[y + s:min(h, y + s + 6), max(0, x + 3 * s // 8):x + 5 * s // 8].reshape(-1, 3)
    if y + s >= h or x < 0 or x + s > w or below.size == 0:
        return mask
    ref = np.median(below, axis=0)
    top = y + s // 2
    half = np.ascontiguousarray(image[top:y + s, x:x + s])
    flood = np.zeros((half.shape[0] + 2, half.shape[1] + 2), np.uint8)
    diff = (tolerance,) * 3
    for cx in np.flatnonzero(np.abs(half[-1].astype(int) - ref).max(axis=1) <= tolerance):
        if not flood[half.shape[0], cx + 1]:
            cv2.floodFill(half, flood, (int(cx), half.shape[0] - 1), 0, diff, diff,
                          4 | cv2.FLOODFILL_MASK_ONLY | (255 << 8))
    mask[top:y + s, x:x + s] = flood[1:-1, 1:-1] > 0
    return mask


def without_object(image: np.ndarray, box) -> np.ndarray:
    """``I`` with the box (object and support) replaced by the strip above it, stretched: the
    source of the ``image`` fill, so no copy of the object appears beside it."""
    x, y, s = (int(v) for v in box)
    out = image.copy()
    strip = image[max(0, y - max(4, s // 4)):max(1, y), max(0, x):x + s]
    if strip.size:
        out[max(0, y):y + s, max(0, x):x + s] = cv2.resize(strip, out[max(0, y):y + s, max(0, x):x + s].shape[1::-1])
    return out


def _fill(image: np.ndarray, box, kind: str, rng: np.random.Generator) -> np.ndarray:
    h, w = image.shape[:2]
    if kind == "colour":
        return np.broadcast_to(rng.integers(0, 256, 3, dtype=np.uint8), image.shape).copy()
    if kind == "noise":
        cells = int(rng.integers(2, 25))
        grid = rng.integers(0, 256, (cells, cells, 3), dtype=np.uint8)
        return cv2.resize(grid, (w, h), interpolation=cv2.INTER_LINEAR)
    source = without_object(image, box)
    flipped = source[:, ::-1] if rng.random() < 0.5 else source[::-1]  # another part of I, without the object
    dy, dx = int(rng.integers(h // 4, 3 * h // 4)), int(rng.integers(w // 4, 3 * w // 4))
    grown = cv2.copyMakeBorder(flipped, h, h, w, w, cv2.BORDER_REFLECT_101)
    return grown[h + dy - h // 2:2 * h + dy - h // 2, w + dx - w // 2:2 * w + dx - w // 2].copy()


def photometric(image: np.ndarray, cfg: dict, rng: np.random.Generator) -> np.ndarray:
    """Contrast about the mean, brightness and per-channel gain, clipped to uint8."""
    x = image.astype(np.float32)
    mean = x.mean()
    x = (x - mean) * rng.uniform(1 - cfg["contrast"], 1 + cfg["contrast"]) + mean
    x = x + rng.uniform(-cfg["brightness"], cfg["brightness"])
    x = x * rng.uniform(1 - cfg["channel_gain"], 1 + cfg["channel_gain"], 3).astype(np.float32)
    return np.clip(np.rint(x), 0, 255).astype(np.uint8)


def augment_image(image: np.ndarray, box, cfg: dict, rng: np.random.Generator) -> np.ndarray:
    """One augmented ``I`` (always augmented: the per-episode draw is ``episode_image``'s)."""
    out = image.copy()
    mask = surround_mask(image.shape, box, cfg["ring"]) | support_mask(image, box)
    kind = cfg["fills"][int(rng.integers(len(cfg["fills"])))]
    out[mask] = _fill(image, box, kind, rng)[mask]
    return photometric(out, cfg, rng)


def episode_image(image: np.ndarray, box, cfg: dict | None, rng: np.random.Generator) -> np.ndarray:
    """The image of one training episode: ``I`` itself, or with probability ``cfg["probability"]``
    an augmented copy. Draws nothing from ``rng`` when ``cfg`` is None (plain training)."""
    if cfg is None or rng.random() >= cfg["probability"]:
        return image
    return augment_image(image, box, cfg, rng)
