"""The objects to reach: YCB from ``$OHPL_YCB_DIR``, textured ``pybullet_data`` objects, or any URDF/OBJ.

A name means one object of one set: a paper name is YCB's object when ``$OHPL_YCB_DIR`` is set, else
``pybullet_data``'s of that name (``mug``); ``ycb:NAME`` or ``pybullet_data:NAME`` asks for one set
whatever is installed. Outputs name the set. ``object_record`` says what an agent was trained on
(set, name, file digest), and ``ohpl reach`` compares it with the object it is asked to reach.

YCB layouts read: the official ``<id>/google_16k/{textured.obj,textured.mtl,texture_map.png}``
(a URDF is generated for each object) and the same folders with ``<name>.urdf`` files at the root,
which are used as they are.
"""

from __future__ import annotations

import hashlib
import html
import os
import re
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from ohpl.robot.bullet import BulletClient, p, pybullet_data, quiet

from ohpl.provenance.bounded import check_file, read_text
from ohpl.provenance.manifest import user_cache, write_text

ENV_VAR = "OHPL_YCB_DIR"
FETCH_HINT = f"get the YCB objects with `ohpl fetch-ycb --dest DIR` then `export {ENV_VAR}=DIR`"

# The paper's objects in its order: short name -> YCB id (the id is also the object's folder).
PAPER_OBJECTS = {
    "baseball": "055_baseball",
    "cup-H": "065-h_cups",
    "cup-J": "065-j_cups",
    "rubiks": "077_rubiks_cube",
    "apple": "013_apple",
    "mug": "025_mug",
    "can": "002_master_chef_can",
    "cracker": "003_cracker_box",
}

# Textured or coloured objects of table-top size that ship inside pybullet_data.
FALLBACK_OBJECTS = {
    "duck": "duck_vhacd.urdf",
    "teddy": "teddy_vhacd.urdf",
    "mug": "objects/mug.urdf",
    "lego": "lego/lego.urdf",
    "domino": "domino/domino.urdf",
    "jenga": "jenga/jenga.urdf",
    "ball": "sphere_small.urdf",
    "toy": "random_urdfs/000/000.urdf",
}

_MASS = 0.2  # kg, for generated URDFs and bare OBJ files
MAX_MESH_BYTES = 512 << 20  # an object's URDF or mesh file
SETS = ("ycb:", "pybullet_data:")  # a name's set, given explicitly


@dataclass(frozen=True)
class ObjectSpec:
    name: str
    urdf: Path | None
    obj: Path | None
    source: str  # "ycb" | "pybullet_data" | "path"


def ycb_dir() -> Path | None:
    """The YCB folder named by ``$OHPL_YCB_DIR``; None when unset."""
    value = os.environ.get(ENV_VAR)
    if not value:
        return None
    path = Path(value).expanduser()
    if not path.is_dir():
        raise ValueError(f"{ENV_VAR}={value}: the folder does not exist; {FETCH_HINT}")
    return path


def object_set() -> str:
    """Which object set is in use, for figure labels: "ycb" or "pybullet_data"."""
    return "ycb" if ycb_dir() is not None else "pybullet_data"


def available_objects() -> list[str]:
    """The names resolve_object knows: the paper objects present in the YCB folder, else the fallback set."""
    root = ycb_dir()
    if root is None:
        return list(FALLBACK_OBJECTS)
    return [name for name, ycb_id in PAPER_OBJECTS.items() if _ycb_obj(root, ycb_id).is_file()]


def default_objects() -> list[str]:
    return available_objects()


