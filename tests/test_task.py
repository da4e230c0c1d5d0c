"""Each concept of the task has one home (``ohpl.proxy.task``, ``ohpl.robot.objects.object_label``); the envs,
evaluation and reports use it."""

import inspect

import matplotlib
import numpy as np
import pandas as pd
import pytest
from conftest import TARGET

from ohpl.analysis import report
from ohpl.proxy import boxes, corruption, env, evaluate, task
from ohpl.proxy.images import jaccard
from ohpl.provenance.layout import object_label
from ohpl.robot import deploy, scene
from ohpl.robot import env as robot_env

matplotlib.use("Agg")


def default(fn, name):
    return inspect.signature(fn).parameters[name].default


def test_the_envs_evaluation_and_reports_use_the_one_definition():
    assert env.reward is task.reward and robot_env.reward is task.reward
    assert env.is_success is task.is_success and robot_env.is_success is task.is_success
    assert evaluate.is_success is task.is_success and scene.is_success is task.is_success
    assert corruption.is_success is task.is_success
    assert report.STARTS is task.STARTS and corruption.STARTS is task.STARTS and scene.STARTS is task.STARTS
    assert tuple(scene.START_OFFSETS) == task.STARTS == ("M", "ML", "MR", "T", "TL", "TR", "B", "BL", "BR")
    assert scene.START_GRID is task.START_GRID and set(task.START_GRID) == set(task.STARTS)
    assert task.START_ROWS == {"top": ("T", "TL", "TR"), "middle": ("M", "ML", "MR"), "bottom": ("B", "BL", "BR")}
    assert deploy.success_stats is task.success_stats and report.success_stats is task.success_stats
    assert report.object_label is object_label and deploy.object_label is object_label
    names = ("SUCCESS_JACCARD", "T_MAX", "STARTS", "START_GRID", "ALPHA", "reward", "is_success", "standard_error",
             "success_stats")
    for module in (env, scene, robot_env, evaluate, corruption, deploy, report):  # defined in ohpl.proxy.task alone
        for name in names:
            assert getattr(module, name, getattr(task, name)) is getattr(task, name), (module.__name__, name)
        assert getattr(module, "object_label", object_label) is object_label, module.__name__


@pytest.mark.parametrize("fn,name", [
    (env.LocalisationEnv.__init__, "t_max"), (robot_env.ReachEnv.__init__, "max_steps"),
    (evaluate.localise, "t_max"), (corruption.max_jaccards, "t_max"),
    (deploy.ReachSpec, "t_max"),
])
def test_every_episode_length_defaults_to_t_max(fn, name):
    assert default(fn, name) == task.T_MAX


def test_an_episode_is_truncated_after_50_steps(scene):
    e = env.LocalisationEnv(scene, TARGET, terminate_on_success=False)
    e.reset(seed=0)
    truncated = [e.step(4)[3] for _ in range(50)]
    assert truncated == [False] * 49 + [True]


def test_success_threshold_and_margin_defaults(scene, monkeypatch):
    e = env.LocalisationEnv(scene, TARGET)  # J = (80 / w)^2 for a box of side w around the target
    assert e.reset(options={"box": (146, 126, 89)})[1]["is_success"]  # J = 0.808
    assert not e.reset(options={"box": (145, 125, 90)})[1]["is_success"]  # J = 0.790
    rng = np.random.default_rng(0)
    starts = [boxes.random_box_containing(TARGET, scene.shape, rng) for _ in range(2000)]
    assert max(jaccard(b, TARGET) for b in starts) == pytest.approx((80 / 90) ** 2)  # the best start short of success
    e.reset(options={"box": (-60, -60, 300)})  # the trainer's task: the RoI leaves the image by up to 60 px
    with pytest.raises(ValueError, match="at least -60"):
        e.reset(options={"box": (-61, 0, 300)})
    margins = []

    class Recording(env.LocalisationEnv):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            margins.append(self.margin)

    monkeypatch.setattr(evaluate, "LocalisationEnv", Recording)
    evaluate.localise("random", scene, TARGET, trials=1, t_max=1)
    assert margins == [0]  # the paper's proxy evaluation: the RoI stays in the image


