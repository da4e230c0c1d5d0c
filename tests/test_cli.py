import json
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest
from conftest import TARGET

from ohpl.proxy.agent import load_agent
from ohpl.proxy.images import save_image


def ohpl(*args, **kw):
    return subprocess.run([sys.executable, "-m", "ohpl", *map(str, args)], capture_output=True, text=True, **kw)


@pytest.fixture(scope="module")
def files(tmp_path_factory, scene):
    d = tmp_path_factory.mktemp("cli")
    save_image(d / "scene.png", scene)
    cv2.imwrite(str(d / "gray.png"), scene[..., 0])
    cv2.imwrite(str(d / "rgba.png"), np.dstack([scene, np.full(scene.shape[:2], 255, np.uint8)]))
    (d / "garbage.png").write_bytes(b"not an image at all")
    return d


def assert_one_line_error(res, *fragments):
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ohpl: error:"), res.stderr
    for f in fragments:
        assert f in lines[0], lines[0]


BOX = ",".join(map(str, TARGET))


@pytest.mark.parametrize("image,box,fragments", [
    ("missing.png", BOX, ["not found"]),
    pytest.param("gray.png", BOX, ["grayscale"], marks=pytest.mark.slow),
    pytest.param("rgba.png", BOX, ["RGBA"], marks=pytest.mark.slow),
    pytest.param("garbage.png", BOX, ["cannot read"], marks=pytest.mark.slow),
    pytest.param("scene.png", "300,300,100", ["leaves"], marks=pytest.mark.slow),
    pytest.param("scene.png", "10,10,19", ["at least 20"], marks=pytest.mark.slow),
    pytest.param("scene.png", "1.5,2,30", ["integer"], marks=pytest.mark.slow),
    pytest.param("scene.png", "-1,2,30", ["non-negative"], marks=pytest.mark.slow),
    ("scene.png", "1,2", ["x,y,w"]),
    pytest.param("scene.png", "a,b,c", ["three numbers"], marks=pytest.mark.slow),
])
def test_train_refuses_bad_input(files, image, box, fragments):
    out = files / "never.pt"
    assert_one_line_error(ohpl("train", "--image", files / image, f"--box={box}", "--out", out), *fragments)
    assert not out.exists()


@pytest.mark.slow
def test_bad_arguments_are_one_line(files):
    assert_one_line_error(ohpl("train", "--image", files / "scene.png", "--box", BOX, "--out", files / "x.pt",
                               "--arch", "huge"), "invalid choice: 'huge'", "'aug'")
    assert_one_line_error(ohpl("train", "--image", files / "scene.png"), "required")
    assert_one_line_error(ohpl("train", "--image", files / "scene.png", "--box", BOX, "--out", files / "x.pt",
                               "--episodes", "zero"), "invalid int")
    assert_one_line_error(ohpl("train", "--image", files / "scene.png", "--box", BOX, "--out", files / "x.pt",
                               "--margin", "-3"), "margin must be an integer in [0, 359] pixels")


@pytest.mark.slow
def test_missing_or_bad_checkpoint(files):
    assert_one_line_error(ohpl("localise", "--agent", files / "none.pt", "--image", files / "scene.png", "--box", BOX),
                          "not found")
    assert_one_line_error(ohpl("localise", "--agent", files / "garbage.png", "--image", files / "scene.png",
                               "--box", BOX), "cannot read agent checkpoint")
    assert_one_line_error(ohpl("localise", "--policy", "greedy", "--image", files / "scene.png", "--box", BOX),
                          "oracle, random")


@pytest.mark.slow
def test_existing_agent_is_never_overwritten(files):
    out = files / "agent.pt"
    args = ("train", "--image", files / "scene.png", "--box", BOX, "--arch", "base", "--episodes", "1", "--out", out)
    assert ohpl(*args).returncode == 0
    before = out.read_bytes()
    assert_one_line_error(ohpl(*args), "exists")
    assert out.read_bytes() == before
    res = ohpl("localise", "--agent", out, "--image", files / "scene.png", "--box", BOX, "--trials", 5, "--json",
               "--gif", files / "episode.gif")
    assert res.returncode == 0, res.stderr
    result = json.loads(res.stdout)
    assert set(result["success"]) == {"0.5", "0.6", "0.7", "0.8", "0.9"} and result["trials"] == 5
    assert (files / "episode.gif").stat().st_size > 1000


@pytest.mark.slow
def test_oracle_json(files):
    res = ohpl("localise", "--policy", "oracle", "--image", files / "scene.png", "--box", BOX, "--trials", 20, "--json")
    assert res.returncode == 0 and json.loads(res.stdout)["success"]["0.8"]["success"] == 1.0


@pytest.mark.slow
def test_bench_json_is_one_object():
    res = ohpl("bench", "--json", "--no-robot")
    assert res.returncode == 0, res.stderr
    figures = json.loads(res.stdout)
    for key in ("env_steps_per_s_1core", "update_ms_base", "update_ms_full", "update_ms_full_reference",
                "full_over_base", "act_ms_full", "torch_threads"):
        assert figures[key] > 0, key


def test_without_a_compiler_train_says_which_filter_runs_in_one_line(files, tmp_path):
    """No C compiler: ``ohpl train --arch full`` trains on the Numba fallback and says so, and why,
    in one stderr line; the agent records it."""
    env = {**os.environ, "CC": str(tmp_path / "no-cc"), "OHPL_CACHE_DIR": str(tmp_path / "cache")}
    res = ohpl("train", "--image", files / "scene.png", "--box", BOX, "--arch", "full", "--episodes", "1",
               "--out", tmp_path / "a.pt", env=env)
    assert res.returncode == 0, res.stderr
    warned = [line for line in res.stderr.replace("\r", "\n").splitlines() if "Warning" in line]
    assert len(warned) == 1 and warned[0].startswith("UserWarning: cannot build the fused filter kernel"), res.stderr
    assert "no-cc" in warned[0] and "'numba'" in warned[0]
    assert load_agent(tmp_path / "a.pt").metadata["filter_impl"] == "numba"
