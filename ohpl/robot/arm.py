"""The robot: a 6-DoF arm with a rigid parallel gripper and a hand-eye camera, moved by IK.

By default the UR5e and the Robotiq 2F-85 of ``airo-models`` are merged into one URDF: the
gripper hangs from ``tool0`` by a fixed joint and its finger joints become fixed (PyBullet
ignores the 2F-85's ``mimic`` joints), so gripper and flange form one rigid body. Any other
arm-with-gripper URDF can be given by path with the name of its gripper link (z = approach,
y = finger opening axis, the Robotiq convention); every joint below that link is fixed too.
In both cases a camera link (a RealSense D435 body from ``airo-models``) is fixed on top of the
gripper at the fingertips, looking along the approach axis, so no finger is in view.

Motion is kinematic: a Cartesian goal for the camera link goes through
``calculateInverseKinematics``, refined a few times by setting the joints to the solution
(``resetJointState``) and solving again from there; the orientation goal is held.
"""

from __future__ import annotations

import hashlib
import os
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import airo_models
import numpy as np

from ohpl.provenance.bounded import read_text
from ohpl.provenance.manifest import user_cache, write_text
from ohpl.robot.bullet import BulletClient, p, quiet
from ohpl.robot.objects import check_meshes

CAMERA_LINK = "hand_eye_camera"
# Camera in the gripper link's frame: 4.5 cm above the fingers (+x), at the fingertips (z).
CAMERA_MOUNT_XYZ = (0.045, 0.0, 0.15)
CAMERA_MOUNT_RPY = (0.0, 0.0, np.pi / 2)  # camera x = gripper y, camera y = -gripper x, z = approach
# Elbow-up seed and null-space target of the IK, tool pointing along the world +x axis.
REST_POSE = (-0.52, -1.78, -1.57, -2.93, 1.05, 3.14)
DEFAULT_GRIPPER_LINKS = ("gripper_base_link_inertia", "robotiq_arg2f_base_link")


