"""Images and boxes: loading with validation, the crop-and-resize state, Jaccard, corruptions."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from ohpl import IMAGE_SIZE, STATE_SIZE
from ohpl.provenance.bounded import MAX_IMAGE_BYTES, image_size, read_bytes, read_json
from ohpl.provenance.manifest import atomic_write

MIN_BOX = 20  # smallest RoI side (pixels)


def check_image(image) -> np.ndarray:
    """Return ``image`` as a contiguous HxWx3 uint8 array, or raise ValueError saying why not.

    Sides range from ``MIN_BOX`` to ``IMAGE_SIZE`` (360, the hand-eye image): the RoI is never
    wider than 360 px, so a start box on a larger image could not move."""
    arr = np.asarray(image)
    if arr.dtype != np.uint8:
        raise ValueError(f"image must be uint8, got {arr.dtype}")
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ValueError(f"image must be HxWx3 RGB, got shape {arr.shape}")
    if min(arr.shape[:2]) < MIN_BOX:
        raise ValueError(f"image must be at least {MIN_BOX}x{MIN_BOX} pixels, got {arr.shape[1]}x{arr.shape[0]}")
    if max(arr.shape[:2]) > IMAGE_SIZE:
        raise ValueError(f"image must be at most {IMAGE_SIZE}x{IMAGE_SIZE} pixels (the RoI's largest side), "
                         f"got {arr.shape[1]}x{arr.shape[0]}: resize it first")
    return np.ascontiguousarray(arr)


def load_image(path: str | os.PathLike) -> np.ndarray:
    """Read an RGB image file (PNG, JPEG or BMP); grayscale, RGBA and unreadable files are refused,
    and so, from the header before any decoding, is an image larger than ``IMAGE_SIZE`` a side (a
    decompression bomb costs no memory). The file is read once, bounded (``ohpl.provenance.bounded``)."""
    path = Path(path)
    data = read_bytes(path, "image file", MAX_IMAGE_BYTES)
    width, height = image_size(data, path)
    if max(width, height) > IMAGE_SIZE:
        raise ValueError(f"image must be at most {IMAGE_SIZE}x{IMAGE_SIZE} pixels (the RoI's largest side), "
                         f"{path} is {width}x{height}: resize it first")
    raw = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise ValueError(f"cannot read image file: {path}")
    if raw.ndim == 2 or raw.shape[2] == 1:
        raise ValueError(f"image must be RGB, {path} is grayscale")
    if raw.shape[2] == 4:
        raise ValueError(f"image must be RGB, {path} has an alpha channel (RGBA)")
    if raw.dtype != np.uint8:
        raise ValueError(f"image must be 8-bit, {path} is {raw.dtype}")
    return check_image(cv2.cvtColor(raw, cv2.COLOR_BGR2RGB))


def save_image(path: str | os.PathLike, image: np.ndarray) -> Path:
    """Write an RGB uint8 image atomically (format from the suffix)."""
    image = check_image(image)
    ok, buf = cv2.imencode(Path(path).suffix or ".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError(f"cannot encode image as {Path(path).suffix}")
    return atomic_write(path, lambda tmp: Path(tmp).write_bytes(buf.tobytes()))


def _box_int(name: str, value) -> int:
    """A box coordinate: a Python or NumPy integer, not a bool, float, string or None."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"box {name} must be an integer, got {value!r}")
    return int(value)


def check_box(box, image_shape=(IMAGE_SIZE, IMAGE_SIZE), margin: int = 0) -> tuple[int, int, int]:
    """Validate a square box ``(x, y, w)`` (top-left pixel and side, integers) inside an image of
    ``image_shape`` grown by ``margin`` pixels on each side."""
    if isinstance(box, (str, bytes, dict)):
        raise ValueError(f"box must be (x, y, w), got {box!r}")
    try:
        values = list(box)
    except TypeError:
        raise ValueError(f"box must be (x, y, w), got {box!r}") from None
    if len(values) != 3:
        raise ValueError(f"box must have 3 values (x, y, w), got {len(values)}")
    x, y, w = (_box_int(name, v) for name, v in zip("xyw", values))
    h_img, w_img = image_shape[:2]
    if x < -margin or y < -margin:
        bound = f"at least {-margin}" if margin else "non-negative"
        raise ValueError(f"box x and y must be {bound}, got ({x}, {y}, {w})")
    if w < MIN_BOX:
        raise ValueError(f"box side w must be at least {MIN_BOX}, got {w}")
    if x + w > w_img + margin or y + w > h_img + margin:
        grown = f" grown by {margin} px" if margin else ""
        raise ValueError(f"box ({x}, {y}, {w}) leaves the {w_img}x{h_img} image{grown}")
    return x, y, w


def parse_box(text: str) -> tuple[int, int, int]:
    """Parse ``"x,y,w"`` (integers) or a path to a JSON file ``{"x": .., "y": .., "w": ..}`` of
    JSON integers, read bounded (``ohpl.provenance.bounded``: a regular file, its size and nesting)."""
    if Path(text).suffix == ".json":
        data = read_json(text, "box file", 64 << 10)  # a regular file of at most 64 kB
        if not isinstance(data, dict) or any(k not in data for k in "xyw"):
            raise ValueError(f"{text} must hold one JSON object with integer keys x, y and w")
        try:
            return tuple(_box_int(k, data[k]) for k in "xyw")  # type: ignore[return-value]
        except ValueError as err:
            raise ValueError(f"{text}: {err}") from None
    parts = text.split(",")
    if len(parts) != 3:
        raise ValueError(f"box must be 'x,y,w', got {text!r}")
    try:
        return tuple(int(p) for p in parts)  # type: ignore[return-value]
    except ValueError:
        raise ValueError(f"box must be three numbers 'x,y,w', all integers, got {text!r}") from None


def jaccard(a, b) -> float:
    """Jaccard index (IoU) of two square boxes ``(x, y, w)``."""
    ix = min(a[0] + a[2], b[0] + b[2]) - max(a[0], b[0])
    iy = min(a[1] + a[2], b[1] + b[2]) - max(a[1], b[1])
    if ix <= 0 or iy <= 0:
        return 0.0
    inter = ix * iy
    return float(inter / (a[2] * a[2] + b[2] * b[2] - inter))


def to_state(image: np.ndarray, box=None, image_f32: np.ndarray | None = None) -> np.ndarray:
    """The agent's input: ``image[y:y+w, x:x+w]`` (whole image if no box) resized to 84x84x3 uint8
    with cv2's INTER_AREA.

    ``image_f32`` (``image`` as float32) takes cv2's faster float path for non-integer downscales;
    rounded, it gives the same bytes as the uint8 path (checked in the tests for every side 20..360).
    """
    if box is not None:
        x, y, w = box
        image = image[y : y + w, x : x + w]
        if image_f32 is not None and w > STATE_SIZE and w % STATE_SIZE:
            out = cv2.resize(image_f32[y : y + w, x : x + w], (STATE_SIZE, STATE_SIZE), interpolation=cv2.INTER_AREA)
            return np.rint(out, out=out).astype(np.uint8)
    return cv2.resize(image, (STATE_SIZE, STATE_SIZE), interpolation=cv2.INTER_AREA)


def gaussian_blur(image: np.ndarray, kernel: int) -> np.ndarray:
    return cv2.GaussianBlur(image, (kernel, kernel), 0)


def gaussian_noise(image: np.ndarray, variance: float, rng: np.random.Generator) -> np.ndarray:
    noisy = image.astype(np.float32) + rng.normal(0.0, np.sqrt(variance), image.shape)
    return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
