"""The sweeps (stage ``sweeps``, notebook 07): success against the start offset and against the
floating object's speed, per model, with intervals over agents (tables and figures:
``ohpl.analysis.sweep_curves``).

- Offset sweep: static task, every model from the 9 starts x 3 lights (or ``lights``) x ``trials``
  at each ``start_offset`` (``ohpl.robot.scene``: the off-axis distance of the 8 outer starts);
  success per start row (top T/TL/TR, middle M/ML/MR, bottom B/BL/BR).
- Speed sweep: moving task at the default offset, each ``move_speed`` (m per step per axis; 0:
  the object floats in place, no platform under it), the same grid.

Agents are the train and scratch stages' (``ohpl.provenance.layout.agent_path``): Scratch is evaluated as trained
(at the default offset and speed), never retrained per offset or speed. Each (model, sweep, value)
is one job (``ohpl.study.jobs.run_jobs``) whose runs are cached under a key of its agent file and code,
so an interrupted sweep resumes job by job.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import pandas as pd

from ohpl.analysis.sweep_curves import ROW_OF, SWEEPS, write_outputs
from ohpl.provenance.layout import stage_dir, sweep_runs_path
from ohpl.provenance.manifest import atomic_write
from ohpl.provenance.run_cache import cached_frame
from ohpl.proxy.defaults import AUGMENTED_ARCHS
from ohpl.robot.deploy import ReachSpec
from ohpl.robot.scene import check_motion
from ohpl.study import overlap, reach
from ohpl.study.jobs import JobOptions, JobSet, run_jobs
from ohpl.study.reach import Models
from ohpl.study.stage import Stage


def check_values(offsets, speeds) -> tuple[list[float], list[float]]:
    """The sweep's values as floats, each within the scene's limits (``check_motion``), sorted."""
    offsets, speeds = [float(v) for v in offsets or []], [float(v) for v in speeds or []]
    if not offsets and not speeds:
        raise ValueError("the sweeps need at least one offset or one speed")
    for v in offsets:
        check_motion(start_offset=v)
    for v in speeds:
        check_motion(move_speed=v)
    if len(set(offsets)) != len(offsets) or len(set(speeds)) != len(speeds):
        raise ValueError(f"offsets and speeds must not repeat a value, got {offsets} and {speeds}")
    return sorted(offsets), sorted(speeds)


def check(values: dict) -> None:
    reach.check(values)
    if values.get("offsets") or values.get("speeds"):
        check_values(values.get("offsets"), values.get("speeds"))


STAGE = Stage("sweeps", "07_sweeps", reads=("train", "scratch"), beside=("train", "scratch"), check=check)


@dataclass(frozen=True)
class Sweep:
    """The values of the two sweeps: start offsets (m, static task) and the floating object's speeds
    (m per step per axis, moving task); each checked against the scene's limits, sorted."""

    offsets: tuple[float, ...] = ()
    speeds: tuple[float, ...] = ()

    def __post_init__(self):
        offsets, speeds = check_values(self.offsets, self.speeds)
        object.__setattr__(self, "offsets", tuple(offsets))
        object.__setattr__(self, "speeds", tuple(speeds))

    def jobs(self, models) -> list[tuple]:
        """One job per (sweep, value, model); ``models`` as ``Models.all`` gives them."""
        return ([("offset", v, m) for v in self.offsets for m in models]
                + [("speed", v, m) for v in self.speeds for m in models])


def _sweep_job(run_dir, spec: ReachSpec, device: str, job):
    sweep, value, model = job
    param, mode, _ = SWEEPS[sweep]
    frame = cached_frame(sweep_runs_path(run_dir, sweep, value, model),
                         reach.model_key(run_dir, model, spec, sweep=sweep, value=value),
                         lambda: reach.model_runs(run_dir, model, spec, device, mode == "moving", **{param: value}))
    method, arch, _, seed = model
    return frame.assign(sweep=sweep, value=value, method=method, arch=arch, seed=seed)


def _job_ready(run_dir, job) -> bool:
    return overlap.agent_ready(run_dir, job[2])


def sweep_runs(run_dir, models: Models, sweep: Sweep, spec: ReachSpec, options: JobOptions = JobOptions()):
    """Every model over both sweeps, ``options.workers`` jobs at a time: one row a run, with
    ``sweep``, ``value`` and the start's ``row``."""
    todo = [m for m in models.all() if not (m[0] == "scratch" and m[1] in AUGMENTED_ARCHS)]  # augmentation is OHPL's
    frames = run_jobs(partial(_sweep_job, run_dir, spec, options.device), sweep.jobs(todo), options.workers,
                      JobSet("sweeps", "job", ready=partial(_job_ready, run_dir)), options.progress)
    runs = pd.concat(frames, ignore_index=True)
    runs["row"] = runs["start"].map(ROW_OF)
    return runs


def sweep_stage(run_dir, models: Models, sweep: Sweep, spec: ReachSpec, options: JobOptions = JobOptions(),
                preset: str = "dev"):
    """What notebook 07 computes: the runs (``sweeps/runs.csv``), tables and figures; returns
    (runs, the tables' Markdown, the outputs)."""
    runs = sweep_runs(run_dir, models, sweep, spec, options)
    runs_csv = stage_dir(run_dir, "sweeps") / "runs.csv"
    atomic_write(runs_csv, lambda tmp: runs.to_csv(tmp, index=False))
    outputs, texts = write_outputs(runs, run_dir, preset, models.objects)
    return runs, texts, outputs + [runs_csv]