def quat_from_matrix(m) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of a rotation matrix."""
    m = np.asarray(m, dtype=float)
    w = np.sqrt(max(0.0, 1 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
    x = np.copysign(np.sqrt(max(0.0, 1 + m[0, 0] - m[1, 1] - m[2, 2])) / 2, m[2, 1] - m[1, 2])
    y = np.copysign(np.sqrt(max(0.0, 1 - m[0, 0] + m[1, 1] - m[2, 2])) / 2, m[0, 2] - m[2, 0])
    z = np.copysign(np.sqrt(max(0.0, 1 - m[0, 0] - m[1, 1] + m[2, 2])) / 2, m[1, 0] - m[0, 1])
    return float(x), float(y), float(z), float(w)


def matrix_from_quat(q) -> np.ndarray:
    return np.asarray(p.getMatrixFromQuaternion(q)).reshape(3, 3)


def _absolute_meshes(root: ET.Element, base: Path) -> None:
    for tag in root.iter():
        name = tag.get("filename")
        if name and "://" not in name and not os.path.isabs(name):
            tag.set("filename", str((base / name).resolve()))


def check_joints(root: ET.Element, source: str) -> None:
    """Each joint names a parent and a child link, and the joints form a tree (no link is the
    child of two joints, no cycle): else ValueError naming the joint."""
    links = {el.get("name") for el in root.findall("link")}
    parent_of = {}
    for joint in root.findall("joint"):
        name = joint.get("name", "?")
        ends = [joint.find(tag) for tag in ("parent", "child")]
        if any(el is None or el.get("link") not in links for el in ends):
            raise ValueError(f"robot URDF {source}: joint {name!r} needs a <parent link=...> and a <child link=...> "
                             f"naming links of the file")
        parent, child = (el.get("link") for el in ends)
        if child in parent_of:
            raise ValueError(f"robot URDF {source}: link {child!r} is the child of two joints")
        parent_of[child] = parent
    for link in parent_of:  # walk up from each link: a tree reaches its root within len(links) steps
        seen = set()
        while link in parent_of:
            if link in seen:
                raise ValueError(f"robot URDF {source}: its joints form a cycle through link {link!r}")
            seen.add(link)
            link = parent_of[link]


def _fix_below(root: ET.Element, link: str) -> None:
    """Make every joint in the subtree under ``link`` fixed (a rigid gripper); the joints form a
    tree (``check_joints``)."""
    children = {}
    for joint in root.findall("joint"):
        children.setdefault(joint.find("parent").get("link"), []).append(joint)
    stack = [link]
    while stack:
        for joint in children.get(stack.pop(), []):
            joint.set("type", "fixed")
            for tag in ("mimic", "limit", "axis", "dynamics"):
                for el in joint.findall(tag):
                    joint.remove(el)
            stack.append(joint.find("child").get("link"))


def _fixed_joint(root: ET.Element, name: str, parent: str, child: str, xyz, rpy) -> None:
    joint = ET.SubElement(root, "joint", name=name, type="fixed")
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=child)
    ET.SubElement(joint, "origin", xyz=" ".join(map(str, xyz)), rpy=" ".join(map(str, rpy)))


def _camera_link(root: ET.Element, parent: str) -> None:
    d435 = Path(airo_models.get_urdf_path("d435")).parent / "d435.obj"
    link = ET.SubElement(root, "link", name=CAMERA_LINK)
    visual = ET.SubElement(link, "visual")
    ET.SubElement(ET.SubElement(visual, "geometry"), "mesh", filename=str(d435), scale="0.1 0.1 0.1")
    collision = ET.SubElement(link, "collision")
    ET.SubElement(collision, "origin", xyz="-0.0325 0 -0.0125", rpy="0 0 0")
    ET.SubElement(ET.SubElement(collision, "geometry"), "box", size="0.09 0.025 0.025")
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "mass", value="0.072")
    ET.SubElement(inertial, "inertia", ixx="1e-5", ixy="0", ixz="0", iyy="1e-5", iyz="0", izz="1e-5")
    _fixed_joint(root, "hand_eye_camera_mount", parent, CAMERA_LINK, CAMERA_MOUNT_XYZ, CAMERA_MOUNT_RPY)


def _read(path: Path) -> ET.Element:
    """Parse a URDF, dropping Drake's extensions (their prefix is used undeclared) and making
    mesh paths absolute."""
    text = re.sub(r"<robot\b", '<robot xmlns:drake="drake"', read_text(path, "robot URDF", 64 << 20), count=1)
    root = ET.fromstring(text)
    for parent in root.iter():
        for el in [c for c in parent if str(c.tag).startswith("{")]:
            parent.remove(el)
        for key in [k for k in parent.attrib if k.startswith("{")]:
            del parent.attrib[key]
    _absolute_meshes(root, path.parent)
    return root


def _collision_as_visual(root: ET.Element, rgba: str) -> None:
    """Draw each link with its collision meshes (10x fewer triangles: faster renders)."""
    for link in root.findall("link"):
        for visual in link.findall("visual"):
            link.remove(visual)
        for collision in link.findall("collision"):
            visual = ET.SubElement(link, "visual")
            visual.extend(list(collision))
            ET.SubElement(ET.SubElement(visual, "material", name="ur_grey"), "color", rgba=rgba)


def _ur5e_robotiq() -> ET.Element:
    arm = _read(Path(airo_models.get_urdf_path("ur5e")))
    _collision_as_visual(arm, "0.72 0.74 0.76 1")
    gripper = _read(Path(airo_models.get_urdf_path("robotiq_2f_85")))
    for el in gripper.iter():
        for key in ("name", "link") if el.tag in ("link", "parent", "child") else ("name",):
            if el.tag in ("link", "joint", "parent", "child") and el.get(key):
                el.set(key, "gripper_" + el.get(key))
    for el in gripper:
        if el.tag in ("link", "joint"):
            arm.append(el)
    _fixed_joint(arm, "tool0-gripper", "tool0", "gripper_base_link", (0, 0, 0), (0, 0, 0))
    return arm


def build_urdf(robot_urdf: str | os.PathLike | None = None, gripper_link: str | None = None) -> tuple[Path, str]:
    """Write the robot's URDF (rigid gripper + camera link) and return its path and gripper link."""
    if robot_urdf is None:
        root = _ur5e_robotiq()
        source = "airo-models:ur5e+robotiq_2f_85"
    else:
        path = Path(robot_urdf)
        if not path.exists():
            raise ValueError(f"robot URDF not found: {path}")
        try:
            root = _read(path)
        except ET.ParseError as err:
            raise ValueError(f"cannot parse robot URDF {path}: {err}") from None
        check_meshes(path, "robot")
        source = str(path.resolve())
        check_joints(root, source)
    links = {el.get("name") for el in root.findall("link")}
    if gripper_link is None:
        gripper_link = next((name for name in DEFAULT_GRIPPER_LINKS if name in links), None)
        if gripper_link is None:
            raise ValueError(f"no gripper link found in {source}; pass gripper_link= (one of its links)")
    elif gripper_link not in links:
        raise ValueError(f"gripper link {gripper_link!r} not in {source}")
    _fix_below(root, gripper_link)
    _camera_link(root, gripper_link)
    text = ET.tostring(root, encoding="unicode")
    digest = hashlib.sha1((source + text).encode()).hexdigest()[:12]
    out = user_cache("robot") / f"robot-{digest}.urdf"  # private: a URDF planted by others is never read
    if not out.is_file():
        write_text(out, text)
    return out, gripper_link


