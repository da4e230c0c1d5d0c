"""The field's augmentations of sampled batches, as baselines for OHPL-aug, in the same DQN on the
same one image ``I``:

- ``drq``: DrQ's random shift (Kostrikov, Yarats and Fergus 2021, Sec. 3.1; DrQ-v2, Yarats et al.
  2022, Sec. 3): every state of every sampled batch, and every next state, padded by 4 px
  (its edge pixels repeated) and cut back to 84x84 at a random integer offset, each on its own.
  One augmented copy a state (DrQ-v2's K = M = 1; DrQ averages K = M = 2).
- ``svea``: SVEA (Hansen, Su and Wang 2021, Sec. 4): the random shift above on every state, the
  Q-targets from the shifted, un-overlaid next states only, and the loss on the shifted states
  and on the same states overlaid with another image, ``(1 - 0.5) s + 0.5 x`` (the paper's
  random overlay, alpha = 0.5), with equal weights (alpha = beta = 0.5): one batch of twice the
  size, each target twice.

SVEA's overlay images are Places365 photographs; with one image and no download, ``x`` is a crop of
``I`` with the target box painted over by the strip above it (``ohpl.proxy.augment.without_object``:
no second copy of the object), of random side and place, flipped half the time, resized to 84x84:
``OVERLAYS`` of them, drawn once from the agent's seed. Shifts and overlay choices use PyTorch's
generator, which the trainer seeds and checkpoints: the same seed gives the same agent, and a
resumed training the same one as an uninterrupted one.
"""

from __future__ import annotations

import numpy as np
import torch

from ohpl.proxy.augment import without_object
from ohpl.proxy.defaults import BATCH_AUGMENTS
from ohpl.proxy.images import to_state

PAD = 4  # px of DrQ's random shift
OVERLAY_ALPHA = 0.5  # SVEA's overlay: (1 - alpha) s + alpha x
OVERLAYS = 256  # overlay images drawn from I
MIN_CROP = 60  # px: the smallest crop of I an overlay is resized from


def check_batch_augment(name):
    if name is not None and name not in BATCH_AUGMENTS:
        raise ValueError(f"batch_augment must be none or one of {', '.join(BATCH_AUGMENTS)}, got {name!r}")
    return name


def random_shift(states: torch.Tensor, pad: int = PAD) -> torch.Tensor:
    """(N, H, W, C) states, each padded by ``pad`` px (edges repeated) and cut back at a random
    integer offset in [0, 2 pad] on each axis (PyTorch's generator): as an index into the state,
    clamped at its edges."""
    n, h, w, _ = states.shape
    dy, dx = (torch.randint(0, 2 * pad + 1, (n,)) for _ in range(2))
    rows = (torch.arange(h)[None, :] + dy[:, None] - pad).clamp_(0, h - 1)
    cols = (torch.arange(w)[None, :] + dx[:, None] - pad).clamp_(0, w - 1)
    return torch.stack([states[i][rows[i]][:, cols[i]] for i in range(n)])


def overlay_bank(image: np.ndarray, target_box, seed: int, count: int = OVERLAYS) -> torch.Tensor:
    """``count`` overlay images (uint8, (count, 84, 84, 3)): crops of ``I`` without its object."""
    rng = np.random.default_rng([seed, 7])
    source = without_object(image, target_box)
    h, w = source.shape[:2]
    bank = []
    for _ in range(count):
        side = int(rng.integers(MIN_CROP, min(h, w) + 1))
        x, y = int(rng.integers(0, w - side + 1)), int(rng.integers(0, h - side + 1))
        crop = to_state(source, (x, y, side))
        bank.append(crop[:, ::-1] if rng.random() < 0.5 else crop)
    return torch.from_numpy(np.ascontiguousarray(np.stack(bank)))


def random_overlay(states: torch.Tensor, bank: torch.Tensor, alpha: float = OVERLAY_ALPHA) -> torch.Tensor:
    """Each state blended with a random image of ``bank``: ``(1 - alpha) s + alpha x``, rounded."""
    pick = torch.randint(0, len(bank), (len(states),))
    mixed = (1.0 - alpha) * states.float() + alpha * bank[pick].to(states.device).float()
    return mixed.round_().clamp_(0, 255).to(torch.uint8)


class BatchAugment:
    """One of ``BATCH_AUGMENTS`` for the DQN update (``ohpl.proxy.agent``): ``views`` gives the
    states the Q-network learns on, the next states its targets come from, and how many times each
    target is used."""

    def __init__(self, name: str, image: np.ndarray, target_box, seed: int):
        self.name = check_batch_augment(name)
        self.bank = overlay_bank(image, target_box, seed) if name == "svea" else None

    def views(self, obs: torch.Tensor, next_obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, int]:
        obs, next_obs = random_shift(obs), random_shift(next_obs)
        if self.bank is None:
            return obs, next_obs, 1
        return torch.cat([obs, random_overlay(obs, self.bank)]), next_obs, 2

