"""Hostile inputs: crafted archives and servers, planted libraries and files, interrupted writes,
racing studies and malformed files. Everything is made here; servers bind 127.0.0.1 only."""

import http.server
import io
import json
import os
import signal
import subprocess
import sys
import tarfile
import textwrap
import threading
from pathlib import Path

import numpy as np
import pytest
import torch

from ohpl.robot import fetch_ycb as fy
from ohpl.provenance import manifest
from ohpl.proxy import fused_filter
from ohpl.cli import main
from ohpl.proxy.images import check_box, check_image, save_image

REPO = Path(__file__).resolve().parents[1]


def add_bytes(tar: tarfile.TarFile, name: str, data: bytes = b"", **fields) -> None:
    info = tarfile.TarInfo(name)
    info.size = len(data)
    for key, value in fields.items():
        setattr(info, key, value)
    tar.addfile(info, io.BytesIO(data))


def mug_tgz(path: Path, *extra) -> Path:
    """A small valid 025_mug archive plus ``extra`` (name, data, fields) members."""
    with tarfile.open(path, "w:gz") as tar:
        add_bytes(tar, "025_mug/google_16k/textured.obj", b"v 0 0 0\nv 1 1 1\n")
        for name, data, fields in extra:
            add_bytes(tar, name, data, **fields)
    return path


def one_error_line(capsys) -> str:
    """The error line that ends stderr (a progress bar may come before it); no traceback."""
    err = capsys.readouterr().err.strip()
    last = err.splitlines()[-1] if err else ""
    assert last.startswith("ohpl: error: ") and "Traceback" not in err and "ohpl: error" not in err[: -len(last)], err
    return last


# -- a local server with misbehaving routes -----------------------------------------------------

