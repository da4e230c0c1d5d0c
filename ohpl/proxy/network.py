"""The Q-network (Mnih et al. 2013) and the dynamic filter (context aggregation net as soft attention)."""

from __future__ import annotations

import warnings

import torch
from torch import nn
from torch.nn import functional as F

from ohpl import N_ACTIONS, STATE_SIZE
from ohpl.provenance import manifest
from ohpl.proxy import fused_filter
from ohpl.proxy.fused_filter import FILTER_DILATIONS
from ohpl.proxy.strided_grad import strided_conv_backward

ARCHS = ("base", "full")
FILTER_IMPLS = ("reference", "channels_last", "fused")  # slowest first; see ``ohpl bench``
INPUT_CENTRE = 0.5  # subtracted from the [0, 1] pixels (QNetwork.prepare)


def default_filter_impl() -> str:
    """"fused" (the C kernel) where it builds, else "channels_last", with a warning saying why."""
    ok, reason = fused_filter.available()
    if not ok:
        warnings.warn(f"{reason}; the dynamic filter falls back to PyTorch's convs (slower; same math, other "
                      f"rounding: the same seed trains another agent)", stacklevel=3)
    return "fused" if ok else "channels_last"


def filter_provenance() -> dict:
    """Which filter implementation a default network runs, and what the C kernel was built for
    (compiler, flags, instruction sets, OpenMP runtime) or why it is not available. The fallback
    sums in another order than the kernel: the same seed gives another agent."""
    ok, _ = fused_filter.available()
    return {"impl": "fused" if ok else "channels_last", "dilations": list(FILTER_DILATIONS),
            "kernel": fused_filter.build_info()}


manifest.add_section("dynamic_filter", filter_provenance)


class DynamicFilter(nn.Module):
    """Four 3x3 convs (dilations 1, 2, 4, 1; 3 maps; ReLU), then 1x1 conv + sigmoid: an attention map
    of the state's size that multiplies the state element-wise (Yu & Koltun 2016; Jia et al. 2016).

    Three implementations of the same math (``ohpl bench`` times them): "reference", PyTorch's
    convs in the default NCHW layout, where 3-channel dilated convs take a slow generic kernel;
    "channels_last", the same convs in channels-last memory; "fused", a C kernel for all five convs
    (``ohpl.proxy.fused_filter``), the default on CPU tensors. Other devices use "channels_last".
    """

    def __init__(self, channels: int = 3, impl: str | None = None):
        super().__init__()
        impl = impl or default_filter_impl()
        if impl not in FILTER_IMPLS:
            raise ValueError(f"filter_impl must be one of {', '.join(FILTER_IMPLS)}, got {impl!r}")
        if impl == "fused" and not fused_filter.available()[0]:
            raise ValueError(fused_filter.available()[1])
        self.impl = impl
        self.convs = nn.ModuleList(
            nn.Conv2d(channels, channels, 3, padding=d, dilation=d) for d in FILTER_DILATIONS
        )
        self.out = nn.Conv2d(channels, channels, 1)

    def attention(self, x: torch.Tensor) -> torch.Tensor:
        """The attention map alone (for figures; "fused" computes it with PyTorch's convs)."""
        if self.impl == "reference":  # written plainly, default (NCHW) layout: the check for the fast path
            h = x.contiguous()
            for conv, d in zip(self.convs, FILTER_DILATIONS):
                h = F.relu(F.conv2d(h, conv.weight, conv.bias, padding=d, dilation=d))
        else:
            h = x.contiguous(memory_format=torch.channels_last)
            for conv in self.convs:
                h = F.relu(conv(h))
        return torch.sigmoid(self.out(h))

    def flat_parameters(self) -> torch.Tensor:
        """The 348 parameters in module order, as the fused kernel takes them."""
        return torch.cat([p.reshape(-1) for p in self.parameters()])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self._fused(x):
            return fused_filter.dynamic_filter(x, self.flat_parameters())
        return x * self.attention(x)

    def _fused(self, x: torch.Tensor) -> bool:
        return self.impl == "fused" and x.device.type == "cpu" and x.dtype == torch.float32


