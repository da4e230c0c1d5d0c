"""A fused CPU kernel (numba) for the dynamic filter's stack of dilated 3x3 conv + ReLU layers.

With 3 channels PyTorch's default layout sends dilated convs to a slow reference kernel, and even
channels-last mkldnn pays a lot per layer for so little arithmetic. Here each image runs all
layers back to back (its activations stay in cache) and the batch is split across threads.

Layout: every activation lives in a zero-framed buffer (C, H + 2P, W + 2P), P = max dilation.
Flattened, a 3x3 tap at (ky, kx) is then a constant shift of the whole plane, so a conv is a few
long, unit-stride loops over the plane (``_taps9`` / ``_dot9``) that LLVM vectorises; the frame
columns get junk from the wrap-around and are re-zeroed after each layer.

Math: layer l computes ``h_l = relu(conv2d(h_{l-1}, w_l, b_l, padding=d_l, dilation=d_l))``
exactly as ``F.conv2d`` does; only the order of float additions differs (fastmath is limited to
FMA contraction, plus reassociation inside the weight-gradient dot products), so results agree
with PyTorch to float rounding. Backward: the gradient wrt a layer's input is the same conv with
the weights flipped and transposed, with the previous ReLU's mask fused in; weight and bias
gradients are per-image sums reduced over the batch in float64 (independent of thread count).

API: ``dilated_stack(x, weights, biases, dilations)``; ``dilated_stack_torch`` is the
pure-PyTorch path (channels-last), used for comparison and for tensors the kernel does not take.
"""

from __future__ import annotations

from typing import Sequence

import os

import numba
import numpy as np
import torch
from numba import njit, prange
from torch.nn import functional as F

# numba's "omp" layer loads the system libgomp next to PyTorch's own, and the two thread pools
# spin against each other on a small machine (measured 3-10x slowdowns of both); the workqueue
# pool sleeps between launches. Only takes effect if no numba parallel code has run yet.
if "NUMBA_THREADING_LAYER" not in os.environ:
    numba.config.THREADING_LAYER = "workqueue"

_FM = {"contract"}             # FMA only: no reordering of sums, NaN/inf semantics kept
_FM_SUM = {"contract", "reassoc"}  # for the gradient dot products (vectorised reductions)
_PLAIN, _RELU, _MASK = 0, 1, 2  # epilogue of _conv: none, ReLU, keep only where mask > 0


# The hot loops live in small non-inlined functions: given separate array arguments LLVM
# vectorises them (inlined into the callers, its alias checks defeated vectorisation, ~10x slower).
@njit(fastmath=_FM, cache=True, inline="never")
def _taps9(out, a0, a1, a2, a3, a4, a5, a6, a7, a8, w):
    """out[k] += sum_t w[t] * a_t[k]: the 9 taps of one input plane (a_t its shifted views)."""
    w0, w1, w2, w3, w4, w5, w6, w7, w8 = w[0], w[1], w[2], w[3], w[4], w[5], w[6], w[7], w[8]
    for k in range(out.shape[0]):
        out[k] += (w0 * a0[k] + w1 * a1[k] + w2 * a2[k] + w3 * a3[k] + w4 * a4[k]
                   + w5 * a5[k] + w6 * a6[k] + w7 * a7[k] + w8 * a8[k])


@njit(fastmath=_FM_SUM, cache=True, inline="never")
def _dot9(g, a0, a1, a2, a3, a4, a5, a6, a7, a8, out):
    """out[t] = sum_k g[k] * a_t[k] (float64 result; float32 vector partial sums)."""
    s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = s8 = g.dtype.type(0)
    for k in range(g.shape[0]):
        gk = g[k]
        s0 += gk * a0[k]
        s1 += gk * a1[k]
        s2 += gk * a2[k]
        s3 += gk * a3[k]
        s4 += gk * a4[k]
        s5 += gk * a5[k]
        s6 += gk * a6[k]
        s7 += gk * a7[k]
        s8 += gk * a8[k]
    out[0], out[1], out[2], out[3], out[4] = s0, s1, s2, s3, s4
    out[5], out[6], out[7], out[8] = s5, s6, s7, s8


@njit(fastmath=_FM_SUM, cache=True, inline="never")
def _sum(g):
    s = g.dtype.type(0)
    for k in range(g.shape[0]):
        s += g[k]
    return s


@njit(cache=True)
def _span(buf, p):
    """Flat index range [k0, k0 + n) covering every interior pixel of a framed plane."""
    hp, wp = buf.shape[-2], buf.shape[-1]
    k0 = p * wp + p
    return k0, (hp - p) * wp - p - k0


@njit(cache=True)
def _zero_frame(buf, p):
    c, hp, wp = buf.shape
    for ch in range(c):
        buf[ch, :p, :] = 0
        buf[ch, hp - p:, :] = 0
        buf[ch, :, :p] = 0
        buf[ch, :, wp - p:] = 0


