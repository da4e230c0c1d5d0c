"""Provenance and atomic writes: every stage output records how it was made."""

from __future__ import annotations

import atexit
import glob
import json
import os
import shutil
import platform
import re
import secrets
import stat
import subprocess
import sys
import tempfile
import threading
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

from ohpl import threads

_PACKAGES = ("ohpl", "torch", "numpy", "pybullet", "gymnasium", "opencv-python-headless", "airo-models")


def git_commit() -> str:
    """The commit of the checkout that holds this package ('unknown' outside git)."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent,
            capture_output=True, text=True, timeout=10, check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], cwd=Path(__file__).resolve().parent,
            capture_output=True, text=True, timeout=10,
        ).stdout.strip()
        return out + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def package_versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for name in _PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "absent"
    return versions


SECTIONS = {"dynamic_filter": None}  # sections that the modules above fill in when loaded: name -> () -> dict


def add_section(name: str, describe) -> None:
    """Record ``describe()`` under ``name`` in every later ``provenance()``: a module above this one
    (``ohpl.proxy.network``: the dynamic filter's build) says what it knows without being imported."""
    SECTIONS[name] = describe


def provenance(params: dict | None = None, renderer: str | None = None) -> dict:
    """Parameters, git commit, package versions, renderer, PyTorch's thread count, the sections
    added by loaded modules (the dynamic filter's implementation, once a network is loaded) and time
    of a stage output. Training with another thread count sums in another order and, over hundreds
    of episodes, gives another agent: the same seed gives the same numbers for the same count."""
    torch = sys.modules.get("torch")  # not imported for torch-free outputs (captures)
    return {
        "params": params or {},
        "git_commit": git_commit(),
        "versions": package_versions(),
        "renderer": renderer,
        "torch_threads": torch.get_num_threads() if torch else None,
        "thread_policy": threads.policy(),
        **{name: describe() if describe else None for name, describe in SECTIONS.items()},
        "host": platform.node(),
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }


TEMP_SUFFIX = ".ohpl.tmp"  # ignored by git (.gitignore)
_TEMP_NAME = re.compile(r"^\.(?P<name>.+)\.(?P<pid>[0-9]+)-[0-9a-f]{8}" + re.escape(TEMP_SUFFIX) + "$")


def atomic_write(path: str | os.PathLike, write) -> Path:
    """Call ``write(tmp_path)`` then rename onto ``path``: readers never see a half file.

    The temp file ``.<name>.<pid>-<random>.ohpl.tmp`` is created with the mode the umask gives;
    those a killed writer left for the same ``path`` (their PID no longer running) are removed first.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_temps(path)
    while True:
        tmp = path.with_name(f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}{TEMP_SUFFIX}")
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            break
        except FileExistsError:
            continue
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def clean_stale_temps(path: str | os.PathLike) -> list[Path]:
    """Remove the temp files of interrupted ``atomic_write``s of ``path`` whose writer is gone."""
    path = Path(path)
    removed = []
    for tmp in path.parent.glob(f".{glob.escape(path.name)}.*{TEMP_SUFFIX}"):
        match = _TEMP_NAME.match(tmp.name)
        if match and match["name"] == path.name and not _running(int(match["pid"])):
            tmp.unlink(missing_ok=True)
            removed.append(tmp)
    return removed


def _running(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # exists, owned by someone else
        return True
    return True


def check_writable_dir(folder: str | os.PathLike, what: str = "--out") -> Path:
    """Make ``folder`` if needed and prove it writable with a test file, or raise ValueError."""
    folder = Path(folder).expanduser()
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{what} {folder} is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as err:
        raise ValueError(f"cannot write into {folder} ({err.strerror or err}): pick another {what}") from None
    return folder


def cache_root() -> Path:
    """``$OHPL_CACHE_DIR``, else ``$XDG_CACHE_HOME/ohpl``, else ``~/.cache/ohpl``."""
    if os.environ.get("OHPL_CACHE_DIR"):
        return Path(os.environ["OHPL_CACHE_DIR"]).expanduser()
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache").expanduser() / "ohpl"


def private_dir(folder: str | os.PathLike) -> Path:
    """``folder`` made with mode 0700 if missing; refused (ValueError) unless it is a real folder
    of this user that nobody else can write into."""
    folder = Path(folder)
    try:
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        info = folder.lstat()
    except OSError as err:
        raise ValueError(f"cannot make the private folder {folder}: {err.strerror or err}") from None
    if not stat.S_ISDIR(info.st_mode):
        raise ValueError(f"{folder} is not a folder (a link or a file): refused as a private folder")
    if info.st_uid != os.geteuid():
        raise ValueError(f"{folder} belongs to another user (uid {info.st_uid}): refused as a private folder")
    if info.st_mode & 0o022:
        raise ValueError(f"{folder} is writable by others (mode {stat.S_IMODE(info.st_mode):o}): "
                         f"refused as a private folder")
    return folder


def user_cache(name: str) -> Path:
    """The private folder ``cache_root()/name``; where that cannot be had, a fresh private temp
    folder of this process (``tempfile.mkdtemp``), never a fixed shared path."""
    try:
        return private_dir(cache_root() / name)
    except ValueError:
        return _process_temp(name)


def neutral_dir() -> Path:
    """An empty private folder of this process (removed at exit): the working directory of the
    code the study starts (notebook kernels, Ray drivers), so that nothing imports from a run folder
    or from the directory the user is in."""
    return _process_temp("cwd")


_process_temps: dict[str, Path] = {}
_process_temps_lock = threading.Lock()  # stages side by side start their kernels from threads


def _process_temp(name: str) -> Path:
    with _process_temps_lock:
        if name not in _process_temps:
            _process_temps[name] = Path(tempfile.mkdtemp(prefix=f"ohpl-{name}-"))
            atexit.register(shutil.rmtree, _process_temps[name], ignore_errors=True)
        return _process_temps[name]


def write_text(path, text: str) -> Path:
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text))


def write_json(path, obj) -> Path:
    return write_text(path, json.dumps(obj, indent=2, default=_json_default) + "\n")


def _json_default(obj):
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")