def resolve_object(name_or_path: str) -> ObjectSpec:
    """A known object name (or YCB id), or a path to a .urdf or .obj file."""
    path = Path(name_or_path).expanduser()
    if path.suffix.lower() in (".urdf", ".obj"):
        if not path.exists():
            raise ValueError(f"object file {name_or_path} does not exist")
        check_file(path, "object file", MAX_MESH_BYTES)
        is_urdf = path.suffix.lower() == ".urdf"
        if is_urdf:
            check_meshes(path)
        return ObjectSpec(path.stem, path if is_urdf else None, None if is_urdf else path, "path")

    wanted, _, name = name_or_path.rpartition(":") if name_or_path.startswith(SETS) else ("", "", name_or_path)
    if wanted == "pybullet_data" or (not wanted and name not in PAPER_OBJECTS and name in FALLBACK_OBJECTS):
        if name not in FALLBACK_OBJECTS:
            raise ValueError(f"unknown object {name_or_path!r}; pybullet_data has {', '.join(FALLBACK_OBJECTS)}")
        return ObjectSpec(name, Path(pybullet_data.getDataPath()) / FALLBACK_OBJECTS[name], None, "pybullet_data")
    name_or_path = name
    root = ycb_dir()
    if root is None and wanted == "ycb":
        raise ValueError(f"{name!r} of the YCB set: {ENV_VAR} is unset; {FETCH_HINT}")
    if root is None:
        if name_or_path in FALLBACK_OBJECTS:
            urdf = Path(pybullet_data.getDataPath()) / FALLBACK_OBJECTS[name_or_path]
            return ObjectSpec(name_or_path, urdf, None, "pybullet_data")
        raise ValueError(
            f"unknown object {name_or_path!r}; available (pybullet_data, no {ENV_VAR} set): "
            f"{', '.join(FALLBACK_OBJECTS)}, or a path to a .urdf/.obj file; {FETCH_HINT}"
        )

    ids = {**PAPER_OBJECTS, **{v: v for v in PAPER_OBJECTS.values()}}
    names = {v: k for k, v in PAPER_OBJECTS.items()}
    if name_or_path not in ids:
        raise ValueError(
            f"unknown object {name_or_path!r}; available in {root}: "
            f"{', '.join(available_objects()) or 'none'}, or a path to a .urdf/.obj file"
        )
    ycb_id = ids[name_or_path]
    obj = _ycb_obj(root, ycb_id)
    if not obj.is_file():
        raise ValueError(
            f"object {name_or_path!r} is not in {root} (no {obj.relative_to(root)}); "
            f"get it with `ohpl fetch-ycb --dest {root} --objects {ycb_id}`"
        )
    urdf = root / f"{re.sub(r'^[0-9]+[-_]', '', ycb_id)}.urdf"  # 065-h_cups -> h_cups.urdf
    return ObjectSpec(names[ycb_id], urdf if urdf.is_file() else _generated_urdf(ycb_id, obj), obj, "ycb")


def check_meshes(urdf: Path, what: str = "object") -> None:
    """Every local file a URDF names (its meshes) a regular file of bounded size: PyBullet would
    block on a FIFO and read a device without end."""
    text = read_text(urdf, f"{what} URDF", MAX_MESH_BYTES)
    for name in re.findall(r"""filename\s*=\s*["']([^"']+)["']""", text):
        name = html.unescape(name)
        if "://" in name:
            continue
        mesh = Path(name) if os.path.isabs(name) else urdf.parent / name
        if mesh.exists():  # a missing mesh is PyBullet's error, with its name
            check_file(mesh, f"mesh of {urdf}", MAX_MESH_BYTES)


def load_object(bullet: BulletClient, spec: ObjectSpec, position, orientation=(0, 0, 0, 1), fixed=True, scale=1.0) -> int:
    """Load ``spec`` into a physics client with the bottom centre of its bounding box at ``position``.
    A file PyBullet cannot load (broken URDF, missing or unreadable mesh) raises ValueError."""
    source = spec.urdf if spec.urdf is not None else spec.obj
    try:
        body = _load_body(bullet, spec, position, orientation, fixed, scale)
    except p.error as err:
        raise ValueError(f"cannot load object {spec.name} from {source}: {err} (check the file and its mesh paths)") from None
    links = range(-1, bullet.getNumJoints(body))
    boxes = np.array([bullet.getAABB(body, link) for link in links])
    low, high = boxes[:, 0].min(axis=0), boxes[:, 1].max(axis=0)
    bottom_centre = np.array([(low[0] + high[0]) / 2, (low[1] + high[1]) / 2, low[2]])
    base, _ = bullet.getBasePositionAndOrientation(body)
    shifted = np.array(base) + np.asarray(position, dtype=float) - bottom_centre
    bullet.resetBasePositionAndOrientation(body, shifted.tolist(), orientation)
    return body