@njit(fastmath=_FM, cache=True)
def _conv(src, w, b, d, dst, mask, mode, p):
    """dst = conv2d(src, w, b, padding=d, dilation=d) on framed planes (C, H+2p, W+2p), then the
    epilogue ``mode`` (mask: framed like dst); the frame of dst is left zero."""
    c_out, c_in, wp = dst.shape[0], src.shape[0], dst.shape[2]
    k0, n = _span(dst, p)
    s = src.reshape(c_in, -1)
    t = dst.reshape(c_out, -1)
    wf = w.reshape(c_out, c_in, 9)
    a, e = k0 - d * wp - d, d * wp  # start of the (ky, kx) = (0, 0) view; one row step
    for o in range(c_out):
        out = t[o, k0:k0 + n]
        out[:] = b[o]
        for i in range(c_in):
            si = s[i]
            _taps9(out, si[a:a + n], si[a + d:a + d + n], si[a + 2 * d:a + 2 * d + n],
                   si[a + e:a + e + n], si[a + e + d:a + e + d + n],
                   si[a + e + 2 * d:a + e + 2 * d + n], si[a + 2 * e:a + 2 * e + n],
                   si[a + 2 * e + d:a + 2 * e + d + n], si[a + 2 * e + 2 * d:a + 2 * e + 2 * d + n],
                   wf[o, i])
        if mode == _RELU:
            for k in range(n):
                if out[k] < 0:
                    out[k] = 0
        elif mode == _MASK:
            m = mask.reshape(c_out, -1)[o, k0:k0 + n]
            for k in range(n):
                if not m[k] > 0:
                    out[k] = 0
    _zero_frame(dst, p)


@njit(cache=True)
def _conv_grad_params(gz, src, d, gw, gb, p):
    """gw[o,i,ky,kx] = sum_{y,x} gz[o,y,x] src[i, y+(ky-1)d, x+(kx-1)d], gb[o] = sum gz[o]
    (framed planes; gz's frame must be zero)."""
    c_out, c_in, wp = gz.shape[0], src.shape[0], gz.shape[2]
    k0, n = _span(gz, p)
    s = src.reshape(c_in, -1)
    g = gz.reshape(c_out, -1)
    gwf = gw.reshape(c_out, c_in, 9)
    a, e = k0 - d * wp - d, d * wp
    for o in range(c_out):
        go = g[o, k0:k0 + n]
        gb[o] = _sum(go)
        for i in range(c_in):
            si = s[i]
            _dot9(go, si[a:a + n], si[a + d:a + d + n], si[a + 2 * d:a + 2 * d + n],
                  si[a + e:a + e + n], si[a + e + d:a + e + d + n],
                  si[a + e + 2 * d:a + e + 2 * d + n], si[a + 2 * e:a + 2 * e + n],
                  si[a + 2 * e + d:a + 2 * e + d + n], si[a + 2 * e + 2 * d:a + 2 * e + 2 * d + n],
                  gwf[o, i])


@njit(cache=True)
def _frame_in(img, buf, p):
    """buf = img (C, H, W) with a zero frame of width p."""
    _, h, wd = img.shape
    _zero_frame(buf, p)
    buf[:, p:p + h, p:p + wd] = img


@njit(parallel=True, cache=True)
def _forward(x, w, b, dil, bufs, y):
    """All layers, image by image (threads split the batch). Layer l reads bufs[l % nb] and
    writes bufs[(l + 1) % nb] (bufs[0] starts as the framed input): nb = L + 1 keeps every
    activation for backward, nb = 2 ping-pongs. y gets the last activation, unframed."""
    n_layers, nb, p = w.shape[0], bufs.shape[0], dil.max()
    _, _, h, wd = x.shape
    for n in prange(x.shape[0]):
        _frame_in(x[n], bufs[0, n], p)
        for l in range(n_layers):
            _conv(bufs[l % nb, n], w[l], b[l], dil[l], bufs[(l + 1) % nb, n], bufs[0, n], _RELU, p)
        y[n] = bufs[n_layers % nb, n, :, p:p + h, p:p + wd]


@njit(parallel=True, cache=True)
def _backward(wt, dil, hs, gy, gx, gw, gb, need_gx):
    """Backprop through all layers for each image. hs (L+1, N, C, H+2P, W+2P): the framed input
    and activations; wt: weights flipped and transposed ('transposed conv'); gw (N, L, C, C, 3, 3)
    and gb (N, L, C): per-image float64 sums."""
    n_layers, c, p = wt.shape[0], wt.shape[1], dil.max()
    _, _, h, wd = gy.shape
    zero_b = np.zeros(c, hs.dtype)
    for n in prange(gy.shape[0]):
        gz = np.empty_like(hs[0, n])
        nxt = np.empty_like(hs[0, n])
        _frame_in(gy[n], gz, p)
        top = hs[n_layers, n]
        gz[top <= 0] = 0                       # through the last ReLU (NaN kept, as PyTorch)
        for l in range(n_layers - 1, -1, -1):  # layer l maps hs[l] -> hs[l + 1]
            _conv_grad_params(gz, hs[l, n], dil[l], gw[n, l], gb[n, l], p)
            if l > 0:  # grad wrt h_l, through its ReLU
                _conv(gz, wt[l], zero_b, dil[l], nxt, hs[l, n], _MASK, p)
                gz, nxt = nxt, gz
            elif need_gx:
                _conv(gz, wt[0], zero_b, dil[0], nxt, nxt, _PLAIN, p)
                gx[n] = nxt[:, p:p + h, p:p + wd]


