"""The thread policy: how many threads PyTorch, OpenMP and llvmpipe use in one process."""

from __future__ import annotations

import os

ENV = "OHPL_THREADS"
DEFAULT = 1


def configured(threads: int | None = None) -> int:
    """``threads`` if given, else ``$OHPL_THREADS``, else the default."""
    value = threads if threads is not None else os.environ.get(ENV, DEFAULT)
    try:
        n = int(value)
    except (TypeError, ValueError):
        raise ValueError(f"thread count must be a positive integer, got {value!r}") from None
    if n < 1:
        raise ValueError(f"thread count must be a positive integer, got {value!r}")
    return n


def apply(threads: int | None = None) -> int:
    """Set this process's thread count for PyTorch and llvmpipe; returns it."""
    n = configured(threads)
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    os.environ["LP_NUM_THREADS"] = str(n)
    import torch

    torch.set_num_threads(n)
    return n
