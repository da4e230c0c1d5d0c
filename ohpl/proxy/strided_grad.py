"""The gradients of a conv with no padding and a kernel k = r * stride s (conv1), its input
gradient as s x s blocks: a stride-1 transposed conv with an r x r kernel and c_in * s * s output
maps, whose ``pixel_shuffle`` by s is the input gradient (oneDNN's backward-data for 3 input
channels takes about 3x longer). ``StridedConv2d`` is conv1 with that backward."""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F


def strided_conv_backward(grad_y: torch.Tensor, x: torch.Tensor, weight: torch.Tensor, stride: int,
                          needs: tuple[bool, bool, bool]):
    """(input gradient's blocks, weight gradient, bias gradient) of ``conv2d(x, weight, bias,
    stride)``, each None where ``needs`` (input, weight, bias) says it is not wanted."""
    s = stride
    _, grad_w, grad_b = torch.ops.aten.convolution_backward(
        grad_y, x, weight, [weight.shape[0]], [s, s], [0, 0], [1, 1], False, [0, 0], 1, [False, needs[1], needs[2]])
    blocks = None
    if needs[0]:
        c_out, c_in, k, _ = weight.shape
        r = k // s
        kernel = weight.reshape(c_out, c_in, r, s, r, s).permute(0, 1, 3, 5, 2, 4).reshape(c_out, c_in * s * s, r, r)
        blocks = F.conv_transpose2d(grad_y, kernel)
    return blocks, grad_w, grad_b


class _StridedConv(torch.autograd.Function):
    """conv2d (no padding, kernel k = r * stride s) with the blocked input gradient."""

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
            grad_x = covered if covered.shape[2:] == (h, w) else F.pad(
                covered, (0, w - covered.shape[3], 0, h - covered.shape[2]))
        return grad_x, grad_w, grad_b, None


class StridedConv2d(nn.Conv2d):
    """nn.Conv2d(c_in, c_out, k, stride=s) with the faster input gradient; other settings (padding,
    dilation, groups, no bias, k not a multiple of s) take nn.Conv2d's path."""

    def plain(self) -> bool:
        """No padding, dilation or groups, a bias, and a square kernel that is a multiple of the stride."""
        (k, k2), (s, s2) = self.kernel_size, self.stride
        return (self.padding == (0, 0) and self.dilation == (1, 1) and self.groups == 1 and self.bias is not None
                and k == k2 and s == s2 and k % s == 0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.plain() and x.requires_grad and torch.is_grad_enabled():
            return _StridedConv.apply(x, self.weight, self.bias, self.stride[0])
        return super().forward(x)
