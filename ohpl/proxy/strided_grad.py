"""The gradients of a conv with no padding and a kernel k = r * stride s (conv1), its input
gradient as s x s blocks: a stride-1 transposed conv with an r x r kernel and c_in * s * s output
maps, whose ``pixel_shuffle`` by s is the input gradient (oneDNN's backward-data for 3 input
channels takes about 3x longer)."""

from __future__ import annotations

import torch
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
