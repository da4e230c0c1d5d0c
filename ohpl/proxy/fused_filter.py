"""The dynamic filter as one C kernel (``filter_kernel.c``), built on first use with the system's
C compiler (``CC``, default ``cc``; about a second) and cached in the private folder
``<cache>/kernels`` (``ohpl.provenance.manifest.cache_root``), named by a hash of the source, compiler, flags,
dilations and OpenMP runtime. A cached library is loaded only if it is a regular file of this
user that nobody else can write; any build or load failure leaves ``available()`` false with the
reason, and ``ohpl.proxy.network`` falls back with a warning (``ohpl.proxy.numba_filter``).

Builds with fused multiply-add (``x86-64-v3``, ``x86-64-v4``) compute the same bits as each
other, and builds without it (the portable baseline) the same bits as each other: every product-and-add is contracted where the instruction set has FMA
(``-ffp-contract=fast``; about 17 % faster than separate products on AVX2), nothing is
reassociated, and sums over pixels are kept in 16 partial sums whatever the vector width, so
within a group the instruction set changes the speed, never the numbers (the tests compare the
portable build, the levels this CPU runs and the other vector widths' code built for this CPU,
in each group). The two groups differ by float32 rounding, and ``native``, tuned to this CPU, may
differ from both (GCC splits chains of FMAs for AMD's Zen). The source sizes its vectors
and register tiles to the level it is compiled for (``ohpl_filter_target`` says which, in the
provenance). By default the best of a few fixed instruction-set levels the CPU has is used
(``x86-64-v4``: AVX-512; ``x86-64-v3``: AVX2; the compiler's baseline); ``OHPL_KERNEL_MARCH`` picks
one (``portable``, ``native`` or any ``-march`` value), or ``legacy``: the one-seed run's
host-dependent build of its own source (``filter_kernel_legacy.c``), to reproduce the agents it
trained. It is linked to the OpenMP runtime bundled with PyTorch, so it runs on PyTorch's threads.

``dynamic_filter(x, params)`` is ``DynamicFilter``'s math (four dilated 3x3 convs with ReLU, a 1x1
conv, sigmoid, product with x) with its own backward.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import stat
import subprocess
import tempfile
import threading
from pathlib import Path

import torch
from torch.nn import functional as F

from ohpl.provenance import manifest
from ohpl.proxy.strided_grad import strided_conv_backward

SOURCE = Path(__file__).with_name("filter_kernel.c")
LEGACY_SOURCE = Path(__file__).with_name("filter_kernel_legacy.c")
FLAGS = ("-O3", "-fPIC", "-ffp-contract=fast")
MARCH_VAR = "OHPL_KERNEL_MARCH"
_SYMBOLS = ("ohpl_filter_n_params", "ohpl_filter_max_threads", "ohpl_filter_target", "ohpl_filter_scratch",
            "ohpl_filter_forward", "ohpl_filter_backward")


def openmp_runtime() -> Path | None:
    """The OpenMP library bundled with PyTorch (libgomp or libiomp, in torch/lib or torch.libs)."""
    torch_dir = Path(torch.__file__).resolve().parent
    for folder in (torch_dir / "lib", torch_dir.with_name("torch.libs")):
        found = sorted(folder.glob("libgomp*.so*")) + sorted(folder.glob("libiomp*.so*"))
        if found:
            return found[0]
    return None


# -march levels: (name, CPU flags they need, as /proc/cpuinfo spells them), best first.
LEVELS = (("x86-64-v4", ("avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl", "avx2", "fma", "bmi2", "movbe")),
          ("x86-64-v3", ("avx", "avx2", "fma", "bmi1", "bmi2", "f16c", "movbe", "abm")))


FILTER_DILATIONS = (1, 2, 4, 1)  # the dynamic filter's four 3x3 convs, compiled into the kernel
LEGACY = "legacy"  # the build of the committed paper run: -march=native with the compiler's FMA contraction


def build_flags(march: str) -> list[str]:
    """Compiler flags: the fixed ones, ``-march=<march>`` unless ``march`` is "" (the portable
    baseline), and the network's dilations. ``legacy`` is the one-seed run's build (``-O3
    -march=native`` of ``LEGACY_SOURCE``, contraction left to the compiler), whose numbers depend on
    the host CPU: it reproduces, on a CPU like theirs, the agents that build trained."""
    dilations = f"-DOHPL_DILATIONS={','.join(map(str, FILTER_DILATIONS))}"
    if march == LEGACY:
        return ["-O3", "-fPIC", "-march=native", dilations]
    return [*FLAGS, *([f"-march={march}"] if march else []), dilations]


def _host_cpu() -> str:
    """The host CPU's feature flags line."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return os.uname().machine
    return next((line for line in lines if line.startswith(("flags", "Features"))), os.uname().machine)


