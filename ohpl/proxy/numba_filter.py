"""The dynamic filter compiled by Numba: the path where no C compiler builds ``filter_kernel.c``.

Numba ships its own LLVM (the llvmlite wheel), so this needs no compiler on the machine. Its loops
run over image rows in NCHW planes padded by the largest dilation, which LLVM vectorises for the
host CPU, with fused multiply-adds and reassociated sums (``fastmath``): the same numbers on the
same machine, other rounding than the C kernel and PyTorch's convs (the same seed trains another
agent). Numba is imported and the loops compiled on first use (a few seconds; cached beside this
file), so a machine where the C kernel builds never loads it. One thread.

``dynamic_filter(x, params)`` is ``DynamicFilter``'s math, as ``fused_filter.dynamic_filter``.
"""

from __future__ import annotations

import functools
import threading
from types import SimpleNamespace

import numpy as np
import torch
from torch.nn import functional as F

from ohpl.proxy.fused_filter import FILTER_DILATIONS
from ohpl.proxy.strided_grad import strided_conv_backward

PAD = max(FILTER_DILATIONS)
N_PARAMS = len(FILTER_DILATIONS) * (81 + 3) + 9 + 3
FAST = {"contract", "reassoc", "nsz", "arcp"}


def _conv_relu(inp, w, b, d, out):
    """out's interior = relu(conv3x3(inp, w, b, dilation d)); inp and out padded by PAD (zeros)."""
    n_img, h, wd = inp.shape[0], inp.shape[2] - 2 * PAD, inp.shape[3] - 2 * PAD
    acc = np.empty((3, wd), np.float32)
    a0, a1, a2 = acc[0], acc[1], acc[2]
    left, mid, right = np.uintp(PAD - d), np.uintp(PAD), np.uintp(PAD + d)
    for n in range(n_img):
        for y in range(h):
            for o in range(3):
                acc[o, :] = b[o]
            for c in range(3):
                for ky in range(3):
                    src = inp[n, c, PAD + y + (ky - 1) * d]
                    w00, w01, w02 = w[0, c, ky, 0], w[0, c, ky, 1], w[0, c, ky, 2]
                    w10, w11, w12 = w[1, c, ky, 0], w[1, c, ky, 1], w[1, c, ky, 2]
                    w20, w21, w22 = w[2, c, ky, 0], w[2, c, ky, 1], w[2, c, ky, 2]
                    for x in range(np.uintp(wd)):
                        lv, mv, rv = src[left + x], src[mid + x], src[right + x]
                        a0[x] += w00 * lv + w01 * mv + w02 * rv
                        a1[x] += w10 * lv + w11 * mv + w12 * rv
                        a2[x] += w20 * lv + w21 * mv + w22 * rv
            for o in range(3):
                row = out[n, o, PAD + y]
                for x in range(wd):
                    row[PAD + x] = max(acc[o, x], np.float32(0.0))


