"""The proxy's start boxes (ohpl.proxy.starts): how far they lie from the goal, in the env, the
evaluation and the trainer's config."""

import numpy as np
import pytest
from conftest import TARGET

from ohpl.proxy import evaluate, starts
from ohpl.proxy.agent import DQNConfig, load_agent
from ohpl.proxy.env import LocalisationEnv
from ohpl.proxy.images import jaccard
from ohpl.proxy.task import START_STEPS

SHAPE = (360, 360, 3)
CAPTURE_TARGET = (120, 120, 120)  # the goal view of every capture: the middle third of I


def contains(box, target=TARGET) -> bool:
    x, y, w = box
    return x <= target[0] and y <= target[1] and x + w >= target[0] + target[2] and y + w >= target[1] + target[2]


def test_far_starts_contain_the_target_and_lie_7_to_15_oracle_steps_away():
    boxes = evaluate.start_boxes(SHAPE, CAPTURE_TARGET, 200, seed=3, start_box="far")
    distances = [starts.oracle_distance(b, CAPTURE_TARGET, SHAPE, 360, 0) for b in boxes]
    assert all(contains(b, CAPTURE_TARGET) for b in boxes)
    assert all(START_STEPS[0] <= d <= START_STEPS[1] for d in distances), distances
    near = evaluate.start_boxes(SHAPE, CAPTURE_TARGET, 200, seed=3, start_box="any")
    assert min(starts.oracle_distance(b, CAPTURE_TARGET, SHAPE, 360, 0) for b in near) < START_STEPS[0]


def test_the_oracle_walks_far_starts_in_7_to_15_steps_on_average_and_any_starts_in_fewer():
    far = starts.oracle_steps(CAPTURE_TARGET, SHAPE, "far", 300, seed=0)
    near = starts.oracle_steps(CAPTURE_TARGET, SHAPE, "any", 300, seed=0)
    assert (far >= 0).all() and START_STEPS[0] <= far.mean() <= START_STEPS[1]
    assert near[near >= 0].mean() < START_STEPS[0] < far.mean()
    assert np.array_equal(far, starts.oracle_steps(CAPTURE_TARGET, SHAPE, "far", 300, seed=0))  # seeded


def test_the_oracle_distance_is_the_greedy_walk_at_the_mean_step():
    assert starts.oracle_distance(CAPTURE_TARGET, CAPTURE_TARGET, SHAPE, 360, 0) == 0
    # one centred zoom in at sigma 0.1 (w -> 0.8 w) from a box of side 150 around a target of 120 gives J = 1
    assert starts.oracle_distance((105, 105, 150), CAPTURE_TARGET, SHAPE, 360, 0) == 1
    assert jaccard((105, 105, 150), CAPTURE_TARGET) <= 0.8


def test_the_env_draws_its_starts_from_its_distribution(scene):
    for kind in starts.START_BOXES:
        env = LocalisationEnv(scene, TARGET, margin=0, start_box=kind)
        drawn = [env.reset(seed=i)[1]["box"] for i in range(30)]
        assert drawn == [env.reset(seed=i)[1]["box"] for i in range(30)]  # seeded
        distances = [starts.oracle_distance(b, TARGET, scene.shape, 360, 0) for b in drawn]
        if kind == "far":
            assert all(START_STEPS[0] <= d <= START_STEPS[1] for d in distances)
        assert all(contains(b) for b in drawn)
    with pytest.raises(ValueError, match="start_box must be one of far, any, got 'near'"):
        LocalisationEnv(scene, TARGET, start_box="near")


def test_a_target_too_large_for_far_starts_is_refused_in_one_line(scene):
    env = LocalisationEnv(scene, (20, 20, 300), margin=0)
    with pytest.raises(ValueError, match=r"no box containing the target \(20, 20, 300\) lies 7-15 oracle steps"):
        env.reset(seed=0)
    assert LocalisationEnv(scene, (20, 20, 300), margin=0, start_box="any").reset(seed=0)[1]["box"][2] >= 300


def test_the_trainer_records_its_start_boxes_and_older_agents_read_as_any(tmp_path, scene):
    with pytest.raises(ValueError, match="start_box must be one of"):
        DQNConfig(start_box="everywhere")
    from ohpl.proxy.agent import train

    out = tmp_path / "a.pt"
    train(scene, TARGET, DQNConfig(arch="base", episodes=2, t_max=5, learning_starts=4, batch_size=4,
                                   start_box="any"), out, progress=False)
    assert load_agent(out).config.start_box == "any"
    import torch

    ckpt = torch.load(out, weights_only=True)
    del ckpt["config"]["start_box"]
    torch.save(ckpt, tmp_path / "older.pt")
    assert load_agent(tmp_path / "older.pt").config.start_box == "any"


def test_the_command_line_names_the_way_out_for_a_target_too_large_for_far_starts(scene, tmp_path, capsys):
    from ohpl import cli
    from ohpl.proxy.images import save_image

    image = tmp_path / "scene.png"
    save_image(image, scene)
    args = ["localise", "--policy", "oracle", "--image", str(image), "--box", "90,90,180", "--trials", "3"]
    assert cli.main(args) == 2
    assert "--start-box any" in capsys.readouterr().err
    assert cli.main(args + ["--start-box", "any"]) == 0


def test_an_env_with_its_own_success_threshold_starts_short_of_it(scene):
    from ohpl.proxy.images import jaccard as j

    for kind in starts.START_BOXES:
        env = LocalisationEnv(scene, TARGET, margin=0, success_iou=0.5, start_box=kind)
        boxes = [env.reset(seed=i)[1]["box"] for i in range(200)]
        assert max(j(b, TARGET) for b in boxes) <= 0.5, kind
