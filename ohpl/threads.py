"""The thread policy: how many threads PyTorch, OpenMP, OpenCV and llvmpipe use in one process.

Default: one thread per process; parallelism comes from running processes side by side (the
study's workers). Two OpenMP threads on two cores meet at a barrier in every op, and when another
process holds one of the cores the waiting thread spins through its time slice: on a 2-core
machine beside one busy process a DQN update took 2-10x longer with two threads than with one.
``OHPL_THREADS`` (or ``threads=``, the CLI's ``--threads``) overrides the count.

The policy holds wherever the package runs: ``import ohpl`` sets the variables the libraries read
when they start (``adopt``), so a notebook's kernel or a script that makes the envs or loads an
agent gets it as the CLI (``apply``) and the study's jobs do; ``OHPL_THREADS`` or ``apply(N)``
after the import overrides it, and provenance records it (``policy``).

``OMP_WAIT_POLICY=PASSIVE`` (unless set) makes waiting OpenMP threads sleep instead of spin: it
matters only for more than one thread, and libgomp reads it once, when PyTorch is first
imported, so ``set_wait_policy`` must run before that (``import ohpl`` calls it).
The count changes the order of floating-point sums: the same seed gives the same agent only for
the same count, which provenance records as ``torch_threads``.
"""

from __future__ import annotations

import os
import sys
import warnings

ENV = "OHPL_THREADS"
DEFAULT = 1
WAIT_POLICY = "PASSIVE"

_policy_before_torch: bool | None = None  # was OMP_WAIT_POLICY set before PyTorch was imported?
_applied: dict = {"threads": None, "source": None, "by": None}  # the policy in force in this process


def configured(threads: int | None = None) -> int:
    """``threads`` if given, else ``$OHPL_THREADS``, else the default (1)."""
    value = threads if threads is not None else os.environ.get(ENV, DEFAULT)
    try:
        n = int(value)
        exact = isinstance(value, str) or float(value) == n
    except (TypeError, ValueError):
        n, exact = 0, False
    if isinstance(value, bool) or not exact or n < 1:
        source = "threads" if threads is not None else f"${ENV}"
        raise ValueError(f"{source} must be a positive integer, got {value!r}")
    return n


def set_wait_policy() -> bool:
    """``OMP_WAIT_POLICY=PASSIVE`` unless set; True if it was set before PyTorch was imported
    (only then does it take effect)."""
    global _policy_before_torch
    if _policy_before_torch is None:
        _policy_before_torch = "OMP_WAIT_POLICY" in os.environ or "torch" not in sys.modules
    os.environ.setdefault("OMP_WAIT_POLICY", WAIT_POLICY)
    return _policy_before_torch


def prepare_environment(threads: int | None = None) -> int:
    """Set the variables read when the libraries start (OpenMP: wait policy and count; llvmpipe:
    ``LP_NUM_THREADS``, read when the EGL renderer loads) without importing any of them."""
    n = configured(threads)
    set_wait_policy()
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "LP_NUM_THREADS"):
        os.environ[name] = str(n)
    return n


def adopt() -> int | None:
    """The policy for whatever imports ``ohpl`` (a notebook's kernel, a script that makes the envs
    or loads an agent), run by ``import ohpl``: the variables that PyTorch, OpenCV and llvmpipe read
    when they start, and the counts of those already started. None when ``$OHPL_THREADS`` is bad
    (``apply`` and the CLI refuse it with one line)."""
    global _applied
    try:
        n = prepare_environment()
    except ValueError:
        return None
    os.environ["OPENCV_FOR_THREADS_NUM"] = str(n)  # read when OpenCV starts
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(n)
    if "cv2" in sys.modules:
        sys.modules["cv2"].setNumThreads(n)
    _applied = {"threads": n, "source": ENV if ENV in os.environ else "default", "by": "import ohpl"}
    return n


def policy() -> dict:
    """What provenance records: the count, where it came from, and what applied it."""
    return dict(_applied)


def apply(threads: int | None = None) -> int:
    """Apply the policy in this process (PyTorch, OpenCV, and llvmpipe for renderers made after
    this call); returns the thread count."""
    n = prepare_environment(threads)
    if n > 1 and not set_wait_policy():
        warnings.warn("PyTorch was imported before OMP_WAIT_POLICY was set: its OpenMP threads spin-wait; "
                      "call ohpl.threads.set_wait_policy() before importing torch", stacklevel=2)
    import cv2  # deferred, as torch: imported after the environment above is set, and not by `import ohpl`
    import torch  # deferred: see cv2

    global _applied
    torch.set_num_threads(n)
    cv2.setNumThreads(n)
    source = "threads=" if threads is not None else ENV if ENV in os.environ else "default"
    _applied = {"threads": n, "source": source, "by": "ohpl.threads.apply"}
    return n
