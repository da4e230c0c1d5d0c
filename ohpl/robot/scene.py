"""The task scene: floor, grey platform, the object, the goal pose, start poses and target area.

World frame: the camera always looks along +x with its up along +z (orientation held), so the
camera's right is -y. All numbers are in metres; one action moves the camera 0.02 m.

- Object: on a grey box at x = 0.55, y = 0, whose height puts the object's centre (the centre
  of its bounding box) at z = 0.44 m: the same starts, goal and region for every object, all
  within both robots' reach (a 0.21 m tall cracker box on a fixed 0.40 m box put the region's
  top corners out of the UR5's accurate reach). The box's top is the object's footprint plus
  ``PLATFORM_MARGIN`` on each side: the proxy zooms one image, where nearer things do not grow
  faster, and a 0.2 m box under a 7 cm ball filled 30 % of ``I``, and its parallax misled the
  agents (REPRODUCTION.md).
- Goal pose: the camera 0.30 m in front of the object centre (``GOAL_DEPTH``), on its axis.
- Robot: base on a 0.20 m pedestal at (-0.35, -0.40), behind and to the right of the start
  poses: no part of either robot is in the hand-eye view anywhere in the reachable region (from
  (-0.25, -0.35) on the floor, the arm's base filled up to 13 % of the view from MR, TR and BR).
- Start poses (``ohpl.proxy.task.STARTS``): 30 steps (0.60 m) behind the goal; M on the goal's axis,
  the others offset by 0.08 m (4 steps) to the camera's left/right and up/down: ML, MR, T, TL,
  TR, B, BL, BR (``START_OFFSETS``). The offset is a parameter (``start_offset``, up to
  ``MAX_START_OFFSET`` = 0.12 m), and the region's sides grow with it (``REGION_SIDE_MARGIN``).
  From M the object is 0.90 m away and the goal view is the centred box of side
  360 * 0.30 / 0.90 = 120 px in ``I``; every start sees the object (offsets of at most 0.08 m
  move it at most 34 px from the centre of a 0.84 m wide view).
- Target area: the camera positions whose view, at the object's depth, has a Jaccard index
  above 0.8 with the goal view (``ohpl.proxy.task.is_success``, the proxy's test). With the 50 deg
  camera the goal view is 0.280 m wide; the area reaches along the axis from 0.032 m in front
  of the goal to 0.035 m behind it, sideways 0.031 m along one axis at the goal depth, and it
  holds the whole cube of +-0.0155 m around the goal (corners included), so a camera on the
  0.02 m action grid within one half step of the goal on each axis succeeds.
  ``target_area_extent`` recomputes these numbers.
- Reachable region: the box of camera positions from 0.04 m behind the starts to 0.04 m beyond
  the goal along x, and +-0.14 m (7 steps) around the axis in y and z; an action that would
  leave it leaves the robot where it is. Both robots reach all of it with the orientation held
  (at its back top corners the UR5 is near full stretch), and it keeps the fingertips at least
  0.16 m from the front face of a platform up to 0.2 m deep (an object up to 0.19 m), so the
  robot never touches platform or object. The robot's foremost point is the camera (1 mm ahead
  of it), so an object whose front face, moving mode included, would come within
  ``MIN_CLEARANCE`` of the region's front is refused: deeper than 0.41 m static, 0.34 m moving.
- Moving mode: the object floats at the same height (no platform); every step it moves by a
  velocity drawn afresh in x, y and z, up to 0.01 m per step per axis, kept within 0.04 m
  (x) and 0.06 m (y, z) of where it started, so its goal pose stays inside the region
  (``move_speed`` and ``move_range``, checked by ``check_motion``; speed 0 floats it in place).
"""

from __future__ import annotations

import numpy as np

from ohpl.robot.arm import Arm
from ohpl.robot.camera import Intrinsics, square_jaccard
from ohpl.robot.objects import load_object, resolve_object
from ohpl.robot.sim import p, quiet
from ohpl.proxy.task import START_GRID, STARTS, is_success

