"""One study per run folder: an exclusive lock on ``<run_dir>/.study/lock``; one ``ohpl train`` per
agent file: a lock on ``<out>.lock``.

The lock is ``fcntl.flock`` on a file that holds the owner's PID: the kernel drops it when the
owner exits or is killed, so a crashed study never leaves a stale lock behind.
"""

from __future__ import annotations

import fcntl
import os
from contextlib import contextmanager
from pathlib import Path


def lock_path(run_dir) -> Path:
    return Path(run_dir) / ".study" / "lock"


def run_lock(run_dir):
    """Hold the run folder's lock for the block; ValueError naming the holder's PID if another
    process holds it."""
    return file_lock(lock_path(run_dir), f"run folder {run_dir}", "another study")


def agent_lock_path(out) -> Path:
    """The lock ``ohpl train`` holds on its agent file ``out`` (``<out>.lock``, ignored by git)."""
    out = Path(out)
    return out.with_name(out.name + ".lock")


@contextmanager
def file_lock(path, what: str, holder_kind: str = "another process"):
    """Hold an exclusive lock on ``path`` for the block; ValueError naming ``what`` and the
    holder's PID if another process holds it."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o666)
    except OSError as err:
        raise ValueError(f"cannot lock {what}: {err.strerror or err}") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            raise ValueError(f"{what} is in use by {holder_kind} (PID {holder})") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        try:
            yield path
        finally:
            os.ftruncate(fd, 0)
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)
