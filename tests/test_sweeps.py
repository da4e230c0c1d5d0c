"""The sweeps: start offset and object speed as parameters of the scene and ``ReachEnv``, their
limits, and the sweep stage's tables and figures (``ohpl.study.stages.sweeps``)."""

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
    e = ReachEnv(OBJECT, mode="moving")
    try:
        camera = {}
        for start in ("M", "TL", "BR", "B"):  # reached 0.08 m off the goal axis, right and up
            e.reset(seed=0, options={"start": start})
            camera[start] = e.scene.arm.camera_pose()[0]
            assert e.ik_error < 1e-3, start
        s = e.scene
        right_down = {k: (sc.CAMERA_ROTATION.T @ (v - camera["M"]))[:2] for k, v in camera.items()}
        np.testing.assert_allclose(right_down["TL"], (-0.08, -0.08), atol=2e-3)
        np.testing.assert_allclose(right_down["BR"], (0.08, 0.08), atol=2e-3)
        np.testing.assert_allclose(right_down["B"], (0.0, 0.08), atol=2e-3)
        goal = s.home_goal + sc.camera_offset(0.0, 0.0, -sc.START_STEPS * sc.STEP)  # the region: +-0.14 m right/up
        for right, up in ((0.14, 0.14), (-0.14, 0.0), (0.0, -0.14)):
            assert s.in_region(goal + sc.camera_offset(right, up, 0.0)), (right, up)
            assert not s.in_region(goal + sc.camera_offset(1.01 * right, 1.01 * up, 0.0)), (right, up)
        prev, steps = s.object_centre(), []
        for _ in range(30):  # at most 0.01 m a step on each axis
            pos = e.step(6)[4]["object_position"]
            steps.append(np.abs(pos - prev).max())
            prev = pos
        assert 0.008 < max(steps) <= 0.01 + 1e-12
        rng, drift = np.random.default_rng(0), np.zeros(3)
        for _ in range(3000):
            s.move_object(rng)
            drift = np.maximum(drift, np.abs(s.object_centre() - s.home_centre))
        np.testing.assert_allclose(drift, (0.04, 0.06, 0.06), atol=1e-12)  # kept within this of home
        s.reset_object()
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


def sweep_frame():
    """Synthetic runs: OHPL-full fails more from the bottom row as the offset grows, two seeds."""
    import pandas as pd

    from ohpl.analysis.sweep_curves import ROW_OF
    from ohpl.proxy.task import STARTS

    LIGHTS = ("left", "right", "above")

    rows = []
    for seed in (0, 1):
        for value in (0.04, 0.12):
            for start in STARTS:
                for trial in range(4):
                    fail = ROW_OF[start] == "bottom" and value == 0.12 and trial < 2 + seed
                    rows.append({"sweep": "offset", "value": value, "method": "ohpl", "arch": "full", "seed": seed,
                                 "object": "mug", "start": start, "row": ROW_OF[start], "trial": trial,
                                 "light": LIGHTS[trial % 3], "success": int(not fail), "renderer": "tiny"})
        for value in (0.0, 0.04):
            rows += [{"sweep": "speed", "value": value, "method": "scratch", "arch": "base", "seed": seed,
                      "object": "mug", "start": "M", "row": "middle", "trial": t, "light": LIGHTS[t % 3],
                      "success": int(value == 0 or t < 1), "renderer": "tiny"} for t in range(4)]
    return pd.DataFrame(rows)


@pytest.mark.slow
def test_curve_tables_are_means_over_agents_per_row_and_value(tmp_path):
    from ohpl.analysis import sweep_curves as sweeps

    runs = sweep_frame()
    off = sweeps.curve_table(runs, "offset", resamples=200)
    bottom = off[(off["row"] == "bottom") & (off["value"] == 0.12)].iloc[0]
    assert bottom["agents"] == 2 and bottom["mean"] == pytest.approx(100 * (6 / 12 + 3 / 12) / 2)
    assert bottom["low"] <= bottom["mean"] <= bottom["high"] < 100
    assert (off[off["row"] != "bottom"]["mean"] == 100).all()
    assert list(off["row"][:3]) == ["top", "middle", "bottom"]
    import pandas as pd

    more = pd.concat([runs.assign(arch="aug"), runs, runs.assign(arch="base")], ignore_index=True)
    assert list(dict.fromkeys(sweeps.curve_table(more, "offset", resamples=20)["arch"])) == ["base", "full", "aug"]
    speed = sweeps.curve_table(runs, "speed", resamples=200)
    assert list(speed["mean"]) == [100.0, 25.0] and "row" not in speed
    md = sweeps.curve_markdown(off, "offset")
    assert "| OHPL | full | bottom | 100.0 [100.0, 100.0] | 37.5 [" in md
    outputs, texts = sweeps.write_outputs(runs, tmp_path, "test", ["mug"], resamples=200)
    names = {p.name for p in outputs}
    assert {"sweep_offset.csv", "sweep_offset.md", "fig_sweep_offset.png", "sweep_speed.md", "fig_sweep_speed.pdf"} <= names
    speed_md, offset_md = ((tmp_path / "tables" / f"sweep_{s}.md").read_text() for s in ("speed", "offset"))
    assert "not retrained" in speed_md and "Scratch-base 2 agents (2 seeds)" in speed_md
    assert "not retrained" not in offset_md and "OHPL-full 2 agents (2 seeds)" in offset_md  # no Scratch in it
    assert "only" not in offset_md
    sweeps.write_outputs(runs[runs["light"] == "left"], tmp_path, "test", ["mug"], resamples=20)
    assert "OHPL-full 2 agents (2 seeds); light(s) left only" in (tmp_path / "tables" / "sweep_offset.md").read_text()


def test_sweep_values_are_checked_against_the_scene():
    from ohpl.study.stages import sweeps

    assert sweeps.check_values([0.12, 0.04], [0.02, 0]) == ([0.04, 0.12], [0.0, 0.02])
    with pytest.raises(ValueError, match=f"start_offset must be in \\[0, {sc.MAX_START_OFFSET}\\]"):
        sweeps.check_values([0.2], [])
    with pytest.raises(ValueError, match="move_speed must be in"):
        sweeps.check_values([], [0.1])
    with pytest.raises(ValueError, match="repeat"):
        sweeps.check_values([0.04, 0.04], [])
    jobs = sweeps.Sweep((0.04,), (0.0, 0.01)).jobs([("ohpl", "full", "mug", 0)])
    assert [j[:2] for j in jobs] == [("offset", 0.04), ("speed", 0.0), ("speed", 0.01)]
