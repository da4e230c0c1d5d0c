"""The robot workspace: scene, arm, camera, actions, target box, lights, env API, capture, deploy."""

import json
import os

import numpy as np
import pybullet as p
import pytest

from ohpl import ACTIONS
from ohpl.proxy.images import jaccard, to_state
from ohpl.robot.objects import object_record, resolve_object
from ohpl.robot import ReachEnv
from ohpl.robot import scene as sc
from ohpl.robot.arm import REST_POSE
from ohpl.proxy.task import T_MAX
from ohpl.robot.capture import capture, mask_jaccard, object_mask, silhouette_depth, target_box
from ohpl.robot.deploy import ReachTrials, reach, success_stats

YCB = "/work/shared/assets/ycb"
UR5_URDF = "/work/shared/assets/ur5_robotiq/urdf/ur5_robotiq_85.urdf"
needs_ycb = pytest.mark.skipif(not os.path.isdir(os.environ.get("OHPL_YCB_DIR", "")),
                               reason="OHPL_YCB_DIR unset: the YCB objects are not available "
                                      "(ohpl fetch-ycb, then export OHPL_YCB_DIR)")
OBJECT = "mug"  # in both the YCB and the pybullet_data sets
A = {robot: i for i, (_, robot) in enumerate(ACTIONS)}


@pytest.fixture(scope="module")
def env():
    e = ReachEnv(OBJECT)
    yield e
    e.close()


def robot_pixels(e) -> int:
    """Pixels of the robot or its pedestal in the hand-eye view."""
    _, seg = e.hand_eye_view(segmentation=True)
    return int(np.isin(seg, [e.scene.arm.body, e.scene.pedestal]).sum())


def centroid_and_area(mask):
    ys, xs = np.nonzero(mask)
    return np.array([xs.mean(), ys.mean()]), mask.mean()


@pytest.mark.parametrize("robot_urdf", [None, UR5_URDF], ids=["ur5e-airo", "ur5-shared"])
def test_scene_builds_and_gripper_is_rigid(robot_urdf):
    e = ReachEnv(OBJECT, robot_urdf=robot_urdf)
    try:
        e.reset(seed=0)
        arm = e.scene.arm
        ref = arm.gripper_in_flange()
        drift, errors = 0.0, []
        for k in range(T_MAX):  # a zig-zag episode over the region
            _, _, term, trunc, info = e.step([A["move_forward"], A["move_left"], A["move_up"]][k % 3])
            drift = max(drift, float(np.linalg.norm(arm.gripper_in_flange() - ref)))
            errors.append(info["ik_error"])
            assert e.scene.clearance() > 0, "the robot touched the object or platform"
            if term or trunc:
                break
        assert drift <= 1e-3
        assert max(errors) <= 2e-3
        lo, hi = e.scene.region  # every corner of the region is reached step by step
        for corner in np.array(np.meshgrid(*zip(lo, hi))).T.reshape(-1, 3):
            arm.set_joints(REST_POSE)
            here = e.scene.start_position("M")
            arm.move_camera(here, sc.CAMERA_ROTATION, refinements=30)
            n = int(np.ceil(np.abs(corner - here).max() / sc.STEP))
            err = max(arm.move_camera(here + (corner - here) * k / n, sc.CAMERA_ROTATION) for k in range(1, n + 1))
            assert err <= 2e-3, corner
            assert robot_pixels(e) == 0, f"the robot is in the hand-eye view at {corner}"
        for start in sc.STARTS:
            e.reset(options={"start": start})
            assert robot_pixels(e) == 0, f"the robot is in the hand-eye view from {start}"
        assert e.renderer in ("egl", "tiny")
    finally:
        e.close()


@needs_ycb
@pytest.mark.parametrize("name", ["cracker", "baseball"])
def test_scene_with_ycb_objects(name):
    e = ReachEnv(name)
    try:
        e.reset(seed=0)
        assert e.scene.spec.source == "ycb"
        assert object_mask(e).sum() > 100  # the object is in view from M
        # the platform: the object's footprint plus the margin, under it, its top at the object's bottom
        lo, hi = (np.array(v) for v in e.sim.bullet.getAABB(e.scene.platform))
        obj_lo, obj_hi = e.scene._aabb()
        np.testing.assert_allclose((hi - lo)[:2], obj_hi[:2] - obj_lo[:2] + 2 * sc.PLATFORM_MARGIN, atol=2e-3)
        np.testing.assert_allclose((hi + lo)[:2] / 2, (obj_hi + obj_lo)[:2] / 2, atol=1e-3)
        assert abs(hi[2] - obj_lo[2]) < 2e-3
    finally:
        e.close()


