"""The study runner and the report: SE, smoothing, tables, parameter validation, skip, resume and
failure paths. The runner tests drive small stand-in notebooks (one kernel start each), so they
stay fast; the real notebooks run in test_notebooks.py."""

import hashlib
import json
import math
import os
import shutil
import subprocess
import time
import warnings
import sys
from dataclasses import replace
from pathlib import Path

import nbformat
import numpy as np
import pandas as pd
import pytest
import torch
import yaml

from ohpl.study import params as params_file
from ohpl.analysis import paper, report
from ohpl.proxy import agent_files
from ohpl.provenance import layout
from ohpl.provenance.layout import history_csv_path, partial_path
from ohpl.proxy.agent import DQNConfig, load_agent
from ohpl.robot.deploy import ReachSpec, check_lights
from ohpl.study import reach, runner
from ohpl.study.stage import REPO, finish_stage, require, resolve_objects, resolve_run_dir
from ohpl.study.jobs import JobOptions
from ohpl.study.stages import declared
from ohpl.study.stages import scratch, train
from ohpl.provenance.manifest import write_json
from ohpl.proxy.task import standard_error
from ohpl.robot.scratch import ScratchSetup, scratch_task


# -- numbers -----------------------------------------------------------------------------------------

def test_standard_error_formula_matches_the_papers_tables():
    assert standard_error(0.5, 100) == pytest.approx(0.05)
    assert standard_error(1.0, 24) == 0.0
    assert standard_error(23 / 24, 24) == pytest.approx(math.sqrt(23 / 24 / 24 / 24))
    # Table I: 95.8 (4.1) over 24 runs; Table II: 28.4 (5.0) over 81 runs
    assert 100 * standard_error(23 / 24, 24) == pytest.approx(4.1, abs=0.05)
    assert 100 * standard_error(23 / 81, 81) == pytest.approx(5.0, abs=0.05)
    with pytest.raises(ValueError):
        standard_error(0.5, 0)


def test_running_success_averages_the_past_window():
    s = [1, 0, 1, 1, 0, 0]
    out = report.running_success(s, window=3)
    assert out.tolist() == pytest.approx([1, 0.5, 2 / 3, 2 / 3, 2 / 3, 1 / 3])
    assert report.running_success([], 30).size == 0


def runs_frame(objects=("mug", "apple"), p_success=None):
    rows = []
    for method in ("scratch", "ohpl"):
        for arch in ("base", "full"):
            for obj in objects:
                for light in ("left", "right", "above"):
                    for start in report.STARTS:
                        ok = int(start != "BR" or method == "scratch") if p_success is None else p_success
                        rows.append({"method": method, "arch": arch, "object": obj, "light": light, "start": start,
                                     "trial": 0, "success": ok})
    return pd.DataFrame(rows)


def test_static_table_pools_objects_and_lights_and_sits_beside_the_paper(tmp_path):
    long, md = report.static_table(runs_frame())
    assert len(long) == 4 * 9
    br = long[(long["method"] == "OHPL") & (long["start"] == "BR")].iloc[0]
    assert br["n"] == 6 and br["success"] == 0.0 and br["paper_success"] == 4.2 and br["paper_se"] == 4.1
    m = long[(long["method"] == "Scratch") & (long["arch"] == "full") & (long["start"] == "TR")].iloc[0]
    assert m["success"] == 100.0 and m["paper_success"] == 87.5
    assert "| OHPL | full | ours |" in md and "54.2 (10.2)" in md
    paths = report.write_table(long, md, tmp_path, "table1_static", "Table I")
    assert [p.name for p in paths] == ["table1_static.csv", "table1_static.md"]
    assert len(pd.read_csv(paths[0])) == 36


def test_moving_table_is_per_object_with_paper_numbers():
    long, md = report.moving_table(runs_frame(objects=("mug", "duck")))
    mug = long[(long["method"] == "OHPL") & (long["arch"] == "full") & (long["object"] == "mug")].iloc[0]
    assert mug["n"] == 27 and mug["paper_success"] == 91.4
    duck = long[long["object"] == "duck"].iloc[0]
    assert np.isnan(duck["paper_success"])  # not one of the paper's objects
    assert "| Scratch | base | ours |" in md


def test_paper_tables_are_transcribed_whole():
    assert all(len(v) == 9 for v in paper.PAPER_TABLE1.values()) and len(paper.PAPER_TABLE1) == 4
    assert all(len(v) == 8 for v in paper.PAPER_TABLE2.values()) and len(paper.PAPER_TABLE2) == 4
    assert paper.PAPER_TABLE1[("OHPL", "full")]["BL"] == (54.2, 10.2)
    assert paper.PAPER_TABLE2[("Scratch", "full")]["cracker"] == (98.8, 1.2)
    from ohpl.robot.objects import PAPER_OBJECTS

    assert set(paper.TABLE2_OBJECTS) == set(PAPER_OBJECTS)


