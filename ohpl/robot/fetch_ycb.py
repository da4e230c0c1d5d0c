"""``ohpl fetch-ycb``: download the paper's YCB objects (official Google 16k archives) into a folder."""

from __future__ import annotations

import gzip
import hashlib
import http.client
import os
import shlex
import shutil
import sys
import tarfile
import tempfile
import urllib.error
import urllib.parse
import urllib.request
import zlib
from pathlib import Path, PurePosixPath

from tqdm import tqdm

from ohpl.provenance.manifest import check_writable_dir
from ohpl.robot.objects import ENV_VAR, PAPER_OBJECTS

DEFAULT_BASE_URL = "https://ycb-benchmarks.s3.amazonaws.com/data/google/"
# SHA-256 of official archives, checked when listed; every download prints its digest to pin here.
ARCHIVE_SHA256: dict[str, str] = {}
MAX_DOWNLOAD_BYTES = 1 << 30  # the 16k archives are tens of MB
MAX_UNPACKED_BYTES = 2 << 30
MAX_MEMBERS = 1000  # an object's archive holds about ten files
TIMEOUT_S = 60.0  # a read that waits longer is a stalled download


def fetch_ycb(dest, objects=None, base_url=DEFAULT_BASE_URL, progress=True) -> list[Path]:
    """Download and unpack ``<id>_google_16k.tgz`` for each object (short name or YCB id).

    Objects already unpacked in ``dest`` are skipped. Returns the object folders, ``dest/<id>``.
    An archive is used only when complete (its Content-Length reached, its SHA-256 the one in
    ``ARCHIVE_SHA256`` where listed) and holds regular files and folders under ``<id>/`` alone.
    """
    ids = [_ycb_id(name) for name in (objects or PAPER_OBJECTS)]
    dest = check_writable_dir(dest, "--dest")
    _check_url(base_url)
    folders = []
    for ycb_id in ids:
        folder = dest / ycb_id
        if (folder / "google_16k" / "textured.obj").is_file():
            print(f"{ycb_id}: present, skipped")
        else:
            archive = _download(f"{base_url.rstrip('/')}/{ycb_id}_google_16k.tgz", dest, progress)
            try:
                _check_digest(archive, ycb_id)
                _extract(archive, dest, ycb_id)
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
    cmd.add_argument("--base-url", default=DEFAULT_BASE_URL, help=f"folder that holds the .tgz files (default {DEFAULT_BASE_URL})")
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


def _check_url(base_url: str) -> None:
    url = urllib.parse.urlsplit(base_url)
    if url.scheme not in ("https", "http", "file"):
        raise ValueError(f"--base-url must be an https:// (or http://, file://) URL, got {base_url!r}")
    if url.scheme == "http" and url.hostname not in ("127.0.0.1", "localhost", "::1"):
        print(f"ohpl: warning: {base_url} is plain http: archives without a pinned SHA-256 are not "
              f"authenticated", file=sys.stderr)


def _check_digest(archive: Path, ycb_id: str) -> None:
    digest = hashlib.sha256()
    with open(archive, "rb") as f:
        while chunk := f.read(1 << 20):
            digest.update(chunk)
    expected = ARCHIVE_SHA256.get(ycb_id)
    if expected and digest.hexdigest() != expected:
        raise ValueError(f"{archive.name}: SHA-256 {digest.hexdigest()} is not the official {expected}; refused")
    print(f"{archive.name}: sha256 {digest.hexdigest()}" + (" (verified)" if expected else ""))


def _download(url: str, dest: Path, progress: bool) -> Path:
    """Fetch ``url`` into ``dest`` through a temporary file renamed only once complete; a finished
    download is reused."""
    target = dest / url.rsplit("/", 1)[1]
    if target.is_file():
        return target
    fd, tmp = tempfile.mkstemp(dir=dest, prefix=f".{target.name}.", suffix=".part")
    try:
        with os.fdopen(fd, "wb") as out, urllib.request.urlopen(url, timeout=TIMEOUT_S) as response:
            total = int(response.headers.get("Content-Length") or 0) or None
            if (total or 0) > MAX_DOWNLOAD_BYTES:
                raise ValueError(f"{url} is {total} bytes, over the {MAX_DOWNLOAD_BYTES} byte limit; refused")
            got = 0
            with tqdm(total=total, unit="B", unit_scale=True, desc=target.name, disable=not progress) as bar:
                while chunk := response.read(1 << 20):
                    got += len(chunk)
                    if got > MAX_DOWNLOAD_BYTES:
                        raise ValueError(f"{url} exceeds the {MAX_DOWNLOAD_BYTES} byte limit; refused")
                    out.write(chunk)
                    bar.update(len(chunk))
            if total is not None and got != total:
                raise ValueError(f"download of {url} truncated: {got} of {total} bytes; run fetch-ycb again")
        os.replace(tmp, target)
    except urllib.error.URLError as error:
        reason = getattr(error, "reason", error)
        if isinstance(reason, TimeoutError):
            raise ValueError(f"download of {url} stalled (no data for {TIMEOUT_S:g} s); run fetch-ycb again") from None
        raise ValueError(f"could not download {url}: {reason}; check --base-url") from None
    except TimeoutError:
        raise ValueError(f"download of {url} stalled (no data for {TIMEOUT_S:g} s); run fetch-ycb again") from None
    except (http.client.HTTPException, ConnectionError) as error:
        raise ValueError(f"download of {url} broke off ({type(error).__name__}); run fetch-ycb again") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