@pytest.fixture
def site():
    """An HTTP server on 127.0.0.1: ``routes[path] = (body, mode)``, mode "ok", "truncate" (sends
    half the body with the full Content-Length) or "stall" (sends headers, then waits)."""
    routes, release = {}, threading.Event()

    class Handler(http.server.BaseHTTPRequestHandler):
        def log_message(self, *args):
            pass

        def do_GET(self):
            if self.path not in routes:
                self.send_error(404)
                return
            body, mode = routes[self.path]
            self.send_response(200)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            if mode == "stall":
                self.wfile.write(body[:10])
                self.wfile.flush()
                release.wait(5)  # bounded: the test releases it on exit
                return
            self.wfile.write(body[: len(body) // 2] if mode == "truncate" else body)

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=httpd.serve_forever, args=(0.05,), daemon=True)
    thread.start()
    try:
        yield routes, f"http://127.0.0.1:{httpd.server_port}/g/"
    finally:
        release.set()
        httpd.shutdown()
        httpd.server_close()
        thread.join(5)


# -- 1. archives that reach outside --dest --------------------------------------------------------

def test_symlink_through_symlink_cannot_write_outside_dest(tmp_path, site):
    """The CVE-2025-4517 pattern: a link whose target passes through another link."""
    routes, url = site
    outside = tmp_path / "outside.txt"
    outside.write_text("safe")
    depth = len((tmp_path / "ycb" / "025_mug").parts)
    archive = mug_tgz(tmp_path / "a.tgz",
                      ("025_mug/d", b"", {"type": tarfile.DIRTYPE}),
                      ("025_mug/d/up", b"", {"type": tarfile.SYMTYPE, "linkname": ".."}),
                      ("025_mug/esc", b"", {"type": tarfile.SYMTYPE, "linkname": "d/up/" + "../" * depth}),
                      (f"025_mug/esc{outside}", b"owned", {}))
    routes["/g/025_mug_google_16k.tgz"] = (archive.read_bytes(), "ok")
    with pytest.raises(ValueError, match="a link: YCB archives hold none"):
        fy.fetch_ycb(tmp_path / "ycb", ["mug"], base_url=url, progress=False)
    assert outside.read_text() == "safe"
    assert list((tmp_path / "ycb").iterdir()) == []


def test_https_by_default_and_a_pinned_digest_is_checked(tmp_path, site, monkeypatch):
    assert fy.DEFAULT_BASE_URL.startswith("https://")
    routes, url = site
    routes["/g/025_mug_google_16k.tgz"] = (mug_tgz(tmp_path / "a.tgz").read_bytes(), "ok")
    monkeypatch.setitem(fy.ARCHIVE_SHA256, "025_mug", "0" * 64)
    with pytest.raises(ValueError, match="is not the official 0000"):
        fy.fetch_ycb(tmp_path / "ycb", ["mug"], base_url=url, progress=False)
    assert list((tmp_path / "ycb").iterdir()) == []


# -- 2. planted kernel libraries ------------------------------------------------------------------

def _evil_library(path: Path, marker: Path, with_symbols: bool = False) -> None:
    """A shared library whose constructor writes ``marker``; optionally with the kernel's symbol names."""
    symbols = "".join(f"int {name}(void) {{ return 0; }}\n" for name in fused_filter._SYMBOLS) if with_symbols else ""
    src = path.with_suffix(".c")
    src.write_text(textwrap.dedent(f"""
        #include <stdio.h>
        __attribute__((constructor)) static void planted(void) {{
          FILE *f = fopen("{marker}", "w"); if (f) {{ fputs("ran", f); fclose(f); }}
        }}
        {symbols}"""))
    subprocess.run([os.environ.get("CC", "cc"), "-shared", "-fPIC", str(src), "-o", str(path)], check=True)
    src.unlink()


@pytest.fixture
def kernel_cache(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    monkeypatch.setenv("OHPL_CACHE_DIR", str(cache))
    fused_filter._library.cache_clear()
    yield cache
    fused_filter._library.cache_clear()


def test_planted_kernel_in_a_shared_cache_never_runs(tmp_path, kernel_cache):
    kernels = kernel_cache / "kernels"
    kernels.mkdir(parents=True)
    kernels.chmod(0o777)  # a world-writable cache folder
    marker = tmp_path / "ran"
    _evil_library(fused_filter.library_path(kernels, fused_filter.marches()[0]), marker, with_symbols=True)
    with pytest.warns(UserWarning, match="writable by others.*falls back to"):
        from ohpl.proxy.network import QNetwork, fallback_impl

        assert QNetwork("full").filter.impl == fallback_impl()
    assert not marker.exists()


@pytest.mark.parametrize("mode, owner, why", [(0o777, None, "nobody else can write"),
                                              (0o700, 12345, "regular file of this user")])
def test_planted_kernel_in_the_private_cache_is_refused(tmp_path, kernel_cache, monkeypatch, mode, owner, why):
    kernels = manifest.private_dir(kernel_cache / "kernels")
    marker = tmp_path / "ran"
    lib = fused_filter.library_path(kernels, fused_filter.marches()[0])
    _evil_library(lib, marker, with_symbols=True)
    lib.chmod(mode)
    if owner is not None:  # the file's owner is not the user running ohpl
        monkeypatch.setattr(os, "geteuid", lambda: owner)
        kernels.chmod(0o700)
        monkeypatch.setattr(manifest, "private_dir", lambda folder: Path(folder))
    ok, reason = fused_filter.available()
    assert not ok and why in reason and not marker.exists()


def test_a_library_without_the_kernel_symbols_falls_back(tmp_path, kernel_cache):
    kernels = manifest.private_dir(kernel_cache / "kernels")
    lib = fused_filter.library_path(kernels, fused_filter.marches()[0])
    _evil_library(lib, tmp_path / "ran")
    lib.chmod(0o700)
    ok, reason = fused_filter.available()
    assert not ok and "cannot load the fused filter kernel" in reason and "undefined symbol" in reason


# -- 3. --gif over an existing file ---------------------------------------------------------------

@pytest.fixture
def small_task(tmp_path):
    image = np.random.default_rng(0).integers(0, 256, (120, 120, 3), dtype=np.uint8)
    save_image(tmp_path / "image.png", image)
    (tmp_path / "target.json").write_text(json.dumps({"x": 40, "y": 40, "w": 40}))
    return tmp_path / "image.png", tmp_path / "target.json"


def test_gif_never_replaces_another_file(tmp_path, small_task, capsys):
    image, target = small_task
    agent = tmp_path / "agent.pt"
    agent.write_bytes(b"precious weights")
    other = tmp_path / "notes.gif"
    other.write_text("not a gif")
    for gif, why in ((agent, "must end in .gif"), (other, "exists and is not a GIF")):
        argv = ["localise", "--policy", "random", "--image", str(image), "--box", str(target), "--trials", "1",
                "--gif", str(gif)]
        assert main(argv) == 2
        assert why in one_error_line(capsys)
    assert agent.read_bytes() == b"precious weights" and other.read_text() == "not a gif"
    gif = tmp_path / "episode.gif"
    for _ in range(2):  # its own output is replaced
        assert main(argv[:-1] + [str(gif)]) == 0
        assert gif.read_bytes()[:6] == b"GIF89a"


# -- 4. truncated, stalled and oversized downloads ------------------------------------------------

def test_truncated_download_is_refused_and_nothing_kept(tmp_path, site):
    routes, url = site
    body = mug_tgz(tmp_path / "a.tgz").read_bytes()
    routes["/g/025_mug_google_16k.tgz"] = (body, "truncate")
    dest = tmp_path / "ycb"
    with pytest.raises(ValueError, match=rf"truncated: {len(body) // 2} of {len(body)} bytes"):
        fy.fetch_ycb(dest, ["mug"], base_url=url, progress=False)
    assert list(dest.iterdir()) == []


@pytest.mark.parametrize("kind", ["tgz", "tar"])
def test_an_archive_cut_short_is_refused(tmp_path, site, kind):
    routes, url = site
    raw = io.BytesIO()
    with tarfile.open(fileobj=raw, mode="w:gz" if kind == "tgz" else "w") as tar:
        add_bytes(tar, "025_mug/google_16k/textured_vhacd.stl", os.urandom(20000))
        add_bytes(tar, "025_mug/google_16k/textured.obj", b"v 0 0 0\n")
    cut = raw.getvalue()[: len(raw.getvalue()) // 3]  # served whole, but itself cut short
    routes["/g/025_mug_google_16k.tgz"] = (cut, "ok")
    with pytest.raises(ValueError, match="(not a valid archive|holds no 025_mug/google_16k/textured.obj)"):
        fy.fetch_ycb(tmp_path / "ycb", ["mug"], base_url=url, progress=False)
    assert list((tmp_path / "ycb").iterdir()) == []


def test_stalled_server_gives_one_line(tmp_path, site, monkeypatch, capsys):
    routes, url = site
    routes["/g/025_mug_google_16k.tgz"] = (b"x" * 1000, "stall")
    monkeypatch.setattr(fy, "TIMEOUT_S", 0.5)
    assert main(["fetch-ycb", "--dest", str(tmp_path / "ycb"), "--objects", "mug", "--base-url", url]) == 2
    assert "stalled" in one_error_line(capsys)
    assert list((tmp_path / "ycb").iterdir()) == []


def test_gzip_bomb_and_oversized_download_are_refused(tmp_path, site, monkeypatch):
    routes, url = site
    bomb = mug_tgz(tmp_path / "bomb.tgz", ("025_mug/google_16k/zeros.bin", bytes(8 << 20), {}))
    assert bomb.stat().st_size < 100_000  # 8 MB of zeros in a few kB
    routes["/g/025_mug_google_16k.tgz"] = (bomb.read_bytes(), "ok")
    monkeypatch.setattr(fy, "MAX_UNPACKED_BYTES", 1 << 20)
    with pytest.raises(ValueError, match="unpacks to over 1048576 bytes"):
        fy.fetch_ycb(tmp_path / "ycb", ["mug"], base_url=url, progress=False)
    monkeypatch.setattr(fy, "MAX_DOWNLOAD_BYTES", 1000)
    with pytest.raises(ValueError, match="over the 1000 byte limit"):
        fy.fetch_ycb(tmp_path / "ycb", ["mug"], base_url=url, progress=False)
    assert list((tmp_path / "ycb").iterdir()) == []


# -- 5. temp files of interrupted atomic writes -------------------------------------------------

def test_a_killed_write_leaves_a_temp_that_the_next_write_removes(tmp_path):
    target = tmp_path / "agent.partial.pt"
    script = ("import os, signal; from ohpl.provenance.manifest import atomic_write\n"
              f"def write(tmp):\n    open(tmp, 'wb').write(b'x' * 1000); os.kill(os.getpid(), signal.SIGKILL)\n"
              f"atomic_write({str(target)!r}, write)\n")
    subprocess.run([sys.executable, "-c", script], env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=60)
    orphans = list(tmp_path.glob(".agent.partial.pt.*.ohpl.tmp"))
    assert len(orphans) == 1 and not target.exists()
    live = tmp_path / f".agent.partial.pt.{os.getpid()}-0123abcd.ohpl.tmp"  # a writer still running
    foreign = tmp_path / ".agent.partial.pt.12345.tmp"  # not this package's pattern
    other = tmp_path / ".other.pt.99999999-0123abcd.ohpl.tmp"  # another file's temp
    for path in (live, foreign, other):
        path.write_text("keep")
    manifest.write_text(target, "done")
    assert target.read_text() == "done" and not orphans[0].exists()
    assert live.exists() and foreign.exists() and other.exists()


def test_temp_files_are_ignored_by_git():
    if not (REPO / ".git").exists():
        pytest.skip("not a git checkout")
    for name in ("notebooks/.a.pt.123-0123abcd.ohpl.tmp", ".manifest.json.9-0123abcd.ohpl.tmp"):
        assert subprocess.run(["git", "-C", str(REPO), "check-ignore", "-q", name]).returncode == 0, name


# -- 6. which filter ran -----------------------------------------------------------------------------

def test_checkpoints_and_provenance_record_the_filter(tmp_path, scene):
    from ohpl.proxy.agent import DQNConfig, load_agent, train

    config = DQNConfig(arch="full", episodes=1, t_max=3, learning_starts=2, batch_size=2)
    train(scene, (150, 130, 80), config, tmp_path / "a.pt", progress=False)
    meta = load_agent(tmp_path / "a.pt").metadata
    from ohpl.proxy.network import fallback_impl

    expected = "fused" if fused_filter.available()[0] else fallback_impl()
    assert meta["filter_impl"] == expected and meta["dynamic_filter"]["impl"] == expected
    kernel = meta["dynamic_filter"]["kernel"]
    if kernel["available"]:
        assert kernel["target"].split()[0] in ("x86-64", "aarch64", "other")
        assert "-ffp-contract=fast" in kernel["flags"]
        assert "-march=native" not in kernel["flags"] or os.environ.get(fused_filter.MARCH_VAR) == "native"


def test_the_fallback_is_recorded(tmp_path, kernel_cache, monkeypatch):
    monkeypatch.setenv("CC", str(tmp_path / "no-cc"))
    info = manifest.provenance()["dynamic_filter"]
    assert info["impl"] == "numba" and not info["kernel"]["available"] and info["numba"]["available"]
    assert "no-cc" in info["kernel"]["reason"]


# -- 7. images larger than the RoI can be ----------------------------------------------------------

def test_images_larger_than_360_are_refused(tmp_path, capsys):
    with pytest.raises(ValueError, match="at most 360x360 pixels .* got 400x361"):
        check_image(np.zeros((361, 400, 3), np.uint8))
    import cv2

    assert check_image(np.zeros((360, 300, 3), np.uint8)).shape == (360, 300, 3)
    big = tmp_path / "big.png"
    cv2.imwrite(str(big), np.zeros((800, 800, 3), np.uint8))
    assert main(["localise", "--policy", "oracle", "--image", str(big), "--box", "0,0,100", "--trials", "1"]) == 2
    assert "at most 360x360" in one_error_line(capsys)


# -- 8. fixed shared temp paths --------------------------------------------------------------------

def test_no_fixed_paths_in_the_shared_temp_folder(tmp_path, monkeypatch):
    from ohpl.robot.arm import build_urdf

    monkeypatch.setattr("tempfile.tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    for name in ("ohpl-robot", "ohpl_urdf", "ohpl-urdf", "ohpl-kernels"):
        (tmp_path / "tmp" / name).write_text("planted")  # a plain file where a folder was expected
    monkeypatch.setenv("OHPL_CACHE_DIR", str(tmp_path / "shared-cache"))
    robot = tmp_path / "shared-cache" / "robot"
    robot.mkdir(parents=True)
    robot.chmod(0o777)  # not private: refused, a per-process temp folder is used instead
    monkeypatch.setattr(manifest, "_process_temps", {})
    urdf, _ = build_urdf()
    (robot / urdf.name).write_text("<robot name='planted'/>")
    again, _ = build_urdf()
    assert again == urdf and robot not in urdf.parents and "planted" not in urdf.read_text()
    assert (urdf.parent.stat().st_mode & 0o077) == 0 and urdf.parent.parent == tmp_path / "tmp"
    (robot.parent / "kernels").mkdir()
    (robot.parent / "kernels").chmod(0o777)  # refused too
    for folder in (manifest.user_cache("robot"), manifest.user_cache("kernels"), manifest.neutral_dir()):
        assert folder.parent == tmp_path / "tmp" and folder.name.startswith("ohpl-") and folder.is_dir()
        assert (folder.stat().st_mode & 0o077) == 0, folder  # fresh private folders of this process
    planted = {f.name: f.read_text() for f in (tmp_path / "tmp").iterdir() if f.is_file()}
    assert planted == dict.fromkeys(("ohpl-robot", "ohpl_urdf", "ohpl-urdf", "ohpl-kernels"), "planted")


# -- 9. one object's archive over another's files ------------------------------------------------

def test_an_archive_cannot_touch_another_objects_files(tmp_path, site):
    routes, url = site
    dest = tmp_path / "ycb"
    cracker = dest / "003_cracker_box" / "google_16k"
    cracker.mkdir(parents=True)
    (cracker / "textured.obj").write_text("cracker")
    archive = mug_tgz(tmp_path / "m.tgz", ("003_cracker_box/google_16k/textured.obj", b"mug", {}),
                      ("mug.urdf", b"<robot/>", {}))
    routes["/g/025_mug_google_16k.tgz"] = (archive.read_bytes(), "ok")
    with pytest.raises(ValueError, match="outside the object's folder 025_mug/"):
        fy.fetch_ycb(dest, ["mug"], base_url=url, progress=False)
    assert (cracker / "textured.obj").read_text() == "cracker"
    assert sorted(p.name for p in dest.iterdir()) == ["003_cracker_box"]


# -- 10. two studies on one run folder -------------------------------------------------------------

_HOLD = ("import sys, time; from ohpl.provenance.runlock import run_lock\n"
         "with run_lock(sys.argv[1]):\n    print('held', flush=True); time.sleep(30)\n")


def test_a_second_study_on_a_run_folder_is_refused_with_the_pid(tmp_path):
    from ohpl.provenance.runlock import run_lock

    env = {**os.environ, "PYTHONPATH": str(REPO)}
    for stop in (signal.SIGTERM, signal.SIGKILL):  # a clean exit and a crash both release the lock
        holder = subprocess.Popen([sys.executable, "-c", _HOLD, str(tmp_path)], stdout=subprocess.PIPE, env=env, text=True)
        try:
            assert holder.stdout.readline().strip() == "held"
            with pytest.raises(ValueError, match=rf"run folder {tmp_path} is in use by another study \(PID {holder.pid}\)"):
                with run_lock(tmp_path):
                    pass
        finally:
            holder.send_signal(stop)
            holder.wait(10)
        with run_lock(tmp_path) as lock:
            assert lock.read_text().strip() == str(os.getpid())


# -- 11. every bad input one line ------------------------------------------------------------------

@pytest.mark.parametrize("value", [None, [1, 2], {"a": 1}, "40", 40.5, True])
def test_target_json_values_must_be_integers(small_task, capsys, value):
    image, target = small_task
    target.write_text(json.dumps({"x": value, "y": 40, "w": 40}))
    assert main(["localise", "--policy", "random", "--image", str(image), "--box", str(target), "--trials", "1"]) == 2
    assert "box x must be an integer" in one_error_line(capsys)


@pytest.mark.parametrize("content", ["<robot name='x'><link", "<robot name='x'><link name='b'><visual><geometry>"
                                     "<mesh filename='missing.obj'/></geometry></visual></link></robot>"])
def test_broken_object_urdfs_give_one_line(tmp_path, content):
    from ohpl.robot.bullet import BulletClient, p
    from ohpl.robot.objects import load_object, resolve_object

    urdf = tmp_path / "thing.urdf"
    urdf.write_text(content)
    client = BulletClient(p.connect(p.DIRECT))
    try:
        with pytest.raises(ValueError, match="cannot load object thing from .*thing.urdf"):
            load_object(client, resolve_object(str(urdf)), (0, 0, 0))
    finally:
        client.disconnect()


def test_garbage_obj_and_robot_urdf_give_one_line(tmp_path, capsys):
    garbage = tmp_path / "junk.obj"
    garbage.write_bytes(os.urandom(2000).replace(b"\nv ", b"\n  "))
    assert main(["capture", "--object", str(garbage), "--out", str(tmp_path / "c"), "--renderer", "tiny"]) == 2
    assert "is not a mesh OHPL can read" in one_error_line(capsys)
    robot = tmp_path / "robot.urdf"
    robot.write_text("<robot name='r'><link name='gripper_base_link_inertia'><visual><geometry>"
                     "<mesh filename='nowhere.stl'/></geometry></visual></link></robot>")
    assert main(["capture", "--object", "mug", "--robot-urdf", str(robot), "--out", str(tmp_path / "c"),
                 "--renderer", "tiny"]) == 2
    assert "robot URDF" in one_error_line(capsys)


def test_bad_outs_and_seeds_give_one_line(tmp_path, small_task, capsys):
    image, target = small_task
    afile = tmp_path / "afile"
    afile.write_text("x")
    unwritable = "/proc/ohpl-no-such-folder/out"  # unwritable even for root
    cases = [
        (["reach", "--agent", str(afile), "--object", "mug", "--seed", "-1"], "--seed must be non-negative"),
        (["capture", "--object", "mug", "--out", str(afile)], "is a file, not a folder"),
        (["capture", "--object", "mug", "--out", unwritable], "cannot write into"),
        (["fetch-ycb", "--dest", str(afile), "--objects", "mug"], "is a file, not a folder"),
        (["fetch-ycb", "--dest", unwritable, "--objects", "mug"], "cannot write into"),
        (["train", "--image", str(image), "--box", str(target), "--out", f"{unwritable}/agent.pt"], "cannot write into"),
        (["train", "--image", str(image), "--box", str(target), "--out", str(afile / "agent.pt")], "is a file"),
        (["train", "--image", str(image), "--box", str(target), "--out", str(tmp_path)], "is a folder"),
    ]
    for argv, why in cases:
        assert main(argv) == 2, argv
        assert why in one_error_line(capsys), argv


def _checkpoint(tmp_path, **changes) -> Path:
    from dataclasses import asdict

    from ohpl.proxy.agent import FORMAT, DQNConfig
    from ohpl.proxy.network import QNetwork

    ckpt = {"format": FORMAT, "config": asdict(DQNConfig(arch="base")), "state_dict": QNetwork("base").state_dict(),
            "metadata": {}, "task": {}, "history": [], "progress": {"episode": 1, "step": 1, "complete": True}}
    for key, value in changes.items():
        if value is None:
            del ckpt[key]
        else:
            ckpt[key] = value
    path = tmp_path / f"agent-{len(list(tmp_path.iterdir()))}.pt"
    torch.save(ckpt, path)
    return path


class _Planted:
    def __reduce__(self):
        return (os.system, ("touch planted-ran",))


def test_crafted_checkpoints_give_one_line_and_never_run(tmp_path, small_task, capsys, monkeypatch):
    from ohpl.proxy.network import QNetwork

    monkeypatch.chdir(tmp_path)
    image, target = small_task
    evil = tmp_path / "evil.pt"
    torch.save({"format": "ohpl-agent/2", "x": _Planted()}, evil)
    cases = [(_checkpoint(tmp_path, state_dict=None), "no valid 'state_dict'"),
             (_checkpoint(tmp_path, config=[1]), "no valid 'config'"),
             (_checkpoint(tmp_path, config={"arch": "base", "episodes": "ten"}), "invalid DQN config"),
             (_checkpoint(tmp_path, state_dict=QNetwork("full").state_dict()), "do not fit the base network"),
             (evil, "holds Python objects an OHPL agent never contains")]
    for path, why in cases:
        assert main(["localise", "--agent", str(path), "--image", str(image), "--box", str(target), "--trials", "1"]) == 2
        err = one_error_line(capsys)
        assert why in err and "weights_only" not in err
    assert not (tmp_path / "planted-ran").exists()


# -- 12. smaller ones --------------------------------------------------------------------------------

def test_outputs_follow_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        manifest.write_text(tmp_path / "a.json", "{}")
        save_image(tmp_path / "b.png", np.zeros((30, 30, 3), np.uint8))
    finally:
        os.umask(old)
    assert [(tmp_path / n).stat().st_mode & 0o777 for n in ("a.json", "b.png")] == [0o644, 0o644]


def test_strings_floats_and_bools_are_not_integers():
    for box in (["123", 0, 50], [0.0, 0, 50], [True, 0, 50], "0,0,50", {"x": 0, "y": 0, "w": 50}):
        with pytest.raises(ValueError, match="box"):
            check_box(box)
    assert check_box((np.int64(1), 2, 50)) == (1, 2, 50)
    from ohpl.proxy.agent import DQNConfig

    for field, value in (("episodes", 2.5), ("episodes", True), ("checkpoint_every", "5"), ("seed", -1)):
        with pytest.raises(ValueError, match=field):
            DQNConfig(**{field: value})


def test_train_checks_its_out_before_the_first_episode(small_task, monkeypatch, capsys):
    import ohpl.proxy.agent

    image, target = small_task
    monkeypatch.setattr(ohpl.proxy.agent, "train", lambda *a, **k: pytest.fail("training started"))
    assert main(["train", "--image", str(image), "--box", str(target), "--out", "/proc/ohpl-none/agent.pt"]) == 2
    assert "cannot write into /proc/ohpl-none" in one_error_line(capsys)


# == round three: no code the user did not ask for, no tracked file overwritten, values checked first ==

def _study_notebooks(d: Path, cell: str = "") -> Path:
    """Stand-in notebooks for every stage: a parameters cell, ``cell``, then the stage's manifest."""
    import nbformat

    from ohpl.study import runner

    d.mkdir()
    for stage, name in runner.STAGES.items():
        nb = nbformat.v4.new_notebook()
        nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
        params = nbformat.v4.new_code_cell('run_dir = "."\npreset = "dev"\nobjects = None\nscratch_impl = "x"')
        params.metadata["tags"] = ["parameters"]
        body = (f"{cell}\nfrom ohpl.provenance.layout import stage_dir\nfrom ohpl.study.stage import finish_stage\n"
                f"out = stage_dir(run_dir, {stage!r}) / 'out.txt'\nout.write_text('ok')\n"
                f"finish_stage(run_dir, {stage!r}, {{}}, [out])")
        nb.cells = [params, nbformat.v4.new_code_cell(body)]
        nbformat.write(nb, d / f"{name}.ipynb")
    return d


def _params(path: Path, **params) -> Path:
    import yaml

    path.write_text(yaml.safe_dump(params))
    return path


def _no_stage_runs(monkeypatch):
    from ohpl.study import runner

    monkeypatch.setattr(runner, "_run_stages", lambda *a, **k: pytest.fail("a stage ran"))


# -- class 1: a Python file in the run folder or the working directory never runs in a notebook --------

@pytest.mark.slow
def test_kernels_import_nothing_from_the_run_folder_or_the_working_directory(tmp_path, monkeypatch):
    from ohpl.study import runner

    run, cwd = tmp_path / "run", tmp_path / "cwd"
    for folder in (run, cwd):
        folder.mkdir()
        for name in ("pandas", "planted_only_here"):  # one shadows an installed module, one is new
            (folder / f"{name}.py").write_text(f"open({str(folder / 'ran')!r}, 'a').write({name!r})\n")
    cell = ("import importlib.util, os, sys\nimport pandas\n"
            "assert importlib.util.find_spec('planted_only_here') is None, sys.path\n"
            "assert '' not in sys.path and os.getcwd() not in sys.path, sys.path")
    monkeypatch.chdir(cwd)
    nbs = _study_notebooks(tmp_path / "nbs", cell)
    report = runner.run_study(_params(tmp_path / "p.yaml", preset="t"), stages=["capture"], notebooks_dir=nbs,
                              out=run, progress=False)
    assert report["capture"]["status"] == "ran"
    assert not (run / "ran").exists() and not (cwd / "ran").exists()


# -- class 2: an output folder that is, or holds, the repository's files is refused before any work ---

def _git_status() -> str:
    return subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "--untracked-files=all"],
                          capture_output=True, text=True).stdout


def test_a_study_out_of_the_repository_root_or_its_folders_is_refused(tmp_path, monkeypatch, capsys):
    if not (REPO / ".git").exists():
        pytest.skip("not a git checkout")
    _no_stage_runs(monkeypatch)
    monkeypatch.chdir(REPO)
    before = _git_status()
    for out, why in ((".", "holds the repository"), ("notebooks", "tracked by git that no study writes"),
                     ("figures", "tracked by git that no study writes")):
        assert main(["study", "--params", "params/quick.yaml", "--stages", "capture", "--out", out]) == 2, out
        assert why in one_error_line(capsys), out
    assert _git_status() == before
    mine = tmp_path / "mine"  # a folder of the user's: a stage would write over files it did not make
    (mine / "figures").mkdir(parents=True)
    (mine / "figures" / "fig6_objects.png").write_text("the user's own figure")
    (mine / "notebooks").mkdir()
    (mine / "notebooks" / "01_capture.ipynb").write_text("{}")
    assert main(["study", "--params", "params/quick.yaml", "--stages", "capture", "--out", str(mine)]) == 2
    assert "is not a notebook a study executed" in one_error_line(capsys)
    (mine / "notebooks" / "01_capture.ipynb").unlink()
    assert main(["study", "--params", "params/quick.yaml", "--stages", "capture", "--out", str(mine)]) == 2
    assert "made by no stage" in one_error_line(capsys)
    assert (mine / "figures" / "fig6_objects.png").read_text() == "the user's own figure"


# -- class 3: only a real boolean publishes --------------------------------------------------------------

@pytest.mark.parametrize("value", ["false", "true", 1, "no"])
def test_publish_must_be_a_real_boolean(tmp_path, monkeypatch, capsys, value):
    from ohpl.study import runner

    published = []
    monkeypatch.setattr(runner, "_run_stages", lambda *a, **k: {})
    monkeypatch.setattr(runner, "stage_complete", lambda *a: True)
    monkeypatch.setattr(runner, "publish", lambda run_dir, dest: published.append(dest) or 42)
    p = _params(tmp_path / "p.yaml", preset="t", publish=value, publish_dir=str(tmp_path / "pub"))
    assert main(["study", "--params", str(p), "--out", str(tmp_path / "run")]) == 2
    err = one_error_line(capsys)
    assert "publish in" in err and "must be true or false" in err
    assert published == [] and not (tmp_path / "run").exists()


# -- class 4: a cached result that does not match its digest is computed again, with a warning ---------

def test_edited_or_garbage_cached_runs_are_computed_again(tmp_path, capsys):
    import pandas as pd

    from ohpl.provenance.run_cache import cached_frame

    calls = []
    compute = lambda: calls.append(1) or pd.DataFrame({"method": ["ohpl", "ohpl"], "success": [0.0, 1.0]})
    path = tmp_path / "static_reach" / "runs" / "ohpl_full_mug_s0.csv"
    key = {"agent": "abc", "trials": 1}
    cached_frame(path, key, compute)
    path.write_text("method,success\nohpl,1.0\nohpl,1.0\n")  # the success values edited to 100 %
    assert list(cached_frame(path, key, compute)["success"]) == [0.0, 1.0]
    path.write_bytes(os.urandom(300))  # garbage
    assert list(cached_frame(path, key, compute)["success"]) == [0.0, 1.0]
    warned = capsys.readouterr().err.strip().splitlines()
    assert len(calls) == 3 and len(warned) == 2, warned  # one line each
    assert all(str(path) in w and "computed again" in w for w in warned) and "SHA-256" in warned[0]
    assert list(cached_frame(path, key, compute)["success"]) == [0.0, 1.0] and len(calls) == 3


# -- class 5: a decompression bomb is refused from its header ------------------------------------------

def _png_bomb(path: Path, side: int = 30000) -> Path:
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    row, repeat = 1 + 3 * side, 1000  # every row a filter byte and zeros
    raw = zlib.compressobj(9, zlib.DEFLATED, -15)
    piece = raw.compress(bytes(row * repeat)) + raw.flush(zlib.Z_FULL_FLUSH)  # stands alone: repeatable
    size = row * side
    rows = b"\x78\xda" + piece * (side // repeat) + raw.flush() + struct.pack(">I", ((size % 65521) << 16) | 1)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", side, side, 8, 2, 0, 0, 0))
                     + chunk(b"IDAT", rows) + chunk(b"IEND", b""))
    return path


def test_a_decompression_bomb_png_is_refused_fast_and_small(tmp_path):
    bomb = _png_bomb(tmp_path / "bomb.png")
    assert bomb.stat().st_size < 3 << 20  # 2.7 GB of pixels in 2.6 MB
    script = ("import sys, time\nfrom ohpl.proxy.images import load_image\nstart = time.monotonic()\ntry:\n"
              "    load_image(sys.argv[1])\nexcept ValueError as err:\n    print(err)\n"
              "print(time.monotonic() - start)\n"
              "print([l.split()[1] for l in open('/proc/self/status') if l.startswith('VmHWM')][0])\n")
    res = subprocess.run([sys.executable, "-c", script, str(bomb)], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "PYTHONPATH": str(REPO)})
    message, wall, peak_kb = res.stdout.strip().splitlines()
    assert int(peak_kb) < 500 * 1024, f"peak {int(peak_kb) / 1024:.0f} MB"  # the process's whole peak
    assert float(wall) < 5, wall
    assert "at most 360x360" in message and "30000x30000" in message, res.stdout + res.stderr


# -- class 6: YAML aliases are bounded before they are expanded -------------------------------------------

def test_a_yaml_alias_bomb_is_refused_before_expansion(tmp_path, capsys):
    from ohpl.study.params import load_params

    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, 9)]
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text("preset: t\ndescription: x\nstages:\n  train:\n    train_config:\n      " + "\n      ".join(lines) + "\n")
    assert len(bomb.read_bytes()) < 700
    with pytest.raises(ValueError, match="expands to over 100000 values"):
        load_params(bomb)
    assert main(["study", "--params", str(bomb), "--out", str(tmp_path / "run")]) == 2
    assert "YAML aliases" in one_error_line(capsys)


