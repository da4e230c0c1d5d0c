"""How long a set of training jobs will take, said before it starts.

The cost of an episode is measured in the committed paper run (``results/paper``: the median over
its agents' training histories of wall time per episode, by stage and arch); a job set's estimate
is its agents still to train x their episodes x that cost, over the workers. Another machine is
faster or slower (REPRODUCTION.md gives figures by CPU): the estimate says where it comes from.
"""

from __future__ import annotations

import csv
import statistics
from functools import lru_cache
from pathlib import Path

REFERENCE = Path(__file__).resolve().parents[2] / "results" / "paper"
MIN_S = 180.0  # announced only for more than a few minutes of work


@lru_cache(maxsize=None)
def episode_s(stage: str, arch: str) -> float | None:
    """Median wall seconds per episode of ``arch``'s agents in the paper run's ``stage`` folder."""
    rates = []
    for path in sorted((REFERENCE / stage).glob(f"*_{arch}_s*.history.csv")):
        with path.open() as f:
            rows = list(csv.DictReader(f))
        if rows and rows[-1].get("wall_s"):
            rates.append(float(rows[-1]["wall_s"]) / len(rows))
    return statistics.median(rates) if rates else None


def duration(seconds: float) -> str:
    minutes = round(seconds / 60)
    return f"{minutes // 60} h {minutes % 60:02d} min" if minutes >= 60 else f"{max(1, minutes)} min"


def announce(desc: str, stage: str, jobs: list[dict], to_train, workers: int, log=print) -> str | None:
    """Say how many of ``jobs`` (each with a ``config``: arch, episodes) are still to train
    (``to_train(job)``) and about how long they take on ``workers``, when that is over ``MIN_S``."""
    if any("config" not in job for job in jobs):  # another trainer's jobs: nothing to go by
        return None
    todo = [job for job in jobs if to_train(job)]
    costs = [(job["config"].episodes, episode_s(stage, job["config"].arch)) for job in todo]
    if not todo or any(rate is None for _, rate in costs):
        return None
    total = sum(episodes * rate for episodes, rate in costs) / max(1, int(workers))
    if total < MIN_S:
        return None
    rates = ", ".join(f"{arch} {episode_s(stage, arch):.2f} s" for arch in sorted({j["config"].arch for j in todo}))
    text = (f"{desc}: {len(todo)} of {len(jobs)} to train, about {duration(total)} with {workers} worker(s) "
            f"(per episode in the paper run: {rates}; times differ by CPU, REPRODUCTION.md)")
    log(text)
    return text
