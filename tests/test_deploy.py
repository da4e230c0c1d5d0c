import pytest

from ohpl import ACTIONS
from ohpl.report import pooled
from ohpl.robot.deploy import reach_runs

FORWARD = [robot for _, robot in ACTIONS].index("move_forward")
STOP = [robot for _, robot in ACTIONS].index("stop")


@pytest.mark.parametrize("action,expected", [(FORWARD, 1.0), (STOP, 0.0)])
def test_reach_runs_scores_a_fixed_policy(action, expected):
    # From M the target area is straight ahead (30 steps): always-forward reaches it, always-stop never.
    calls = []
    runs = reach_runs(lambda obs: action, "mug", trials=1, renderer="tiny", lights=["left"], starts=["M"],
                      progress=lambda: calls.append(1))
    assert list(runs["start"]) == ["M"] and list(runs["success"]) == [int(expected)] and calls == [1]
    assert list(runs["steps"]) == [29 if expected else 50]  # success on step 29; else truncated at T_MAX
    cell = pooled(runs, ["object", "start"]).iloc[0]
    assert (cell["object"], cell["success"], cell["n"], cell["se"]) == ("mug", expected, 1, 0.0)
