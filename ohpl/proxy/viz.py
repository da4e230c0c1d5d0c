"""Pictures of localisation episodes: boxes colour-coded over time (paper Fig. 4) and GIFs."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from ohpl import ACTIONS
from ohpl.proxy.env import draw_boxes
from ohpl.provenance.manifest import atomic_write, check_writable_dir


def time_colours(n: int) -> list[tuple[int, int, int]]:
    """``n`` RGB colours from dark blue to yellow (viridis)."""
    from matplotlib import colormaps  # deferred: matplotlib is slow to import, and only the colours need it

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


TARGET_COLOUR, ROI_COLOUR = (40, 200, 40), (255, 210, 0)  # RGB: the target box, the agent's box
GIF_COLOURS = 64  # palette size: GIF frames of a few tens of KB
GIF_FRAMES = 60  # at most this many frames (an episode has at most T_MAX + 1)


def caption(frame: np.ndarray, *lines: str) -> np.ndarray:
    """``frame`` above a white strip with ``lines`` of text."""
    strip = np.full((18 * len(lines) + 6, frame.shape[1], 3), 255, np.uint8)
    for k, line in enumerate(lines):
        cv2.putText(strip, line, (6, 16 + 18 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([frame, strip], axis=0)


def localisation_frame(image: np.ndarray, target, box, t: int, jaccard: float, action: str | None) -> np.ndarray:
    """One step of a localisation episode: the target box (green) and the agent's (yellow) on
    ``image``, with the step, J and the action about to be taken."""
    drawn = draw_boxes(image, [target, box], [TARGET_COLOUR, ROI_COLOUR])
    return caption(drawn, f"t={t}  J={jaccard:.2f}  next: {action or 'done'}", "green: target box, yellow: agent's box")


def localisation_gif_frames(env, policy, start_box, seed: int, full_episode: bool = False) -> list[np.ndarray]:
    """Frames of one episode of ``policy`` in ``env`` (a ``LocalisationEnv``) from ``start_box``:
    it stops at success (J > 0.8) unless ``full_episode``, and at ``env.t_max`` steps."""
    obs, info = env.reset(seed=seed, options={"box": start_box})
    frames, done, t = [], False, 0
    while not done:
        action = int(policy(obs, info))
        frames.append(localisation_frame(env.image, env.target, info["box"], t, info["jaccard"], ACTIONS[action][0]))
        obs, _, _, truncated, info = env.step(action)
        t += 1
        done = truncated or t >= env.t_max or (info["is_success"] and not full_episode)
    frames.append(localisation_frame(env.image, env.target, info["box"], t, info["jaccard"], None))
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


def save_gif(path, frames, fps: float = 4.0, colours: int = GIF_COLOURS, max_frames: int = GIF_FRAMES) -> Path:
    """``frames`` (RGB uint8) as a looping GIF of one ``colours``-entry palette; at most
    ``max_frames`` of them, evenly spaced, the first and last kept."""
    path = check_gif_path(path)
    if not frames:
        raise ValueError("no frames to write")
    if len(frames) > max_frames:
        frames = [frames[i] for i in np.linspace(0, len(frames) - 1, max_frames).round().astype(int)]
    fixed = [TARGET_COLOUR, ROI_COLOUR, (0, 0, 0), (255, 255, 255)]  # the drawing's colours, exactly
    sample = Image.fromarray(np.concatenate(frames[:: max(1, len(frames) // 8)], axis=0))
    rgb = sample.quantize(colours - len(fixed)).getpalette()[: 3 * (colours - len(fixed))] + [c for f in fixed for c in f]
    palette = Image.new("P", (1, 1))
    palette.putpalette(rgb + [0] * (768 - len(rgb)))
    images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    return atomic_write(path, lambda tmp: images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                                                         duration=int(1000 / fps), loop=0, optimize=True))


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