def _conv_relu_backward(inp, w, d, act, grad_act, grad_in, grad_w, grad_b, need_in):
    """Accumulates the gradients of ``_conv_relu`` from grad_act (the gradient of its output's
    interior): into grad_w, grad_b, and (need_in) grad_in's padded planes."""
    n_img, h, wd = inp.shape[0], inp.shape[2] - 2 * PAD, inp.shape[3] - 2 * PAD
    gz = np.empty((3, wd), np.float32)
    g0, g1, g2 = gz[0], gz[1], gz[2]
    sums_w = np.zeros((3, 3, 3, 3), np.float64)
    sums_b = np.zeros(3, np.float64)
    offsets = (np.uintp(PAD - d), np.uintp(PAD), np.uintp(PAD + d))
    for n in range(n_img):
        for y in range(h):
            for o in range(3):
                a, g = act[n, o, PAD + y], grad_act[n, o, PAD + y]
                s = np.float32(0.0)
                for x in range(wd):
                    v = g[PAD + x] if a[PAD + x] > 0 else np.float32(0.0)
                    gz[o, x] = v
                    s += v
                sums_b[o] += s
            for c in range(3):
                for ky in range(3):
                    yy = PAD + y + (ky - 1) * d
                    src = inp[n, c, yy]
                    s00 = s01 = s02 = s10 = s11 = s12 = s20 = s21 = s22 = np.float32(0.0)
                    for x in range(np.uintp(wd)):
                        lv, mv, rv = src[offsets[0] + x], src[offsets[1] + x], src[offsets[2] + x]
                        s00 += g0[x] * lv
                        s01 += g0[x] * mv
                        s02 += g0[x] * rv
                        s10 += g1[x] * lv
                        s11 += g1[x] * mv
                        s12 += g1[x] * rv
                        s20 += g2[x] * lv
                        s21 += g2[x] * mv
                        s22 += g2[x] * rv
                    sums_w[0, c, ky, 0] += s00
                    sums_w[0, c, ky, 1] += s01
                    sums_w[0, c, ky, 2] += s02
                    sums_w[1, c, ky, 0] += s10
                    sums_w[1, c, ky, 1] += s11
                    sums_w[1, c, ky, 2] += s12
                    sums_w[2, c, ky, 0] += s20
                    sums_w[2, c, ky, 1] += s21
                    sums_w[2, c, ky, 2] += s22
                    if need_in:
                        dst = grad_in[n, c, yy]
                        for kx in range(3):
                            off, v0, v1, v2 = offsets[kx], w[0, c, ky, kx], w[1, c, ky, kx], w[2, c, ky, kx]
                            for x in range(np.uintp(wd)):
                                dst[off + x] += v0 * g0[x] + v1 * g1[x] + v2 * g2[x]
    grad_w += sums_w.astype(np.float32)
    grad_b += sums_b.astype(np.float32)


def _mix(hp, wo, bo, z):
    """z = wo . h + bo (the 1x1 conv) from h padded by PAD."""
    n_img, h, wd = z.shape[0], z.shape[2], z.shape[3]
    for n in range(n_img):
        for o in range(3):
            w0, w1, w2, b = wo[o, 0], wo[o, 1], wo[o, 2], bo[o]
            for r in range(h):
                h0, h1, h2, row = hp[n, 0, PAD + r], hp[n, 1, PAD + r], hp[n, 2, PAD + r], z[n, o, r]
                for x in range(wd):
                    row[x] = w0 * h0[PAD + x] + w1 * h1[PAD + x] + w2 * h2[PAD + x] + b


def _attend_backward(xp, hp, wo, att, grad_y, grad_h, grad_wo, grad_bo, grad_x, need_x):
    """The gradients of ``_attend``: into grad_wo, grad_bo, grad_h's interior (set) and (need_x) grad_x."""
    n_img, h, wd = att.shape[0], att.shape[2], att.shape[3]
    gs = np.empty((3, wd), np.float32)
    sums_w = np.zeros((3, 3), np.float64)
    sums_b = np.zeros(3, np.float64)
    for n in range(n_img):
        for r in range(h):
            for o in range(3):
                s = np.float32(0.0)
                for x in range(wd):
                    a, g = att[n, o, r, x], grad_y[n, o, r, x]
                    v = g * xp[n, o, PAD + r, PAD + x] * a * (np.float32(1.0) - a)
                    gs[o, x] = v
                    s += v
                    if need_x:
                        grad_x[n, o, r, x] = g * a
                sums_b[o] += s
            for c in range(3):
                hr, dst = hp[n, c, PAD + r], grad_h[n, c, PAD + r]
                s0 = s1 = s2 = np.float32(0.0)
                for x in range(wd):
                    hv = hr[PAD + x]
                    s0 += gs[0, x] * hv
                    s1 += gs[1, x] * hv
                    s2 += gs[2, x] * hv
                    dst[PAD + x] = wo[0, c] * gs[0, x] + wo[1, c] * gs[1, x] + wo[2, c] * gs[2, x]
                sums_w[0, c] += s0
                sums_w[1, c] += s1
                sums_w[2, c] += s2
    grad_wo += sums_w.astype(np.float32)
    grad_bo += sums_b.astype(np.float32)