def _load_body(bullet: BulletClient, spec: ObjectSpec, position, orientation, fixed: bool, scale: float) -> int:
    if spec.urdf is not None:
        with quiet():
            return bullet.loadURDF(str(spec.urdf), position, orientation, useFixedBase=fixed, globalScaling=scale)
    _obj_bounds(spec.obj)  # PyBullet loads a garbage OBJ as an empty shape
    mesh = dict(shapeType=p.GEOM_MESH, fileName=str(spec.obj), meshScale=[scale] * 3)
    return bullet.createMultiBody(
        baseMass=0 if fixed else _MASS,
        baseCollisionShapeIndex=bullet.createCollisionShape(**mesh),
        baseVisualShapeIndex=bullet.createVisualShape(**mesh),  # the .mtl texture comes with the mesh
        basePosition=position, baseOrientation=orientation,
    )


def _ycb_obj(root: Path, ycb_id: str) -> Path:
    return root / ycb_id / "google_16k" / "textured.obj"


def _generated_urdf(ycb_id: str, obj: Path) -> Path:
    """A cached URDF for an official-layout object: the mesh centred in x, y and resting on z = 0.

    It goes to the user's private cache folder (else a private temp folder of this process,
    ``manifest.user_cache``), never into the YCB folder, which may be shared or read-only.
    """
    stat = obj.stat()
    key = hashlib.sha1(f"{obj.resolve()}:{stat.st_mtime_ns}:{stat.st_size}".encode()).hexdigest()[:12]
    name = f"{ycb_id}-{key}.urdf"
    cache = user_cache("urdf")
    if (cache / name).is_file():
        return cache / name

    low, high = _obj_bounds(obj)
    origin = -np.array([(low[0] + high[0]) / 2, (low[1] + high[1]) / 2, low[2]])
    size = high - low
    inertia = _MASS / 12 * (size[[1, 0, 0]] ** 2 + size[[2, 2, 1]] ** 2)  # solid box of the same size
    vhacd = obj.with_name("textured_vhacd.stl")
    collision = vhacd if vhacd.is_file() else obj
    xyz = " ".join(f"{v:.6f}" for v in origin)
    text = f"""<robot name={quoteattr(ycb_id)}>
  <link name="base_link">
    <visual>
      <origin xyz="{xyz}" rpy="0 0 0"/>
      <geometry><mesh filename={quoteattr(str(obj.resolve()))} scale="1 1 1"/></geometry>
      <material name="texture"><color rgba="1 1 1 1"/></material>
    </visual>
    <collision>
      <origin xyz="{xyz}" rpy="0 0 0"/>
      <geometry><mesh filename={quoteattr(str(collision.resolve()))} scale="1 1 1"/></geometry>
    </collision>
    <inertial>
      <mass value="{_MASS}"/>
      <inertia ixx="{inertia[0]:.3e}" ixy="0" ixz="0" iyy="{inertia[1]:.3e}" iyz="0" izz="{inertia[2]:.3e}"/>
    </inertial>
  </link>
</robot>
"""
    return write_text(cache / name, text)


def _obj_bounds(obj: Path) -> tuple[np.ndarray, np.ndarray]:
    """Min and max corner of the vertices of an OBJ file (ValueError if it has no valid ones)."""
    try:
        with open(obj, errors="replace") as f:
            rows = [line.split()[1:4] for line in f if line.startswith("v ")]
    except OSError as err:
        raise ValueError(f"cannot read {obj}: {err.strerror or err}") from None
    try:
        vertices = np.array(rows, dtype=float) if rows and all(len(r) == 3 for r in rows) else None
    except ValueError:
        vertices = None
    if vertices is None or not np.isfinite(vertices).all():
        raise ValueError(f"{obj} is not a mesh OHPL can read: it needs 'v x y z' vertex lines of finite numbers")
    return vertices.min(axis=0), vertices.max(axis=0)


def object_record(spec: ObjectSpec) -> dict:
    """What identifies an object: its set, name and the SHA-256 of its mesh (else its URDF) file."""
    source = spec.obj if spec.obj is not None else spec.urdf
    digest = hashlib.sha256()
    with open(source, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return {"set": spec.source, "name": spec.name, "sha256": digest.hexdigest()}


def describe(record: dict) -> str:
    """``mug (ycb, sha256 1a2b3c4d)``."""
    digest = f", sha256 {record['sha256'][:8]}" if record.get("sha256") else ""
    return f"{record['name']} ({record['set']}{digest})"
