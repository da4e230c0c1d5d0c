from pathlib import Path

import pytest

from ohpl import ACTIONS
from ohpl.analysis.report import pooled
from ohpl.robot.deploy import ReachSpec, reach_runs

FORWARD = [robot for _, robot in ACTIONS].index("move_forward")
STOP = [robot for _, robot in ACTIONS].index("stop")


@pytest.mark.parametrize("action,expected", [(FORWARD, 1.0), (STOP, 0.0)])
def test_reach_runs_scores_a_fixed_policy(action, expected):
    # From M the target area is straight ahead (30 steps): always-forward reaches it, always-stop never.
    calls = []
    spec = ReachSpec(trials=1, renderer="tiny", lights=("left",), starts=("M",))
    runs = reach_runs(lambda obs: action, "mug", spec, progress=lambda: calls.append(1))
    assert list(runs["start"]) == ["M"] and list(runs["success"]) == [int(expected)] and calls == [1]
    assert list(runs["steps"]) == [29 if expected else 50]  # success on step 29; else truncated at T_MAX
    cell = pooled(runs, ["object", "start"]).iloc[0]
    assert (cell["object"], cell["success"], cell["n"], cell["se"]) == ("mug", expected, 1, 0.0)


def test_the_deploy_loop_needs_only_observe_move_reached_and_replays_a_recorded_episode():
    """Record an episode in the simulator, then replay its camera images through a fake robot: the
    policy sees the same states and takes the same actions, with no simulator."""
    import numpy as np

    from ohpl.proxy.agent import load_agent
    from ohpl.robot.deploy import PyBulletRobot, ReplayRobot, deploy
    from ohpl.robot.env import ReachEnv

    agent = load_agent(Path(__file__).resolve().parents[1] / "results" / "paper" / "train" / "mug_full_s0.pt")
    env = ReachEnv("mug", renderer="tiny")
    try:
        robot = PyBulletRobot(env, env.reset(seed=0, options={"start": "BL"})[1])
        images = []
        live = deploy(agent, robot, t_max=12, on_step=lambda t, a: images.append(env.render().copy()))
    finally:
        env.close()
    fake = ReplayRobot(images[:-1], reached_after=live["steps"] if live["success"] else None)
    replayed = deploy(agent, fake, t_max=12)
    assert replayed["actions"] == fake.moves == live["actions"] and len(set(live["actions"])) > 1
    assert replayed["success"] == live["success"] and replayed["steps"] == live["steps"]
    assert deploy(lambda s: 4, ReplayRobot([np.zeros((360, 360, 3), np.uint8)], reached_after=3))["steps"] == 3
    with pytest.raises(ValueError, match="at least one image"):
        ReplayRobot([])