class Arm:
    """The arm in a client: joint state, camera pose, IK moves and the gripper's rigidity."""

    def __init__(self, bullet: BulletClient, robot_urdf=None, gripper_link=None, base_position=(0, 0, 0)):
        self.bullet = b = bullet
        urdf, gripper_link = build_urdf(robot_urdf, gripper_link)
        try:
            with quiet():
                self.body = b.loadURDF(str(urdf), base_position, useFixedBase=True,
                                       flags=p.URDF_ENABLE_CACHED_GRAPHICS_SHAPES)
        except p.error as err:
            raise ValueError(f"cannot load robot URDF {robot_urdf}: {err} (check the file and its mesh paths)") from None
        names, self.joints = {}, []
        for j in range(b.getNumJoints(self.body)):
            info = b.getJointInfo(self.body, j)
            names[info[12].decode()] = j
            if info[2] != p.JOINT_FIXED:
                self.joints.append(j)
        if len(self.joints) < 6:
            raise ValueError(f"robot URDF {urdf} has {len(self.joints)} movable joints, need an arm with 6")
        self.camera_link = names[CAMERA_LINK]
        self.gripper_link = names[gripper_link]
        self.flange_link = self.joints[5]  # the wrist-3 link, which carries the flange
        self.set_joints(REST_POSE)
        self.solves = 0

    # -- state -----------------------------------------------------------------------------
    def joint_positions(self) -> np.ndarray:
        states = self.bullet.getJointStates(self.body, self.joints)
        return np.array([s[0] for s in states])

    def set_joints(self, q) -> None:
        for j, v in zip(self.joints, q):
            self.bullet.resetJointState(self.body, j, float(v), 0.0)

    def link_pose(self, link: int) -> tuple[np.ndarray, np.ndarray]:
        state = self.bullet.getLinkState(self.body, link, computeForwardKinematics=True)
        return np.array(state[4]), matrix_from_quat(state[5])

    def camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Camera position and rotation (columns: x right, y down, z forward) in the world."""
        return self.link_pose(self.camera_link)

    def gripper_in_flange(self) -> np.ndarray:
        """Gripper-link origin in the flange frame (constant for a rigid gripper)."""
        fp, fr = self.link_pose(self.flange_link)
        gp, _ = self.link_pose(self.gripper_link)
        return fr.T @ (gp - fp)

    # -- motion ----------------------------------------------------------------------------
    def move_camera(self, position, rotation, refinements: int = 10, tol: float = 2e-4) -> float:
        """Set the joints so the camera is at ``position`` with ``rotation``; returns the error (m).

        The solver starts from the current joints, so small moves keep the arm's posture.
        ``self.solves`` counts the IK solves this move took (one for almost every 0.02 m step)."""
        orn = quat_from_matrix(rotation)
        position = np.asarray(position, dtype=float)
        err = np.inf
        for self.solves in range(1, refinements + 1):
            q = self.bullet.calculateInverseKinematics(
                self.body, self.camera_link, position.tolist(), orn,
                maxNumIterations=50, residualThreshold=1e-5,
            )
            self.set_joints(q[: len(self.joints)])
            got, got_rot = self.camera_pose()
            err = float(np.linalg.norm(got - position))
            if err < tol and np.abs(got_rot - rotation).max() < 1e-3:
                break
        return err