def marches() -> list[str]:
    """The ``-march`` values to try, best first: ``$OHPL_KERNEL_MARCH`` alone if set, else the
    levels this CPU has, then the portable baseline ("")."""
    chosen = os.environ.get(MARCH_VAR)
    if chosen:
        return ["" if chosen == "portable" else chosen]
    flags = set(_host_cpu().split())
    return [name for name, needs in LEVELS if os.uname().machine == "x86_64" and flags.issuperset(needs)] + [""]


def source(march: str) -> Path:
    return LEGACY_SOURCE if march == LEGACY else SOURCE


def library_path(folder: Path, march: str, extra: tuple[str, ...] = ()) -> Path:
    compiler, flags = os.environ.get("CC", "cc"), [*build_flags(march), *extra]
    host = "" if march in ("", *(name for name, _ in LEVELS)) else _host_cpu()  # e.g. native: this CPU only
    key = "\n".join([compiler, *flags, str(openmp_runtime()), host]).encode()
    return folder / f"filter_kernel-{hashlib.sha256(source(march).read_bytes() + key).hexdigest()[:16]}.so"


def build(folder: Path, march: str, extra: tuple[str, ...] = ()) -> Path:
    """The kernel library in ``folder``, compiled unless already there (raises OSError or
    CalledProcessError); ``extra``: more compiler flags (the tests set the vector width)."""
    compiler, openmp = os.environ.get("CC", "cc"), openmp_runtime()  # no OpenMP: one thread
    path = library_path(folder, march, extra)
    if not path.exists():
        with tempfile.TemporaryDirectory(dir=folder) as tmp:  # build aside, then rename: safe for parallel runs
            obj, built = Path(tmp) / "kernel.o", Path(tmp) / path.name
            omp_compile = ["-fopenmp"] if openmp else []
            omp_link = [str(openmp), f"-Wl,-rpath,{openmp.parent}"] if openmp else []
            for command in ([compiler, *build_flags(march), *extra, *omp_compile, "-c", str(source(march)), "-o", str(obj)],
                            [compiler, "-shared", str(obj), *omp_link, "-o", str(built)]):
                subprocess.run(command, check=True, capture_output=True, text=True)
            built.chmod(0o700)
            os.replace(built, path)
    return path


def load(path: Path) -> ctypes.CDLL | str:
    """The library at ``path`` after checking it (regular file, this user's, writable by nobody
    else) and its symbols, or a one-line reason it was refused."""
    info = path.lstat()
    if not stat.S_ISREG(info.st_mode) or info.st_uid != os.geteuid() or info.st_mode & 0o022:
        return (f"refusing the cached kernel {path}: it must be a regular file of this user that nobody "
                f"else can write (uid {info.st_uid}, mode {stat.S_IMODE(info.st_mode):o})")
    try:
        lib = ctypes.CDLL(str(path))
        for name in _SYMBOLS:
            getattr(lib, name)
    except (OSError, AttributeError) as e:
        return f"cannot load the fused filter kernel {path}: {str(e).splitlines()[0]}"
    ptr, i32 = ctypes.c_void_p, ctypes.c_int
    lib.ohpl_filter_target.restype = ctypes.c_char_p
    lib.ohpl_filter_scratch.argtypes, lib.ohpl_filter_scratch.restype = [i32, i32, i32], ctypes.c_long
    lib.ohpl_legacy = not hasattr(lib, "ohpl_filter_saved")  # LEGACY_SOURCE: recomputes, channels-last grad_y
    if lib.ohpl_legacy:
        lib.ohpl_filter_forward.argtypes = [ptr] * 4 + [i32] * 4
        lib.ohpl_filter_backward.argtypes = [ptr] * 6 + [i32] * 4
    else:
        lib.ohpl_filter_saved.argtypes, lib.ohpl_filter_saved.restype = [i32, i32], ctypes.c_long
        lib.ohpl_filter_forward.argtypes = [ptr] * 5 + [i32] * 4
        lib.ohpl_filter_backward.argtypes = [ptr] * 4 + [i32] * 3 + [ptr] * 4 + [i32] * 4
    return lib