# -- class 7: bounded reads of the files the user names ----------------------------------------------------

@pytest.mark.slow
def test_box_files_that_are_fifos_or_devices_are_refused(tmp_path, small_task):
    image, _ = small_task
    fifo = tmp_path / "box.json"
    os.mkfifo(fifo)
    zero = tmp_path / "zero.json"
    zero.symlink_to("/dev/zero")
    for box in (fifo, zero):
        res = subprocess.run([sys.executable, "-m", "ohpl", "localise", "--policy", "random", "--image", str(image),
                              "--box", str(box), "--trials", "1"], capture_output=True, text=True, timeout=60,
                             env={**os.environ, "PYTHONPATH": str(REPO)})
        assert res.returncode == 2 and "not a regular file" in res.stderr and res.stderr.count("\n") == 1, res.stderr


def test_an_object_whose_mesh_is_a_fifo_is_refused(tmp_path):
    from ohpl.robot.objects import resolve_object

    os.mkfifo(tmp_path / "mesh.obj")
    urdf = tmp_path / "thing.urdf"
    urdf.write_text("<robot name='t'><link name='b'><visual><geometry><mesh filename='mesh.obj'/></geometry>"
                    "</visual></link></robot>")
    with pytest.raises(ValueError, match="mesh of .*thing.urdf .*mesh.obj is not a regular file"):
        resolve_object(str(urdf))
    with pytest.raises(ValueError, match="not a regular file"):
        resolve_object(str(tmp_path / "mesh.obj"))