def _stacked(weights, biases):
    w = torch.stack([t.detach() for t in weights]).contiguous()
    b = torch.stack([t.detach() for t in biases]).contiguous()
    return w, b


def _run_forward(x, w, b, dil, keep):
    """(y, bufs): y the stack's output; bufs the framed activations (all of them if keep)."""
    p = int(dil.max())
    n, c, h, wd = x.shape
    bufs = x.new_empty((len(dil) + 1 if keep else 2, n, c, h + 2 * p, wd + 2 * p))
    y = torch.empty_like(x)
    _forward(x.numpy(), w.numpy(), b.numpy(), dil, bufs.numpy(), y.numpy())
    return y, bufs


def _like(y, x):
    """y in x's memory format, as a PyTorch conv would return it: the convs after the stack (and
    the rest of the Q-network) run far faster channels-last (mkldnn) than in the default layout."""
    if x.dim() == 4 and not x.is_contiguous() and x.is_contiguous(memory_format=torch.channels_last):
        return y.contiguous(memory_format=torch.channels_last)
    return y


class _DilatedStack(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, dil, *params):
        n_layers = len(params) // 2
        w, b = _stacked(params[:n_layers], params[n_layers:])
        y, hs = _run_forward(x.detach().contiguous(), w, b, dil, keep=True)
        ctx.save_for_backward(w, hs)
        ctx.dil = dil
        return _like(y, x)

    @staticmethod
    def backward(ctx, gy):
        w, hs = ctx.saved_tensors
        n_layers, n = w.shape[0], hs.shape[1]
        need_gx = ctx.needs_input_grad[0]
        gy = gy.contiguous()
        wt = w.transpose(1, 2).flip((3, 4)).contiguous()
        gx = torch.empty_like(gy) if need_gx else gy.new_empty((n, 0, 0, 0))
        gw = torch.empty((n,) + tuple(w.shape), dtype=torch.float64)
        gb = torch.empty((n, n_layers, w.shape[1]), dtype=torch.float64)
        _backward(wt.numpy(), ctx.dil, hs.numpy(), gy.numpy(), gx.numpy(), gw.numpy(), gb.numpy(),
                  need_gx)
        gw, gb = gw.sum(0).to(w.dtype), gb.sum(0).to(w.dtype)
        return (gx if need_gx else None, None, *gw.unbind(0), *gb.unbind(0))


def dilated_stack_torch(x, weights, biases, dilations, channels_last: bool = True):
    """The same stack in PyTorch: relu(conv2d(., w, b, padding=d, dilation=d)) per layer."""
    h = x.contiguous(memory_format=torch.channels_last) if channels_last else x
    for w, b, d in zip(weights, biases, dilations):
        h = F.relu(F.conv2d(h, w, b, padding=d, dilation=d))
    return h


def _check(x, weights, biases, dilations):
    if not (len(weights) == len(biases) == len(dilations) >= 1):
        raise ValueError("need as many weights, biases and dilations (at least one layer)")
    if x.dim() != 4:
        raise ValueError(f"x must be (N, C, H, W), got shape {tuple(x.shape)}")
    c = x.shape[1]
    for w, b, d in zip(weights, biases, dilations):
        if tuple(w.shape) != (c, c, 3, 3) or b is None or tuple(b.shape) != (c,):
            raise ValueError(f"each layer needs a ({c}, {c}, 3, 3) weight and a ({c},) bias")
        if int(d) < 1:
            raise ValueError(f"dilations must be >= 1, got {d}")


def dilated_stack(x: torch.Tensor, weights: Sequence[torch.Tensor], biases: Sequence[torch.Tensor],
                  dilations: Sequence[int]) -> torch.Tensor:
    """``relu(conv2d(h, w, b, padding=d, dilation=d))`` for each layer in turn, for x (N, C, H, W),
    3x3 weights (C, C, 3, 3) and biases (C,), any N, C, H, W; differentiable wrt all of them.

    CPU float32/float64 tensors (all of one dtype) take the numba kernel; anything else (GPU,
    other dtypes) takes ``dilated_stack_torch``. Without autograd (no_grad / inference_mode, or
    nothing requiring grad) no graph is recorded and only two activation buffers are used.
    """
    _check(x, weights, biases, dilations)
    params = (*weights, *biases)
    if (x.device.type != "cpu" or x.dtype not in (torch.float32, torch.float64)
            or any(t.dtype != x.dtype or t.device.type != "cpu" for t in params)):
        return dilated_stack_torch(x, weights, biases, dilations)
    dil = np.asarray([int(d) for d in dilations], dtype=np.int64)
    if torch.is_grad_enabled() and (x.requires_grad or any(t.requires_grad for t in params)):
        return _DilatedStack.apply(x, dil, *params)
    w, b = _stacked(weights, biases)
    return _like(_run_forward(x.detach().contiguous(), w, b, dil, keep=False)[0], x)
