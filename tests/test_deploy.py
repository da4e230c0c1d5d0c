import pytest

from ohpl import ACTIONS
from ohpl.robot.deploy import reach_grid

FORWARD = [robot for _, robot in ACTIONS].index("move_forward")
STOP = [robot for _, robot in ACTIONS].index("stop")


@pytest.mark.parametrize("action,expected", [(FORWARD, 1.0), (STOP, 0.0)])
def test_reach_grid_scores_a_fixed_policy(action, expected):
    # From M the target area is straight ahead (30 steps): always-forward reaches it, always-stop never.
    grid = reach_grid(lambda obs: action, ["mug"], ["left"], ["M"], trials=1, renderer="tiny", progress=False)
    assert list(grid["start"]) == ["M"] and list(grid["success_ratio"]) == [expected]
    assert grid["se"].iloc[0] == 0.0
