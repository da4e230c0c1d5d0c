"""The Q-network (Mnih et al. 2013) and the dynamic filter (context aggregation net as soft attention)."""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from ohpl import N_ACTIONS, STATE_SIZE

ARCHS = ("base", "full")
FILTER_DILATIONS = (1, 2, 4, 1)
FILTER_IMPLS = ("reference", "channels_last")  # slowest first; see ``ohpl bench``


class DynamicFilter(nn.Module):
    """Four 3x3 convs (dilations 1, 2, 4, 1; 3 maps; ReLU), then 1x1 conv + sigmoid: an attention map
    of the state's size that multiplies the state element-wise (Yu & Koltun 2016; Jia et al. 2016).

    The convs run in channels-last memory: with only 3 channels, PyTorch's default (NCHW) layout
    sends dilated convs to a slow reference kernel (``ohpl bench`` shows both); the math is unchanged.
    """

    def __init__(self, channels: int = 3, impl: str | None = None):
        super().__init__()
        impl = impl or FILTER_IMPLS[-1]
        if impl not in FILTER_IMPLS:
            raise ValueError(f"filter_impl must be one of {', '.join(FILTER_IMPLS)}, got {impl!r}")
        self.impl = impl
        self.convs = nn.ModuleList(
            nn.Conv2d(channels, channels, 3, padding=d, dilation=d) for d in FILTER_DILATIONS
        )
        self.out = nn.Conv2d(channels, channels, 1)

    def attention(self, x: torch.Tensor) -> torch.Tensor:
        if self.impl == "reference":  # written plainly, default (NCHW) layout: the check for the fast path
            h = x.contiguous()
            for conv, d in zip(self.convs, FILTER_DILATIONS):
                h = F.relu(F.conv2d(h, conv.weight, conv.bias, padding=d, dilation=d))
        else:
            h = x.contiguous(memory_format=torch.channels_last)
            for conv in self.convs:
                h = F.relu(conv(h))
        return torch.sigmoid(self.out(h))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.attention(x)


class QNetwork(nn.Module):
    """uint8 states (N, 84, 84, 3) -> Q-values (N, 7); ``arch="full"`` puts the dynamic filter first."""

    def __init__(self, arch: str = "full", n_actions: int = N_ACTIONS, filter_impl: str | None = None):
        super().__init__()
        if arch not in ARCHS:
            raise ValueError(f"arch must be one of {', '.join(ARCHS)}, got {arch!r}")
        self.arch = arch
        self.filter = DynamicFilter(impl=filter_impl) if arch == "full" else None
        self.features = nn.Sequential(
            nn.Conv2d(3, 16, 8, stride=4), nn.ReLU(),
            nn.Conv2d(16, 32, 4, stride=2), nn.ReLU(),
            nn.Flatten(),
        )
        n_flat = 32 * 9 * 9  # 84 -> 20 -> 9
        self.head = nn.Sequential(nn.Linear(n_flat, 256), nn.ReLU(), nn.Linear(256, n_actions))

    @staticmethod
    def prepare(states: torch.Tensor) -> torch.Tensor:
        """(N, 84, 84, 3) uint8 -> (N, 3, 84, 84) float in [0, 1]."""
        if states.shape[1:] != (STATE_SIZE, STATE_SIZE, 3):
            raise ValueError(f"states must be (N, {STATE_SIZE}, {STATE_SIZE}, 3), got {tuple(states.shape)}")
        return states.permute(0, 3, 1, 2).float().div_(255.0)

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        x = self.prepare(states)
        if self.filter is not None:
            x = self.filter(x)
        return self.head(self.features(x))


def parameter_counts(net: QNetwork) -> dict:
    """Total parameters, those of the dynamic filter, and the filter's share of the total."""
    total = sum(p.numel() for p in net.parameters())
    filt = sum(p.numel() for p in net.filter.parameters()) if net.filter is not None else 0
    return {"total": total, "filter": filt, "filter_share": filt / total}