class _StridedConv(torch.autograd.Function):
    """conv2d (no padding, kernel k = r * stride s) with a faster input gradient
    (``ohpl.proxy.strided_grad``). Used for conv1 behind the dynamic filter."""

    @staticmethod
    def forward(ctx, x, weight, bias, stride):
        ctx.save_for_backward(x, weight)
        ctx.stride = stride
        return F.conv2d(x, weight, bias, stride=stride)

    @staticmethod
    def backward(ctx, grad_y):
        x, weight = ctx.saved_tensors
        blocks, grad_w, grad_b = strided_conv_backward(grad_y, x, weight, ctx.stride, ctx.needs_input_grad[:3])
        grad_x = None
        if blocks is not None:
            covered = F.pixel_shuffle(blocks, ctx.stride)  # rows and columns the kernel reached
            h, w = x.shape[2:]
            grad_x = covered if covered.shape[2:] == (h, w) else F.pad(covered, (0, w - covered.shape[3], 0, h - covered.shape[2]))
        return grad_x, grad_w, grad_b, None


class StridedConv2d(nn.Conv2d):
    """nn.Conv2d(c_in, c_out, k, stride=s) with a faster input gradient (see _StridedConv); other
    settings (padding, dilation, groups, no bias, k not a multiple of s) take nn.Conv2d's path."""

    def plain(self) -> bool:
        """No padding, dilation or groups, a bias, and a square kernel that is a multiple of the stride."""
        (k, k2), (s, s2) = self.kernel_size, self.stride
        return (self.padding == (0, 0) and self.dilation == (1, 1) and self.groups == 1 and self.bias is not None
                and k == k2 and s == s2 and k % s == 0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.plain() and x.requires_grad and torch.is_grad_enabled():
            return _StridedConv.apply(x, self.weight, self.bias, self.stride[0])
        return super().forward(x)


class QNetwork(nn.Module):
    """uint8 states (N, 84, 84, 3) -> Q-values (N, 7); ``arch="full"`` puts the dynamic filter first."""

    def __init__(self, arch: str = "full", n_actions: int = N_ACTIONS, filter_impl: str | None = None):
        super().__init__()
        if arch not in ARCHS:
            raise ValueError(f"arch must be one of {', '.join(ARCHS)}, got {arch!r}")
        self.arch = arch
        self.filter = DynamicFilter(impl=filter_impl) if arch == "full" else None
        self.features = nn.Sequential(
            StridedConv2d(3, 16, 8, stride=4), nn.ReLU(),
            nn.Conv2d(16, 32, 4, stride=2), nn.ReLU(),
            nn.Flatten(),
        )
        n_flat = 32 * 9 * 9  # 84 -> 20 -> 9
        self.head = nn.Sequential(nn.Linear(n_flat, 256), nn.ReLU(), nn.Linear(256, n_actions))

    @staticmethod
    def prepare(states: torch.Tensor) -> torch.Tensor:
        """(N, 84, 84, 3) uint8 -> (N, 3, 84, 84) float in [-0.5, 0.5], zero-centred.

        With all-positive inputs every conv1 weight of a map gets a gradient of one sign, RMSprop
        moves them together by about lr each update, and within a few hundred updates most of the
        16 maps were dead for every input (all 16 in one proxy agent, which then never succeeded).
        """
        if states.shape[1:] != (STATE_SIZE, STATE_SIZE, 3):
            raise ValueError(f"states must be (N, {STATE_SIZE}, {STATE_SIZE}, 3), got {tuple(states.shape)}")
        return states.permute(0, 3, 1, 2).float().div_(255.0).sub_(INPUT_CENTRE)

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        x = self.prepare(states)
        conv1 = self.features[0]
        if self.filter is not None and self.filter._fused(x) and conv1.plain():  # the two as one: faster backward
            h = fused_filter.filter_then_conv(x, self.filter.flat_parameters(), conv1.weight, conv1.bias, conv1.stride[0])
            return self.head(self.features[1:](h))
        if self.filter is not None:
            x = self.filter(x)
        return self.head(self.features(x))


def parameter_counts(net: QNetwork) -> dict:
    """Total parameters, those of the dynamic filter, and the filter's share of the total."""
    total = sum(p.numel() for p in net.parameters())
    filt = sum(p.numel() for p in net.filter.parameters()) if net.filter is not None else 0
    return {"total": total, "filter": filt, "filter_share": filt / total}