def test_scene_with_fallback_object(monkeypatch):
    monkeypatch.delenv("OHPL_YCB_DIR", raising=False)
    e = ReachEnv("duck")
    try:
        e.reset(seed=0)
        assert e.scene.spec.source == "pybullet_data"
        assert object_mask(e).sum() > 50
    finally:
        e.close()


def test_every_action_moves_the_camera_one_step_the_right_way(env):
    env.reset(seed=0, options={"start": "M"})
    expected = {"move_left": (0, 1, 0), "move_right": (0, -1, 0), "move_up": (0, 0, 1), "move_down": (0, 0, -1),
                "move_forward": (1, 0, 0), "move_backward": (-1, 0, 0), "stop": (0, 0, 0)}
    for robot, direction in expected.items():
        before, rot_before = env.scene.arm.camera_pose()
        env.step(A[robot])
        after, rot_after = env.scene.arm.camera_pose()
        np.testing.assert_allclose(after - before, sc.STEP * np.array(direction), atol=2e-3)
        np.testing.assert_allclose(rot_after, rot_before, atol=1e-3)  # orientation held


def test_image_moves_as_under_the_matching_proxy_action(env):
    """Shift left in the proxy (box x decreases) and move left in the robot move the object the same way."""
    env.reset(seed=0, options={"start": "M"})
    for _ in range(10):
        env.step(A["move_forward"])
    image_mask = object_mask(env)
    box = (90, 90, 180)
    proxy = {"shift_left": (-18, 0, 0), "shift_right": (18, 0, 0), "shift_up": (0, -18, 0),
             "shift_down": (0, 18, 0), "zoom_in": (18, 18, -36), "zoom_out": (-18, -18, 36)}

    def crop_stats(b):
        x, y, w = b
        return centroid_and_area(to_state(image_mask[y:y + w, x:x + w, None].astype(np.uint8).repeat(3, 2))[..., 0] > 0)

    c0, a0 = crop_stats(box)
    for i, (name, robot) in enumerate(ACTIONS[:6]):
        pc, pa = crop_stats(tuple(np.add(box, proxy[name])))
        start = env.scene.arm.joint_positions(), env.command.copy()
        rc0, ra0 = centroid_and_area(object_mask(env))
        env.step(i)
        rc, ra = centroid_and_area(object_mask(env))
        env.scene.arm.set_joints(start[0])
        env.command = start[1]
        if name.startswith("shift"):
            axis = 0 if name in ("shift_left", "shift_right") else 1
            assert np.sign(pc - c0)[axis] == np.sign(rc - rc0)[axis] != 0, name
        else:
            assert np.sign(pa - a0) == np.sign(ra - ra0) != 0, name


def test_goal_view_matches_the_crop_of_I_at_the_target_box(env):
    env.reset(seed=0, options={"start": "M"})
    at_centre = target_box(env)
    assert at_centre == (120, 120, 120)  # centred, side 360 * 0.30 / 0.90
    image_mask = object_mask(env)
    depth, match = silhouette_depth(env)  # leaves the camera at the goal pose
    goal_mask = object_mask(env)
    env.reset(seed=0, options={"start": "M"})
    box = target_box(env, depth)
    assert match == pytest.approx(mask_jaccard(image_mask, box, goal_mask)) and match >= 0.9
    assert match >= mask_jaccard(image_mask, at_centre, goal_mask)
    assert abs(depth - sc.GOAL_DEPTH) < 0.1  # within the object, whose outline is nearer than its centre


