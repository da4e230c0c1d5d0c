"""``ohpl fetch-ycb``: download the paper's YCB objects (official Google 16k archives) into a folder."""

from __future__ import annotations

import os
import posixpath
import shlex
import tarfile
import tempfile
import urllib.error
import urllib.request
from pathlib import Path, PurePosixPath

from tqdm import tqdm

from ohpl.objects import ENV_VAR, PAPER_OBJECTS

DEFAULT_BASE_URL = "http://ycb-benchmarks.s3-website-us-east-1.amazonaws.com/data/google/"


def fetch_ycb(dest, objects=None, base_url=DEFAULT_BASE_URL, progress=True) -> list[Path]:
    """Download and unpack ``<id>_google_16k.tgz`` for each object (short name or YCB id).

    Objects already unpacked in ``dest`` are skipped. Returns the object folders, ``dest/<id>``.
    """
    ids = [_ycb_id(name) for name in (objects or PAPER_OBJECTS)]
    dest = Path(dest).expanduser()
    dest.mkdir(parents=True, exist_ok=True)
    if not os.access(dest, os.W_OK):
        raise ValueError(f"cannot write into {dest}: pick another folder with --dest")
    folders = []
    for ycb_id in ids:
        folder = dest / ycb_id
        if (folder / "google_16k" / "textured.obj").is_file():
            print(f"{ycb_id}: present, skipped")
        else:
            archive = _download(f"{base_url.rstrip('/')}/{ycb_id}_google_16k.tgz", dest, progress)
            try:
                _extract(archive, dest)
            finally:
                archive.unlink()
        folders.append(folder)
    return folders


def add_command(subparsers) -> None:
    cmd = subparsers.add_parser(
        "fetch-ycb", help="download the YCB objects of the paper",
        description=f"Download the official YCB Google 16k archives and unpack them; then point {ENV_VAR} at DIR.",
    )
    cmd.add_argument("--dest", type=Path, help=f"target folder (default: ${ENV_VAR} if set, else ./data/ycb)")
    cmd.add_argument("--objects", nargs="+", metavar="NAME",
                     help=f"short names or YCB ids (default: all of {', '.join(PAPER_OBJECTS)})")
    cmd.add_argument("--base-url", default=DEFAULT_BASE_URL, help="folder that holds the .tgz files")
    cmd.set_defaults(func=_run)


def _run(args) -> int:
    dest = args.dest or Path(os.environ.get(ENV_VAR) or "data/ycb")
    fetch_ycb(dest, args.objects, args.base_url)
    print(f"export {ENV_VAR}={shlex.quote(str(Path(dest).expanduser().resolve()))}")
    return 0


def _ycb_id(name: str) -> str:
    if name in PAPER_OBJECTS:
        return PAPER_OBJECTS[name]
    if name in PAPER_OBJECTS.values():
        return name
    valid = ", ".join(f"{short} ({ycb_id})" for short, ycb_id in PAPER_OBJECTS.items())
    raise ValueError(f"unknown YCB object {name!r}; valid: {valid}")


def _download(url: str, dest: Path, progress: bool) -> Path:
    """Fetch ``url`` into ``dest`` through a temporary file; a finished download is reused."""
    target = dest / url.rsplit("/", 1)[1]
    if target.is_file():
        return target
    fd, tmp = tempfile.mkstemp(dir=dest, prefix=f".{target.name}.", suffix=".part")
    try:
        with os.fdopen(fd, "wb") as out, urllib.request.urlopen(url, timeout=60) as response:
            total = int(response.headers.get("Content-Length") or 0) or None
            with tqdm(total=total, unit="B", unit_scale=True, desc=target.name, disable=not progress) as bar:
                while chunk := response.read(1 << 20):
                    out.write(chunk)
                    bar.update(len(chunk))
        os.replace(tmp, target)
    except urllib.error.URLError as error:
        raise ValueError(f"could not download {url}: {getattr(error, 'reason', error)}; check --base-url") from error
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


def _extract(archive: Path, dest: Path) -> None:
    """Unpack ``archive`` into ``dest`` after checking every member; on a bad member, unpack nothing."""
    try:
        with tarfile.open(archive) as tar:
            members = tar.getmembers()
            for member in members:
                _check_member(member, archive)
            # Unpack beside dest, then move in by renames, so no half object is ever "present".
            with tempfile.TemporaryDirectory(dir=dest, prefix=".extract-") as tmp:
                tar.extractall(tmp, members=members, filter="data")
                _merge(Path(tmp), dest)
    except tarfile.TarError as error:
        raise ValueError(f"{archive.name} is not a valid archive: {error}") from error


def _merge(src: Path, dst: Path) -> None:
    """Move the entries of ``src`` into ``dst``, keeping what ``dst`` holds already (e.g. other YCB models)."""
    for entry in src.iterdir():
        target = dst / entry.name
        if entry.is_dir() and target.is_dir():
            _merge(entry, target)
        else:
            os.replace(entry, target)


def _check_member(member: tarfile.TarInfo, archive: Path) -> None:
    def refuse(why: str):
        raise ValueError(f"{archive.name}: refusing member {member.name!r} ({why}); nothing extracted")

    name = PurePosixPath(member.name)
    if name.is_absolute() or member.name.startswith("\\"):
        refuse("absolute path")
    if ".." in name.parts:
        refuse("path with '..'")
    if member.isdev():
        refuse("device or fifo")
    if member.issym() or member.islnk():
        # Symlinks resolve from the member's folder, hard links from the archive root.
        base = str(name.parent) if member.issym() else ""
        resolved = posixpath.normpath(posixpath.join(base, member.linkname))
        if posixpath.isabs(member.linkname) or resolved == ".." or resolved.startswith("../"):
            refuse(f"link to {member.linkname!r} outside the destination")
