import argparse
import functools
import http.server
import io
import os
import tarfile
import threading
from pathlib import Path

import pytest

from ohpl.robot import fetch_ycb as fy

SHARED_YCB = Path(os.environ.get("OHPL_YCB_DIR") or Path(__file__).resolve().parents[2] / "shared" / "assets" / "ycb")
needs_ycb = pytest.mark.skipif(not SHARED_YCB.is_dir(), reason=f"no YCB test data at {SHARED_YCB}")


def official_tgz(folder: Path, ycb_id: str) -> Path:
    """``<id>_google_16k.tgz`` as the YCB site serves it, made from the test data."""
    src = SHARED_YCB / ycb_id / "google_16k"
    path = folder / f"{ycb_id}_google_16k.tgz"
    with tarfile.open(path, "w:gz", compresslevel=1) as tar:
        for name in ("textured.obj", "textured_vhacd.stl"):
            tar.add(src / name, f"{ycb_id}/google_16k/{name}")
        tar.add(src / "texture_map.jpg", f"{ycb_id}/google_16k/texture_map.png")
        add_bytes(tar, f"{ycb_id}/google_16k/textured.mtl",
                  (src / "textured.mtl").read_bytes().replace(b"texture_map.jpg", b"texture_map.png"))
    return path


def add_bytes(tar: tarfile.TarFile, name: str, data: bytes, **fields) -> None:
    info = tarfile.TarInfo(name)
    info.size = len(data)
    for key, value in fields.items():
        setattr(info, key, value)
    tar.addfile(info, io.BytesIO(data))


@pytest.fixture
def server(tmp_path):
    """A local HTTP server on 127.0.0.1 serving tmp_path/site; yields (site folder, base URL, requested paths)."""
    site = tmp_path / "site"
    site.mkdir()
    requests = []

    class Handler(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):
            requests.append(self.path)

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(Handler, directory=str(site)))
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield site, f"http://127.0.0.1:{httpd.server_port}/data/google/", requests
    httpd.shutdown()
    httpd.server_close()


@pytest.fixture
def google(server):
    site, url, requests = server
    folder = site / "data" / "google"
    folder.mkdir(parents=True)
    return folder, url, requests


@needs_ycb
def test_fetch_two_objects_then_skip(tmp_path, google):
    folder, url, requests = google
    for ycb_id in ("025_mug", "003_cracker_box"):
        official_tgz(folder, ycb_id)
    dest = tmp_path / "ycb"
    got = fy.fetch_ycb(dest, ["mug", "003_cracker_box"], base_url=url, progress=False)
    assert got == [dest / "025_mug", dest / "003_cracker_box"]
    for path in got:
        files = sorted(f.name for f in (path / "google_16k").iterdir())
        assert files == ["texture_map.png", "textured.mtl", "textured.obj", "textured_vhacd.stl"]
    assert sorted(p.name for p in dest.iterdir()) == ["003_cracker_box", "025_mug"]  # no archives or temp files left
    assert len(requests) == 2

    assert fy.fetch_ycb(dest, ["mug", "cracker"], base_url=url, progress=False) == got
    assert len(requests) == 2  # both present: nothing downloaded


def test_path_traversal_is_refused(tmp_path, google):
    folder, url, _ = google
    with tarfile.open(folder / "025_mug_google_16k.tgz", "w:gz") as tar:
        add_bytes(tar, "025_mug/google_16k/textured.obj", b"v 0 0 0\n")
        add_bytes(tar, "../evil", b"owned")
    dest = tmp_path / "ycb"
    with pytest.raises(ValueError, match=r"refusing member '\.\./evil'"):
        fy.fetch_ycb(dest, ["mug"], base_url=url, progress=False)
    assert not (tmp_path / "evil").exists()
    assert list(dest.iterdir()) == []  # nothing of that archive extracted


@pytest.mark.parametrize("name, fields, why", [
    ("/tmp/evil", {}, "absolute"),
    ("025_mug/link", {"type": tarfile.SYMTYPE, "linkname": "../../evil"}, "a link"),
    ("025_mug/link", {"type": tarfile.SYMTYPE, "linkname": "/etc/passwd"}, "a link"),
    ("025_mug/hard", {"type": tarfile.LNKTYPE, "linkname": "../evil"}, "a link"),
    ("025_mug/dev", {"type": tarfile.CHRTYPE}, "device"),
    ("025_mug/fifo", {"type": tarfile.FIFOTYPE}, "fifo"),
    ("003_cracker_box/google_16k/textured.obj", {}, "outside the object's folder 025_mug/"),
    ("mug.urdf", {}, "outside the object's folder"),
])
def test_bad_members_are_refused(tmp_path, name, fields, why):
    archive = tmp_path / "bad.tgz"
    with tarfile.open(archive, "w:gz") as tar:
        add_bytes(tar, "025_mug/google_16k/textured.obj", b"v 0 0 0\n")
        add_bytes(tar, name, b"", **fields)
    dest = tmp_path / "ycb"
    dest.mkdir()
    with pytest.raises(ValueError, match=why):
        fy._extract(archive, dest, "025_mug")
    assert list(dest.iterdir()) == []


def test_even_a_link_inside_the_object_is_refused(tmp_path):
    archive = tmp_path / "ok.tgz"
    with tarfile.open(archive, "w:gz") as tar:
        add_bytes(tar, "025_mug/google_16k/textured.obj", b"v 0 0 0\n")
        add_bytes(tar, "025_mug/google_16k/alias.obj", b"", type=tarfile.SYMTYPE, linkname="textured.obj")
    with pytest.raises(ValueError, match="a link"):
        fy._extract(archive, tmp_path, "025_mug")
    assert not (tmp_path / "025_mug").exists()


def test_unknown_object_and_missing_archive(tmp_path, google):
    with pytest.raises(ValueError, match=r"unknown YCB object 'banana'; valid: baseball \(055_baseball\)"):
        fy.fetch_ycb(tmp_path, ["mug", "banana"])
    _, url, _ = google
    with pytest.raises(ValueError, match="could not download .*025_mug_google_16k.tgz"):
        fy.fetch_ycb(tmp_path / "ycb", ["mug"], base_url=url, progress=False)
    assert list((tmp_path / "ycb").iterdir()) == []


@needs_ycb
def test_command(tmp_path, google, monkeypatch, capsys):
    folder, url, _ = google
    official_tgz(folder, "013_apple")
    parser = argparse.ArgumentParser()
    fy.add_command(parser.add_subparsers())
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("OHPL_YCB_DIR", raising=False)
    args = parser.parse_args(["fetch-ycb", "--objects", "apple", "--base-url", url])
    assert args.func(args) == 0
    assert (tmp_path / "data" / "ycb" / "013_apple" / "google_16k" / "textured.obj").is_file()
    assert capsys.readouterr().out.strip().endswith(f"export OHPL_YCB_DIR={tmp_path / 'data' / 'ycb'}")
