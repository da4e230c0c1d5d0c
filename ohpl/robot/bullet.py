"""pybullet, imported without its banner; ``quiet()`` for its other C-level chatter; ``BulletClient``,
one physics client's view of pybullet."""

from __future__ import annotations

import contextlib
import ctypes
import functools
import inspect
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



class BulletClient:
    """pybullet bound to one physics client, as ``pybullet_utils.bullet_client.BulletClient``:
    ``client.loadURDF(...)`` is ``p.loadURDF(..., physicsClientId=client.id)``. It wraps a client
    that is already connected and never disconnects it (its owner, ``ohpl.robot.sim.Sim``, does)."""

    def __init__(self, client_id: int):
        if isinstance(client_id, bool) or not isinstance(client_id, int) or client_id < 0:
            raise ValueError(f"a physics client id is a non-negative integer, got {client_id!r}")
        self.id = client_id

    def __getattr__(self, name):
        attribute = getattr(p, name)  # constants (p.GEOM_BOX, ...) pass through
        if inspect.isbuiltin(attribute):
            return functools.partial(attribute, physicsClientId=self.id)
        return attribute

    def __repr__(self) -> str:
        return f"BulletClient({self.id})"


__all__ = ["BulletClient", "p", "pybullet_data", "quiet"]
