"""The platform's pixels against the object's in the static view from M (light left), per object.

Prints, for each of the 8 objects, the object's and the platform's pixel counts in the 360x360
hand-eye view and their ratio: the check that the platform's share of ``I`` does not tell the
objects whose agents fail floating objects (the baseball's) from the others. Run from the
repository root with OHPL_YCB_DIR set.
"""
from ohpl.robot.env import ReachEnv

OBJECTS = ["baseball", "cup-H", "cup-J", "rubiks", "apple", "mug", "can", "cracker"]

for obj in OBJECTS:
    env = ReachEnv(obj, "static")
    env.reset(seed=0, options={"start": "M", "light": "left"})
    _, seg = env.hand_eye_view(segmentation=True)
    n_obj, n_plat = int((seg == env.scene.object).sum()), int((seg == env.scene.platform).sum())
    print(f"{obj}: object {n_obj} px, platform {n_plat} px, platform / object {n_plat / n_obj:.1f}")
    env.close()