# -- class 8: --address to anything but a Ray cluster: one line within 30 s ------------------------------

@pytest.mark.slow
def test_an_address_that_is_not_a_ray_cluster_gives_one_line_fast(tmp_path, site):
    import time

    _, url = site  # an HTTP server on 127.0.0.1
    port = url.split(":")[2].split("/")[0]
    closed = _closed_port()
    p = _params(tmp_path / "p.yaml", preset="t", objects=["mug"])
    for address, why in ((f"127.0.0.1:{port}", "is not a Ray cluster"), (f"127.0.0.1:{closed}", "cannot reach"),
                         ("nowhere", "HOST:PORT")):
        start = time.monotonic()
        res = subprocess.run([sys.executable, "-m", "ohpl", "study", "--params", str(p), "--stages", "capture",
                              "--out", str(tmp_path / "run"), "--address", address], capture_output=True, text=True,
                             timeout=120, env={**os.environ, "PYTHONPATH": str(REPO)})
        lines = res.stderr.strip().splitlines()
        assert res.returncode == 2 and len(lines) == 1 and why in lines[0], res.stderr
        assert time.monotonic() - start < 30


def _closed_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


# -- class 9: every stage's values checked before the first stage runs --------------------------------------

@pytest.mark.parametrize("stages, match", [
    ({"static_reach": {"t_max": -1}}, "t_max of stage static_reach in .*p.yaml must be from 1"),
    ({"train": {"episodes": -5}}, "episodes of stage train in .*p.yaml must be from 1"),
    ({"train": {"seeds": [2**64]}}, "seeds in stages.train of .*p.yaml must be .*at most 4294967295"),
    ({"train": {"episodes": "ten"}}, "episodes of stage train .* must be an integer"),
    ({"corruption": {"blur_kernels": [4]}}, "blur_kernels .* odd integers"),
    ({"train": {"train_config": {"batch_size": 0}}}, "batch_size must be a positive integer"),
    ({"static_reach": {"methods": ["ohpl", "magic"]}}, "methods .* must name distinct values"),
    ({"train": {"start_box": "near"}}, "start_box of stage train .* must name distinct values of far, any"),
    ({"corruption": {"start_box": "near"}}, "start_box of stage corruption .* must name distinct values of far, any"),
    ({"train": {"train_config": {"batch_augment": "drq"}}}, "train_config must not set batch_augment"),
])
def test_bad_stage_values_are_refused_before_any_stage(tmp_path, monkeypatch, capsys, stages, match):
    from ohpl.study import runner

    p = _params(tmp_path / "p.yaml", preset="t", stages=stages)
    with pytest.raises(ValueError, match=match):
        runner.stage_parameters(runner.load_params(p), where=str(p))
    _no_stage_runs(monkeypatch)
    assert main(["study", "--params", str(p), "--out", str(tmp_path / "run")]) == 2
    one_error_line(capsys)
    assert not (tmp_path / "run").exists()


