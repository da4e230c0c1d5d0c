"""What the training stages (OHPL's and Scratch's) share: which jobs still train, and how far each is."""

from __future__ import annotations

from pathlib import Path

from ohpl.provenance.layout import history_csv_path, partial_path, record_path
from ohpl.study.jobs import JobSet


def to_train(job: dict) -> bool:
    """Whether the job's agent is still to train (its file and its record absent, or a job of
    another trainer without ``out``): such a job is deferred on Ray (``jobs.run``), the others take
    a moment."""
    out = job.get("out")
    return out is None or not (Path(out).is_file() or record_path(out).is_file())


def training_status(job: dict) -> str | None:
    """``E/N episodes`` of a job's agent in training, from the history of its last checkpoint."""
    out, config = job.get("out"), job.get("config")
    if out is None or config is None:
        return None
    try:
        with history_csv_path(partial_path(out)).open() as f:
            episodes = sum(1 for _ in f) - 1  # the header
    except OSError:  # no checkpoint yet, or the agent is finished
        return None
    return f"{max(episodes, 0)}/{config.episodes} episodes"


def training_set(desc: str) -> JobSet:
    """A set of training jobs: the agents still to train wait for a free slot (``to_train``), each
    shows its episodes (``training_status``)."""
    return JobSet(desc, "agent", defer=to_train, status=training_status)