def test_is_success_and_reward_at_the_threshold():
    assert not task.is_success(0.8) and task.is_success(0.8 + 1e-9)
    assert task.is_success(np.array([0.5, 0.8, 0.81])).tolist() == [False, False, True]
    assert task.is_success(0.6, threshold=0.5)
    assert task.reward(0.81) == 1.0 and task.reward(0.8) == pytest.approx(-0.1)
    assert task.reward(0.5) == pytest.approx(-0.25) and task.reward(0.0) == -1.0
    assert task.reward(0.6, threshold=0.5) == 1.0 and task.reward(0.5, alpha=1.0) == pytest.approx(-0.5)


def test_the_proxy_env_rewards_and_stops_by_the_task(scene):
    e = env.LocalisationEnv(scene, TARGET)
    _, info = e.reset(seed=0)
    for a in [4, 4, 4, 0, 1, 2, 3, 5, 4, 4, 4, 4] * 3:
        _, r, terminated, truncated, info = e.step(a)
        assert r == task.reward(info["jaccard"]) and terminated == info["is_success"] == task.is_success(info["jaccard"])
        if terminated or truncated:
            break


def test_success_stats_is_the_papers_standard_error():
    assert task.success_stats([1, 0, 1, 1]) == (0.75, pytest.approx(np.sqrt(0.75 * 0.25 / 4)))
    assert task.success_stats([True] * 24) == (1.0, 0.0) and task.success_stats([]) == (0.0, 0.0)
    assert task.success_stats([1] * 21 + [0] * 3)[1] == task.standard_error(0.875, 24)  # the paper's 87.5 (6.8)
    with pytest.raises(ValueError, match="n >= 1"):
        task.standard_error(0.5, 0)


def test_evaluation_and_reports_pool_with_success_stats():
    rng = np.random.default_rng(0)
    runs = pd.DataFrame({"start": rng.choice(task.STARTS, 200), "success": rng.integers(0, 2, 200)})
    cells = report.pooled(runs, ["start"])
    assert list(cells.columns) == ["start", "success", "n", "se"]
    for _, cell in cells.iterrows():
        outcomes = runs.loc[runs["start"] == cell["start"], "success"]
        assert (cell["success"], cell["se"]) == task.success_stats(outcomes) and cell["n"] == len(outcomes)
    m = rng.uniform(0.4, 1.0, 50)
    summary = evaluate.summarise(m, [None] * 50)
    for t, cell in summary["success"].items():
        assert (cell["success"], cell["se"]) == task.success_stats(task.is_success(m, float(t)))


def test_a_jaccard_equal_to_a_threshold_is_no_success():
    """Integer boxes can give J exactly 0.5 (a box of half the target's area inside it): no success there."""
    summary = evaluate.summarise([0.5, 0.5, 0.9, 1.0], [None] * 4)
    assert summary["success"]["0.5"]["success"] == 0.5 and summary["success"]["0.9"]["success"] == 0.25
    for t in evaluate.THRESHOLDS:
        cell = evaluate.summarise([t] * 3 + [np.nextafter(t, 1.0)], [None] * 4)["success"][f"{t:.1f}"]
        assert cell["success"] == 0.25, t


def test_object_label_is_a_file_safe_name():
    assert object_label("mug") == "mug" and object_label("/x/y/box.URDF") == "box" and object_label("a/b.obj") == "b"
    footer, _ = report.stamp_text("paper", ["mug", "/x/thing.urdf"], "ycb")
    assert "(mug, thing)" in footer


# -- the reports' tables and figures -------------------------------------------------------------