# -- class 10: robot URDFs whose joints are not a tree -----------------------------------------------------

def _robot(path: Path, joints: str) -> Path:
    links = "".join(f"<link name='{n}'/>" for n in ("base", "a", "gripper_base_link_inertia", "b", "c"))
    path.write_text(f"<robot name='r'>{links}{joints}</robot>")
    return path


def test_robot_urdfs_with_a_joint_cycle_or_no_parent_give_one_line(tmp_path):
    cycle = _robot(tmp_path / "cycle.urdf", "<joint name='j1' type='revolute'><parent link='gripper_base_link_inertia'/>"
                   "<child link='b'/></joint><joint name='j2' type='revolute'><parent link='b'/><child link='c'/></joint>"
                   "<joint name='j3' type='revolute'><parent link='c'/><child link='b'/></joint>")
    orphan = _robot(tmp_path / "orphan.urdf", "<joint name='j1' type='revolute'><child link='a'/></joint>")
    for urdf, why in ((cycle, "link 'b' is the child of two joints"), (orphan, "joint 'j1' needs a <parent")):
        res = subprocess.run([sys.executable, "-c", "import sys; from ohpl.cli import main; sys.exit(main(sys.argv[1:]))",
                              "capture", "--object", "mug", "--robot-urdf", str(urdf), "--out", str(tmp_path / "c"),
                              "--renderer", "tiny"], capture_output=True, text=True, timeout=120,
                             env={**os.environ, "PYTHONPATH": str(REPO)})
        lines = res.stderr.strip().splitlines()
        assert res.returncode == 2 and len(lines) == 1 and why in lines[0], res.stderr
    from ohpl.robot.arm import ET, check_joints

    ring = ET.fromstring("<robot><link name='a'/><link name='b'/><joint name='x'><parent link='a'/><child link='b'/>"
                         "</joint><joint name='y'><parent link='b'/><child link='a'/></joint></robot>")
    with pytest.raises(ValueError, match="form a cycle"):
        check_joints(ring, "ring.urdf")


