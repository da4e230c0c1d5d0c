"""The field's batch augmentations (ohpl.proxy.batch_augment): DrQ's random shift, SVEA's overlay
with targets on clean states, in the DQN update and on the command line."""

import numpy as np
import pytest
import torch
from conftest import TARGET

from ohpl import cli
from ohpl.proxy import batch_augment as ba
from ohpl.proxy.agent import DQNConfig, load_agent, train
from ohpl.proxy.images import save_image


def states(n=6, seed=0) -> torch.Tensor:
    return torch.from_numpy(np.random.default_rng(seed).integers(0, 256, (n, 84, 84, 3), dtype=np.uint8))


def test_a_random_shift_is_a_crop_of_the_edge_padded_state():
    torch.manual_seed(0)
    x = states()
    shifted = ba.random_shift(x)
    assert shifted.shape == x.shape and shifted.dtype == torch.uint8
    padded = np.pad(x.numpy(), ((0, 0), (4, 4), (4, 4), (0, 0)), mode="edge")
    for i in range(len(x)):
        crops = [(dy, dx) for dy in range(9) for dx in range(9)
                 if np.array_equal(padded[i, dy:dy + 84, dx:dx + 84], shifted[i].numpy())]
        assert crops, f"state {i} is no crop of its padded state"
    assert not all(torch.equal(shifted[i], x[i]) for i in range(len(x)))  # most are moved
    assert torch.equal(ba.random_shift(x, pad=0), x)


def test_an_overlay_blends_each_state_with_an_image_of_the_bank(scene):
    bank = ba.overlay_bank(scene, TARGET, seed=1, count=8)
    assert bank.shape == (8, 84, 84, 3) and bank.dtype == torch.uint8
    assert torch.equal(bank, ba.overlay_bank(scene, TARGET, seed=1, count=8))  # seeded
    x = states(4)
    assert torch.equal(ba.random_overlay(x, bank, alpha=0.0), x)
    mixed = ba.random_overlay(x, bank, alpha=1.0)
    assert all(any(torch.equal(m, b) for b in bank) for m in mixed)


def test_svea_learns_on_clean_and_overlaid_states_with_targets_from_clean_next_states(scene):
    torch.manual_seed(0)
    obs, nxt = states(5, 1), states(5, 2)
    svea = ba.BatchAugment("svea", scene, TARGET, seed=0)
    views, next_views, uses = svea.views(obs, nxt)
    assert uses == 2 and views.shape[0] == 10 and next_views.shape == nxt.shape
    padded = np.pad(nxt.numpy(), ((0, 0), (4, 4), (4, 4), (0, 0)), mode="edge")
    for i in range(5):  # next states only shifted: no overlay in the targets
        assert any(np.array_equal(padded[i, dy:dy + 84, dx:dx + 84], next_views[i].numpy())
                   for dy in range(9) for dx in range(9))
    drq_views, _, drq_uses = ba.BatchAugment("drq", scene, TARGET, seed=0).views(obs, nxt)
    assert drq_uses == 1 and drq_views.shape == obs.shape
    with pytest.raises(ValueError, match="batch_augment must be none or one of drq, svea, got 'mixup'"):
        DQNConfig(batch_augment="mixup")


@pytest.mark.parametrize("name", ba.BATCH_AUGMENTS)
def test_a_batch_augmented_agent_is_reproducible_and_differs_from_a_plain_one(scene, tmp_path, name):
    tiny = {"arch": "base", "episodes": 4, "t_max": 15, "learning_starts": 16, "batch_size": 8}
    a, b = (train(scene, TARGET, DQNConfig(**tiny, batch_augment=name), tmp_path / f"{k}.pt", progress=False)
            for k in "ab")
    plain = train(scene, TARGET, DQNConfig(**tiny), tmp_path / "plain.pt", progress=False)
    wa, wb, wp = (x.net.state_dict() for x in (a, b, plain))
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    assert not all(torch.equal(wa[k], wp[k]) for k in wa)
    assert load_agent(tmp_path / "a.pt").config.batch_augment == name


def test_the_command_line_trains_the_field_baselines_by_arch_or_augment(scene, tmp_path):
    image = tmp_path / "scene.png"
    save_image(image, scene)
    common = ["train", "--image", str(image), "--box", ",".join(map(str, TARGET)), "--episodes", "2"]
    assert cli.main(common + ["--arch", "drq", "--out", str(tmp_path / "drq.pt")]) == 0
    drq = load_agent(tmp_path / "drq.pt")
    assert (drq.config.arch, drq.config.batch_augment) == ("full", "drq")
    assert cli.main(common + ["--arch", "base", "--augment", "svea", "--out", str(tmp_path / "svea.pt")]) == 0
    assert load_agent(tmp_path / "svea.pt").config.batch_augment == "svea"
    assert cli.main(common + ["--arch", "svea", "--augment", "drq", "--out", str(tmp_path / "x.pt")]) == 2
    assert not (tmp_path / "x.pt").exists()