def test_every_table_header_says_what_its_cells_are(tmp_path):
    counts = pd.DataFrame({"arch": ["base", "full"], "total": [676919, 677267], "filter": [0, 348]})
    plain = report.write_table(counts, report.markdown_table(counts), tmp_path, "share", "Parameter share")[1]
    assert "Success" not in plain.read_text() and plain.read_text().startswith("# Parameter share\n\n| arch |")
    named = report.write_table(counts, report.markdown_table(counts), tmp_path, "named", "Share",
                               caption="Cells: parameter counts.")[1]
    assert named.read_text().startswith("# Share\n\nCells: parameter counts.\n\n| arch |")
    runs = pd.DataFrame({"start": list(task.STARTS) * 2, "success": [1, 0] * 9})
    cells = report.pooled(runs, ["start"])
    success = report.write_table(cells, report.markdown_table(cells), tmp_path, "success", "Success")[1]
    assert report.SUCCESS_CAPTION in success.read_text()
    assert report.markdown_table(counts, caption="Cells: counts.").startswith("Cells: counts.\n\n| arch |")
    runs = pd.DataFrame([{"method": m, "arch": a, "start": s, "success": 1}
                         for m in ("scratch", "ohpl") for a in ("base", "full") for s in task.STARTS])
    long, md = report.static_table(runs)
    table1 = report.write_table(long, md, tmp_path, "table1", "Table I")[1]
    assert report.PAPER_CAPTION in table1.read_text()


def corruption_frame(low=0.65):
    rows = []
    for cond in ("original", "blur 7", "blur 15", "noise 10", "noise 20", "light right", "light above"):
        for arch in ("base", "full"):
            for t in evaluate.THRESHOLDS:
                p = 0.98 if t < 0.9 else low
                rows += [{"object": "mug", "seed": k % 4, "arch": arch, "condition": cond, "threshold": t,
                          "hit": int(k < 100 * p)} for k in range(100)]  # 4 agents of 25 runs per cell
    return pd.DataFrame(rows)


def test_fig5_zooms_to_the_data_and_keys_style_to_arch_and_colour_to_condition():
    import matplotlib.pyplot as plt

    frame = corruption_frame()
    cells = report.corruption_cells(frame, resamples=2000)
    assert (cells["agents"] == 4).all() and (cells["runs"] == 100).all()
    at_09 = cells[cells["threshold"] == 0.9]
    assert at_09["mean"].tolist() == pytest.approx([0.65] * len(at_09)) and (at_09["low"] < 0.65).all() and (at_09["high"] > 0.65).all()
    fig = report.corruption_figure(frame, resamples=2000)
    ax = fig.axes[0]
    lo, hi = ax.get_ylim()
    assert 0.5 <= lo < cells["low"].min() and lo == report.zoomed_ylim(cells["low"].min())[0] and 1.0 < hi < 1.02
    bars = [c for c in ax.collections if c.get_segments()]  # the error bars span each cell's interval
    lows = sorted(min(seg[:, 1].min() for seg in c.get_segments()) for c in bars)
    assert lows[0] == pytest.approx(cells["low"].min())
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["OHPL-base", "OHPL-full", "original", "blur 7", "blur 15"]
    handles = ax.get_legend().legend_handles
    assert [h.get_linestyle() for h in handles[:2]] == ["--", "-"] and handles[0].get_color() == handles[1].get_color()
    assert len({h.get_color() for h in handles[2:]}) == 3 and all(h.get_linestyle() == "None" for h in handles[2:])
    plt.close(fig)
    assert report.zoomed_ylim(-0.2)[0] == 0.0 and report.zoomed_ylim(0.99)[0] == pytest.approx(0.9)
    assert report.zoomed_ylim(0.3, floor=0.5)[0] == 0.5


def test_fig4_panel_titles_do_not_overlap_the_state_titles(scene):
    import matplotlib.pyplot as plt

    e = env.LocalisationEnv(scene, TARGET, terminate_on_success=False, margin=0)
    run = evaluate.rollout(e, evaluate.OraclePolicy(e), (100, 90, 200), seed=0, keep_states=True)
    fig = report.localisation_figure(scene, run)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    texts = [sub._suptitle for sub in fig.subfigs] + [t for ax in fig.axes for t in (ax.title, ax._left_title) if t.get_text()]
    assert [t.get_text() for t in texts][1:4] == ["(b) input states", "t=0", "t=1"]
    assert texts[0].get_text() == f"(a) boxes over {run['steps_to_success'] + 1} steps"
    boxes = [t.get_window_extent(renderer) for t in texts]
    assert not any(a.overlaps(b) for i, a in enumerate(boxes) for b in boxes[i + 1:])
    plt.close(fig)
