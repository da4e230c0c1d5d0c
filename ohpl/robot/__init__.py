"""The robot workspace: a UR5-class arm with a Robotiq 2F-85 and a hand-eye camera in PyBullet.

Split as in panda-gym: ``sim`` (client, renderer, lights), ``arm`` (robot, IK), ``camera``
(intrinsics, projections), ``scene`` (platform, object, starts, target area), ``env`` (ReachEnv).
"""

from ohpl.robot.env import ReachEnv
from ohpl.robot.sim import LIGHTS, RENDERERS

__all__ = ["ReachEnv", "LIGHTS", "RENDERERS"]