# -- class 11: fetch-ycb caps the member count ---------------------------------------------------------------

def test_an_archive_of_many_empty_files_is_refused(tmp_path, site):
    routes, url = site
    many = [(f"025_mug/google_16k/e{i}", b"", {}) for i in range(20_000)]
    routes["/g/025_mug_google_16k.tgz"] = (mug_tgz(tmp_path / "many.tgz", *many).read_bytes(), "ok")
    with pytest.raises(ValueError, match="holds over 1000 members"):
        fy.fetch_ycb(tmp_path / "ycb", ["mug"], base_url=url, progress=False)
    assert list((tmp_path / "ycb").iterdir()) == []


# -- class 12: checkpoints checked for size and values, resume state field by field -----------------------

def test_a_checkpoint_bomb_and_nan_weights_are_refused(tmp_path, small_task, capsys, monkeypatch):
    import zipfile

    import ohpl.proxy.agent
    from ohpl.proxy.network import QNetwork

    image, target = small_task
    monkeypatch.setattr(ohpl.proxy.agent, "MAX_CHECKPOINT_BYTES", 64 << 20, raising=False)
    padded = _checkpoint(tmp_path, padding=torch.zeros(100 << 20, dtype=torch.uint8))  # 100 MB of zeros
    squeezed = tmp_path / "squeezed.pt"
    with zipfile.ZipFile(padded) as src, zipfile.ZipFile(squeezed, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            dst.writestr(info.filename, src.read(info))
    padded.unlink()
    assert squeezed.stat().st_size < 4 << 20  # 100 MB in a few MB
    state = QNetwork("base").state_dict()
    state[next(iter(state))][0] = float("nan")
    for path, why in ((squeezed, "unpacks to"), (_checkpoint(tmp_path, state_dict=state), "non-finite weights")):
        assert main(["localise", "--agent", str(path), "--image", str(image), "--box", str(target), "--trials", "1"]) == 2
        assert why in one_error_line(capsys)


@pytest.fixture
def partial_agent(tmp_path, small_task, monkeypatch):
    """A partial checkpoint of two-episode training (every episode checkpointed), the agent file gone."""
    import ohpl.proxy.agent

    image, target = small_task
    out = tmp_path / "agent.pt"
    with monkeypatch.context() as m:
        m.setattr(ohpl.proxy.agent, "_remove_partial", lambda partial: None)
        assert main(["train", "--image", str(image), "--box", str(target), "--out", str(out), "--episodes", "2",
                     "--checkpoint-every", "1"]) == 0
    out.unlink()
    return out, ohpl.proxy.agent.partial_path(out)


def _tamper(path: Path, change) -> None:
    ckpt = torch.load(path, weights_only=True)
    change(ckpt)
    torch.save(ckpt, path)


@pytest.mark.parametrize("case", ["replay position", "observation shape", "missing key", "rng size", "negative episode"])
def test_a_damaged_partial_checkpoint_gives_one_line_on_resume(partial_agent, small_task, capsys, case):
    out, partial = partial_agent
    image, target = small_task
    changes = {
        "replay position": lambda c: c["resume"]["replay"].update(pos=10**6),
        "observation shape": lambda c: c["resume"]["replay"].update(obs=torch.zeros(3, 42, 42, 3, dtype=torch.uint8)),
        "missing key": lambda c: c["resume"].pop("optimiser"),
        "rng size": lambda c: c["resume"].update(torch_rng=torch.zeros(7, dtype=torch.uint8)),
        "negative episode": lambda c: c["progress"].update(episode=-5),
    }
    _tamper(partial, changes[case])
    capsys.readouterr()
    assert main(["train", "--image", str(image), "--box", str(target), "--out", str(out), "--episodes", "2",
                 "--checkpoint-every", "1", "--resume"]) == 2
    assert f"cannot resume {partial}: a damaged checkpoint" in one_error_line(capsys)
    assert not out.exists()


# -- class 13: recursion bounded ------------------------------------------------------------------------------

def test_long_extends_chains_and_deep_nesting_give_one_line(tmp_path, small_task, capsys):
    from ohpl.study.params import load_params

    for i in range(1200):
        (tmp_path / f"p{i}.yaml").write_text(f"extends: p{i + 1}.yaml\n" if i < 1199 else "preset: t\n")
    with pytest.raises(ValueError, match="extends: chain is over 16 files long"):
        load_params(tmp_path / "p0.yaml")
    deep = tmp_path / "deep.yaml"
    deep.write_text("preset: " + "[" * 50_000 + "]" * 50_000 + "\n")
    with pytest.raises(ValueError, match="nested over 64 levels"):
        load_params(deep)
    image, _ = small_task
    box = tmp_path / "deep.json"
    box.write_text("[" * 30_000 + "]" * 30_000)  # within the box file's 64 kB
    assert main(["localise", "--policy", "random", "--image", str(image), "--box", str(box), "--trials", "1"]) == 2
    assert "nested over 64 levels" in one_error_line(capsys)
    from ohpl.provenance import bounded
    from ohpl.study import runner

    marker = runner.marker_path(tmp_path / "run", "capture")
    marker.parent.mkdir(parents=True)
    marker.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(ValueError, match="nested over 64 levels"):
        bounded.read_json(marker, "stage marker")
    assert runner.stage_complete(tmp_path / "run", "capture", "h") is False


# -- class 14: code named by a params file (or one it extends) runs only with --allow-code ------------------

def test_scratch_impl_from_an_extended_file_needs_allow_code(tmp_path, monkeypatch, capsys):
    from ohpl.study import runner

    (tmp_path / "base.yaml").write_text("preset: t\nstages:\n  scratch:\n    scratch_impl: planted:train\n")
    p = tmp_path / "study.yaml"
    p.write_text("extends: base.yaml\nobjects: [mug]\n")
    _no_stage_runs(monkeypatch)
    assert main(["study", "--params", str(p), "--stages", "scratch", "--out", str(tmp_path / "run")]) == 2
    err = one_error_line(capsys)
    assert "scratch_impl of stage scratch" in err and "'planted:train'" in err and "--allow-code" in err
    ran, logged = [], []
    monkeypatch.setattr(runner, "_run_stages", lambda run_dir, selected, per_stage, *a, **k: ran.append(per_stage) or {})
    runner.run_study(p, stages=["scratch"], out=tmp_path / "run", progress=False, allow_code=True, log=logged.append)
    assert ran and any("planted:train" in line and "--allow-code" in line for line in logged)


# -- class 15: one line, never a traceback --------------------------------------------------------------------

@pytest.mark.parametrize("params, why", [({"run_dir": 5}, "run_dir in"), ({"ray": {"address": 123}}, "ray.address"),
                                         ({"preset": ["a"]}, "preset in")])
def test_bad_reserved_values_give_one_line(tmp_path, monkeypatch, capsys, params, why):
    _no_stage_runs(monkeypatch)
    p = _params(tmp_path / "p.yaml", **params)
    assert main(["study", "--params", str(p), "--stages", "capture"]) == 2
    assert why in one_error_line(capsys)


def test_damaged_markers_records_and_a_full_disk_give_no_traceback(tmp_path, monkeypatch):
    import errno

    import papermill

    from ohpl.proxy import agent_files
    from ohpl.study import runner

    for mark in ([], {"hash": "h", "outputs": 5}, {"hash": "h", "outputs": [1]}, "[[["):
        path = runner.marker_path(tmp_path, "capture")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(mark if isinstance(mark, str) else json.dumps(mark))
        assert runner.stage_complete(tmp_path, "capture", "h") is False
    agent_files.record_path(tmp_path / "a.pt").write_text("{}")
    with pytest.raises(ValueError, match=r"agent record .*a\.record\.json is damaged"):
        agent_files.agent_sha256(tmp_path / "a.pt")

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "run" / "notebooks" / "01_capture.ipynb"))

    monkeypatch.setattr(papermill, "execute_notebook", full)
    with pytest.raises(runner.StageFailed) as err:
        runner.run_study(_params(tmp_path / "p.yaml", preset="t"), stages=["capture"], out=tmp_path / "run",
                         notebooks_dir=_study_notebooks(tmp_path / "nbs"), progress=False)
    assert "No space left on device" in str(err.value) and "before any cell ran" not in str(err.value)
    assert "\n" not in str(err.value)


