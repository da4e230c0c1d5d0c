import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pybullet as p
import pytest

from ohpl.robot import objects
from ohpl.robot.bullet import BulletClient
from ohpl.robot.objects import load_object, resolve_object

# The test data: the shared assets beside the checkout, else $OHPL_YCB_DIR (same layout: URDFs at its root).
SHARED_YCB = Path(__file__).resolve().parents[2] / "shared" / "assets" / "ycb"
if not SHARED_YCB.is_dir() and os.environ.get("OHPL_YCB_DIR"):
    SHARED_YCB = Path(os.environ["OHPL_YCB_DIR"])
needs_ycb = pytest.mark.skipif(
    not (SHARED_YCB / "mug.urdf").is_file(), reason=f"no YCB test data (layout of shared/assets/ycb) at {SHARED_YCB}")


@pytest.fixture(autouse=True)
def cache_home(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))


@pytest.fixture
def client():
    bullet = BulletClient(p.connect(p.DIRECT))
    yield bullet
    bullet.disconnect()


def official_layout(root: Path, ycb_id: str) -> Path:
    """Copy one object of the test data into ``root`` in the official layout (texture_map.png)."""
    src, dst = SHARED_YCB / ycb_id / "google_16k", root / ycb_id / "google_16k"
    dst.mkdir(parents=True)
    for name in ("textured.obj", "textured_vhacd.stl"):
        shutil.copyfile(src / name, dst / name)
    shutil.copyfile(src / "texture_map.jpg", dst / "texture_map.png")  # the loader reads the format from the bytes
    (dst / "textured.mtl").write_text((src / "textured.mtl").read_text().replace("texture_map.jpg", "texture_map.png"))
    return root


def bottom_z(client, body) -> float:
    return min(client.getAABB(body, link)[0][2] for link in range(-1, client.getNumJoints(body)))


def saturation(client, body) -> float:
    """Mean colour saturation of the object's pixels in a close-up render (0 for grey)."""
    low, high = np.array(client.getAABB(body))
    centre, size = (low + high) / 2, np.linalg.norm(high - low)
    view = p.computeViewMatrix(centre + size * np.array([0.8, -1.2, 0.8]), centre, [0, 0, 1])
    proj = p.computeProjectionMatrixFOV(45, 1, 0.01, 10)
    _, _, rgb, _, seg = client.getCameraImage(96, 96, view, proj, renderer=p.ER_TINY_RENDERER)
    rgb = np.asarray(rgb, dtype=float).reshape(96, 96, 4)[..., :3][np.asarray(seg).reshape(96, 96) == body]
    assert len(rgb) > 200, "object not in view"
    return float(((rgb.max(axis=1) - rgb.min(axis=1)) / np.maximum(rgb.max(axis=1), 1)).mean())


@pytest.mark.slow
@needs_ycb
def test_ycb_with_root_urdfs(monkeypatch, client):
    monkeypatch.setenv("OHPL_YCB_DIR", str(SHARED_YCB))
    assert objects.object_set() == "ycb"
    assert objects.default_objects() == list(objects.PAPER_OBJECTS) == [
        "baseball", "cup-H", "cup-J", "rubiks", "apple", "mug", "can", "cracker"]
    for i, name in enumerate(objects.default_objects()):
        spec = resolve_object(name)
        assert spec.source == "ycb" and spec.urdf.parent == SHARED_YCB and spec.obj.is_file()
        body = load_object(client, spec, (0.3 * i, 0.0, 0.12))
        assert bottom_z(client, body) == pytest.approx(0.12, abs=2e-3)
    assert resolve_object("025_mug").name == "mug"
    low, high = client.getAABB(body)  # the cracker box, at real size
    assert 0.20 < high[2] - low[2] < 0.24


@needs_ycb
def test_official_layout_generates_urdf_and_renders_textured(tmp_path, monkeypatch, client):
    root = official_layout(tmp_path / "ycb", "025_mug")
    monkeypatch.setenv("OHPL_YCB_DIR", str(root))
    assert objects.available_objects() == ["mug"]
    spec = resolve_object("mug")
    assert spec.urdf.is_file() and tmp_path / "cache" in spec.urdf.parents and spec.obj.parent == root / "025_mug" / "google_16k"
    assert resolve_object("mug") == spec  # cached
    body = load_object(client, spec, (0.5, 0.2, 0.05), fixed=False)
    assert bottom_z(client, body) == pytest.approx(0.05, abs=2e-3)
    assert saturation(client, body) > 0.3  # the red texture, not a grey mesh

    with pytest.raises(ValueError, match="fetch-ycb --dest .* --objects 003_cracker_box"):
        resolve_object("cracker")


