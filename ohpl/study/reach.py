"""What the reach stages (static and moving, notebooks 05 and 06) and the sweeps share: the models
they evaluate (method x arch x object x seed), each reaching its object from the 9 starts under the
3 lights (or some of them), ``trials`` runs each, as one job a model (``ohpl.study.jobs``) once its
agent is ready; each model's runs cached (``ohpl.provenance.run_cache``) under a key of its agent
file and the code that runs it, so that a stage resumes model by model; and the paper-style tables
beside the paper's numbers."""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from pathlib import Path

import pandas as pd

from ohpl.analysis import report
from ohpl.provenance.code_digest import module_digest
from ohpl.provenance.layout import agent_path, agents_of, object_label, reach_runs_path, stage_dir
from ohpl.provenance.manifest import atomic_write
from ohpl.provenance.run_cache import cached_frame
from ohpl.proxy.agent_files import agent_digest, load_weights
from ohpl.robot.deploy import ReachSpec, check_lights, lights_only, reach_runs
from ohpl.study import overlap
from ohpl.study.jobs import JobOptions, JobSet, run_jobs


def check(values: dict) -> None:
    """A reach stage's lights."""
    check_lights(values.get("lights"))


@dataclass(frozen=True)
class Models:
    """The models a reach stage evaluates: every method x arch x object x seed, Scratch with its own
    seeds when ``scratch_seeds`` is given."""

    objects: tuple[str, ...]
    archs: tuple[str, ...] = ("base", "full")
    methods: tuple[str, ...] = ("scratch", "ohpl")
    seeds: tuple[int, ...] = (0,)
    scratch_seeds: tuple[int, ...] | None = None

    def all(self) -> list[tuple[str, str, str, int]]:
        """(method, arch, object, seed) of every model."""
        return agents_of(self.methods, self.archs, self.objects, self.seeds, self.scratch_seeds)

    def seed_text(self) -> str:
        scratch = self.scratch_seeds if self.scratch_seeds is not None else self.seeds
        return f"{len(self.seeds)} OHPL seed(s), {len(scratch)} Scratch seed(s)"


def model_key(run_dir, model, spec: ReachSpec, **more) -> dict:
    """The cache key of one model's runs: its agent file, the runs' spec and the code that runs them."""
    method, arch, obj, seed = model
    return {"agent": agent_digest(agent_path(run_dir, method, obj, arch, seed)), **more, **spec.key(),
            "code": module_digest("ohpl.robot.deploy", "ohpl.proxy.agent")}


def model_runs(run_dir, model, spec: ReachSpec, device: str, moving: bool, **motion) -> pd.DataFrame:
    """One model's reach runs (``ohpl.robot.deploy.reach_runs``), its agent loaded on ``device``."""
    method, arch, obj, seed = model
    agent = load_weights(agent_path(run_dir, method, obj, arch, seed), device)
    return reach_runs(agent.act, obj, spec, moving, **motion)


def _reach_model(run_dir, stage: str, moving: bool, spec: ReachSpec, device: str, model):
    return cached_frame(reach_runs_path(run_dir, stage, model), model_key(run_dir, model, spec, moving=moving),
                        lambda: model_runs(run_dir, model, spec, device, moving))


def reach_study(run_dir, stage: str, models: Models, spec: ReachSpec, moving: bool = False,
                options: JobOptions = JobOptions()):
    """Every model's runs (one row a run; see the module's docstring), static or ``moving``,
    ``options.workers`` models at a time, each once its agent is ready (``overlap.agent_ready``),
    cached in ``<stage>/runs/``."""
    todo = models.all()
    frames = run_jobs(partial(_reach_model, run_dir, stage, moving, spec, options.device), todo, options.workers,
                      JobSet(stage, "model", ready=partial(overlap.agent_ready, run_dir)), options.progress)
    return pd.concat([df.assign(method=m, arch=a, seed=s) for df, (m, a, _, s) in zip(frames, todo)],
                     ignore_index=True)


def reach_stage(run_dir, stage: str, models: Models, spec: ReachSpec, options: JobOptions = JobOptions(),
                preset: str = "dev"):
    """What notebooks 05 (static) and 06 (moving) compute: every model's runs (``runs.csv``) and the
    paper-style table beside the paper's numbers; returns (runs, table, its Markdown, outputs)."""
    moving = stage == "moving_reach"
    runs = reach_study(run_dir, stage, models, spec, moving, options)
    runs_csv = stage_dir(run_dir, stage) / "runs.csv"
    atomic_write(runs_csv, lambda tmp: runs.to_csv(tmp, index=False))
    long, markdown = (report.moving_table if moving else report.static_table)(runs)
    labels = ", ".join(object_label(o) for o in models.objects)
    n_lights = runs["light"].nunique()
    per_cell = n_lights * 9 * spec.trials if moving else len(models.objects) * n_lights * spec.trials
    note = (f"Ours: {len(models.objects)} object(s) ({labels}), {models.seed_text()}{lights_only(runs, ', ')}, "
            f"{per_cell} run{'s' * (per_cell != 1)} per agent and cell, preset {preset}. Paper: 8 YCB objects, one "
            f"agent, n = {81 if moving else 24}. Cells: success % (binomial SE % over runs, which treats runs of one "
            f"agent as independent: see the intervals over agents).")
    title = ("Table II: moving object reaching, success per object (pooled over lights, starts, trials, seeds)" if moving
             else "Table I: static object reaching, success per start (pooled over objects, lights, trials, seeds)")
    tables = report.write_table(long, markdown, Path(run_dir) / "tables", "table2_moving" if moving else "table1_static",
                                title, note)
    return runs, long, markdown, tables + [runs_csv]