def _unshuffle(blocks, f, out):
    """out (zeros) = pixel_shuffle(blocks, f) where the blocks reach: conv1's input gradient as an image."""
    n_img, bh, bw = blocks.shape[0], blocks.shape[2], blocks.shape[3]
    for n in range(n_img):
        for c in range(3):
            for r in range(bh * f):
                row = out[n, c, r]
                for px in range(f):
                    src = blocks[n, c * f * f + (r % f) * f + px, r // f]
                    for bx in range(bw):
                        row[bx * f + px] = src[bx]


def _split(params: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray, np.ndarray]:
    """The flat parameters (module order: each conv's weight then bias, then the 1x1 conv's) as views."""
    weights, biases, i = [], [], 0
    for _ in FILTER_DILATIONS:
        weights.append(params[i:i + 81].reshape(3, 3, 3, 3))
        biases.append(params[i + 81:i + 84])
        i += 84
    return weights, biases, params[i:i + 9].reshape(3, 3), params[i + 9:i + 12]


_free: dict[str, list[np.ndarray]] = {"planes": [], "gradients": []}  # buffers of finished passes, reused
_free_lock = threading.Lock()  # (fresh pages are slow)


class _Buffers(list):
    """Padded (N, 3, H + 2 PAD, W + 2 PAD) buffers taken from ``_free[kind]`` and given back when
    this list is freed: a forward's are held by its graph (so ``retain_graph`` keeps them). The
    "planes" kind has zero borders (only interiors are written), "gradients" any."""

    def __init__(self, kind: str):
        super().__init__()
        self.kind = kind

    def take(self, shape: tuple[int, int, int, int], zero: bool = False) -> np.ndarray:
        padded = (*shape[:2], shape[2] + 2 * PAD, shape[3] + 2 * PAD)
        with _free_lock:
            free = _free[self.kind]
            fits = [i for i, a in enumerate(free) if a.shape == padded]
            buffer = free.pop(fits[-1]) if fits else None
        if buffer is None:
            buffer = np.zeros(padded, np.float32)
        elif zero:
            buffer.fill(0.0)
        self.append(buffer)
        return buffer

    def __del__(self):
        with _free_lock:
            free = _free[self.kind]
            free.extend(self[:max(0, 12 - len(free))])


def _forward(x: torch.Tensor, params: torch.Tensor):
    """(y, the planes the backward reads: padded x, the four padded activations; the attention)."""
    weights, biases, wo, bo = _split(params.detach().numpy())
    planes = _Buffers("planes")
    planes.take(x.shape)[:, :, PAD:-PAD, PAD:-PAD] = x.detach().numpy()
    for w, b, d in zip(weights, biases, FILTER_DILATIONS):
        _loops().conv_relu(planes[-1], w, b, d, planes.take(x.shape))
    z = np.empty(x.shape, np.float32)
    _loops().mix(planes[-1], wo, bo, z)
    att = torch.sigmoid_(torch.from_numpy(z))  # PyTorch's vectorised exp: Numba's is scalar
    return x * att, planes, att.numpy()


def _backward(ctx, params: torch.Tensor, grad_y: np.ndarray):
    """(dL/dx or None, dL/dparams) from dL/dy (NCHW)."""
    weights, _, wo, _ = _split(params.detach().numpy())
    grads = np.zeros(N_PARAMS, np.float32)
    grad_weights, grad_biases, grad_wo, grad_bo = _split(grads)
    planes, need_x = ctx.planes, ctx.needs_input_grad[0]
    grad_x = np.empty(ctx.att.shape, np.float32) if need_x else np.empty((1, 1, 1, 1), np.float32)
    temporary = _Buffers("gradients")
    grad = temporary.take(ctx.att.shape)
    _loops().attend_backward(planes[0], planes[-1], wo, ctx.att, grad_y, grad, grad_wo, grad_bo, grad_x, need_x)
    for i in reversed(range(len(FILTER_DILATIONS))):
        need_in = i > 0 or need_x
        grad_in = temporary.take(ctx.att.shape, zero=True) if need_in else grad
        _loops().conv_relu_backward(planes[i], weights[i], FILTER_DILATIONS[i], planes[i + 1], grad, grad_in,
                            grad_weights[i], grad_biases[i], need_in)
        grad = grad_in
    if need_x:  # the product's own term plus the attention's
        grad_x += grad[:, :, PAD:-PAD, PAD:-PAD]
    return (torch.from_numpy(grad_x) if need_x else None), torch.from_numpy(grads)


class _Filter(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, params):
        y, ctx.planes, ctx.att = _forward(x, params)
        ctx.save_for_backward(params)
        return y

    @staticmethod
    def backward(ctx, grad_y):
        (params,) = ctx.saved_tensors
        return _backward(ctx, params, grad_y.contiguous().numpy())


class _FilterConv(torch.autograd.Function):
    """The filter, then conv1 (kernel r * stride s, bias): conv1's input gradient comes from
    ``ohpl.proxy.strided_grad`` as s x s blocks, laid out as an image by ``_unshuffle``."""

    @staticmethod
    def forward(ctx, x, params, weight, bias, stride):
        y, ctx.planes, ctx.att = _forward(x, params)
        ctx.save_for_backward(params, y, weight)
        ctx.stride = stride
        return F.conv2d(y, weight, bias, stride=stride)

    @staticmethod
    def backward(ctx, grad_z):
        params, y, weight = ctx.saved_tensors
        needs = ctx.needs_input_grad
        blocks, grad_w, grad_b = strided_conv_backward(grad_z, y, weight, ctx.stride, (needs[0] or needs[1], *needs[2:4]))
        if blocks is None:
            return None, None, grad_w, grad_b, None
        grad_y = np.zeros(ctx.att.shape, np.float32)
        _loops().unshuffle(blocks.contiguous().numpy(), ctx.stride, grad_y)
        return *_backward(ctx, params, grad_y), grad_w, grad_b, None


@functools.lru_cache(maxsize=None)
def _numba():
    """Numba, or the one-line reason it is not importable."""
    try:
        import numba  # deferred: about 0.4 s to import, and only a machine without the C kernel needs it
    except ImportError as e:
        return f"Numba is not importable ({e})"
    return numba


@functools.lru_cache(maxsize=None)
def _loops() -> SimpleNamespace:
    """The loops above compiled by Numba (each on its first call)."""
    jit = functools.partial(_numba().njit, fastmath=FAST, cache=True, boundscheck=False, nogil=True)
    return SimpleNamespace(**{f.__name__.lstrip("_"): jit(f) for f in (_conv_relu, _conv_relu_backward, _mix,
                                                                       _attend_backward, _unshuffle)})


def available() -> tuple[bool, str]:
    numba = _numba()
    return (False, numba) if isinstance(numba, str) else (True, "")


def build_info() -> dict:
    """Numba's version and the CPU its LLVM compiles for, or why Numba is not available."""
    numba = _numba()
    if isinstance(numba, str):
        return {"available": False, "reason": numba}
    import llvmlite.binding  # deferred: Numba's own LLVM, loaded with Numba

    return {"available": True, "version": numba.__version__, "llvm_cpu": llvmlite.binding.get_host_cpu_name(),
            "fastmath": sorted(FAST)}


def _check(x: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    if x.dtype != torch.float32 or x.device.type != "cpu" or x.ndim != 4 or x.shape[1] != 3:
        raise ValueError(f"the Numba filter takes float32 (N, 3, H, W) CPU tensors, got {x.dtype} {tuple(x.shape)} on {x.device}")
    if params.numel() != N_PARAMS:
        raise ValueError(f"the Numba filter takes {N_PARAMS} parameters, got {params.numel()}")
    return params.contiguous()


def dynamic_filter(x: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """x * attention(x): x (N, 3, H, W) float32 on the CPU (any memory layout); params: the
    filter's 348 parameters flattened in module order. Returns x's memory layout."""
    params = _check(x, params)
    if torch.is_grad_enabled() and (x.requires_grad or params.requires_grad):
        return _Filter.apply(x, params)
    return _forward(x, params)[0]


def filter_then_conv(x: torch.Tensor, params: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor,
                     stride: int) -> torch.Tensor:
    """``conv2d(dynamic_filter(x, params), weight, bias, stride)`` for a kernel that is a multiple
    of ``stride`` and no padding, with a faster backward."""
    if not torch.is_grad_enabled():
        return F.conv2d(dynamic_filter(x, params), weight, bias, stride=stride)
    return _FilterConv.apply(x, _check(x, params), weight, bias, stride)