STEP = 0.02
GOAL_DEPTH = 0.30
START_STEPS = 30
START_OFFSET = 0.08
OBJECT_XY = (0.55, 0.0)
PLATFORM_MARGIN = 0.005  # the platform's top: the object's footprint plus this on each side
SCENE = "ohpl-scene/2"  # 2: the platform fits the object (1: 0.2 x 0.2 m for every object)
OBJECT_CENTRE_Z = 0.44
ROBOT_BASE = (-0.35, -0.40, 0.20)
PEDESTAL_SIDE = 0.16
REGION_MARGIN = 0.04
REGION_SIDE_MARGIN = 0.06  # the region reaches this far beyond the outer starts, in y and z
REGION_HALF_WIDTH = START_OFFSET + REGION_SIDE_MARGIN  # 0.14 at the default offset
# The largest start offset: with the region grown to offset + REGION_SIDE_MARGIN, every start is
# reached from REST_POSE and every corner of the region by 0.02 m steps from every start with an IK
# error of at most 0.2 mm and the orientation held (1e-3), both robots, the clearance to a cracker
# box unchanged (0.216 m) and no robot pixel in view. Steps of 0.01 m: the shared UR5 reaches the
# region of 0.12 m; at 0.13 m its corner errs 4.8 mm (the UR5e's: at 0.16 m, 8 mm at 0.18 m).
MAX_START_OFFSET = 0.12
MOVE_SPEED = 0.01
MOVE_RANGE = (0.04, 0.06, 0.06)
MIN_CLEARANCE = 0.05  # m between the region's front and the object's (or platform's) front face

# Camera rotation in the world: columns x right = -y, y down = -z, z forward = +x.
CAMERA_ROTATION = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def start_offsets(offset: float = START_OFFSET) -> dict:
    """Start offsets (right, up) in the camera frame, metres, keyed by the start names (M, ML, ...)."""
    return {name: (offset * START_GRID[name][0], offset * START_GRID[name][1]) for name in STARTS}


START_OFFSETS = start_offsets()
MODES = ("static", "moving")


def check_motion(start_offset: float = START_OFFSET, move_speed: float = MOVE_SPEED, move_range=MOVE_RANGE):
    """``(start_offset, move_speed, move_range)`` as floats, or a one-line ValueError naming the limit."""
    offset, speed = float(start_offset), float(move_speed)
    rng = tuple(float(v) for v in move_range)
    if not 0.0 <= offset <= MAX_START_OFFSET:
        raise ValueError(f"start_offset must be in [0, {MAX_START_OFFSET}] m (the largest offset the robots reach "
                         f"with the orientation held), got {start_offset}")
    half = offset + REGION_SIDE_MARGIN
    if len(rng) != 3 or not (0.0 <= rng[0] <= REGION_MARGIN and all(0.0 <= v <= half for v in rng[1:])):
        raise ValueError(f"move_range must be 3 values (x, y, z) in [0, {REGION_MARGIN}] x [0, {half:.2f}]^2 m "
                         f"(the goal pose stays in the region), got {move_range}")
    if not 0.0 <= speed <= min(rng):
        raise ValueError(f"move_speed must be in [0, {min(rng)}] m per step (at most the smallest move_range), "
                         f"got {move_speed}")
    return offset, speed, rng


def camera_offset(right: float, up: float, forward: float) -> np.ndarray:
    """World displacement of a move expressed in the camera frame (right, up, forward)."""
    return CAMERA_ROTATION @ np.array([right, -up, forward])


def view_jaccard(intr: Intrinsics, camera_position, object_centre, goal_depth=GOAL_DEPTH) -> float:
    """Jaccard index, at the object's depth, of the camera's view and the goal view."""
    rel = CAMERA_ROTATION.T @ (np.asarray(object_centre) - np.asarray(camera_position))
    if rel[2] <= 0:
        return 0.0
    return square_jaccard(intr.footprint(rel[2]), rel[:2], intr.footprint(goal_depth), (0.0, 0.0))