def _extract(archive: Path, dest: Path, ycb_id: str) -> None:
    """Unpack ``archive`` into ``dest/<ycb_id>`` after checking every member; on a bad member,
    unpack nothing. Only regular files and folders under ``<ycb_id>/`` are written, at most
    ``MAX_MEMBERS`` of them and ``MAX_UNPACKED_BYTES`` in all, by this code (no tarfile extraction: no link is ever made)."""
    # Unpack beside dest, then move in by renames, so no half object is ever "present".
    with tempfile.TemporaryDirectory(dir=dest, prefix=".extract-") as tmp:
        root = Path(tmp).resolve()
        try:
            with tarfile.open(archive) as tar:
                total = 0
                for count, member in enumerate(tar, 1):  # headers one by one: a bomb is refused before it is inflated
                    if count > MAX_MEMBERS:
                        raise ValueError(f"{archive.name} holds over {MAX_MEMBERS} members; refused, nothing extracted")
                    _check_member(member, archive, ycb_id)
                    total += member.size
                    if total > MAX_UNPACKED_BYTES:
                        raise ValueError(f"{archive.name} unpacks to over {MAX_UNPACKED_BYTES} bytes; refused")
                    _write_member(tar, member, root)
            if not (root / ycb_id / "google_16k" / "textured.obj").is_file():
                raise ValueError(f"{archive.name} holds no {ycb_id}/google_16k/textured.obj; nothing extracted")
            _merge(root / ycb_id, dest / ycb_id)
        except (tarfile.TarError, EOFError, zlib.error, gzip.BadGzipFile) as error:
            raise ValueError(f"{archive.name} is not a valid archive (truncated or corrupt: {error}); "
                             f"nothing extracted") from None
        except OSError as error:
            raise ValueError(f"cannot unpack {archive.name} into {dest}: {error.strerror or error}") from None


def _write_member(tar: tarfile.TarFile, member: tarfile.TarInfo, root: Path) -> None:
    path = root.joinpath(*PurePosixPath(member.name).parts)
    if not path.resolve().is_relative_to(root):  # a folder made earlier cannot be a link, but check
        raise ValueError(f"member {member.name!r} resolves outside the destination")
    if member.isdir():
        path.mkdir(parents=True, exist_ok=True)
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o666)
    with os.fdopen(fd, "wb") as out, tar.extractfile(member) as data:
        shutil.copyfileobj(data, out)


def _merge(src: Path, dst: Path) -> None:
    """Move the entries of ``src`` into ``dst``, keeping what ``dst`` holds already."""
    if dst.is_symlink():
        raise ValueError(f"{dst} is a symbolic link: refusing to unpack into it")
    if not dst.is_dir():
        os.replace(src, dst)
        return
    for entry in src.iterdir():
        if entry.is_dir():
            _merge(entry, dst / entry.name)
        else:
            os.replace(entry, dst / entry.name)


def _check_member(member: tarfile.TarInfo, archive: Path, ycb_id: str) -> None:
    def refuse(why: str):
        raise ValueError(f"{archive.name}: refusing member {member.name!r} ({why}); nothing extracted")

    name = PurePosixPath(member.name)
    if name.is_absolute() or member.name.startswith("\\"):
        refuse("absolute path")
    if ".." in name.parts:
        refuse("path with '..'")
    if member.issym() or member.islnk():
        refuse("a link: YCB archives hold none")
    if not (member.isfile() or member.isdir()):
        refuse("device, fifo or other special file")
    if name.parts[:1] != (ycb_id,) or (member.isfile() and len(name.parts) < 2):
        refuse(f"outside the object's folder {ycb_id}/")
