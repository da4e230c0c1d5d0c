"""The episode GIFs: boxes, step, J and action drawn; they stop at success unless told; small files."""

import numpy as np
import pytest
from conftest import TARGET
from PIL import Image
from test_cli import ohpl

from ohpl.proxy.images import save_image
from ohpl.proxy.task import T_MAX
from ohpl.proxy.viz import GIF_FRAMES, TARGET_COLOUR, save_gif

BOX = ",".join(map(str, TARGET))


def frames_of(path):
    gif = Image.open(path)
    out = []
    for k in range(gif.n_frames):
        gif.seek(k)
        out.append(np.asarray(gif.convert("RGB")))
    return out


@pytest.mark.slow
def test_localise_gif_stops_at_success_and_draws_the_boxes_and_a_caption(tmp_path, scene):
    save_image(tmp_path / "scene.png", scene)
    args = ("localise", "--policy", "oracle", "--image", tmp_path / "scene.png", "--box", BOX, "--trials", "2")
    assert ohpl(*args, "--gif", tmp_path / "short.gif").returncode == 0
    assert ohpl(*args, "--gif", tmp_path / "full.gif", "--full-episode").returncode == 0
    short, full = frames_of(tmp_path / "short.gif"), frames_of(tmp_path / "full.gif")
    assert 2 <= len(short) < 20 and len(full) == T_MAX + 1
    assert (tmp_path / "short.gif").stat().st_size < 30_000 * len(short)  # a noisy image: 360x360, 64 colours
    frame = short[0]
    assert frame.shape[0] > scene.shape[0]  # the caption strip under the image
    green = np.all(np.abs(frame[: scene.shape[0]].astype(int) - TARGET_COLOUR) < 40, axis=-1)
    assert green[TARGET[1], TARGET[0]: TARGET[0] + TARGET[2]].mean() > 0.8  # the target box's top edge
    strip = frame[scene.shape[0]:]
    assert (strip < 100).any() and (strip == 255).mean() > 0.5  # dark text on white


def test_save_gif_keeps_at_most_its_frame_limit(tmp_path):
    frames = []
    for k in range(GIF_FRAMES * 2):  # a white dot walking over black: every frame differs
        frame = np.zeros((12, 12, 3), np.uint8)
        frame[k // 12, k % 12] = 255
        frames.append(frame)
    save_gif(tmp_path / "many.gif", frames)
    kept = frames_of(tmp_path / "many.gif")
    last = GIF_FRAMES * 2 - 1
    assert len(kept) == GIF_FRAMES and kept[-1][last // 12, last % 12, 0] == 255  # the last frame kept
