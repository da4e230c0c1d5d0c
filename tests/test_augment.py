"""OHPL-aug (``ohpl.proxy.augment``): what is painted, what is kept, its seeding, and that an augmented
agent's task differs from a plain one's."""

import numpy as np
import pytest
import torch
from conftest import TARGET

from ohpl.proxy import augment
from ohpl.proxy.agent import DQNConfig, localisation_task, read_checkpoint, train
from ohpl.proxy.env import LocalisationEnv

TINY = dict(episodes=4, learning_starts=32, checkpoint_every=2, t_max=20)
STILL = {"contrast": 0.0, "brightness": 0.0, "channel_gain": 0.0}  # no photometric change


def platform_scene() -> tuple[np.ndarray, tuple]:
    """A red ball on a grey platform (a vertical gradient) before a blue wall, its box around it."""
    image = np.full((360, 360, 3), (60, 80, 200), np.uint8)
    shade = np.linspace(110, 150, 360).astype(np.uint8)
    image[150:, 165:195] = shade[150:, None, None]  # the platform, from under the ball to the bottom
    yy, xx = np.mgrid[:360, :360]
    image[(xx - 180) ** 2 + (yy - 140) ** 2 < 15 ** 2] = (220, 30, 30)
    return image, (120, 80, 120)


def test_settings_defaults_overrides_and_refusals():
    assert augment.settings(None) is None and augment.settings(False) is None
    full = augment.settings(True)
    assert full == augment.settings({}) == {"version": augment.VERSION, **augment.DEFAULTS}
    assert augment.settings({"probability": 1})["probability"] == 1.0
    for bad, match in (({"probablity": 0.5}, "unknown augment setting"), ({"probability": 0}, "probability"),
                       ({"fills": ["paint"]}, "fills"), ({"ring": 9}, "ring"), ("yes", "mapping"),
                       ({"version": "ohpl-augment/0"}, "version")):
        with pytest.raises(ValueError, match=match):
            augment.settings(bad)


def test_the_surround_and_the_platform_are_painted_and_the_object_kept():
    image, box = platform_scene()
    x, y, s = box
    support = augment.support_mask(image, box)
    assert support[180:200, 170:190].all()  # the platform's top inside the box
    ball = np.all(image == (220, 30, 30), axis=-1)
    assert not support[:y + s // 2].any() and not support[ball].any() and ball.sum() > 500
    surround = augment.surround_mask(image.shape, box, 0.5)
    assert not surround[y:y + s, x:x + s].any() and surround[y + s:, 170].all() and surround[y - 10, x + 5]
    assert not surround[5, 5]  # far from the box: kept
    cfg = augment.settings({"fills": ["colour"], **STILL})
    out = augment.augment_image(image, box, cfg, np.random.default_rng(0))
    keep = ~(surround | support)
    np.testing.assert_array_equal(out[keep], image[keep])
    assert (out[support] == out[support][0]).all() and not (out[surround] == image[surround]).all(axis=1).all()
    shifted = augment.augment_image(image, box, augment.settings({"fills": ["image"], **STILL}), np.random.default_rng(1))
    red = np.all(shifted == (220, 30, 30), axis=-1)
    assert red[~keep].sum() == 0  # the image fill holds no copy of the object


def test_episode_images_are_seeded_and_plain_training_draws_nothing(scene):
    rng = np.random.default_rng(4)
    state = rng.bit_generator.state
    assert augment.episode_image(scene, TARGET, None, rng) is scene and rng.bit_generator.state == state
    always = augment.settings({"probability": 1.0})
    a = augment.episode_image(scene, TARGET, always, np.random.default_rng(4))
    b = augment.episode_image(scene, TARGET, always, np.random.default_rng(4))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, scene)
    env = LocalisationEnv(scene, TARGET, augment=True)
    first = [env.reset(seed=2 if k == 0 else None)[0] for k in range(6)]
    again = [env.reset(seed=2 if k == 0 else None)[0] for k in range(6)]
    np.testing.assert_array_equal(np.array(first), np.array(again))
    plain = LocalisationEnv(scene, TARGET)
    states = [plain.reset(seed=2 if k == 0 else None)[0] for k in range(6)]
    assert sum(not np.array_equal(p, f) for p, f in zip(states, first)) >= 1  # some episodes augmented


@pytest.mark.slow
def test_an_augmented_agent_has_its_own_task_and_the_same_seed_gives_the_same_agent(scene, tmp_path):
    plain_task = localisation_task(scene, TARGET, 60)
    aug_task = localisation_task(scene, TARGET, 60, True)
    assert "augment" not in plain_task and aug_task["augment"] == augment.settings(True)
    a = train(scene, TARGET, DQNConfig(arch="full", **TINY), tmp_path / "a.pt", progress=False, augment=True)
    b = train(scene, TARGET, DQNConfig(arch="full", **TINY), tmp_path / "b.pt", progress=False, augment=True)
    for k, v in a.net.state_dict().items():
        assert torch.equal(v, b.net.state_dict()[k]), k
    assert read_checkpoint(tmp_path / "a.pt")["task"] == aug_task
    with pytest.raises(ValueError, match="another task"):
        train(scene, TARGET, DQNConfig(arch="full", **TINY), tmp_path / "a.pt", resume=True, progress=False)


def test_the_study_maps_arch_aug_to_the_augmented_full_network(scene, tmp_path):
    from ohpl.provenance.layout import agent_path
    from ohpl.study.stages.train import Training, train_agents

    caps = {"disc": {"image": scene, "box": TARGET}}
    training = Training(episodes=3, margin=60, config={"learning_starts": 32, "t_max": 10}, eval_trials=2)
    table, files = train_agents(tmp_path, caps, ["aug"], [3], training)
    path = agent_path(tmp_path, "ohpl", "disc", "aug", 3)
    ckpt = read_checkpoint(path)
    assert path in files and ckpt["config"]["arch"] == "full" and ckpt["task"]["augment"]["version"] == augment.VERSION
    assert list(table["arch"]) == ["aug"]


def test_ohpl_train_augment_option(scene, tmp_path):
    from ohpl.cli import main
    from ohpl.proxy.images import save_image

    save_image(tmp_path / "I.png", scene)
    out = tmp_path / "agent.pt"
    assert main(["train", "--image", str(tmp_path / "I.png"), "--box", ",".join(map(str, TARGET)), "--arch", "full",
                 "--episodes", "2", "--out", str(out), "--augment"]) == 0
    assert read_checkpoint(out)["task"]["augment"] == augment.settings(True)
