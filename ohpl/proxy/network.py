"""The Q-network (Mnih et al. 2013) and the dynamic filter (context aggregation net as soft attention)."""

from __future__ import annotations

import functools
import warnings

import torch
from torch import nn
from torch.nn import functional as F

from ohpl import N_ACTIONS, STATE_SIZE
from ohpl.provenance import manifest
from ohpl.proxy import fused_filter, numba_filter
from ohpl.proxy.fused_filter import FILTER_DILATIONS
from ohpl.proxy.strided_grad import StridedConv2d

ARCHS = ("base", "full")
# The filter's backends, fastest first: the C kernel; loops of its own compiled by Numba (the fallback
# where no C compiler builds the kernel); PyTorch's convs in channels-last memory (the fallback's
# fallback, and other devices); the same convs in the default NCHW layout (the plain form: ONNX
# export, the tests' reference). ``ohpl bench`` times them.
FILTER_IMPLS = ("fused", "numba", "channels_last", "reference")
FALLBACKS = {"numba": "loops of its own compiled by Numba", "channels_last": "PyTorch's convs in channels-last memory"}
INPUT_CENTRE = 0.5  # subtracted from the [0, 1] pixels (QNetwork.prepare)


def fallback_impl() -> str:
    """The backend that runs where the C kernel does not: "numba" where Numba imports, else "channels_last"."""
    return "numba" if numba_filter.available()[0] else "channels_last"


@functools.lru_cache(maxsize=None)
def _warn_fallback(reason: str, impl: str) -> None:
    """One warning line per reason the kernel is not available, however many networks are built."""
    warnings.warn(f"{reason}; the dynamic filter falls back to {FALLBACKS[impl]} ({impl!r}: same math, "
                  f"other rounding: the same seed trains another agent)", stacklevel=4)


def default_filter_impl() -> str:
    """"fused" (the C kernel) where it builds, else the fallback, with a warning saying which and why."""
    ok, reason = fused_filter.available()
    if ok:
        return "fused"
    impl = fallback_impl()
    _warn_fallback(reason if impl == "numba" else f"{reason}; {numba_filter.available()[1]}", impl)
    return impl


def filter_provenance() -> dict:
    """Which filter implementation a default network runs, and what the C kernel was built for
    (compiler, flags, instruction sets, OpenMP runtime) or why it is not available, and where the
    Numba fallback runs, its build (version, LLVM's target CPU). The fallbacks sum in another order than the kernel: the
    same seed gives another agent."""
    impl = "fused" if fused_filter.available()[0] else fallback_impl()
    numba = {"numba": numba_filter.build_info()} if impl == "numba" else {}
    return {"impl": impl, "dilations": list(FILTER_DILATIONS), "kernel": fused_filter.build_info(), **numba}


manifest.add_section("dynamic_filter", filter_provenance)


class DynamicFilter(nn.Module):
    """Four 3x3 convs (dilations 1, 2, 4, 1; 3 maps; ReLU), then 1x1 conv + sigmoid: an attention map
    of the state's size that multiplies the state element-wise (Yu & Koltun 2016; Jia et al. 2016).

    ``impl`` (one of ``FILTER_IMPLS``; default ``default_filter_impl()``) picks the backend: "fused",
    the C kernel for all five convs and the product (``ohpl.proxy.fused_filter``), or "numba", the
    same math compiled by Numba (``ohpl.proxy.numba_filter``), on float32 CPU tensors, other tensors
    taking PyTorch's convs; "channels_last" or "reference", PyTorch's convs in that memory layout.
    The same parameters and math whatever the backend.
    """

    def __init__(self, channels: int = 3, impl: str | None = None):
        super().__init__()
        impl = impl or default_filter_impl()
        if impl not in FILTER_IMPLS:
            raise ValueError(f"filter_impl must be one of {', '.join(FILTER_IMPLS)}, got {impl!r}")
        for name, module in (("fused", fused_filter), ("numba", numba_filter)):
            if impl == name and not module.available()[0]:
                raise ValueError(module.available()[1])
        self.impl = impl
        self.convs = nn.ModuleList(
            nn.Conv2d(channels, channels, 3, padding=d, dilation=d) for d in FILTER_DILATIONS
        )
        self.out = nn.Conv2d(channels, channels, 1)

    def attention(self, x: torch.Tensor) -> torch.Tensor:
        """The attention map alone, with PyTorch's convs (NCHW for "reference", else channels-last)."""
        h = x.contiguous(memory_format=torch.contiguous_format if self.impl == "reference" else torch.channels_last)
        for conv, d in zip(self.convs, FILTER_DILATIONS):
            h = F.relu(F.conv2d(h, conv.weight, conv.bias, padding=d, dilation=d))
        return torch.sigmoid(F.conv2d(h, self.out.weight, self.out.bias))

    def flat_parameters(self) -> torch.Tensor:
        """The 348 parameters in module order, as the fused kernel takes them."""
        return torch.cat([p.reshape(-1) for p in self.parameters()])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self._compiled(x):
            return (fused_filter if self.impl == "fused" else numba_filter).dynamic_filter(x, self.flat_parameters())
        return x * self.attention(x)

    def then_conv(self, x: torch.Tensor, conv: StridedConv2d) -> torch.Tensor:
        """``conv(self(x))``; with the kernel and a plain conv, the two as one function (a faster
        backward, the same bits)."""
        if self._compiled(x) and conv.plain():
            backend = fused_filter if self.impl == "fused" else numba_filter
            return backend.filter_then_conv(x, self.flat_parameters(), conv.weight, conv.bias, conv.stride[0])
        return conv(self(x))

    def _compiled(self, x: torch.Tensor) -> bool:
        return self.impl in ("fused", "numba") and x.device.type == "cpu" and x.dtype == torch.float32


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
        conv1, rest = self.features[0], self.features[1:]
        h = conv1(x) if self.filter is None else self.filter.then_conv(x, conv1)
        return self.head(rest(h))


def parameter_counts(net: QNetwork) -> dict:
    """Total parameters, those of the dynamic filter, and the filter's share of the total."""
    total = sum(p.numel() for p in net.parameters())
    filt = sum(p.numel() for p in net.filter.parameters()) if net.filter is not None else 0
    return {"total": total, "filter": filt, "filter_share": filt / total}
