"""Capture the proxy's single image ``I`` and its target box, plus the test images.

``I`` is the hand-eye view from the M start lit from the left; its target box is the goal-pose
view projected through the intrinsics at the object's depth (``Intrinsics.view_box``), computed
from the poses the robot actually reached, never drawn by hand.
"""

from __future__ import annotations

from pathlib import Path

from ohpl.images import save_image
from ohpl.manifest import provenance, write_json
from ohpl.robot import scene as sc
from ohpl.robot.env import ReachEnv
from ohpl.robot.sim import LIGHTS


def target_box(env: ReachEnv) -> tuple[int, int, int]:
    """The goal view as a box in the current hand-eye image of ``env``."""
    pos, rot = env.scene.arm.camera_pose()
    return env.scene.intrinsics.view_box(rot, pos, env.scene.goal_position(), sc.GOAL_DEPTH)


def capture(object, out_dir, light="left", renderer="auto", robot_urdf=None, test_images=True) -> dict:
    """Write ``image.png``, ``target.json``, ``object.png`` (the goal view), the test images of
    the 9 starts x 3 lights with ``test/boxes.json``, and ``manifest.json`` into ``out_dir``."""
    out = Path(out_dir)
    env = ReachEnv(object, start="M", light=light, renderer=renderer, robot_urdf=robot_urdf)
    try:
        env.reset(seed=0)
        image, box = env.render(), target_box(env)
        save_image(out / "image.png", image)
        write_json(out / "target.json", dict(zip("xyw", box)))
        env.scene.arm.move_camera(env.scene.goal_position(), sc.CAMERA_ROTATION, refinements=30)
        save_image(out / "object.png", env.hand_eye_view())
        boxes = {}
        if test_images:
            for start in sc.STARTS:
                for lit in LIGHTS:
                    env.reset(options={"start": start, "light": lit})
                    name = f"{start}_{lit}"
                    save_image(out / "test" / f"{name}.png", env.render())
                    boxes[name] = dict(zip("xyw", target_box(env)))
            write_json(out / "test" / "boxes.json", boxes)
        spec = env.scene.spec
        params = {"object": spec.name, "object_source": spec.source, "light": light, "start": "M",
                  "robot_urdf": str(robot_urdf) if robot_urdf else "airo-models:ur5e+robotiq_2f_85",
                  "intrinsics": vars(env.scene.intrinsics), "goal_depth": sc.GOAL_DEPTH,
                  "start_steps": sc.START_STEPS, "start_offset": sc.START_OFFSET}
        write_json(out / "manifest.json", provenance(params, renderer=env.renderer))
        return {"image": out / "image.png", "box": box, "renderer": env.renderer, "test_boxes": boxes}
    finally:
        env.close()


def montage(capture_dirs, path, titles=None):
    """A figure like the paper's Fig. 6: each object's goal view above, its ``I`` below."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ohpl.images import load_image
    from ohpl.manifest import atomic_write

    dirs = [Path(d) for d in capture_dirs]
    titles = titles or [d.name for d in dirs]
    fig, axes = plt.subplots(2, len(dirs), figsize=(1.8 * len(dirs), 3.8), squeeze=False)
    for col, (d, title) in enumerate(zip(dirs, titles)):
        for row, name in enumerate(("object.png", "image.png")):
            ax = axes[row, col]
            ax.imshow(load_image(d / name))
            ax.set_xticks([]), ax.set_yticks([])
        axes[0, col].set_title(title, fontsize=9)
    axes[0, 0].set_ylabel("object")
    axes[1, 0].set_ylabel(r"$\mathcal{I}$")
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, format=Path(path).suffix.lstrip(".") or "png", dpi=150))
    plt.close(fig)
    return Path(path)