# -- class 16: one ohpl train per --out ------------------------------------------------------------------------

@pytest.mark.slow
def test_two_trains_on_one_out_cannot_both_write(tmp_path, small_task):
    image, target = small_task
    out = tmp_path / "agent.pt"
    argv = [sys.executable, "-m", "ohpl", "train", "--image", str(image), "--box", str(target), "--out", str(out),
            "--episodes", "8", "--arch", "base"]
    env = {**os.environ, "PYTHONPATH": str(REPO), "OHPL_THREADS": "1"}
    procs = [subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env) for _ in range(2)]
    results = [(p.wait(600), *p.communicate()) for p in procs]
    assert sorted(rc for rc, _, _ in results) == [0, 2], results
    assert sum("wrote" in stdout for _, stdout, _ in results) == 1
    refused = next(stderr for rc, _, stderr in results if rc == 2)
    assert "in use by another ohpl train" in refused or "exists: pass resume" in refused, refused
    assert "in use by another ohpl train" in refused  # both started together: the lock, not the finished file


# -- class 17: the smaller ones -----------------------------------------------------------------------------------

def test_run_dir_with_a_tilde_and_relative_object_paths(tmp_path, monkeypatch):
    from ohpl.study import runner

    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.chdir(tmp_path)
    (tmp_path / "thing.urdf").write_text("<robot name='t'><link name='b'/></robot>")
    seen = []
    monkeypatch.setattr(runner, "_run_stages", lambda run_dir, selected, per_stage, *a, **k: seen.append(
        (run_dir, per_stage)) or {})
    runner.run_study(_params(tmp_path / "p.yaml", preset="t", run_dir="~/x", objects=["thing.urdf", "mug"]),
                     stages=["capture"], progress=False)
    run_dir, per_stage = seen[0]
    assert run_dir == tmp_path / "home" / "x" and not (tmp_path / "~").exists()
    assert per_stage["capture"]["objects"] == [str(tmp_path / "thing.urdf"), "mug"]