def test_figures_are_stamped_and_saved_as_png_and_pdf(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot([0, 1])
    texts = []
    orig = fig.text
    fig.text = lambda *a, **k: texts.append(a[2]) or orig(*a, **k)
    paths = report.save_figure(fig, tmp_path, "demo", "quick", ["mug"], object_set="ycb")
    assert [p.name for p in paths] == ["demo.png", "demo.pdf"] and all(p.stat().st_size > 0 for p in paths)
    assert any("QUICK SMOKE RUN — not paper scale" in t for t in texts)
    assert any("object set: ycb (mug)" in t for t in texts)
    assert report.stamp_text("paper", ["mug"], "ycb")[1] is None


def test_a_figure_saved_twice_gives_the_same_bytes(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    saved = []
    for out in (tmp_path / "a", tmp_path / "b"):
        fig, ax = plt.subplots()
        ax.plot([0, 1])
        saved.append([p.read_bytes() for p in report.save_figure(fig, out, "demo", "paper", ["mug"], object_set="ycb")])
    assert saved[0] == saved[1] and b"CreationDate" not in saved[0][1]


# -- the runner ----------------------------------------------------------------------------------------

OK_CELL = '''
from pathlib import Path
from ohpl.provenance.layout import stage_dir
from ohpl.study.stage import finish_stage
out = stage_dir(run_dir, "{stage}") / "out.txt"
n = int(out.read_text()) + 1 if out.exists() else 1
out.write_text(str(n))
if fail:
    raise RuntimeError("boom in {stage}")
finish_stage(run_dir, "{stage}", {{"value": value}}, [out])
'''


@pytest.fixture
def notebooks(tmp_path):
    """Stand-in notebooks for the six stages: each counts its runs and can be told to fail."""
    return write_notebooks(tmp_path / "nbs", 'run_dir = "."\npreset = "dev"\nvalue = 1\nfail = False',
                           {stage: OK_CELL.format(stage=stage).strip() for stage in runner.STAGES})


def write_notebooks(d, parameters: str, cells: dict) -> Path:
    """One notebook per stage in ``d``: a parameters cell, then ``cells[stage]`` (empty if absent)."""
    d.mkdir()
    for stage, name in runner.STAGES.items():
        nb = nbformat.v4.new_notebook()
        nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
        params = nbformat.v4.new_code_cell(parameters)
        params.metadata["tags"] = ["parameters"]
        nb.cells = [params, nbformat.v4.new_code_cell(cells.get(stage, ""))]
        nbformat.write(nb, d / f"{name}.ipynb")
    return d


def write_params(path, **params):
    path.write_text(yaml.safe_dump(params))
    return path


def runs_of(run_dir, stage):
    return int((run_dir / stage / "out.txt").read_text())


def test_unknown_or_mistyped_parameters_are_named(notebooks, tmp_path):
    p = write_params(tmp_path / "p.yaml", preset="t", valeu=2)
    with pytest.raises(ValueError, match=r"unknown parameter 'valeu'.*did you mean 'value'"):
        runner.run_study(p, notebooks_dir=notebooks, out=tmp_path / "run", progress=False)
    p = write_params(tmp_path / "p.yaml", preset="t", stages={"train": {"episods": 3}})
    with pytest.raises(ValueError, match=r"unknown parameter 'episods' in stages\.train"):
        runner.run_study(p, notebooks_dir=notebooks, out=tmp_path / "run", progress=False)
    p = write_params(tmp_path / "p.yaml", stages={"trian": {}})
    with pytest.raises(ValueError, match=r"unknown stage 'trian'"):
        runner.run_study(p, notebooks_dir=notebooks, out=tmp_path / "run", progress=False)
    with pytest.raises(ValueError, match="unknown stage 'nope'"):
        runner.run_study(write_params(tmp_path / "p.yaml"), stages=["nope"], notebooks_dir=notebooks,
                        out=tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()  # nothing ran


def test_the_real_presets_validate_against_the_notebooks():
    for name in ("quick", "paper"):
        params = params_file.load_params(REPO / "params" / f"{name}.yaml")
        per_stage = runner.stage_parameters(params)
        assert set(per_stage) == set(runner.STAGES)
        assert all(v["preset"] == name for v in per_stage.values())
    paper = params_file.load_params(REPO / "params" / "paper.yaml")
    assert paper["publish"] is True and len(paper["objects"]) == 8
    per_stage = runner.stage_parameters(paper)
    value = lambda stage, key: {**declared()[stage].defaults(), **per_stage[stage]}[key]  # noqa: E731
    assert value("corruption", "trials") == 10 and value("moving_reach", "trials") == 3
    assert value("train", "episodes") == 500 and value("scratch", "episodes") == 1000
    assert params_file.load_params(REPO / "params" / "quick.yaml").get("publish") is False


def test_paper_ohpl_is_the_paper_preset_with_only_ohpl_in_the_reach_stages():
    paper = runner.stage_parameters(params_file.load_params(REPO / "params" / "paper.yaml"))
    ohpl_only = runner.stage_parameters(params_file.load_params(REPO / "params" / "paper_ohpl.yaml"))
    for stage in paper:
        differs = {k for k in {*paper[stage], *ohpl_only[stage]} if paper[stage].get(k) != ohpl_only[stage].get(k)}
        assert differs == ({"methods"} if stage in ("static_reach", "moving_reach", "sweeps") else set()), stage
        assert ohpl_only[stage].get("methods", ["ohpl"]) == ["ohpl"]
    assert params_file.load_params(REPO / "params" / "paper_ohpl.yaml")["publish"] is False


def test_extends_lays_a_params_file_over_another(tmp_path):
    (tmp_path / "base.yaml").write_text("preset: dev\nseeds: [0, 1]\nobjects: [mug]\n"
                                        "stages:\n  train: {episodes: 10, workers: 2}\n  capture:\n")
    (tmp_path / "over.yaml").write_text("extends: base.yaml\nseed: 3\nstages:\n  train: {episodes: 20}\n"
                                        "  corruption: {trials: 2}\n")
    params = params_file.load_params(tmp_path / "over.yaml")
    assert params == {"preset": "dev", "objects": ["mug"], "seed": 3,  # seed replaces the base's seeds
                      "stages": {"train": {"episodes": 20, "workers": 2}, "capture": {}, "corruption": {"trials": 2}}}
    (tmp_path / "loop.yaml").write_text("extends: loop2.yaml\n")
    (tmp_path / "loop2.yaml").write_text("extends: loop.yaml\n")
    with pytest.raises(ValueError, match="extends loop.yaml, which extends it in turn"):
        params_file.load_params(tmp_path / "loop.yaml")
    for text, match in (("extends: nope.yaml\n", "params file not found"), ("extends: [a]\n", "must name a params file"),
                        ("extends: base.yaml\nstages: [train]\n", "stages in .* must map each stage")):
        (tmp_path / "bad.yaml").write_text(text)
        with pytest.raises(ValueError, match=match):
            params_file.load_params(tmp_path / "bad.yaml")


def test_git_keeps_the_paper_run_folder_but_not_unfinished_checkpoints():
    """A paper run spans sessions, each on a fresh checkout: its agents must be committable."""
    if not (REPO / ".git").exists():
        pytest.skip("not a git checkout")
    run_dir = params_file.load_params(REPO / "params" / "paper.yaml")["run_dir"]
    agent, other_seed = (layout.agent_path(run_dir, "scratch", "mug", "full", s) for s in (0, 3))
    paths = [agent, history_csv_path(agent), history_csv_path(other_seed),
             partial_path(agent), history_csv_path(partial_path(agent)), other_seed, agent.with_suffix(".stale.pt")]
    check = subprocess.run(["git", "check-ignore", "--no-index", *map(str, paths)], cwd=REPO,
                           capture_output=True, text=True)
    # partial files, weights beyond seed 0 (their SHA-256 is in the manifest) and stale agents are ignored
    assert check.stdout.split() == [str(p) for p in paths[3:]]
    kept = [agent_files.record_path(other_seed), Path(run_dir) / "static_reach" / "runs" / "ohpl_full_mug_s3.csv",
            Path(run_dir) / "train" / "runs" / "mug_full_s3.proxy.key.json", Path("runs") / "quick" / "x.csv"]
    check = subprocess.run(["git", "check-ignore", "--no-index", *map(str, kept)], cwd=REPO,
                           capture_output=True, text=True)
    assert check.stdout.split() == [str(kept[-1])]  # records and cached evaluations are kept; runs/ of other presets not


def test_agent_weights_may_be_absent_when_their_sha256_is_recorded(tmp_path):
    run = tmp_path / "run"
    agent, log = layout.stage_dir(run, "train") / "mug_full_s1.pt", run / "train" / "mug_full_s1.history.csv"
    agent.write_bytes(b"weights")
    log.write_text("episode\n")
    man = json.loads(finish_stage(run, "train", {}, [agent, log]).read_text())
    assert man["weights_sha256"] == {"train/mug_full_s1.pt": hashlib.sha256(b"weights").hexdigest()}
    write_json(layout.marker_path(run, "train"), {"hash": "h", "outputs": man["outputs"],
                                                          "weights_sha256": man["weights_sha256"]})
    agent.unlink()
    assert runner.stage_complete(run, "train", "h")  # the weights are not in git, their digest is
    with pytest.raises(FileNotFoundError, match="kept out of git.*records its SHA-256.*again with --force"):
        require(agent, "train")
    log.unlink()
    assert not runner.stage_complete(run, "train", "h")  # any other output must be there
    log.write_text("episode\n")
    agent.write_bytes(b"weights")  # retrained bit for bit: nothing to say
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        finish_stage(run, "train", {}, [agent, log])
    agent.write_bytes(b"other weights")
    with pytest.warns(UserWarning, match="1 agent file.*differ from those recorded.*train/mug_full_s1.pt"):
        finish_stage(run, "train", {}, [agent, log])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        finish_stage(run, "train", {"episodes": 2}, [agent, log])  # other parameters: other agents


@pytest.mark.slow
def test_skip_rerun_on_change_and_failure_report(notebooks, tmp_path):
    run = tmp_path / "run"
    p = write_params(tmp_path / "p.yaml", preset="t", value=1)
    rep = runner.run_study(p, notebooks_dir=notebooks, out=run, progress=False)
    assert all(r["status"] == "ran" for r in rep.values())
    assert (run / "notebooks" / "01_capture.ipynb").is_file() and (run / "timings.json").is_file()
    # unchanged parameters: every stage skipped
    rep = runner.run_study(p, notebooks_dir=notebooks, out=run, progress=False)
    assert all(r["status"] == "skipped" for r in rep.values())
    assert runs_of(run, "capture") == 1
    # a stage parameter changes: that stage and those that read it run again, the others are skipped
    p = write_params(tmp_path / "p.yaml", preset="t", value=1, stages={"train": {"value": 2}})
    rep = runner.run_study(p, notebooks_dir=notebooks, out=run, progress=False)
    status = {s: r["status"] for s, r in rep.items()}
    assert status == {"capture": "skipped", "train": "ran", "corruption": "ran", "scratch": "skipped",
                      "static_reach": "ran", "moving_reach": "ran", "sweeps": "ran"}
    # a missing output makes a stage incomplete
    (run / "scratch" / "out.txt").unlink()
    rep = runner.run_study(p, stages=["scratch"], notebooks_dir=notebooks, out=run, progress=False)
    assert rep["scratch"]["status"] == "ran"
    # a failing stage: named with its executed notebook and the failing cell; it is not marked done
    p = write_params(tmp_path / "p.yaml", preset="t", value=1, stages={"train": {"value": 2, "fail": True}})
    with pytest.raises(runner.StageFailed) as err:
        runner.run_study(p, notebooks_dir=notebooks, out=run, progress=False)
    msg = str(err.value)
    assert "stage train (02_train) failed in cell" in msg and "RuntimeError: boom in train" in msg
    assert f"executed notebook: {run / 'notebooks' / '02_train.ipynb'}" in msg
    assert (run / "notebooks" / "02_train.ipynb").is_file()
    assert not layout.marker_path(run, "train").exists()
    # a later stage cannot run alone on an incomplete upstream stage
    with pytest.raises(ValueError, match="reads the outputs of train"):
        runner.run_study(p, stages=["corruption"], notebooks_dir=notebooks, out=run, progress=False)


@pytest.mark.slow
def test_publish_copies_figures_and_tables_only_when_asked_and_the_run_is_complete(notebooks, tmp_path):
    run = tmp_path / "run"
    (run / layout.MARKERS).mkdir(parents=True)  # a study's run folder: the stages' figures and tables are its own
    for sub, name in (("figures", "fig.png"), ("tables", "t.md")):
        (run / sub).mkdir(parents=True)
        (run / sub / name).write_text("x")
    dest = tmp_path / "published"
    p = write_params(tmp_path / "p.yaml", preset="t", publish=True, publish_dir=str(dest))
    logged = []
    runner.run_study(p, stages=["capture", "train"], notebooks_dir=notebooks, out=run, progress=False,
                     log=logged.append)  # a part of the run would mix with the run published before
    assert not dest.exists() and any("not published" in line and "corruption" in line for line in logged)
    p = write_params(tmp_path / "p.yaml", preset="t", publish=False, publish_dir=str(dest))
    runner.run_study(p, notebooks_dir=notebooks, out=run, progress=False)
    assert not dest.exists()
    p = write_params(tmp_path / "p.yaml", preset="t", publish=True, publish_dir=str(dest))
    runner.run_study(p, notebooks_dir=notebooks, out=run, progress=False)
    assert (dest / "fig.png").is_file() and (dest / "tables" / "t.md").is_file()


def test_objects_resolve_from_count_list_or_all(monkeypatch):
    monkeypatch.setattr("ohpl.study.stage.default_objects", lambda: ["a", "b", "c"])
    assert resolve_objects(None) == ["a", "b", "c"]
    assert resolve_objects(2) == ["a", "b"]
    assert resolve_objects(["mug"]) == ["mug"]
    with pytest.raises(ValueError, match="first 4"):
        resolve_objects(4)


# -- resume ----------------------------------------------------------------------------------------------

def synthetic():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (120, 120, 3), dtype=np.uint8)
    image[40:80, 40:80] = (220, 30, 30)
    return image, (40, 40, 40)


def test_interrupted_training_resumes_from_its_checkpoint(tmp_path, monkeypatch):
    import ohpl.proxy.agent as agent_mod

    image, box = synthetic()
    config = DQNConfig(arch="base", episodes=4, checkpoint_every=2, learning_starts=32, t_max=10)
    out = tmp_path / "a.pt"
    real = agent_mod._write_history

    def interrupt(path, rows):  # the run dies right after its first checkpoint
        real(path, rows)
        raise KeyboardInterrupt

    monkeypatch.setattr(agent_mod, "_write_history", interrupt)
    with pytest.raises(KeyboardInterrupt):
        train.train_agent(image, box, config, out, log=lambda *_: None)
    monkeypatch.setattr(agent_mod, "_write_history", real)
    assert not out.exists() and not load_agent(partial_path(out)).metadata["progress"]["complete"]
    assert not history_csv_path(out).exists()
    first = pd.read_csv(history_csv_path(partial_path(out)))
    assert len(first) == 2
    # an unfinished checkpoint for another config is set aside too, never resumed
    other = tmp_path / "b.pt"
    shutil.copy(partial_path(out), partial_path(other))
    assert agent_files.set_aside_if_stale(other, replace(config, episodes=3), log=lambda m: None)
    assert partial_path(other.with_suffix(".stale.pt")).is_file() and not partial_path(other).exists()
    logs = []
    train.train_agent(image, box, config, out, log=logs.append)
    assert any("resuming at episode 2" in m for m in logs)
    hist = pd.read_csv(history_csv_path(out))
    assert len(hist) == 4 and hist["episode"].tolist() == [0, 1, 2, 3]
    pd.testing.assert_frame_equal(hist.iloc[:2], first)
    assert load_agent(out).metadata["progress"]["complete"]
    assert not partial_path(out).exists() and not history_csv_path(partial_path(out)).exists()
    # a changed config never silently reuses the old agent: it is set aside and trained afresh
    logs = []
    train.train_agent(image, box, replace(config, episodes=3), out, log=logs.append)
    assert any("stale" in m for m in logs) and out.with_suffix(".stale.pt").is_file()
    assert len(pd.read_csv(history_csv_path(out))) == 3
    logs = []  # and so does another margin (the task, not the config)
    train.train_agent(image, box, replace(config, episodes=3), out, log=logs.append, margin=0)
    assert any("stale" in m for m in logs) and load_agent(out).metadata["task"]["margin"] == 0
    # the first agent set aside is kept, not overwritten by the second
    assert load_agent(out.with_suffix(".stale.pt")).config.episodes == 4
    assert load_agent(out.with_suffix(".stale2.pt")).config.episodes == 3
    # an agent of the first checkpoint format (inputs not zero-centred) is refused, then retrained
    ckpt = torch.load(out, weights_only=True)
    torch.save({**ckpt, "format": "ohpl-agent/1"}, out)
    with pytest.raises(ValueError, match="older ohpl .*train it again"):
        load_agent(out)
    logs = []
    train.train_agent(image, box, replace(config, episodes=3), out, log=logs.append, margin=0)
    assert any("made by an older ohpl" in m for m in logs) and load_agent(out).metadata["progress"]["complete"]


def test_a_trained_agents_proxy_row_is_cached_until_the_agent_or_its_evaluation_changes(tmp_path, monkeypatch):
    image, box = synthetic()
    caps = {"disc": {"image": image, "box": box}}
    args = (tmp_path, caps, ["base"], [0])
    training = train.Training(episodes=3, margin=60, config={"learning_starts": 32, "t_max": 10}, eval_trials=4)
    first, _ = train.train_agents(*args, training)
    calls = []
    real = train.localise
    monkeypatch.setattr(train, "localise", lambda *a, **k: calls.append(k) or real(*a, **k))
    again, _ = train.train_agents(*args, training)
    assert calls == []  # the same agent and evaluation: the cached row, no evaluation
    pd.testing.assert_frame_equal(again, first)
    training = replace(training, eval_trials=5)
    train.train_agents(*args, training)  # other trials: evaluated afresh
    assert [k["trials"] for k in calls] == [5]
    agent = layout.agent_path(tmp_path, "ohpl", "disc", "base", 0)
    agent.unlink()  # its weights elsewhere, its record here: neither trained nor evaluated again
    pd.testing.assert_frame_equal(train.train_agents(*args, training)[0], again)
    assert [k["trials"] for k in calls] == [5] and not agent.exists()
    agent_files.record_path(agent).unlink()  # the agent retrained (another file): evaluated afresh
    train.train_agents(*args, training)
    assert [k["trials"] for k in calls] == [5, 5]


def test_a_cached_frame_is_reused_for_its_key_and_computed_afresh_for_another(tmp_path):
    from ohpl.provenance.run_cache import cached_frame

    calls = []
    compute = lambda: calls.append(1) or pd.DataFrame({"success": [1.0, float("nan")]})
    path = tmp_path / "runs" / "model.csv"
    first = cached_frame(path, {"agent": "abc", "trials": 2}, compute)
    pd.testing.assert_frame_equal(cached_frame(path, {"agent": "abc", "trials": 2}, compute), first)
    stored = json.loads(path.with_suffix(".key.json").read_text())
    assert len(calls) == 1 and stored == {"agent": "abc", "trials": 2, "csv_sha256": stored["csv_sha256"]}
    cached_frame(path, {"agent": "abc", "trials": 3}, compute)
    assert len(calls) == 2


def test_reach_lights_and_sweep_values_are_checked_and_every_light_keeps_the_default_key():
    assert check_lights(None) is None and check_lights(["above", "left", "right"]) is None
    assert check_lights(["right"]) == ("right",) and ReachSpec(lights=["right"]).key()["lights"] == ["right"]
    assert "lights" not in ReachSpec(lights=["above", "left", "right"]).key()
    for bad in ("left", [], ["left", "left"], ["sun"]):
        with pytest.raises(ValueError, match="lights must be null or a list of distinct names from left, right, above"):
            check_lights(bad)
    with pytest.raises(ValueError, match="^sweeps in p.yaml: lights must be"):
        runner.stage_parameters({"stages": {"sweeps": {"lights": ["sun"]}}}, where="p.yaml")
    assert runner.stage_parameters({"stages": {"sweeps": {"lights": ["left"]}}})["sweeps"]["lights"] == ["left"]
    for bad, match in (({"offsets": [0.5]}, "start_offset must be in"), ({"speeds": [0.01, 0.01]}, "repeat"),
                       ({"offsets": ["near"]}, "could not convert")):
        with pytest.raises(ValueError, match=f"^sweeps in p.yaml: .*{match}"):
            runner.stage_parameters({"stages": {"sweeps": bad}}, where="p.yaml")


def test_the_committed_reach_runs_keep_their_cache_keys(monkeypatch):
    """The paper run's cached static and sweep runs are filed under the keys the code builds now,
    their CSVs' digests included, but for the code digest: that is the digest of the code that
    made them (a change to the code they ran makes them stale, and a study recomputes them)."""
    from ohpl.study.stages import sweeps

    run_dir, keys = REPO / "results" / "paper", []
    capture = lambda path, key, compute: keys.append((path, key)) or pd.DataFrame()
    monkeypatch.setattr(reach, "cached_frame", capture)
    monkeypatch.setattr(sweeps, "cached_frame", capture)
    model = ("ohpl", "base", "baseball", 0)
    reach._reach_model(run_dir, "static_reach", False, ReachSpec(trials=1, t_max=50), "cpu", model)
    sweeps._sweep_job(run_dir, ReachSpec(trials=1, t_max=50), "cpu", ("offset", 0.04, model))
    for path, key in keys:
        stored = json.loads(path.with_suffix(".key.json").read_text())
        assert stored.pop("csv_sha256") == hashlib.sha256(path.read_bytes()).hexdigest(), path
        assert len(stored.pop("code")) == 16 and {k: v for k, v in key.items() if k != "code"} == stored, path
    reach._reach_model(run_dir, "static_reach", False, ReachSpec(trials=1, t_max=50, lights=["left"]), "cpu", model)
    assert keys[-1][1] == {**keys[0][1], "lights": ["left"]}


@pytest.mark.slow
def test_scratch_agents_train_and_reach_in_worker_processes(tmp_path):
    training = scratch.ScratchTraining(episodes=2, config={"t_max": 4, "learning_starts": 4, "batch_size": 4,
                                                           "checkpoint_every": 1}, setup=ScratchSetup(random_steps=4))
    jobs = scratch.scratch_jobs(tmp_path, ["mug"], ["base", "full"], [0], training)
    scratch.train_scratch_agents(jobs, JobOptions(workers=2))
    for job, arch in zip(jobs, ("base", "full")):
        agent = load_agent(job["out"])
        assert agent.metadata["progress"]["complete"] and agent.config.arch == arch
        assert len(pd.read_csv(history_csv_path(job["out"]))) == 2
    # the reach grid: the same runs, in the same order, from two workers as from one
    models = reach.Models(("mug",), ("base", "full"), ("scratch",), (0,))
    grid = lambda stage, workers: reach.reach_study(tmp_path, stage, models, ReachSpec(trials=1, t_max=2), True,
                                                    JobOptions(workers=workers))
    one, two = grid("one", 1), grid("two", 2)
    assert len(one) == 2 * 27 and list(one["arch"]) == ["base"] * 27 + ["full"] * 27
    pd.testing.assert_frame_equal(one, two)
    lit = reach.reach_study(tmp_path, "lit", reach.Models(("mug",), ("base",), ("scratch",), (0,)),
                            ReachSpec(trials=1, t_max=2, lights=["above"]))
    assert len(lit) == 9 and set(lit["light"]) == {"above"}
    assert sorted(p.name for p in (tmp_path / "two" / "runs").glob("*.csv")) == ["scratch_base_mug_s0.csv", "scratch_full_mug_s0.csv"]
    with pytest.raises(FileNotFoundError, match="run the train stage"):  # before any worker starts
        reach.reach_study(tmp_path, "two", reach.Models(("mug",), ("base",), ("scratch", "ohpl"), (0,)), ReachSpec(),
                          True, JobOptions(workers=2))
    # an agent trained on another task (here: in the older scene) is set aside, never resumed
    out, config, task = jobs[0]["out"], jobs[0]["config"], scratch_task("mug", None, 4)
    assert not agent_files.set_aside_if_stale(out, config, task)
    assert agent_files.set_aside_if_stale(out, config, {**task, "scene": "ohpl-scene/1"}, log=lambda m: None)
    assert not out.exists() and out.with_suffix(".stale.pt").is_file()
    bad = [{**jobs[0], "object": "no_such_object", "out": tmp_path / "bad.pt"}]
    with pytest.raises(ValueError, match="no_such_object"):
        scratch.train_scratch_agents(bad, JobOptions(workers=2))
    with pytest.raises(ValueError, match="workers must be at least 1"):
        scratch.train_scratch_agents(jobs, JobOptions(workers=0))
    # on another machine, from what git keeps (histories, records, cached runs) without the weights:
    # the agents are not trained again and their runs come from the cache
    scratch.train_scratch_agents(jobs)  # the agent set aside above, trained again
    before = grid("two", 1)
    histories = [history_csv_path(job["out"]).read_bytes() for job in jobs]
    digests = [hashlib.sha256(job["out"].read_bytes()).hexdigest() for job in jobs]
    assert [agent_files.read_record(job["out"])["sha256"] for job in jobs] == digests
    for job in jobs:
        job["out"].unlink()
    scratch.train_scratch_agents(jobs)
    assert [history_csv_path(job["out"]).read_bytes() for job in jobs] == histories
    assert not any(job["out"].exists() for job in jobs)
    pd.testing.assert_frame_equal(grid("two", 1), before)
    (tmp_path / "two" / "runs" / "scratch_full_mug_s0.csv").unlink()  # an evaluation not cached needs the file
    with pytest.raises(FileNotFoundError, match=f"mug_full_s0.pt \\(SHA-256 {digests[1]}\\) is not on this machine"):
        grid("two", 1)
    scratch.train_scratch_agents([{**jobs[1], "config": replace(jobs[1]["config"], episodes=3)}])
    assert load_agent(jobs[1]["out"]).config.episodes == 3  # recorded for other parameters: trained


@pytest.mark.slow
def test_an_error_stops_the_other_scratch_worker_at_once(tmp_path):
    import time

    pid_file = tmp_path / "sleeper.pid"
    jobs = [{"role": role, "pid_file": pid_file} for role in ("sleep", "fail")]
    start = time.monotonic()
    with pytest.raises(ValueError, match="this trainer fails"):
        scratch.train_scratch_agents(jobs, JobOptions(workers=2), scratch_impl="conftest:stand_in_trainer")
    assert time.monotonic() - start < 60  # not the sleeper's 300 s
    pid = int(pid_file.read_text())
    assert _gone(pid, within_s=5), f"worker {pid} still runs"  # terminated, not left to finish


def _gone(pid: int, within_s: float) -> bool:
    import os
    import time

    end = time.monotonic() + within_s
    while time.monotonic() < end:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


@pytest.mark.slow
def test_ctrl_c_stops_the_study_its_kernel_and_scratch_workers(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    cell = (f"import os, sys\nsys.path.insert(0, {str(Path(__file__).parent)!r})\nfrom pathlib import Path\n"
            f"from ohpl.study.jobs import JobOptions\nfrom ohpl.study.stages.scratch import train_scratch_agents\n"
            f"Path({str(tmp_path / 'kernel.pid')!r}).write_text(str(os.getpid()))\n"
            f"train_scratch_agents([{{'role': 'sleep', 'pid_file': {str(tmp_path / 'w0.pid')!r}}}, "
            f"{{'role': 'sleep', 'pid_file': {str(tmp_path / 'w1.pid')!r}}}], JobOptions(workers=2), "
            f"scratch_impl='conftest:stand_in_trainer')")
    nbs = write_notebooks(tmp_path / "nbs", 'run_dir = "."', {"capture": cell})  # it sleeps in two workers
    p = write_params(tmp_path / "p.yaml", preset="t")
    code = (f"from ohpl.study import runner; runner.run_study({str(p)!r}, stages=['capture'], notebooks_dir={str(nbs)!r}, "
            f"out={str(tmp_path / 'run')!r}, progress=False)")
    # a terminal's Ctrl-C: SIGINT to the foreground process group (the kernel has a session of its own)
    proc = subprocess.Popen([sys.executable, "-c", code], start_new_session=True, stderr=subprocess.DEVNULL,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        pid_files = [tmp_path / f for f in ("kernel.pid", "w0.pid", "w1.pid")]
        end = time.monotonic() + 120
        while not all(f.exists() for f in pid_files) and time.monotonic() < end and proc.poll() is None:
            time.sleep(0.1)
        assert all(f.exists() for f in pid_files), "the stand-in stage did not start its workers"
        os.killpg(proc.pid, signal.SIGINT)
        assert proc.wait(timeout=30) != 0
        for f in pid_files:
            assert _gone(int(f.read_text()), within_s=15), f"{f.stem} still runs"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


# -- seeds, code keys, run folders ------------------------------------------------------------------------

@pytest.mark.slow
def test_seeds_are_a_checked_list_and_a_single_seed_still_works(notebooks, tmp_path):
    nbs = write_notebooks(tmp_path / "seeded", 'run_dir = "."\npreset = "dev"\nseeds = [0]\nscratch_seeds = None', {})
    per_stage = runner.stage_parameters({"seed": 3}, nbs)
    assert per_stage["train"]["seeds"] == [3]
    per_stage = runner.stage_parameters({"seeds": [0, 1], "stages": {"scratch": {"seeds": [2]}}}, nbs)
    assert per_stage["train"]["seeds"] == [0, 1] and per_stage["scratch"]["seeds"] == [2]
    for bad, match in (([], "non-empty list"), ([0, "1"], "non-empty list"), ([0, 0], "repeats"),
                       ([True], "non-empty list"), (1.5, "non-empty list"), ([-1], "non-negative")):
        with pytest.raises(ValueError, match=match):
            runner.stage_parameters({"seeds": bad}, nbs)
    with pytest.raises(ValueError, match="both seed and seeds"):
        runner.stage_parameters({"seed": 0, "seeds": [0]}, nbs)
    out = subprocess.run([str(Path(sys.executable).with_name("ohpl")), "study", "--params",
                          str(write_params(tmp_path / "p.yaml", seeds=[]))], capture_output=True, text=True)
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "seeds" in out.stderr


def test_a_stage_key_covers_the_code_it_runs(notebooks, monkeypatch):
    params = runner.stage_parameters({"value": 1}, notebooks)
    before = runner.stage_hashes(params, notebooks)
    monkeypatch.setattr(runner, "notebook_digest", lambda nb: "other code")
    assert all(before[s] != h for s, h in runner.stage_hashes(params, notebooks).items())


def test_the_code_digest_follows_imports_and_sees_an_edit(tmp_path, monkeypatch):
    import shutil as sh

    from ohpl.provenance import code_digest

    closure = {p.name for p in code_digest.closure("ohpl.proxy.agent")}
    assert {"agent.py", "env.py", "network.py", "task.py"} <= closure and "report.py" not in closure
    copy = tmp_path / "ohpl"
    sh.copytree(code_digest.PACKAGE, copy, ignore=sh.ignore_patterns("__pycache__"))
    monkeypatch.setattr(code_digest, "PACKAGE", copy)
    code_digest.closure.cache_clear()
    try:
        agent, package = code_digest.module_digest("ohpl.proxy.agent"), code_digest.package_digest()
        (copy / "analysis" / "report.py").write_text((copy / "analysis" / "report.py").read_text() + "\n# an edit\n")
        assert code_digest.module_digest("ohpl.proxy.agent") == agent  # the trainer does not import the report
        assert code_digest.package_digest() != package
        (copy / "proxy" / "task.py").write_text((copy / "proxy" / "task.py").read_text().replace("ALPHA = 0.5", "ALPHA = 0.25"))
        assert code_digest.module_digest("ohpl.proxy.agent") != agent  # the reward changed: agents are stale
    finally:
        code_digest.closure.cache_clear()


def test_an_agent_made_by_other_code_is_set_aside(tmp_path):
    image, box = synthetic()
    config = DQNConfig(arch="base", episodes=2, checkpoint_every=1, learning_starts=32, t_max=5)
    out = tmp_path / "a.pt"
    train.train_agent(image, box, config, out, log=lambda m: None)
    ckpt = torch.load(out, weights_only=True)
    torch.save({**ckpt, "task": {**ckpt["task"], "code": "older code"}}, out)
    logs = []
    train.train_agent(image, box, config, out, log=logs.append)
    assert any("by other code" in m for m in logs) and out.with_suffix(".stale.pt").is_file()


def test_a_relative_run_dir_is_the_repositorys_and_reach_stages_read_only_their_methods():
    assert resolve_run_dir("runs/dev") == REPO / "runs" / "dev"
    assert resolve_run_dir("/tmp/x") == Path("/tmp/x")
    assert runner.stage_depends("static_reach", {"methods": ["ohpl"]}) == ("train",)
    assert runner.stage_depends("moving_reach", {}) == ("train", "scratch", "static_reach")
    assert layout.agent_path("r", "ohpl", "mug", "full", 3) == Path("r/train/mug_full_s3.pt")


@pytest.mark.slow
def test_a_stage_kernel_logs_only_its_errors(notebooks, tmp_path, capfd):
    p = write_params(tmp_path / "p.yaml", preset="t")
    assert runner.run_study(p, stages=["capture"], notebooks_dir=notebooks, out=tmp_path / "run",
                            progress=False)["capture"]["status"] == "ran"
    assert "running over TCP without encryption" not in capfd.readouterr().err


def test_a_second_study_on_a_run_folder_is_refused_before_any_stage(notebooks, tmp_path):
    import os

    from ohpl.provenance.runlock import run_lock

    run = tmp_path / "run"
    p = write_params(tmp_path / "p.yaml", preset="t")
    with run_lock(run):  # another study holds the folder
        with pytest.raises(ValueError, match=f"in use by another study \\(PID {os.getpid()}\\)"):
            runner.run_study(p, notebooks_dir=notebooks, out=run, progress=False)
    assert not (run / "capture").exists()  # nothing ran
    assert runner.run_study(p, notebooks_dir=notebooks, out=run, progress=False)["capture"]["status"] == "ran"


TIMED_CELL = '''
import json, os, time
from ohpl.provenance.layout import stage_dir
from ohpl.study.stage import finish_stage
out = stage_dir(run_dir, "{stage}") / "out.txt"
Path(run_dir, "{stage}.pid").write_text(str(os.getpid()))
start = time.time()
time.sleep(sleep_s)
if fail:
    raise RuntimeError("boom in {stage}")
out.write_text(json.dumps([start, time.time(), os.getcwd()]))
finish_stage(run_dir, "{stage}", {{}}, [out])
'''


def overlapped(tmp_path, **stages):
    """The runner's stages side by side on stand-in notebooks that sleep (``{stage: seconds}``)."""
    cells = {s: "from pathlib import Path\n" + TIMED_CELL.format(stage=s).strip() for s in runner.STAGES}
    nbs = write_notebooks(tmp_path / "nbs", 'run_dir = "."\nsleep_s = 0.0\nfail = False', cells)
    params = write_params(tmp_path / "p.yaml", preset="t", stages=stages)
    per_stage = runner.stage_parameters(params_file.load_params(params), nbs)
    run = tmp_path / "run"
    (run / "notebooks").mkdir(parents=True)
    return lambda: runner._run_stages(run, list(runner.STAGES), per_stage, runner.stage_hashes(per_stage, nbs),
                                      nbs, False, False, lambda *_: None, side_by_side=True), run


def test_independent_stages_run_side_by_side_and_a_stage_waits_for_what_it_reads(tmp_path):
    go, run = overlapped(tmp_path, train={"sleep_s": 4.0}, scratch={"sleep_s": 9.0})  # Scratch outlasts train
    report = go()
    assert [r["status"] for r in report.values()] == ["ran"] * len(runner.STAGES)
    span = {s: json.loads((run / s / "out.txt").read_text()) for s in runner.STAGES}
    assert span["scratch"][0] < span["train"][1] and span["train"][0] < span["scratch"][1]  # side by side
    for stage in runner.STAGES:
        for dep in runner.DEPENDS[stage]:
            if dep in runner.BESIDE.get(stage, ()):  # beside it: started after it, its jobs wait per agent
                assert span[dep][0] <= span[stage][0], (dep, stage)
            else:
                assert span[dep][1] <= span[stage][0], (dep, stage)  # never before what it reads
    assert span["static_reach"][0] < span["scratch"][1]  # the reach stage ran beside Scratch's tail
    assert not list((run / layout.MARKERS).glob("*.running"))
    from ohpl.study import overlap

    assert not overlap.KERNELS  # every stage's kernel manager forgotten when its stage ended
    assert all(layout.marker_path(run, s).is_file() for s in runner.STAGES)
    cwds = {span[s][2] for s in runner.STAGES}  # every kernel runs in one empty folder, never the run folder
    assert len(cwds) == 1 and cwds != {str(run)} and not any(Path(cwds.pop()).iterdir())


def test_a_failing_stage_stops_the_stages_beside_it(tmp_path):
    go, run = overlapped(tmp_path, train={"fail": True, "sleep_s": 3.0}, scratch={"sleep_s": 300.0})
    start = time.monotonic()
    with pytest.raises(runner.StageFailed, match="RuntimeError: boom in train"):
        go()
    assert time.monotonic() - start < 60  # not the Scratch stand-in's 300 s
    assert _gone(int((run / "scratch.pid").read_text()), within_s=10)  # its kernel was stopped
    assert not layout.marker_path(run, "scratch").exists() and not (run / "corruption").exists()


def test_an_agent_is_ready_once_there_or_once_its_running_stage_recorded_it(tmp_path):
    from ohpl.study import overlap

    model = ("scratch", "full", "mug", 1)
    agent = layout.agent_path(tmp_path, *[model[i] for i in (0, 2, 1, 3)])
    record = agent_files.record_path(agent)
    with pytest.raises(FileNotFoundError, match="run the scratch stage"):
        overlap.agent_ready(tmp_path, model)  # its stage is not running: it must be there
    agent.parent.mkdir(parents=True)
    agent.write_bytes(b"old")
    assert overlap.agent_ready(tmp_path, model)
    agent.unlink()
    record.write_text("{}")
    assert overlap.agent_ready(tmp_path, model)  # recorded, its weights elsewhere
    write_json(overlap.running_path(tmp_path, "scratch"), {"started": record.stat().st_mtime + 5})
    assert not overlap.agent_ready(tmp_path, model)  # recorded before the running stage: may be stale
    os.utime(record, (record.stat().st_mtime + 10,) * 2)
    assert overlap.agent_ready(tmp_path, model)  # recorded by the running stage
    record.unlink()
    assert not overlap.agent_ready(tmp_path, model)  # not yet recorded: wait


def test_jobs_wait_for_their_readiness_in_order(monkeypatch):
    from ohpl.study import jobs

    monkeypatch.setattr(jobs, "POLL_S", 0.01)
    asked = []

    def ready(job):
        asked.append(job)
        return asked.count(job) >= 3  # ready at the third look

    assert jobs.run_jobs(lambda j: 10 * j, [1, 2], job_set=jobs.JobSet(ready=ready)) == [10, 20]
    assert asked == [1, 1, 1, 2, 2, 2]


def _timed_sleep(job):
    import time

    name, seconds, log = job
    with open(log, "a") as f:
        f.write(f"{name} {time.time()}\n")
    time.sleep(seconds)


@pytest.mark.slow
def test_a_deferred_job_set_lets_the_evaluations_beside_it_go_first(tmp_path):
    """Training jobs wait for a slot that stays free; an evaluation submitted meanwhile takes it."""
    import threading

    import ray

    from ohpl.study import jobs

    jobs.connect(workers=2)
    slots = int(ray.cluster_resources()["CPU"])
    log = tmp_path / "starts.txt"
    train = [(f"train{i}", 5.0, log) for i in range(slots + 1)]
    trainer = threading.Thread(target=jobs.run, args=(_timed_sleep, train, jobs.JobSet(defer=lambda job: True)))
    trainer.start()
    end = time.monotonic() + 60
    while len(log.read_text().splitlines() if log.exists() else []) < slots and time.monotonic() < end:
        time.sleep(0.1)  # until the first `slots` training jobs run
    jobs.run(_timed_sleep, [("eval", 0.1, log)])
    trainer.join()
    order = [line.split()[0] for line in sorted(log.read_text().splitlines(), key=lambda l: float(l.split()[1]))]
    assert order == [f"train{i}" for i in range(slots)] + ["eval", f"train{slots}"]


def test_stages_side_by_side_share_one_neutral_folder(monkeypatch):
    """Kernels started from several threads at once all get the process's one empty folder, however
    slowly the folder is made."""
    import tempfile
    import threading

    from ohpl.provenance import manifest

    make = tempfile.mkdtemp
    monkeypatch.setattr(manifest.tempfile, "mkdtemp", lambda **kw: (time.sleep(0.05), make(**kw))[1])
    monkeypatch.setattr(manifest, "_process_temps", {})
    barrier, found = threading.Barrier(16), []

    def start():
        barrier.wait()
        found.append(manifest.neutral_dir())
    threads = [threading.Thread(target=start) for _ in range(16)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(set(found)) == 1 and found[0].is_dir()
