"""How far a study's stages are, on its progress bar: each stage's jobs run in a kernel of their own,
so they report ``done`` of ``total`` to a file in ``$OHPL_PROGRESS_DIR`` (set by the runner and
inherited by the kernels), and the runner shows every unfinished job set beside the stage count
(``study: 1/7 [..., OHPL agents 24/80, scratch agents 2/48 (650/1000 episodes, 700/1000
episodes)]``: a training set also says how far its running agents are, from their last
checkpoints). Without the variable (a notebook run by hand, a test) nothing is written."""

from __future__ import annotations

import json
import os
import shutil
import threading
import time
from contextlib import contextmanager
from pathlib import Path

from ohpl.provenance.manifest import write_json

ENV = "OHPL_PROGRESS_DIR"
EVERY_S = 2.0  # how often the bar is refreshed from the reports


def report(desc: str, done: int, total: int, running: str = "") -> None:
    """Record that ``done`` of the ``total`` jobs called ``desc`` are finished, and how far the
    running ones are (``running``, shown in brackets; when a study runs)."""
    folder = os.environ.get(ENV)
    if folder:
        write_json(Path(folder) / f"{desc.replace(' ', '_').replace('/', '_')}.json",
                   {"desc": desc, "done": int(done), "total": int(total), **({"running": running} if running else {})})


def summary(folder) -> str:
    """The unfinished job sets reported in ``folder``, as ``desc done/total`` joined by commas."""
    parts = []
    for path in sorted(Path(folder).glob("*.json")):
        try:
            rec = json.loads(path.read_text())
        except (OSError, ValueError):  # a report being replaced is read at the next refresh
            continue
        if rec["done"] < rec["total"]:
            running = f" ({rec['running']})" if rec.get("running") else ""
            parts.append(f"{rec['desc']} {rec['done']}/{rec['total']}{running}")
    return ", ".join(parts)


_SET_BAR = None  # the bar of the job set running in this process (``ohpl.study.jobs.run_jobs``), when shown
_RUNNING_EVERY_S = 0.5
_running_shown = [0.0]


@contextmanager
def set_bar(bar):
    """While the block runs, ``running`` writes to ``bar``: one bar for a job set, which its jobs
    (an agent's episodes) move in place instead of opening bars of their own."""
    global _SET_BAR
    before, _SET_BAR = _SET_BAR, (bar if not getattr(bar, "disable", True) else None)
    try:
        yield
    finally:
        _SET_BAR = before


def in_set() -> bool:
    """True when a job set's bar is shown in this process (its jobs then open no bar of their own)."""
    return _SET_BAR is not None


def running(text: str, force: bool = False) -> None:
    """Show how far the running job is (``mug_full_s0 120/500 ep``) on its set's bar, at most
    twice a second unless ``force``; nothing without one."""
    if _SET_BAR is not None and (force or time.monotonic() - _running_shown[0] >= _RUNNING_EVERY_S):
        _running_shown[0] = time.monotonic()
        _SET_BAR.set_postfix_str(text)


@contextmanager
def shown(folder, bar, every_s: float = EVERY_S):
    """While the block runs, jobs report to ``folder`` (emptied first, removed after) and ``bar``'s
    postfix shows ``summary(folder)`` every ``every_s`` seconds."""
    folder = Path(folder)
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    before = os.environ.get(ENV)
    os.environ[ENV] = str(folder)
    stop = threading.Event()

    def refresh():
        shown_text = ""
        while not stop.wait(every_s):
            text = summary(folder)
            if text and text != shown_text:  # a log of the bar grows only when a job set moves
                bar.set_postfix_str(text)
                shown_text = text

    watcher = threading.Thread(target=refresh, name="study-progress", daemon=True)
    watcher.start()
    try:
        yield folder
    finally:
        stop.set()
        watcher.join()
        if before is None:
            os.environ.pop(ENV, None)
        else:
            os.environ[ENV] = before
        shutil.rmtree(folder, ignore_errors=True)