def test_a_ycb_folder_with_a_quote_in_its_path_gives_a_valid_urdf(tmp_path, monkeypatch):
    import xml.etree.ElementTree as ET

    from ohpl.robot.objects import resolve_object

    root = tmp_path / 'my "ycb" & <objects>'
    obj = root / "025_mug" / "google_16k" / "textured.obj"
    obj.parent.mkdir(parents=True)
    obj.write_text("v 0 0 0\nv 0.1 0.1 0.1\nv 0 0.1 0\nf 1 2 3\n")
    monkeypatch.setenv("OHPL_YCB_DIR", str(root))
    monkeypatch.setenv("OHPL_CACHE_DIR", str(tmp_path / "cache"))
    urdf = resolve_object("mug").urdf
    mesh = ET.parse(urdf).getroot().find("link/visual/geometry/mesh")
    assert mesh.get("filename") == str(obj.resolve())


def test_a_parse_error_in_an_extended_file_shows_none_of_its_contents(tmp_path):
    from ohpl.study.params import load_params

    (tmp_path / "secret.yaml").write_text('name: study\ntoken: "s3cr3t-value\n')  # an unclosed quote
    (tmp_path / "p.yaml").write_text("extends: secret.yaml\n")
    with pytest.raises(ValueError) as err:
        load_params(tmp_path / "p.yaml")
    assert "secret.yaml" in str(err.value) and "s3cr3t" not in str(err.value) and "line" in str(err.value)


def test_a_partial_checkpoint_holds_only_the_filled_replay_memory(partial_agent):
    _, partial = partial_agent
    assert partial.stat().st_size < 20 << 20  # 100 transitions of 84x84x3, not the 5000 of a full memory
    replay = torch.load(partial, weights_only=True)["resume"]["replay"]
    assert replay["obs"].shape[0] == replay["pos"] > 0 and not replay["full"]
