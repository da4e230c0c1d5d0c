"""The sweeps: start offset and object speed as parameters of the scene and ``ReachEnv``, their
limits, and the sweep stage's tables and figures (``ohpl.sweeps``)."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from ohpl.robot import scene as sc
from ohpl.robot.env import ReachEnv

OBJECT = "mug"


def test_check_env_passes_at_non_default_offset_and_speed():
    e = ReachEnv(OBJECT, mode="moving", start_offset=0.12, move_speed=0.03)
    try:
        check_env(e, skip_render_check=True)
        assert e.scene.region_half_width == pytest.approx(0.12 + sc.REGION_SIDE_MARGIN)
        m, br = e.scene.start_position("M"), e.scene.start_position("BR")
        np.testing.assert_allclose(br - m, sc.camera_offset(0.12, -0.12, 0.0), atol=1e-12)
        e.reset(seed=0, options={"start": "TL"})
        assert e.ik_error < 1e-3
        prev, steps = e.scene.object_centre(), []
        for _ in range(10):
            pos = e.step(6)[4]["object_position"]
            steps.append(np.abs(pos - prev).max())
            prev = pos
        assert max(steps) <= 0.03 + 1e-12 and max(steps) > 0.01  # faster than the default speed allows
    finally:
        e.close()


def test_largest_offset_is_reached_with_the_orientation_held():
    e = ReachEnv(OBJECT, start_offset=sc.MAX_START_OFFSET)
    try:
        for start in sc.STARTS:
            e.reset(options={"start": start})
            _, rot = e.scene.arm.camera_pose()
            assert e.ik_error < 1e-3 and np.abs(rot - sc.CAMERA_ROTATION).max() < 1e-3, start
    finally:
        e.close()


def test_a_static_floating_object_stays_where_it_is():
    e = ReachEnv(OBJECT, mode="moving", move_speed=0.0)
    try:
        e.reset(seed=1)
        np.testing.assert_array_equal(e.step(0)[4]["object_position"], e.scene.home_centre)
        assert e.scene.platform is None
    finally:
        e.close()


def test_defaults_are_the_committed_scene():
    assert sc.START_OFFSET == 0.08 and sc.MOVE_SPEED == 0.01 and sc.MOVE_RANGE == (0.04, 0.06, 0.06)
    assert sc.REGION_HALF_WIDTH == 0.14 and sc.start_offsets() == sc.START_OFFSETS
    assert sc.START_OFFSETS["BL"] == (-0.08, -0.08) and sc.START_OFFSETS["M"] == (0.0, 0.0)
    e = ReachEnv(OBJECT, mode="moving")
    try:
        s = e.scene
        assert (s.start_offset, s.move_speed, s.move_range) == (0.08, 0.01, (0.04, 0.06, 0.06))
        np.testing.assert_array_equal(s.region[0], s.home_goal + np.minimum(
            sc.camera_offset(-0.14, -0.14, -0.64), sc.camera_offset(0.14, 0.14, 0.04)))
        rng, ref = np.random.default_rng(5), np.random.default_rng(5)
        for _ in range(3):
            np.testing.assert_array_equal(s.move_object(rng), ref.uniform(-0.01, 0.01, 3))
    finally:
        e.close()


@pytest.mark.parametrize("kwargs,match", [
    ({"start_offset": sc.MAX_START_OFFSET + 0.01}, f"start_offset must be in \\[0, {sc.MAX_START_OFFSET}\\]"),
    ({"start_offset": -0.01}, "start_offset must be in"),
    ({"move_speed": -0.01}, "move_speed must be in \\[0, 0.04\\]"),
    ({"move_speed": 0.5}, "move_speed must be in \\[0, 0.04\\]"),
    ({"move_speed": float("nan")}, "move_speed must be in"),
    ({"move_range": (0.05, 0.06, 0.06)}, "move_range must be"),
])
def test_out_of_range_offsets_and_speeds_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ReachEnv(OBJECT, **kwargs)


@pytest.mark.parametrize("option,value,limit", [
    ("--start-offset", "0.5", str(sc.MAX_START_OFFSET)), ("--move-speed", "-1", "0.04")])
def test_cli_refuses_bad_offsets_and_speeds_with_exit_2(tmp_path, capsys, option, value, limit):
    from ohpl.cli import main

    agent = tmp_path / "agent.pt"
    agent.write_bytes(b"")
    assert main(["reach", "--agent", str(agent), "--object", OBJECT, option, value]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and limit in err[0] and option[2:].replace("-", "_") in err[0]
