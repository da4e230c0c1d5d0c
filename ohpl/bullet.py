"""pybullet, imported without its banner, and ``quiet()`` for its other C-level chatter."""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys

_libc = ctypes.CDLL(None)


@contextlib.contextmanager
def quiet(fds=(1,)):
    """Silence C-level output on ``fds`` (pybullet's banner, EGL and URDF chatter): JSON stays clean."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(fd) for fd in fds]
    try:
        with open(os.devnull, "w") as devnull:
            for fd in fds:
                os.dup2(devnull.fileno(), fd)
            yield
    finally:
        _libc.fflush(None)  # C stdio buffers written inside the block go to /dev/null too
        for fd, s in zip(fds, saved):
            os.dup2(s, fd)
            os.close(s)


with quiet((1, 2)):  # the banner goes to stderr
    import pybullet as p
    import pybullet_data

__all__ = ["p", "pybullet_data", "quiet"]
