"""The study's bar shows how many of each stage's jobs are done (``ohpl.progress``)."""

import os
import time

import pytest
from ohpl import progress
from ohpl.study import jobs, runner
from test_study import write_notebooks, write_params


class Bar:
    def __init__(self):
        self.postfixes = []

    def set_postfix_str(self, text):
        self.postfixes.append(text)


def test_jobs_report_done_of_total_and_the_bar_shows_the_unfinished_sets(tmp_path):
    seen, bar = [], Bar()

    def job(i):
        seen.append(progress.summary(folder))
        time.sleep(0.15)
        return i

    with progress.shown(tmp_path / "progress", bar, every_s=0.05) as folder:
        assert os.environ[progress.ENV] == str(folder)
        assert jobs.run_jobs(job, [1, 2, 3], workers=1, job_set=jobs.JobSet("demo agents")) == [1, 2, 3]
        assert progress.summary(folder) == ""  # a finished set is no longer shown
        progress.report("scratch agents", 2, 48)
        assert progress.summary(folder) == "scratch agents 2/48"
    assert seen == ["demo agents 0/3", "demo agents 1/3", "demo agents 2/3"]
    assert "demo agents 1/3" in bar.postfixes
    assert progress.ENV not in os.environ and not (tmp_path / "progress").exists()


@pytest.mark.slow
def test_jobs_on_ray_report_too(tmp_path, monkeypatch):
    import json

    monkeypatch.delenv(jobs.ADDRESS_ENV, raising=False)
    with progress.shown(tmp_path / "progress", Bar()) as folder:
        assert jobs.run_jobs(abs, [-1, -2, -3], workers=2, job_set=jobs.JobSet("ray jobs")) == [1, 2, 3]
        assert json.loads((folder / "ray_jobs.json").read_text()) == {"desc": "ray jobs", "done": 3, "total": 3}


@pytest.mark.slow
def test_running_jobs_say_how_far_they_are(tmp_path, monkeypatch):
    """A job set's ``status`` of its submitted jobs shows in brackets while they run, and goes once
    they are done."""
    monkeypatch.delenv(jobs.ADDRESS_ENV, raising=False)
    bar = Bar()
    with progress.shown(tmp_path / "progress", bar, every_s=0.05) as folder:
        assert jobs.run_jobs(time.sleep, [2.0, 2.0], workers=2, job_set=jobs.JobSet("slow jobs", status=lambda s: f"{s} s")) == [None, None]
        assert progress.summary(folder) == ""
    assert "slow jobs 0/2 (2.0 s, 2.0 s)" in bar.postfixes


def test_a_training_job_reports_its_checkpointed_episodes(tmp_path):
    from ohpl.provenance.layout import history_csv_path, partial_path
    from ohpl.proxy.agent import DQNConfig
    from ohpl.study.training import training_status

    job = {"out": tmp_path / "mug_full_s0.pt", "config": DQNConfig(episodes=1000)}
    assert training_status(job) is None  # no checkpoint yet
    history_csv_path(partial_path(job["out"])).write_text("episode,return\n" + "0,1.0\n" * 650)
    assert training_status(job) == "650/1000 episodes"
    assert training_status({"label": "a reach model"}) is None


def test_without_a_study_nothing_is_written(tmp_path, monkeypatch):
    monkeypatch.delenv(progress.ENV, raising=False)
    monkeypatch.chdir(tmp_path)
    progress.report("demo agents", 1, 2)
    assert list(tmp_path.iterdir()) == []


def test_a_stage_kernel_reports_to_the_study(tmp_path):
    """The folder reaches the stages' kernels: a stand-in stage reports mid-run, and the study
    cleans it up after."""
    cell = ('import os\nfrom pathlib import Path\nfrom ohpl import progress\nfrom ohpl.provenance.layout import stage_dir\n'
            'from ohpl.study.stage import finish_stage\nprogress.report("stand-in jobs", 1, 2)\n'
            'out = stage_dir(run_dir, "capture") / "seen.txt"\n'
            'out.write_text(str(sorted(p.name for p in Path(os.environ[progress.ENV]).iterdir())))\n'
            'finish_stage(run_dir, "capture", {}, [out])')
    nbs = write_notebooks(tmp_path / "nbs", 'run_dir = "."\npreset = "dev"', {"capture": cell})
    run = tmp_path / "run"
    runner.run_study(write_params(tmp_path / "p.yaml", preset="t"), stages=["capture"], notebooks_dir=nbs,
                     out=run, progress=False)
    assert (run / "capture" / "seen.txt").read_text() == "['stand-in_jobs.json']"
    assert not (run / runner.MARKERS / "progress").exists()
