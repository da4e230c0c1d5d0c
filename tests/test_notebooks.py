"""Every notebook of the study runs under papermill with tiny parameters (the runner drives them).

The tiny preset trains real agents (proxy and Scratch) for a few episodes.
"""

import json

import pandas as pd
import pytest
import yaml

from ohpl.provenance.layout import marker_path
from ohpl.study import runner
from ohpl.study.notebooks import notebook_parameters
from ohpl.study.stage import NOTEBOOKS, REPO

pytestmark = pytest.mark.slow


def tiny_params(run_dir) -> dict:
    return {
        "preset": "tiny", "run_dir": str(run_dir), "objects": ["mug"], "archs": ["base", "full"], "seeds": [0, 1],
        "stages": {
            "capture": {"fig7_objects": 1},
            "train": {"episodes": 3, "eval_trials": 2, "train_config": {"learning_starts": 40, "checkpoint_every": 2}},
            "corruption": {"trials": 1, "t_max": 4, "blur_kernels": [7], "noise_variances": [10], "lights": ["right"]},
            "scratch": {"episodes": 2, "random_steps": 20, "scratch_config": {"learning_starts": 20, "t_max": 5}},
            "static_reach": {"trials": 1, "t_max": 2, "lights": ["above"]},
            "moving_reach": {"trials": 1, "t_max": 2},
            "sweeps": {"offsets": [0.12], "speeds": [0.04], "trials": 1, "t_max": 2, "lights": ["above"]},
        },
    }


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("study")
    params = root / "tiny.yaml"
    params.write_text(yaml.safe_dump(tiny_params(root / "run")))
    published = _published()
    report = runner.run_study(params, progress=False)
    assert _published() == published, "a run without publish: true changed figures/"
    return root / "run", report


def _published() -> dict:
    folder = REPO / "figures"
    return {p.name: p.stat().st_mtime for p in folder.iterdir()} if folder.is_dir() else {}


def test_every_notebook_has_one_parameters_cell_and_short_cells():
    for nb in runner.STAGES.values():
        path = NOTEBOOKS / f"{nb}.ipynb"
        cells = json.loads(path.read_text())["cells"]
        tagged = [c for c in cells if "parameters" in c["metadata"].get("tags", [])]
        assert len(tagged) == 1, path
        for c in cells:
            if c["cell_type"] == "code":
                assert len("".join(c["source"]).splitlines()) <= 40, f"{path}: a cell longer than a screen"
        declared = notebook_parameters(path)
        assert {"run_dir", "preset", "objects"} <= set(declared), path


def test_the_study_runs_every_notebook(tiny_run):
    run_dir, report = tiny_run
    assert [s for s in report] == list(runner.STAGES)
    assert all(r["status"] == "ran" for r in report.values())
    for nb in runner.STAGES.values():
        assert (run_dir / "notebooks" / f"{nb}.ipynb").is_file()
    figures = {p.name for p in (run_dir / "figures").iterdir()}
    for name in ("fig3_scratch_learning_curves", "fig4_localisation", "fig5_corruption", "fig6_objects",
                 "fig7_start_views", "proxy_learning_curves", "dynamic_filter_attention"):
        assert {f"{name}.png", f"{name}.pdf"} <= figures, name
    tables = {p.name for p in (run_dir / "tables").iterdir()}
    assert {"table1_static.csv", "table1_static.md", "table2_moving.csv", "table2_moving.md", "claims.md",
            "table1_over_agents.md", "table2_over_agents.md"} <= tables
    assert {"seed_spread.png", "full_minus_base.png", "table1_over_agents.png"} <= figures
    runs = pd.read_csv(run_dir / "moving_reach" / "runs.csv")
    assert sorted(set(runs["seed"])) == [0, 1] and len(runs) == 2 * 2 * 2 * 27  # methods x archs x seeds x grid
    assert sorted(p.name for p in (run_dir / "train").glob("*.pt")) == [
        f"mug_{a}_s{s}.pt" for a in ("base", "full") for s in (0, 1)]
    for stage in ("static_reach", "sweeps"):  # under the one light they were given
        assert set(pd.read_csv(run_dir / stage / "runs.csv")["light"]) == {"above"}, stage
    t1 = (run_dir / "tables" / "table1_static.md").read_text()
    assert "paper" in t1 and "95.8 (4.1)" in t1  # OHPL base at M, beside ours
    assert "light(s) above only, 1 run per agent and cell" in t1
    for stage in runner.STAGES:
        man = json.loads((run_dir / stage / "manifest.json").read_text())
        assert man["outputs"] and "git_commit" in man and "versions" in man