def test_target_area_and_starts():
    ext = sc.target_area_extent()
    assert ext["cube_half_side"] > sc.STEP / 2  # a grid point within half a step succeeds
    e = ReachEnv(OBJECT, mode="static")
    try:
        for start in sc.STARTS:
            e.reset(options={"start": start})
            assert not e._info()["success"]
            assert object_mask(e).sum() > 100, f"object not in view from {start}"
            depth = (e.scene.goal_position() - e.command) @ sc.CAMERA_ROTATION[:, 2]
            assert depth == pytest.approx(sc.START_STEPS * sc.STEP)
            box = target_box(e)
            assert jaccard(box, (120, 120, 120)) > 0.3
    finally:
        e.close()


def test_each_light_changes_the_image(env):
    env.reset(seed=0, options={"start": "M"})
    for _ in range(20):
        env.step(A["move_forward"])
    images = {light: env.hand_eye_view(light).astype(int) for light in ("left", "right", "above")}
    mask = object_mask(env)
    for a, b in (("left", "right"), ("left", "above"), ("right", "above")):
        assert np.abs(images[a] - images[b])[mask].mean() > 5, (a, b)


def test_egl_shadow_map_pass_is_off(env, tmp_path):
    import ctypes
    import pkgutil

    from ohpl.robot import egl_shadows

    if env.renderer != "egl":
        pytest.skip("EGL unavailable")
    path = pkgutil.get_loader("eglRenderer").get_filename()
    offset = egl_shadows._flag_offset(os.path.realpath(path))  # None unless a one-byte symbol
    assert offset is not None and ctypes.c_uint8.from_address(egl_shadows._load_address(path) + offset).value == 0
    not_elf = tmp_path / "plugin.so"
    not_elf.write_bytes(b"not an ELF file")
    assert egl_shadows._symbol(not_elf.read_bytes(), egl_shadows.SYMBOL) is None
    assert not egl_shadows.disable_shadow_map(str(not_elf))  # not loaded: left alone


def test_check_env_and_seeding():
    from gymnasium.utils.env_checker import check_env

    e = ReachEnv(OBJECT, mode="moving")
    try:
        check_env(e, skip_render_check=True)
        o1, _ = e.reset(seed=3)
        t1 = [e.step(A["move_forward"])[4]["object_position"] for _ in range(3)]
        o2, _ = e.reset(seed=3)
        t2 = [e.step(A["move_forward"])[4]["object_position"] for _ in range(3)]
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_allclose(t1, t2)
        assert np.linalg.norm(t1[-1] - e.scene.home_centre) > 0  # the object moved
        assert e.scene.platform is None
        assert e.render().shape == (360, 360, 3)
    finally:
        e.close()


@pytest.mark.parametrize("kwargs,match", [
    ({"start": "X"}, "valid: M, ML"), ({"start": (0.5, 0.0)}, "outside the reachable region"),
    ({"light": "side"}, "valid: left, right, above"), ({"mode": "flying"}, "valid: static, moving"),
    ({"renderer": "vulkan"}, "valid: auto, egl, tiny"),
])
def test_bad_input_is_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ReachEnv(OBJECT, **kwargs)


def box_obj(path, x, y, z):
    """A plain box mesh (m) as an OBJ file."""
    corners = [(a * x / 2, b * y / 2, c * z) for a in (-1, 1) for b in (-1, 1) for c in (0, 1)]
    faces = [(1, 3, 4, 2), (5, 6, 8, 7), (1, 2, 6, 5), (3, 7, 8, 4), (1, 5, 7, 3), (2, 4, 8, 6)]
    path.write_text("".join(f"v {a} {b} {c}\n" for a, b, c in corners)
                    + "".join("f " + " ".join(map(str, face)) + "\n" for face in faces))
    return path


@pytest.mark.parametrize("size,mode,match", [
    ((0.45, 0.1, 0.1), "static", "0.45 m deep.*up to 0.41 m"),
    ((0.37, 0.1, 0.1), "moving", "0.37 m deep.*moving mode.*up to 0.34 m"),
    ((0.1, 0.1, 0.95), "static", "0.95 m tall"),
])
def test_objects_too_big_for_the_scene_are_refused(tmp_path, size, mode, match):
    with pytest.raises(ValueError, match=match):
        ReachEnv(str(box_obj(tmp_path / "box.obj", *size)), mode)
    ReachEnv(str(box_obj(tmp_path / "fits.obj", 0.33, 0.1, 0.1)), "moving").close()


