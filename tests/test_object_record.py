"""An agent records the object it was trained on, and ``ohpl reach`` refuses another one unless told."""

import json
import os
from pathlib import Path

import pytest
from conftest import TARGET, synthetic_scene
from test_cli import assert_one_line_error, ohpl

from ohpl.proxy.agent import DQNConfig, load_agent, train
from ohpl.robot.objects import describe, object_record, resolve_object

REPO = Path(__file__).resolve().parents[1]


def tiny_agent(path, metadata):
    config = DQNConfig(arch="base", episodes=1, learning_starts=32, t_max=5)
    train(synthetic_scene(), TARGET, config, path, progress=False, extra_metadata=metadata)
    return path


@pytest.mark.slow
def test_reach_refuses_a_ycb_agent_on_the_fallback_mug_unless_told(tmp_path, ycb_dir, monkeypatch):
    monkeypatch.setenv("OHPL_YCB_DIR", str(ycb_dir))
    ycb_mug = object_record(resolve_object("mug"))
    agent = tiny_agent(tmp_path / "a.pt", {"object": ycb_mug})
    assert load_agent(agent).metadata["object"] == ycb_mug
    fallback = {k: v for k, v in os.environ.items() if k != "OHPL_YCB_DIR"}
    res = ohpl("reach", "--agent", agent, "--object", "mug", "--renderer", "tiny", env=fallback)
    assert_one_line_error(res, f"trained on {describe(ycb_mug)}", "mug (pybullet_data, sha256", "--other-object")
    res = ohpl("reach", "--agent", agent, "--object", "mug", "--renderer", "tiny", "--other-object", env=fallback)
    assert res.returncode == 0 and res.stdout.startswith("mug (pybullet_data) static"), res.stderr


@pytest.mark.slow
def test_an_agent_trained_on_a_capture_records_its_object(tmp_path):
    from ohpl.cli import box_object
    from ohpl.proxy.images import save_image

    record = object_record(resolve_object("duck"))
    (tmp_path / "target.json").write_text(json.dumps({**dict(zip("xyw", TARGET)), "object": record}))
    assert box_object(str(tmp_path / "target.json")) == {"object": record} and box_object("1,2,30") == {}
    save_image(tmp_path / "image.png", synthetic_scene())
    out = tmp_path / "duck.pt"
    res = ohpl("train", "--image", tmp_path / "image.png", "--box", tmp_path / "target.json", "--arch", "base",
               "--episodes", "1", "--out", out)
    assert res.returncode == 0, res.stderr
    assert load_agent(out).metadata["object"] == record


def test_a_committed_paper_agent_is_refused_on_the_fallback_mug(tmp_path):
    """The agents of ``results/paper`` name no object themselves: their run folder's capture does."""
    agent = REPO / "results" / "paper" / "train" / "mug_full_s0.pt"
    fallback = {k: v for k, v in os.environ.items() if k != "OHPL_YCB_DIR"}
    res = ohpl("reach", "--agent", agent, "--object", "mug", "--renderer", "tiny", env=fallback)
    assert_one_line_error(res, "trained on mug (ycb)", "--object mug is mug (pybullet_data, sha256")
