"""One study per run folder: an exclusive lock on ``<run_dir>/.study/lock``.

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


@contextmanager
def run_lock(run_dir):
    """Hold the run folder's lock for the block; ValueError naming the holder's PID if another
    process holds it."""
    path = lock_path(run_dir)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError as err:
        raise ValueError(f"cannot lock run folder {run_dir}: {err.strerror or err}") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            raise ValueError(f"run folder {run_dir} is in use by another study (PID {holder})") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        try:
            yield path
        finally:
            os.ftruncate(fd, 0)
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)
