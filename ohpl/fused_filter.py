"""The dynamic filter as one C kernel (``filter_kernel.c``), built on first use with the system's
C compiler (``CC``, default ``cc``; about a second) and cached under ``~/.cache/ohpl``
(``OHPL_CACHE_DIR``), keyed by source, compiler, CPU and OpenMP runtime. It is linked to the
OpenMP runtime PyTorch loaded, so it runs on PyTorch's threads (a second pool would fight them).

``dynamic_filter(x, params)`` is ``DynamicFilter``'s math (four dilated 3x3 convs with ReLU, a 1x1
conv, sigmoid, product with x) with its own backward. ``available()`` says whether the kernel could
be built, and if not why; ``ohpl.network`` then falls back to PyTorch's convs with a warning.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import subprocess
import tempfile
import threading
from pathlib import Path

import torch

SOURCE = Path(__file__).with_name("filter_kernel.c")
FLAGS = ["-O3", "-march=native", "-fPIC"]


def _openmp_runtime() -> str | None:
    """The OpenMP library PyTorch loaded (libgomp or libiomp), so that the kernel shares its threads."""
    try:
        maps = Path("/proc/self/maps").read_text().splitlines()
    except OSError:
        return None
    paths = (line.split(maxsplit=5)[-1] for line in maps if line.count(" ") >= 5)
    return next((p for p in paths if Path(p).name.startswith(("libgomp", "libiomp")) and ".so" in p), None)


def _cpu_id() -> str:
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return os.uname().machine
    return next((line for line in lines if line.startswith(("flags", "Features"))), os.uname().machine)


def _cache_dir() -> Path:
    return Path(os.environ.get("OHPL_CACHE_DIR") or Path.home() / ".cache" / "ohpl")


@functools.lru_cache(maxsize=None)
def _library() -> ctypes.CDLL | str:
    """The loaded kernel, or a one-line reason it is not available."""
    compiler = os.environ.get("CC", "cc")
    openmp = _openmp_runtime()  # None: the kernel runs on one thread
    key = "\n".join([compiler, *FLAGS, str(openmp), _cpu_id()]).encode()
    path = _cache_dir() / f"filter_kernel-{hashlib.sha256(SOURCE.read_bytes() + key).hexdigest()[:16]}.so"
    if not path.exists():
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=path.parent) as tmp:  # build aside, then rename: safe for parallel runs
                obj, built = Path(tmp) / "kernel.o", Path(tmp) / path.name
                omp_compile = ["-fopenmp"] if openmp else []
                omp_link = [openmp, f"-Wl,-rpath,{Path(openmp).parent}"] if openmp else []
                for command in ([compiler, *FLAGS, *omp_compile, "-c", str(SOURCE), "-o", str(obj)],
                                [compiler, "-shared", str(obj), *omp_link, "-o", str(built)]):
                    subprocess.run(command, check=True, capture_output=True, text=True)
                os.replace(built, path)
        except (OSError, subprocess.CalledProcessError) as e:
            detail = (getattr(e, "stderr", None) or str(e)).strip().splitlines()
            return f"cannot build the fused filter kernel with {compiler!r}: {detail[-1] if detail else e}"
    try:
        lib = ctypes.CDLL(str(path))
    except OSError as e:
        return f"cannot load the fused filter kernel {path}: {e}"
    ptr, i32 = ctypes.c_void_p, ctypes.c_int
    lib.ohpl_filter_scratch.argtypes, lib.ohpl_filter_scratch.restype = [i32, i32, i32], ctypes.c_long
    lib.ohpl_filter_forward.argtypes = [ptr] * 4 + [i32] * 4
    lib.ohpl_filter_backward.argtypes = [ptr] * 6 + [i32] * 4
    return lib


def available() -> tuple[bool, str]:
    lib = _library()
    return (True, "") if isinstance(lib, ctypes.CDLL) else (False, lib)


def _lib() -> ctypes.CDLL:
    lib = _library()
    if isinstance(lib, str):
        raise RuntimeError(lib)
    return lib


def _threads(n: int) -> int:
    return max(1, min(torch.get_num_threads(), n, _lib().ohpl_filter_max_threads()))


_local = threading.local()


def _scratch(threads: int, h: int, w: int, backward: bool) -> torch.Tensor:
    """Per-thread working memory for one call, reused across calls (fresh pages are slow)."""
    size = threads * _lib().ohpl_filter_scratch(h, w, int(backward))
    buffer = getattr(_local, "scratch", None)
    if buffer is None or buffer.numel() < size:
        buffer = _local.scratch = torch.empty(size)
    return buffer


def _ptr(t: torch.Tensor | None):
    return None if t is None else t.data_ptr()


def _channels_last(t: torch.Tensor) -> torch.Tensor:
    return t.contiguous(memory_format=torch.channels_last)  # a no-op for prepare()'s states


def _forward(x: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    n, c, h, w = x.shape
    threads = _threads(n)
    y = torch.empty(n, c, h, w, memory_format=torch.channels_last)  # also the layout conv1 is fastest on
    _lib().ohpl_filter_forward(_ptr(params), _ptr(x), _ptr(y), _ptr(_scratch(threads, h, w, False)), n, h, w, threads)
    return y


class _Filter(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, params):
        ctx.save_for_backward(x, params)
        return _forward(x, params)

    @staticmethod
    def backward(ctx, grad_y):
        x, params = ctx.saved_tensors
        n, c, h, w = x.shape
        threads = _threads(n)
        grad_y = _channels_last(grad_y)
        grad_x = torch.empty(n, c, h, w, memory_format=torch.channels_last) if ctx.needs_input_grad[0] else None
        grad_params = torch.empty(n, params.numel())
        _lib().ohpl_filter_backward(_ptr(params), _ptr(x), _ptr(grad_y), _ptr(grad_x), _ptr(grad_params),
                                    _ptr(_scratch(threads, h, w, True)), n, h, w, threads)
        return grad_x, grad_params.sum(0)


def dynamic_filter(x: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """x * attention(x): x (N, 3, H, W) float32 on the CPU (channels-last memory is fastest);
    params: the filter's 348 parameters flattened in module order. Returns channels-last memory."""
    if x.dtype != torch.float32 or params.dtype != torch.float32 or x.device.type != "cpu" or x.ndim != 4 or x.shape[1] != 3:
        raise ValueError(f"the fused filter takes float32 (N, 3, H, W) CPU tensors, got {x.dtype} {tuple(x.shape)} on {x.device}")
    if params.numel() != _lib().ohpl_filter_n_params():
        raise ValueError(f"the fused filter takes {_lib().ohpl_filter_n_params()} parameters, got {params.numel()}")
    x, params = _channels_last(x), params.contiguous()
    if torch.is_grad_enabled() and (x.requires_grad or params.requires_grad):
        return _Filter.apply(x, params)
    return _forward(x.detach(), params.detach())