@needs_ycb
def test_generated_urdf_goes_to_the_cache_not_the_ycb_folder(tmp_path, monkeypatch):
    root = official_layout(tmp_path / "ycb", "013_apple")
    before = sorted(root.rglob("*"))
    monkeypatch.setenv("OHPL_YCB_DIR", str(root))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "unwritable" / "cache"))
    (tmp_path / "unwritable").mkdir(mode=0o555)  # no cache folder can be made here
    urdf = resolve_object("apple").urdf
    assert urdf.is_file() and root not in urdf.parents and sorted(root.rglob("*")) == before
    if not os.access(tmp_path / "unwritable", os.W_OK):  # root writes anywhere
        assert Path(tempfile.gettempdir()) in urdf.parents


def test_fallback_when_unset(monkeypatch, client):
    monkeypatch.delenv("OHPL_YCB_DIR", raising=False)
    assert objects.object_set() == "pybullet_data"
    names = objects.default_objects()
    assert names == objects.available_objects() and len(names) == 8
    for i, name in enumerate(names):
        spec = resolve_object(name)
        assert spec.source == "pybullet_data" and spec.urdf.is_file()
        body = load_object(client, spec, (0.3 * i, 0.0, 0.2))
        assert bottom_z(client, body) == pytest.approx(0.2, abs=2e-3)
        low, high = client.getAABB(body)
        assert 0.02 < max(np.subtract(high, low)) < 0.2  # table-top size
    assert saturation(client, load_object(client, resolve_object("duck"), (0, 1, 0))) > 0.3


@needs_ycb
def test_paths_to_urdf_and_obj(tmp_path, monkeypatch, client):
    monkeypatch.delenv("OHPL_YCB_DIR", raising=False)
    urdf = resolve_object(str(SHARED_YCB / "mug.urdf"))
    assert (urdf.name, urdf.source, urdf.obj) == ("mug", "path", None)
    obj_path = official_layout(tmp_path, "025_mug") / "025_mug" / "google_16k" / "textured.obj"
    obj = resolve_object(str(obj_path))
    assert (obj.urdf, obj.obj, obj.source) == (None, obj_path, "path")
    for x, spec in enumerate((urdf, obj)):
        body = load_object(client, spec, (x, 0, 0.3), orientation=p.getQuaternionFromEuler((0, 0, 1)))
        assert bottom_z(client, body) == pytest.approx(0.3, abs=2e-3)
        assert saturation(client, body) > 0.3
    with pytest.raises(ValueError, match="does not exist"):
        resolve_object(str(tmp_path / "missing.urdf"))


def test_unknown_name_lists_names(tmp_path, monkeypatch):
    monkeypatch.delenv("OHPL_YCB_DIR", raising=False)
    with pytest.raises(ValueError, match="duck, teddy, mug.*fetch-ycb"):
        resolve_object("banana")
    (tmp_path / "055_baseball" / "google_16k").mkdir(parents=True)
    (tmp_path / "055_baseball" / "google_16k" / "textured.obj").write_text("v 0 0 0\n")
    monkeypatch.setenv("OHPL_YCB_DIR", str(tmp_path))
    assert resolve_object("duck").source == "pybullet_data"  # a name only pybullet_data has
    assert resolve_object("pybullet_data:mug").source == "pybullet_data"
    assert resolve_object("baseball").source == resolve_object("ycb:baseball").source == "ycb"
    monkeypatch.delenv("OHPL_YCB_DIR")
    assert resolve_object("mug").source == "pybullet_data"
    with pytest.raises(ValueError, match="'mug' of the YCB set: OHPL_YCB_DIR is unset.*fetch-ycb"):
        resolve_object("ycb:mug")
    with pytest.raises(ValueError, match="pybullet_data has duck"):
        resolve_object("pybullet_data:banana")


def test_missing_folder_says_how_to_fetch(tmp_path, monkeypatch):
    monkeypatch.setenv("OHPL_YCB_DIR", str(tmp_path / "nowhere"))
    with pytest.raises(ValueError, match=r"does not exist.*ohpl fetch-ycb --dest DIR.*export OHPL_YCB_DIR=DIR"):
        objects.ycb_dir()
    with pytest.raises(ValueError, match="fetch-ycb"):
        resolve_object("mug")
