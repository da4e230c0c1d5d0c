"""Pictures of localisation episodes: boxes colour-coded over time (paper Fig. 4) and GIFs."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ohpl.env import draw_boxes
from ohpl.manifest import atomic_write, check_writable_dir


def time_colours(n: int) -> list[tuple[int, int, int]]:
    """``n`` RGB colours from dark blue to yellow (viridis)."""
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    return [tuple(int(255 * c) for c in cmap(i / max(1, n - 1))[:3]) for i in range(n)]


def episode_frames(image: np.ndarray, boxes, states, strip: int = 8) -> list[np.ndarray]:
    """One frame per step: ``image`` with the boxes so far (dark blue -> yellow) beside the last
    ``strip`` input states, stacked in a column of the image's height."""
    colours = time_colours(len(boxes))
    h = image.shape[0]
    cell = h // strip
    frames = []
    for t in range(len(boxes)):
        left = draw_boxes(image, boxes[: t + 1], colours[: t + 1])
        column = np.full((h, cell, 3), 255, np.uint8)
        for k, s in enumerate(states[max(0, t + 1 - strip) : t + 1]):
            column[k * cell : (k + 1) * cell] = cv2.resize(s, (cell, cell), interpolation=cv2.INTER_AREA)
        frames.append(np.concatenate([left, column], axis=1))
    return frames


def check_gif_path(path) -> Path:
    """``path`` if a GIF may be written there: a ``.gif`` name in a writable folder, and no
    existing file there other than a GIF (a ``--gif agent.pt`` would destroy the agent)."""
    path = Path(path)
    if path.suffix.lower() != ".gif":
        raise ValueError(f"GIF path {path} must end in .gif")
    if path.is_dir():
        raise ValueError(f"GIF path {path} is a folder")
    if path.exists():
        with open(path, "rb") as f:
            if f.read(6) not in (b"GIF87a", b"GIF89a"):
                raise ValueError(f"{path} exists and is not a GIF: refusing to overwrite it")
    check_writable_dir(path.parent, "GIF folder")
    return path


def save_gif(path, frames, fps: float = 4.0) -> Path:
    import imageio.v3 as iio

    path = check_gif_path(path)
    if not frames:
        raise ValueError("no frames to write")
    return atomic_write(path, lambda tmp: iio.imwrite(tmp, np.stack(frames), extension=".gif",
                                                      duration=1000.0 / fps, loop=0))


def plot_episode(ax_image, axes_states, image, boxes, states):
    """Matplotlib version of Fig. 4: (a) the boxes on ``I``, (b) a row of input states."""
    colours = time_colours(len(boxes))
    ax_image.imshow(draw_boxes(image, boxes, colours))
    ax_image.set_axis_off()
    picks = np.linspace(0, len(states) - 1, len(axes_states)).round().astype(int)
    for ax, i in zip(axes_states, picks):
        ax.imshow(states[i])
        ax.set_title(f"t={i}", fontsize=8)
        ax.set_axis_off()
