"""Capture the proxy's single image ``I`` and its target box, plus the test images.

``I`` is the hand-eye view from the M start lit from the left; its target box is the goal-pose
view projected through the intrinsics (``Intrinsics.view_box``), computed from the poses the robot
actually reached, never drawn by hand.

A box in ``I`` matches a camera pose exactly only for a plane at one depth. The plane is the
object's silhouette (``silhouette_depth``): the depth at which the crop of ``I`` best matches what
the camera sees at the goal pose (Jaccard of object masks). For a box, whose front face makes the
outline, that plane lies in front of the centre; projected at the centre instead, the box would
ask the agent to stop about two steps (0.04 m) short of the goal.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ohpl.proxy.images import save_image, to_state
from ohpl.provenance.manifest import provenance, write_json
from ohpl.proxy.task import STARTS
from ohpl.robot.objects import object_record
from ohpl.robot import scene as sc
from ohpl.robot.env import ReachEnv
from ohpl.robot.sim import LIGHTS


def target_box(env: ReachEnv, depth: float = sc.GOAL_DEPTH) -> tuple[int, int, int]:
    """The goal view, cut at ``depth`` ahead of the goal camera, as a box in the current hand-eye image."""
    pos, rot = env.scene.arm.camera_pose()
    return env.scene.intrinsics.view_box(rot, pos, env.scene.goal_position(), depth)


def object_mask(env: ReachEnv, light=None) -> np.ndarray:
    """Where the object is in the current hand-eye view."""
    _, seg = env.hand_eye_view(light, segmentation=True)
    return seg == env.scene.object


def mask_jaccard(image_mask: np.ndarray, box, goal_mask: np.ndarray) -> float:
    """Jaccard index of the object in the crop of ``image_mask`` at ``box`` and in ``goal_mask``,
    both as the agent sees them (84 x 84); 0 for a box that leaves the image."""
    x, y, w = box
    if x < 0 or y < 0 or x + w > image_mask.shape[1] or y + w > image_mask.shape[0] or w < 1:
        return 0.0

    def seen(mask, box=None):
        return to_state(np.repeat(mask[..., None].astype(np.uint8) * 255, 3, 2), box)[..., 0] > 127

    crop, goal = seen(image_mask, box), seen(goal_mask)
    union = (crop | goal).sum()
    return float((crop & goal).sum() / union) if union else 0.0


def silhouette_depth(env: ReachEnv, reach: float = 0.15, step: float = 0.0025) -> tuple[float, float]:
    """Depth ahead of the goal camera (``GOAL_DEPTH`` +- ``reach``) at which the box cut from the
    current view best matches the goal-pose view, and that Jaccard index. Leaves the camera at
    the goal pose."""
    image_mask = object_mask(env)
    pos, rot = env.scene.arm.camera_pose()
    env.scene.arm.move_camera(env.scene.goal_position(), sc.CAMERA_ROTATION, refinements=30)
    goal_mask = object_mask(env)
    goal = env.scene.goal_position()
    depths = sc.GOAL_DEPTH + np.arange(-reach, reach + step / 2, step)
    scores = [mask_jaccard(image_mask, env.scene.intrinsics.view_box(rot, pos, goal, d), goal_mask) for d in depths]
    best = max(range(len(depths)), key=lambda k: (round(scores[k], 3), -abs(depths[k] - sc.GOAL_DEPTH)))
    return float(depths[best]), float(scores[best])


def capture(object, out_dir, light="left", renderer="auto", robot_urdf=None, test_images=True) -> dict:
    """Write ``image.png``, ``target.json``, ``object.png`` (the goal view), the test images of
    the 9 starts x 3 lights with ``test/boxes.json``, and ``manifest.json`` into ``out_dir``."""
    out = Path(out_dir)
    env = ReachEnv(object, start="M", light=light, renderer=renderer, robot_urdf=robot_urdf)
    try:
        env.reset(seed=0)
        image, box_at_centre = env.render(), target_box(env)
        depth, match = silhouette_depth(env)
        save_image(out / "object.png", env.hand_eye_view())  # silhouette_depth left the camera at the goal
        env.reset(seed=0)
        box = target_box(env, depth)
        save_image(out / "image.png", image)
        write_json(out / "target.json", {**dict(zip("xyw", box)), "object": object_record(env.scene.spec)})
        boxes = {}
        if test_images:
            for start in STARTS:
                for lit in LIGHTS:
                    env.reset(options={"start": start, "light": lit})
                    name = f"{start}_{lit}"
                    save_image(out / "test" / f"{name}.png", env.render())
                    boxes[name] = dict(zip("xyw", target_box(env, depth)))
            write_json(out / "test" / "boxes.json", boxes)
        spec = env.scene.spec
        params = {"object": spec.name, "object_source": spec.source, "light": light, "start": "M",
                  "robot_urdf": str(robot_urdf) if robot_urdf else "airo-models:ur5e+robotiq_2f_85",
                  "intrinsics": vars(env.scene.intrinsics), "goal_depth": sc.GOAL_DEPTH,
                  "silhouette_depth": depth, "silhouette_mask_jaccard": match,
                  "box_at_object_centre": list(box_at_centre),
                  "start_steps": sc.START_STEPS, "start_offset": sc.START_OFFSET}
        write_json(out / "manifest.json", provenance(params, renderer=env.renderer))
        return {"image": out / "image.png", "box": box, "renderer": env.renderer, "test_boxes": boxes,
                "silhouette_depth": depth, "silhouette_mask_jaccard": match}
    finally:
        env.close()
