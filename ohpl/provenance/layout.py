"""The run folder's layout: where each stage keeps its files, and what their names say.

::

    <run_dir>/<stage>/manifest.json                      a finished stage: its outputs and provenance
    <run_dir>/train/<object>_<arch>_s<seed>.pt           an OHPL agent (scratch/ for Scratch), beside
        its .history.csv, .record.json and, while it trains, .partial.pt
    <run_dir>/corruption/<object>_s<seed>.csv            one agent pair's corruption runs
    <run_dir>/<reach stage>/runs/<method>_<arch>_<object>_s<seed>.csv    one model's reach runs
    <run_dir>/sweeps/runs/<sweep>_<value>_<method>_<arch>_<object>_s<seed>.csv
    <run_dir>/.study/<stage>.json, <stage>.running, progress/            the study's markers

Every name is written here and parsed back here (``parse_run_name``), so the format has one home.
A cached table's key sits beside it as ``<table>.key.json`` (``ohpl.provenance.run_cache``).
"""

from __future__ import annotations

import re
from pathlib import Path

MARKERS = ".study"  # the study's own files in a run folder
METHODS = {"ohpl": "train", "scratch": "scratch"}  # method -> the stage (and folder) that makes its agents
REACH_TASKS = {"static_reach": "static", "moving_reach": "moving"}  # reach stage -> its task name
_RUN_FILE = re.compile(r"^(?P<method>ohpl|scratch)_(?P<arch>[A-Za-z]+)_(?P<object>.+?)(?:_s(?P<seed>\d+))?\.csv$")
_SPREAD_FILE = re.compile(r"^(?P<object>.+)_(?P<arch>[A-Za-z]+)_s(?P<seed>\d+)_(?P<task>static|moving)\.csv$")


def object_label(name: str) -> str:
    """A file-safe name for an object (paths become their stem)."""
    return Path(name).stem if name.lower().endswith((".urdf", ".obj")) else name


def stage_dir(run_dir, stage) -> Path:
    """``<run_dir>/<stage>``, made if missing."""
    d = Path(run_dir) / stage
    d.mkdir(parents=True, exist_ok=True)
    return d


def agent_stage(method: str) -> str:
    """The stage that makes a method's agents (and the folder that keeps them): train or scratch."""
    if method not in METHODS:
        raise ValueError(f"method must be ohpl or scratch, got {method!r}")
    return METHODS[method]


def agent_path(run_dir, method: str, obj, arch: str, seed: int) -> Path:
    """Where a stage keeps an agent: ``train/`` (OHPL) or ``scratch/`` (Scratch), one file a seed."""
    return Path(run_dir) / agent_stage(method) / f"{object_label(obj)}_{arch}_s{int(seed)}.pt"


def agents_of(methods, archs, objects, seeds, scratch_seeds=None) -> list[tuple[str, str, str, int]]:
    """Every (method, arch, object, seed) of a reach stage; Scratch has its own seeds when given."""
    return [(m, a, o, s) for m in methods for a in archs for o in objects
            for s in (scratch_seeds if m == "scratch" and scratch_seeds is not None else seeds)]


def partial_path(out) -> Path:
    """Where training keeps an agent's resume checkpoint (replay memory included) until it is complete."""
    out = Path(out)
    return out.with_name(out.stem + ".partial.pt")


def history_csv_path(out) -> Path:
    """An agent's training history: one row an episode."""
    out = Path(out)
    return out.with_name(out.stem + ".history.csv")


def record_path(out) -> Path:
    """A finished agent's record (``ohpl.proxy.agent_files``): kept in git where its weights are not."""
    out = Path(out)
    return out.with_name(out.stem + ".record.json")


def corruption_path(run_dir, obj, seed: int) -> Path:
    """One agent pair's (base and full of one object and seed) corruption runs."""
    return stage_dir(run_dir, "corruption") / f"{object_label(obj)}_s{int(seed)}.csv"


def run_name(method: str, arch: str, obj, seed: int) -> str:
    """The file of one model's reach runs: ``<method>_<arch>_<object>_s<seed>.csv``."""
    return f"{method}_{arch}_{object_label(obj)}_s{int(seed)}.csv"


def reach_runs_path(run_dir, stage: str, model) -> Path:
    """``<run_dir>/<stage>/runs/<run_name>`` of ``model`` (method, arch, object, seed)."""
    return stage_dir(run_dir, stage) / "runs" / run_name(*model)


def sweep_runs_path(run_dir, sweep: str, value: float, model) -> Path:
    """One model's runs at one value of a sweep (``offset`` or ``speed``)."""
    return stage_dir(run_dir, "sweeps") / "runs" / f"{sweep}_{value:g}_{run_name(*model)}"


def parse_run_name(name: str) -> dict | None:
    """``run_name``'s fields (method, arch, object, seed: None where the name has none), or None."""
    m = _RUN_FILE.match(name)
    return m.groupdict() if m else None


def spread_name(obj, arch: str, seed: int, task: str) -> str:
    """A flat folder's OHPL runs of one agent and task: ``<object>_<arch>_s<seed>_<static|moving>.csv``."""
    return f"{object_label(obj)}_{arch}_s{int(seed)}_{task}.csv"


def parse_spread_name(name: str) -> dict | None:
    """``spread_name``'s fields (object, arch, seed, task), or None."""
    m = _SPREAD_FILE.match(name)
    return m.groupdict() if m else None


def marker_path(run_dir, stage) -> Path:
    """A finished stage's marker: its key and outputs."""
    return Path(run_dir) / MARKERS / f"{stage}.json"


def running_path(run_dir, stage) -> Path:
    """Present while ``stage`` runs beside others, with the unix time the study started it."""
    return Path(run_dir) / MARKERS / f"{stage}.running"


def progress_dir(run_dir) -> Path:
    """Where a running study's stages report how far their jobs are (``ohpl.study.progress``)."""
    return Path(run_dir) / MARKERS / "progress"


_AGENT_FILE = re.compile(r"^(?P<object>.+)_(?P<arch>[A-Za-z]+)(?:_s(?P<seed>\d+))?"
                         r"(?:\.pt|\.history\.csv|\.record\.json)$")
_CORRUPTION_FILE = re.compile(r"^(?P<object>.+?)(?:_s(?P<seed>\d+))?\.csv$")


def parse_agent_name(name: str) -> dict | None:
    """The fields (object, arch, seed: None where the name has none, as in a one-seed run's
    ``mug_full.pt``) of a finished agent's file, history or record (``agent_path``,
    ``history_csv_path``, ``record_path``); None for any other name, a resume checkpoint's included."""
    m = _AGENT_FILE.match(name)
    return m.groupdict() if m else None


def history_agent_path(history) -> Path:
    """The agent file whose training history ``history`` is (the inverse of ``history_csv_path``)."""
    history = Path(history)
    if not history.name.endswith(".history.csv"):
        raise ValueError(f"{history} is no training history (<agent>.history.csv)")
    return history.with_name(history.name[: -len(".history.csv")] + ".pt")


def parse_corruption_name(name: str) -> dict | None:
    """``corruption_path``'s fields (object, seed: None in a one-seed run's ``mug.csv``), or None."""
    m = _CORRUPTION_FILE.match(name)
    return m.groupdict() if m else None