def test_step_refuses_bad_action(env):
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(7)


def test_forward_policy_reaches_from_M_and_stats(env, tmp_path):
    res = reach(lambda obs: A["move_forward"], env, ReachTrials("M", "left", trials=1), gif=tmp_path / "r.gif")
    # the target area begins 0.035 m behind the goal: success on step 29 of the 30
    assert res["success_ratio"] == 1.0 and res["episodes"][0]["steps"] == sc.START_STEPS - 1
    assert (tmp_path / "r.gif").stat().st_size > 0
    assert success_stats([1, 0, 1, 1]) == (0.75, pytest.approx(np.sqrt(0.75 * 0.25 / 4)))


def test_capture_writes_I_box_tests_and_manifest(tmp_path):
    res = capture(OBJECT, tmp_path, test_images=False)
    box = json.loads((tmp_path / "target.json").read_text())
    assert {k: box[k] for k in "xyw"} == dict(zip("xyw", res["box"])) and res["silhouette_mask_jaccard"] >= 0.9
    assert box["object"] == object_record(resolve_object(OBJECT))  # what an agent trained on it records
    assert box["x"] == box["y"] and 100 <= box["w"] <= 120  # centred; the mug's outline is nearer than its centre
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["params"]["box_at_object_centre"] == [120, 120, 120]
    assert manifest["params"]["silhouette_depth"] == pytest.approx(res["silhouette_depth"])
    assert manifest["renderer"] in ("egl", "tiny") and manifest["params"]["object"] == OBJECT
    from ohpl.proxy.images import load_image

    assert load_image(tmp_path / "image.png").shape == (360, 360, 3)


def test_cli_commands_refuse_bad_input(tmp_path):
    import argparse

    from ohpl.robot.cli import add_commands

    parser = argparse.ArgumentParser()
    add_commands(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["capture", "--object", OBJECT, "--out", str(tmp_path), "--light", "side"])
    with pytest.raises(ValueError, match="valid: left, right, above"):
        args.func(args)
    args = parser.parse_args(["reach", "--agent", str(tmp_path / "none.pt"), "--object", OBJECT, "--start", "Q"])
    with pytest.raises(ValueError, match="unknown start"):
        args.func(args)
    args = parser.parse_args(["reach", "--agent", str(tmp_path / "none.pt"), "--object", OBJECT])
    with pytest.raises(ValueError, match="agent file not found"):
        args.func(args)


def test_bullet_client_binds_its_physics_client(env):
    from ohpl.robot.bullet import BulletClient

    bullet = env.scene.bullet
    assert bullet.id == env.sim.client and bullet.GEOM_BOX == p.GEOM_BOX
    other = BulletClient(p.connect(p.DIRECT))  # a second client: each call goes to its own
    try:
        other.createMultiBody(0, other.createCollisionShape(p.GEOM_SPHERE, radius=0.1))
        assert other.getNumBodies() == 1 < bullet.getNumBodies() == p.getNumBodies(physicsClientId=env.sim.client)
    finally:
        p.disconnect(physicsClientId=other.id)
    assert bullet.getBasePositionAndOrientation(env.scene.object) == p.getBasePositionAndOrientation(
        env.scene.object, physicsClientId=env.sim.client)
    for bad in (-1, 1.0, True, "0"):
        with pytest.raises(ValueError, match="physics client id"):
            BulletClient(bad)


def test_every_pybullet_call_of_the_env_goes_to_its_own_client():
    import subprocess
    import sys

    script = f"""
import pybullet as p
from ohpl import ACTIONS
from ohpl.robot import ReachEnv
decoy = p.connect(p.DIRECT)  # client 0, where a call without physicsClientId goes
e = ReachEnv({OBJECT!r}, mode="moving")
e.reset(seed=0, options={{"start": "TL"}})
for a in range(len(ACTIONS)):
    e.step(a)
e.hand_eye_view(segmentation=True)
e.scene.workspace_view(64, 64)
e.scene.clearance()
e.close()
print(decoy, p.getNumBodies(physicsClientId=decoy))
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split()[-2:] == ["0", "0"]  # nothing loaded into the decoy, nothing read from it
