"""The hand-eye camera: intrinsics and the projections between views.

A pinhole camera modelled on the colour imager of a RealSense D435, cropped square:
360x360 pixels, vertical = horizontal field of view 50 deg, so the focal length is
``f = 180 / tan(25 deg) = 386.0`` px with the principal point at the image centre (180, 180);
near 0.01 m, far 5 m. Camera frame as in OpenCV: x right, y down, z forward (the gripper's
approach axis).

A camera at distance ``d`` from a plane facing it sees a square of side ``2 d tan(fov/2)`` of
that plane. The goal-pose view seen from the start pose is therefore a square box in ``I``:
its centre is the goal camera's position projected through the intrinsics at the object's depth,
its side ``W * d_goal / d_start`` (both depths measured to the object along the optical axis).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from ohpl.robot.sim import p

from ohpl import IMAGE_SIZE


@dataclass(frozen=True)
class Intrinsics:
    fov_deg: float = 50.0
    size: int = IMAGE_SIZE
    near: float = 0.01
    far: float = 5.0

    @property
    def focal(self) -> float:
        return self.size / 2 / math.tan(math.radians(self.fov_deg) / 2)

    @property
    def matrix(self) -> np.ndarray:
        c = self.size / 2
        return np.array([[self.focal, 0, c], [0, self.focal, c], [0, 0, 1.0]])

    def projection(self):
        return p.computeProjectionMatrixFOV(self.fov_deg, 1.0, self.near, self.far)

    def footprint(self, depth: float) -> float:
        """Side (m) of the square seen at ``depth``."""
        return 2 * depth * math.tan(math.radians(self.fov_deg) / 2)

    def project(self, point_cam) -> np.ndarray:
        """Pixel (u, v) of a point given in the camera frame (x right, y down, z forward)."""
        x, y, z = point_cam
        return self.matrix[:2, :2] @ np.array([x / z, y / z]) + self.size / 2

    def view_box(self, cam_rotation, cam_position, goal_position, depth_goal: float) -> tuple[int, int, int]:
        """Box ``(x, y, w)`` in this camera's image covering what a camera at ``goal_position``
        (same orientation) sees at the object's depth, ``depth_goal`` ahead of the goal camera."""
        centre = np.asarray(cam_rotation).T @ (np.asarray(goal_position) - np.asarray(cam_position))
        centre[2] += depth_goal  # the goal's optical axis meets the object plane here
        side = self.footprint(depth_goal)
        u, v = self.project(centre)
        w = self.focal * side / centre[2]
        return int(round(u - w / 2)), int(round(v - w / 2)), int(round(w))


def view_matrix(rotation, position):
    """PyBullet view matrix of a camera at ``position`` whose columns of ``rotation`` are x, y, z."""
    rotation = np.asarray(rotation)
    eye = np.asarray(position)
    return p.computeViewMatrix(eye, eye + rotation[:, 2], -rotation[:, 1])


def square_jaccard(side_a, centre_a, side_b, centre_b) -> float:
    """Jaccard index of two axis-aligned squares in a plane (sides, 2-D centres)."""
    lo = np.maximum(np.subtract(centre_a, side_a / 2), np.subtract(centre_b, side_b / 2))
    hi = np.minimum(np.add(centre_a, side_a / 2), np.add(centre_b, side_b / 2))
    inter = float(np.prod(np.clip(hi - lo, 0, None)))
    return inter / (side_a**2 + side_b**2 - inter)