def test_a_rerun_skips_every_stage(tiny_run, tmp_path):
    run_dir, _ = tiny_run
    params = tmp_path / "tiny.yaml"
    params.write_text(yaml.safe_dump(tiny_params(run_dir)))
    mtime = (run_dir / "figures" / "fig6_objects.png").stat().st_mtime
    report = runner.run_study(params, progress=False)
    assert all(r["status"] == "skipped" for r in report.values())
    assert (run_dir / "figures" / "fig6_objects.png").stat().st_mtime == mtime


def test_a_missing_scratch_trainer_fails_clearly(tiny_run, tmp_path):
    run_dir, _ = tiny_run
    p = tiny_params(run_dir)
    p["stages"]["scratch"]["scratch_impl"] = "no_such_module:train_scratch"
    params = tmp_path / "tiny.yaml"
    params.write_text(yaml.safe_dump(p))
    with pytest.raises(runner.StageFailed, match=r"(?s)stage scratch .* cell \d+ .*no_such_module.*"
                                                 r"executed notebook: .*04_scratch\.ipynb"):
        runner.run_study(params, stages=["scratch"], progress=False, allow_code=True)
    assert not marker_path(run_dir, "scratch").exists()  # a failed stage is never marked done


def test_train_notebook_on_your_own_image(tmp_path, scene):
    import papermill

    from ohpl.proxy.images import save_image

    save_image(tmp_path / "mine.png", scene)
    params = {"run_dir": str(tmp_path / "run"), "preset": "tiny", "image": str(tmp_path / "mine.png"),
              "box": "150,130,80", "episodes": 2, "eval_trials": 2,
              "train_config": {"learning_starts": 40, "t_max": 10}}
    papermill.execute_notebook(str(NOTEBOOKS / "02_train.ipynb"), str(tmp_path / "02_train.ipynb"),
                               parameters=params, kernel_name=runner.KERNEL, progress_bar=False)
    figures = {p.name for p in (tmp_path / "run" / "figures").iterdir()}
    assert {"proxy_learning_curves.png", "fig4_localisation.png", "dynamic_filter_attention.png"} <= figures
    assert (tmp_path / "run" / "train" / "manifest.json").is_file()
    from PIL import Image

    for name in ("proxy_learning_curves", "fig4_localisation", "dynamic_filter_attention"):  # labelled as one's own
        assert Image.open(tmp_path / "run" / "figures" / f"{name}.png").info["Description"].startswith(
            "object set: own image (mine)"), name


def test_a_notebook_run_by_hand_shows_one_bar_updating_in_place_and_nothing_on_stderr(tmp_path, scene):
    """As in JupyterLab (nbclient, widget state kept): 02_train with its bars on, two agents."""
    from nbclient import NotebookClient
    from papermill.iorw import load_notebook_node
    from papermill.parameterize import parameterize_notebook

    from ohpl.proxy.images import save_image

    save_image(tmp_path / "mine.png", scene)
    nb = parameterize_notebook(load_notebook_node(str(NOTEBOOKS / "02_train.ipynb")), {
        "run_dir": str(tmp_path / "run"), "preset": "tiny", "image": str(tmp_path / "mine.png"), "box": "150,130,80",
        "archs": ["base"], "seeds": [0, 1], "episodes": 3, "eval_trials": 2, "progress": True,
        "train_config": {"learning_starts": 40, "t_max": 10}})
    NotebookClient(nb, kernel_name=runner.KERNEL, timeout=300, store_widget_state=True,
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for c in nb.cells for o in c.get("outputs", [])]
    assert not [o for o in outputs if o["output_type"] == "stream" and o["name"] == "stderr"], outputs
    bars = [o for o in outputs if "application/vnd.jupyter.widget-view+json" in o.get("data", {})]
    assert len(bars) == 1  # one bar for the agent set, not one per agent
    state = nb.metadata["widgets"]["application/vnd.jupyter.widget-state+json"]["state"].values()
    progress = [w["state"] for w in state if w["model_name"] == "FloatProgressModel"]
    assert [(p["value"], p["max"]) for p in progress] == [(2, 2)]  # moved in place to the end
    texts = " ".join(str(w["state"].get("value")) for w in state if w["model_name"] == "HTMLModel").replace("\u2007", " ")
    assert "OHPL agents" in texts and "mine_base_s1 3/3 ep" in texts