def target_area_extent(intr: Intrinsics = Intrinsics()) -> dict:
    """The target area's size (m): on-axis depth range, one-axis lateral reach, inscribed cube."""
    c = np.array([GOAL_DEPTH, 0.0, 0.0])

    def inside(forward=0.0, right=0.0, up=0.0):
        return is_success(view_jaccard(intr, camera_offset(right, up, forward), c))

    def reach(fn, lo=0.0, hi=0.2):
        for _ in range(40):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if fn(mid) else (lo, mid)
        return lo

    corners = lambda h: all(inside(a * h, b * h, d * h) for a in (-1, 1) for b in (-1, 1) for d in (-1, 1))
    return {
        "goal_depth": GOAL_DEPTH,
        "goal_view_width": intr.footprint(GOAL_DEPTH),
        "forward": reach(lambda h: inside(forward=h)),
        "backward": reach(lambda h: inside(forward=-h)),
        "lateral": reach(lambda h: inside(right=h)),
        "cube_half_side": reach(corners),
    }


class Scene:
    """Floor, platform (static mode), object and robot in one client, with the task geometry."""

    def __init__(self, sim, object="mug", mode="static", robot_urdf=None, gripper_link=None,
                 intrinsics: Intrinsics = Intrinsics(), start_offset: float = START_OFFSET,
                 move_speed: float = MOVE_SPEED, move_range=MOVE_RANGE):
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}; valid: {', '.join(MODES)}")
        self.start_offset, self.move_speed, self.move_range = check_motion(start_offset, move_speed, move_range)
        self.start_offsets = start_offsets(self.start_offset)
        self.region_half_width = self.start_offset + REGION_SIDE_MARGIN
        self.sim, self.mode, self.intrinsics = sim, mode, intrinsics
        self.bullet = b = sim.bullet
        self.spec = resolve_object(str(object))
        self.floor = b.loadURDF("plane.urdf")
        with quiet():
            self.object = load_object(b, self.spec, (*OBJECT_XY, 0.0), fixed=True)
        self.object_orientation = b.getBasePositionAndOrientation(self.object)[1]
        self._centre = self._measure_centre()
        # Every object's centre at OBJECT_CENTRE_Z: the same starts, goal and region for all.
        top = OBJECT_CENTRE_Z - self._centre[2]
        if top < 0:
            raise ValueError(f"object {self.spec.name!r} is {2 * self._centre[2]:.2f} m tall; the scene "
                             f"holds objects up to {2 * OBJECT_CENTRE_Z:.2f} m (its centre at z = {OBJECT_CENTRE_Z} m)")
        self._place_object(self._centre + (0.0, 0.0, top))
        self.platform = None
        if mode == "static":
            half = [*(self.footprint() / 2 + PLATFORM_MARGIN), top / 2]
            self.platform = self._box(half, (0.5, 0.5, 0.5, 1), (*self._centre[:2], top / 2))  # under the object
        pedestal = [PEDESTAL_SIDE / 2, PEDESTAL_SIDE / 2, ROBOT_BASE[2] / 2]
        self.pedestal = self._box(pedestal, (0.3, 0.3, 0.3, 1), (*ROBOT_BASE[:2], ROBOT_BASE[2] / 2))
        self.arm = Arm(b, robot_urdf, gripper_link, ROBOT_BASE)
        self.home_centre = self.object_centre()
        self.home_goal = self.home_centre - GOAL_DEPTH * CAMERA_ROTATION[:, 2]
        w = self.region_half_width
        lo = camera_offset(-w, -w, -START_STEPS * STEP - REGION_MARGIN)
        hi = camera_offset(w, w, REGION_MARGIN)
        self.region = (self.home_goal + np.minimum(lo, hi), self.home_goal + np.maximum(lo, hi))
        self._check_clearance()

    def _box(self, half_extents, rgba, position) -> int:
        """A fixed box body of ``half_extents`` (m) centred at ``position``."""
        b = self.bullet
        return b.createMultiBody(0, b.createCollisionShape(p.GEOM_BOX, halfExtents=half_extents),
                                 b.createVisualShape(p.GEOM_BOX, halfExtents=half_extents, rgbaColor=rgba), position)

    # -- geometry --------------------------------------------------------------------------
    def object_centre(self) -> np.ndarray:
        """Centre of the object's bounding box (all links)."""
        return self._centre.copy()

    def _aabb(self) -> tuple[np.ndarray, np.ndarray]:
        links = range(-1, self.bullet.getNumJoints(self.object))
        boxes = np.array([self.bullet.getAABB(self.object, link) for link in links])
        return boxes[:, 0].min(0), boxes[:, 1].max(0)

    def _measure_centre(self) -> np.ndarray:
        lo, hi = self._aabb()
        return (lo + hi) / 2

    def footprint(self) -> np.ndarray:
        """The object's extent (m) along x and y."""
        lo, hi = self._aabb()
        return (hi - lo)[:2]

    def start_position(self, start) -> np.ndarray:
        """Camera position of a named start, or of ``(right, up)`` offsets in metres."""
        if isinstance(start, str):
            if start not in self.start_offsets:
                raise ValueError(f"unknown start {start!r}; valid: {', '.join(STARTS)}")
            start = self.start_offsets[start]
        right, up = (float(v) for v in start)
        pos = self.home_goal + camera_offset(right, up, -START_STEPS * STEP)
        if not self.in_region(pos):
            raise ValueError(f"start {start} is outside the reachable region "
                             f"(+-{self.region_half_width:.2f} m right/up around the goal axis)")
        return pos

    def in_region(self, position) -> bool:
        return bool(np.all(position >= self.region[0] - 1e-9) and np.all(position <= self.region[1] + 1e-9))

    def goal_position(self) -> np.ndarray:
        return self.object_centre() - GOAL_DEPTH * CAMERA_ROTATION[:, 2]

    def view_jaccard(self, camera_position) -> float:
        return view_jaccard(self.intrinsics, camera_position, self.object_centre())

    def clearance(self, margin: float = 0.05) -> float:
        """Smallest distance (m, capped at ``margin``) from the robot to the object or platform."""
        dists = [margin]
        for body in (self.object, self.platform):
            if body is not None:
                pts = self.bullet.getClosestPoints(self.arm.body, body, margin)
                dists += [pt[8] for pt in pts]
        return min(dists)

    def _check_clearance(self) -> None:
        """Refuse an object so deep that the robot, at the region's front, could touch it."""
        depth = self.footprint()[0]
        nearest = PLATFORM_MARGIN if self.mode == "static" else self.move_range[0]  # platform's margin, or drift
        deepest = 2 * (self.home_centre[0] - nearest - self.region[1][0] - MIN_CLEARANCE)
        if depth > deepest:
            raise ValueError(f"object {self.spec.name!r} is {depth:.2f} m deep along the camera axis; in "
                             f"{self.mode} mode the scene keeps the robot {MIN_CLEARANCE} m clear of objects "
                             f"up to {deepest:.2f} m deep")

    # -- moving object ---------------------------------------------------------------------
    def reset_object(self) -> None:
        self._place_object(self.home_centre)

    def move_object(self, rng: np.random.Generator) -> np.ndarray:
        """One step of the floating object: fresh random velocity (m/step), kept in range."""
        velocity = rng.uniform(-self.move_speed, self.move_speed, 3)
        centre = self.object_centre() + velocity
        centre = np.clip(centre, self.home_centre - self.move_range, self.home_centre + self.move_range)
        self._place_object(centre)
        return velocity

    def _place_object(self, centre) -> None:
        base = np.array(self.bullet.getBasePositionAndOrientation(self.object)[0])
        self.bullet.resetBasePositionAndOrientation(self.object, base + (np.asarray(centre) - self._centre),
                                                    self.object_orientation)
        self._centre = np.array(centre, dtype=float)

    # -- views -----------------------------------------------------------------------------
    def workspace_view(self, width=360, height=360, light="left") -> np.ndarray:
        """Third-person view of the robot and the object (for GIFs and figures)."""
        target = (self.home_goal + self.home_centre) / 2 - np.array([0.25, 0.1, 0.1])
        view = p.computeViewMatrix(target + np.array([0.1, 1.3, 0.7]), target, (0, 0, 1))
        proj = p.computeProjectionMatrixFOV(60, width / height, 0.05, 10)
        return self.sim.render(width, height, view, proj, light)
