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

from ohpl import fetch_ycb as fy
from ohpl import fused_filter, manifest
from ohpl.cli import main
from ohpl.images import check_box, check_image, save_image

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
    with pytest.warns(UserWarning, match="writable by others.*falls back to PyTorch's convs"):
        from ohpl.network import QNetwork

        assert QNetwork("full").filter.impl == "channels_last"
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
    script = ("import os, signal; from ohpl.manifest import atomic_write\n"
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
    from ohpl.agent import DQNConfig, load_agent, train

    config = DQNConfig(arch="full", episodes=1, t_max=3, learning_starts=2, batch_size=2)
    train(scene, (150, 130, 80), config, tmp_path / "a.pt", progress=False)
    meta = load_agent(tmp_path / "a.pt").metadata
    expected = "fused" if fused_filter.available()[0] else "channels_last"
    assert meta["filter_impl"] == expected and meta["dynamic_filter"]["impl"] == expected
    kernel = meta["dynamic_filter"]["kernel"]
    if kernel["available"]:
        assert kernel["target"].split()[0] in ("x86-64", "aarch64", "other")
        assert "-ffp-contract=off" in kernel["flags"]
        assert "-march=native" not in kernel["flags"] or os.environ.get(fused_filter.MARCH_VAR) == "native"


def test_the_fallback_is_recorded(tmp_path, kernel_cache, monkeypatch):
    monkeypatch.setenv("CC", str(tmp_path / "no-cc"))
    info = manifest.provenance()["dynamic_filter"]
    assert info["impl"] == "channels_last" and not info["kernel"]["available"]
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
    sources = "".join(p.read_text() for p in (REPO / "ohpl").rglob("*.py"))
    assert "gettempdir()) /" not in sources and '"/tmp' not in sources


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

_HOLD = ("import sys, time; from ohpl.runlock import run_lock\n"
         "with run_lock(sys.argv[1]):\n    print('held', flush=True); time.sleep(30)\n")


def test_a_second_study_on_a_run_folder_is_refused_with_the_pid(tmp_path):
    from ohpl.runlock import run_lock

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
    from ohpl.bullet import BulletClient, p
    from ohpl.objects import load_object, resolve_object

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

    from ohpl.agent import FORMAT, DQNConfig
    from ohpl.network import QNetwork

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
    from ohpl.network import QNetwork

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
    from ohpl.agent import DQNConfig

    for field, value in (("episodes", 2.5), ("episodes", True), ("checkpoint_every", "5"), ("seed", -1)):
        with pytest.raises(ValueError, match=field):
            DQNConfig(**{field: value})


def test_train_checks_its_out_before_the_first_episode(small_task, monkeypatch, capsys):
    import ohpl.agent

    image, target = small_task
    monkeypatch.setattr(ohpl.agent, "train", lambda *a, **k: pytest.fail("training started"))
    assert main(["train", "--image", str(image), "--box", str(target), "--out", "/proc/ohpl-none/agent.pt"]) == 2
    assert "cannot write into /proc/ohpl-none" in one_error_line(capsys)
