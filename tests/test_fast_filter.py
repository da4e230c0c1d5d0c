"""The fused numba dilated-conv stack (ohpl.fast_filter) against plain F.conv2d(dilation=...)."""

import pytest
import torch
from torch.nn import functional as F

from ohpl.fast_filter import dilated_stack, dilated_stack_torch

DILATIONS = (1, 2, 4, 1)


def reference(x, ws, bs, dilations):
    h = x
    for w, b, d in zip(ws, bs, dilations):
        h = F.relu(F.conv2d(h, w, b, padding=d, dilation=d))
    return h


def params(c=3, dilations=DILATIONS, dtype=torch.float32, seed=0):
    g = torch.Generator().manual_seed(seed)
    # scaled so that roughly half the units stay active through all four layers
    ws = [(torch.randn(c, c, 3, 3, generator=g, dtype=dtype) * 0.35).requires_grad_() for _ in dilations]
    bs = [(torch.randn(c, generator=g, dtype=dtype) * 0.1 + 0.05).requires_grad_() for _ in dilations]
    return ws, bs


def outputs_and_grads(fn, x, ws, bs, dilations, gy):
    x = x.detach().clone().requires_grad_()
    ws = [t.requires_grad_() for t in ws]
    bs = [t.requires_grad_() for t in bs]
    y = fn(x, ws, bs, dilations)
    grads = torch.autograd.grad(y, [x, *ws, *bs], gy)
    return y.detach(), grads


def assert_close(a, b, tol):
    # relative to the tensor's scale: the sums run over up to N*H*W terms in float32
    torch.testing.assert_close(a, b, rtol=tol, atol=tol * max(1.0, b.abs().max().item()))


@pytest.mark.parametrize("n,h,w,dilations", [(32, 84, 84, DILATIONS), (1, 84, 84, DILATIONS),
                                             (3, 17, 40, DILATIONS), (2, 5, 6, (1, 3, 7))])
def test_matches_conv2d_float32(n, h, w, dilations):
    ws, bs = params(dilations=dilations)
    g = torch.Generator().manual_seed(1)
    x = torch.rand(n, 3, h, w, generator=g)
    gy = torch.randn(n, 3, h, w, generator=g)
    y, grads = outputs_and_grads(dilated_stack, x, ws, bs, dilations, gy)
    # The reference runs in float64 on the same values: PyTorch's own float32 default-layout
    # kernel is further from it (grad wrt x off by up to ~0.5 at 32x84x84) than this kernel is.
    y_ref, grads_ref = outputs_and_grads(reference, x.double(), [t.detach().double() for t in ws],
                                         [t.detach().double() for t in bs], dilations, gy.double())
    y_ref, grads_ref = y_ref.float(), [t.float() for t in grads_ref]
    assert 0.05 < (y_ref > 0).float().mean() < 0.95  # the ReLU masks matter
    assert_close(y, y_ref, 1e-5)
    for a, b in zip(grads, grads_ref):
        assert_close(a, b, 1e-5)


def test_matches_conv2d_float64_exactly():
    """In float64 the only difference is the order of additions: agreement to ~1e-12."""
    ws, bs = params(c=2, dtype=torch.float64)
    g = torch.Generator().manual_seed(2)
    x = torch.rand(4, 2, 21, 19, generator=g, dtype=torch.float64)
    gy = torch.randn(4, 2, 21, 19, generator=g, dtype=torch.float64)
    y, grads = outputs_and_grads(dilated_stack, x, ws, bs, DILATIONS, gy)
    y_ref, grads_ref = outputs_and_grads(reference, x, ws, bs, DILATIONS, gy)
    torch.testing.assert_close(y, y_ref, rtol=1e-12, atol=1e-12)
    for a, b in zip(grads, grads_ref):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-10)


def test_gradcheck_float64():
    ws, bs = params(c=2, dilations=(1, 2), dtype=torch.float64, seed=3)
    x = torch.rand(2, 2, 7, 6, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x, *p: dilated_stack(x, p[:2], p[2:], (1, 2)),
                                    (x, *ws, *bs), eps=1e-6, atol=1e-7)


def test_no_grad_paths_and_layouts():
    ws, bs = params()
    x = torch.rand(5, 84, 84, 3).permute(0, 3, 1, 2)  # channels-last, as QNetwork.prepare gives
    y_ref = reference(x.contiguous(), ws, bs, DILATIONS)
    with torch.inference_mode():
        y_inf = dilated_stack(x, ws, bs, DILATIONS)
    with torch.no_grad():
        y_ng = dilated_stack(x, ws, bs, DILATIONS)
    y = dilated_stack(x, ws, bs, DILATIONS)
    for out in (y_inf, y_ng, y, dilated_stack_torch(x, ws, bs, DILATIONS)):
        assert_close(out, y_ref, 1e-5)
    assert y.is_contiguous(memory_format=torch.channels_last)  # follows the input, like conv2d
    assert y.requires_grad and not y_ng.requires_grad
    # only the parameters need grads (the Q-network's case): no grad wrt x is computed
    y.sum().backward()
    assert all(p.grad is not None for p in (*ws, *bs))


def test_invalid_arguments():
    ws, bs = params()
    x = torch.rand(2, 3, 10, 10)
    with pytest.raises(ValueError):
        dilated_stack(x[0], ws, bs, DILATIONS)
    with pytest.raises(ValueError):
        dilated_stack(torch.rand(2, 4, 10, 10), ws, bs, DILATIONS)
    with pytest.raises(ValueError):
        dilated_stack(x, ws, bs, (1, 2, 0, 1))
    with pytest.raises(ValueError):
        dilated_stack(x, ws[:3], bs, DILATIONS)
    with pytest.raises(ValueError):
        dilated_stack(x, [torch.rand(3, 3, 5, 5)] * 4, bs, DILATIONS)
