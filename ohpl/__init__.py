"""OHPL: One-shot Hand-eye Policy Learner.

A DQN agent learns, from one hand-eye image, to localise an object by shifting and zooming a
square RoI; the same policy then drives a simulated arm to reach the object.
"""

import gymnasium

__version__ = "0.1.0"

# The 7 actions, in this order everywhere (proxy name, robot name).
ACTIONS = (
    ("shift_left", "move_left"),
    ("shift_right", "move_right"),
    ("shift_up", "move_up"),
    ("shift_down", "move_down"),
    ("zoom_in", "move_forward"),
    ("zoom_out", "move_backward"),
    ("noop", "stop"),
)
N_ACTIONS = len(ACTIONS)
IMAGE_SIZE = 360  # side of the hand-eye image I
STATE_SIZE = 84  # side of the agent's input state


def _register_envs() -> None:
    """``gymnasium.make("ohpl/Localisation-v0", image=..., target_box=...)`` and
    ``gymnasium.make("ohpl/Reach-v0", object=..., mode=...)``: the envs load on first make. Each
    env truncates its own episodes (``t_max``, ``max_steps``; default ``T_MAX``), so no TimeLimit
    wrapper caps a longer one."""
    for env_id, entry_point in (("ohpl/Localisation-v0", "ohpl.proxy.env:LocalisationEnv"),
                                ("ohpl/Reach-v0", "ohpl.robot.env:ReachEnv")):
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point=entry_point)


_register_envs()

from ohpl import threads as _threads  # noqa: E402

_threads.adopt()  # the thread policy, before PyTorch loads, for whatever imports ohpl (a notebook, a script)