@functools.lru_cache(maxsize=None)
def _library() -> ctypes.CDLL | str:
    """The loaded kernel, or a one-line reason it is not available."""
    compiler = os.environ.get("CC", "cc")
    try:
        folder = manifest.private_dir(manifest.cache_root() / "kernels")
    except ValueError as e:
        return f"cannot use the kernel cache: {e}"
    for march in marches():  # a compiler too old for a level goes on to the next
        try:
            lib = load(build(folder, march))
        except (OSError, subprocess.CalledProcessError) as e:
            detail = (getattr(e, "stderr", None) or str(e)).strip().splitlines()
            reason = f"cannot build the fused filter kernel with {compiler!r}: {detail[-1] if detail else e}"
            continue
        if not isinstance(lib, str):
            lib.ohpl_march = march
        return lib
    return reason


def cpu_model() -> str:
    """The host CPU's model name (``/proc/cpuinfo``), or the machine type."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        lines = []
    names = [line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")]
    return names[0] if names else os.uname().machine


def build_info() -> dict:
    """What the kernel was built for: compiler, flags, the instruction sets, vector width and tile
    the compiler targeted, the OpenMP runtime and the CPU; or why it is not available."""
    lib = _library()
    if isinstance(lib, str):
        return {"available": False, "reason": lib, "cpu": cpu_model()}
    openmp = openmp_runtime()
    return {"available": True, "compiler": os.environ.get("CC", "cc"), "flags": build_flags(lib.ohpl_march),
            "target": lib.ohpl_filter_target().decode(), "openmp": openmp.name if openmp else None, "cpu": cpu_model()}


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


_free_saves: list[torch.Tensor] = []  # buffers of finished backward passes, reused (fresh pages are slow)


class _Saved:
    """A forward's planes for its backward: a buffer taken from ``_free_saves`` and given back
    when the graph that holds it is freed (so ``retain_graph`` keeps it)."""

    def __init__(self, size: int):
        fits = [i for i, t in enumerate(_free_saves) if t.numel() >= size]
        self.buffer = _free_saves.pop(fits[0]) if fits else torch.empty(size)

    def __del__(self):
        if len(_free_saves) < 4:
            _free_saves.append(self.buffer)


def _forward(x: torch.Tensor, params: torch.Tensor, saved: _Saved | None = None) -> torch.Tensor:
    n, c, h, w = x.shape
    lib, threads = _lib(), _threads(n)
    y = torch.empty(n, c, h, w, memory_format=torch.channels_last)  # also the layout conv1 is fastest on
    scratch = _ptr(_scratch(threads, h, w, False))
    if lib.ohpl_legacy:
        lib.ohpl_filter_forward(_ptr(params), _ptr(x), _ptr(y), scratch, n, h, w, threads)
    else:
        lib.ohpl_filter_forward(_ptr(params), _ptr(x), _ptr(y), scratch, saved and _ptr(saved.buffer), n, h, w, threads)
    return y


def _save_planes(x: torch.Tensor) -> _Saved | None:
    """Where a forward that needs its backward saves its planes (None: the backward recomputes them)."""
    n, _, h, w = x.shape
    size = 0 if _lib().ohpl_legacy else n * _lib().ohpl_filter_saved(h, w)
    return _Saved(size) if size else None


def _backward(ctx, x: torch.Tensor, params: torch.Tensor, grad_y: torch.Tensor, f: int = 1):
    """(dL/dx or None, dL/dparams) from dL/dy, or (f > 1) from the f x f blocks of dL/dy."""
    n, c, h, w = x.shape
    threads = _threads(n)
    grad_x = torch.empty(n, c, h, w, memory_format=torch.channels_last) if ctx.needs_input_grad[0] else None
    grad_params = torch.empty(n, params.numel())
    lib, scratch = _lib(), _ptr(_scratch(threads, h, w, True))
    if lib.ohpl_legacy:
        lib.ohpl_filter_backward(_ptr(params), _ptr(x), _ptr(_channels_last(grad_y)), _ptr(grad_x),
                                 _ptr(grad_params), scratch, n, h, w, threads)
    else:  # grad_y in any layout: conv1's input gradient comes as NCHW or as blocks
        strides = (ctypes.c_long * 4)(*grad_y.stride())
        bh, bw = (h, w) if f == 1 else grad_y.shape[2:]
        lib.ohpl_filter_backward(_ptr(params), _ptr(x), _ptr(grad_y), strides, f, bh, bw, _ptr(grad_x),
                                 _ptr(grad_params), scratch, ctx.planes and _ptr(ctx.planes.buffer), n, h, w, threads)
    return grad_x, grad_params.sum(0)


class _Filter(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, params):
        ctx.save_for_backward(x, params)
        ctx.planes = _save_planes(x)
        return _forward(x, params, ctx.planes)

    @staticmethod
    def backward(ctx, grad_y):
        x, params = ctx.saved_tensors
        return _backward(ctx, x, params, grad_y)


class _FilterConv(torch.autograd.Function):
    """The filter, then a conv of kernel r * s and stride s with bias (conv1): its gradients from
    ``ohpl.proxy.strided_grad``, the input gradient's s x s blocks handed to the filter's backward as
    they are, never shuffled into an image."""

    @staticmethod
    def forward(ctx, x, params, weight, bias, stride):
        ctx.planes = _save_planes(x)
        y = _forward(x, params, ctx.planes)
        ctx.save_for_backward(x, params, y, weight)
        ctx.stride = stride
        return F.conv2d(y, weight, bias, stride=stride)

    @staticmethod
    def backward(ctx, grad_z):
        x, params, y, weight = ctx.saved_tensors
        needs = ctx.needs_input_grad
        blocks, grad_w, grad_b = strided_conv_backward(grad_z, y, weight, ctx.stride, (needs[0] or needs[1], *needs[2:4]))
        grad_x, grad_params = (None, None) if blocks is None else _backward(ctx, x, params, blocks, ctx.stride)
        return grad_x, grad_params, grad_w, grad_b, None


def filter_then_conv(x: torch.Tensor, params: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor,
                     stride: int) -> torch.Tensor:
    """``conv2d(dynamic_filter(x, params), weight, bias, stride)`` for a kernel that is a multiple
    of ``stride`` and no padding; the same numbers as the two in turn, with a faster backward."""
    x, params = _check(x, params)
    if _lib().ohpl_legacy or not torch.is_grad_enabled():
        return F.conv2d(dynamic_filter(x, params), weight, bias, stride=stride)
    return _FilterConv.apply(x, params, weight, bias, stride)


def _check(x: torch.Tensor, params: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    if x.dtype != torch.float32 or params.dtype != torch.float32 or x.device.type != "cpu" or x.ndim != 4 or x.shape[1] != 3:
        raise ValueError(f"the fused filter takes float32 (N, 3, H, W) CPU tensors, got {x.dtype} {tuple(x.shape)} on {x.device}")
    if params.numel() != _lib().ohpl_filter_n_params():
        raise ValueError(f"the fused filter takes {_lib().ohpl_filter_n_params()} parameters, got {params.numel()}")
    return _channels_last(x), params.contiguous()


def dynamic_filter(x: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """x * attention(x): x (N, 3, H, W) float32 on the CPU (channels-last memory is fastest);
    params: the filter's 348 parameters flattened in module order. Returns channels-last memory."""
    x, params = _check(x, params)
    if torch.is_grad_enabled() and (x.requires_grad or params.requires_grad):
        return _Filter.apply(x, params)
    return _forward(x.detach(), params.detach())
