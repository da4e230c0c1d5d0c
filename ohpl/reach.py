"""The reach stages (notebooks 05, static, and 06, moving): every model (method x arch x object x
seed) reaching its object from the 9 starts under the 3 lights (or ``lights``), ``trials`` runs
each, as one job a model (``ohpl.jobs``) once its agent is ready; each model's runs cached
(``ohpl.run_cache``) under a key of its agent file and the code that runs it, so that a stage
resumes model by model; and the paper-style tables beside the paper's numbers."""

from __future__ import annotations

from functools import partial
from pathlib import Path

from ohpl import study
from ohpl.objects import object_label
from ohpl.run_cache import cached_frame
from ohpl.task import T_MAX


def check_lights(lights) -> list[str] | None:
    """The reach runs' lights: None (every light of ``ohpl.robot.sim.LIGHTS``) or a list of their names."""
    from ohpl.robot.sim import LIGHTS

    if lights is None:
        return None
    if isinstance(lights, str) or not lights or len(set(lights)) != len(lights) or set(lights) - set(LIGHTS):
        raise ValueError(f"lights must be null or a list of distinct names from {', '.join(LIGHTS)}, got {lights!r}")
    return None if len(lights) == len(LIGHTS) else list(lights)  # every light: the default's runs and cache keys


def lights_key(lights) -> dict:
    """The part of a reach job's cache key for its lights: none for every light, so the runs cached
    before lights could be chosen keep their keys."""
    return {} if lights is None else {"lights": list(lights)}


def lights_only(runs, sep: str) -> str:
    """``sep`` and "light(s) X only" when ``runs`` were made under some of the lights, else "" (for
    the tables' notes)."""
    from ohpl.robot.sim import LIGHTS

    used = sorted(set(runs["light"]))
    return "" if len(used) == len(LIGHTS) else f"{sep}light(s) {', '.join(used)} only"


def reach_study(run_dir, stage: str, objects, archs, methods, moving: bool, trials: int, seeds, eval_seed: int = 0,
                scratch_seeds=None, renderer="auto", robot_urdf=None, t_max=T_MAX, progress=False, workers: int = 1,
                device="cpu", lights=None):
    """Every model's runs (one row a run; see the module's docstring), ``workers`` models at a time,
    each once its agent is ready (``stage_overlap.agent_ready``), cached in ``<stage>/runs/``."""
    import pandas as pd

    from ohpl import stage_overlap
    from ohpl.jobs import run_jobs

    models = study.agents_of(methods, archs, objects, seeds, scratch_seeds)
    run = partial(_reach_model, run_dir, stage, moving, trials, eval_seed, renderer, robot_urdf, t_max, device,
                  check_lights(lights))
    frames = run_jobs(run, models, workers, stage, "model", progress,
                      ready=partial(stage_overlap.agent_ready, run_dir))
    return pd.concat([df.assign(method=m, arch=a, seed=s) for df, (m, a, _, s) in zip(frames, models)],
                     ignore_index=True)


def _reach_model(run_dir, stage, moving, trials, eval_seed, renderer, robot_urdf, t_max, device, lights, model):
    from ohpl.agent_files import agent_digest, load_weights
    from ohpl.code_digest import module_digest
    from ohpl.robot.deploy import reach_runs

    method, arch, obj, seed = model
    path = study.agent_path(run_dir, method, obj, arch, seed)
    key = {"agent": agent_digest(path), "moving": moving, "trials": trials, "seed": eval_seed, "renderer": renderer,
           "robot_urdf": robot_urdf, "t_max": t_max, "code": module_digest("ohpl.robot.deploy", "ohpl.agent"),
           **lights_key(lights)}
    name = f"{method}_{arch}_{object_label(obj)}_s{seed}.csv"
    return cached_frame(study.stage_dir(run_dir, stage) / "runs" / name, key, lambda: reach_runs(
        load_weights(path, device).act, obj, moving, trials, eval_seed, renderer, robot_urdf, t_max, lights))


def reach_stage(run_dir, stage: str, objects, archs, methods, seeds, scratch_seeds, trials: int, eval_seed: int,
                renderer, robot_urdf, t_max, workers: int, preset: str, progress=False, device="cpu", lights=None):
    """What notebooks 05 (static) and 06 (moving) compute: every model's runs (``runs.csv``) and the
    paper-style table beside the paper's numbers; returns (runs, table, its Markdown, outputs)."""
    from ohpl import report
    from ohpl.manifest import atomic_write

    moving = stage == "moving_reach"
    runs = reach_study(run_dir, stage, objects, archs, methods, moving, trials, seeds, eval_seed, scratch_seeds,
                       renderer, robot_urdf, t_max, progress, workers, device, lights)
    runs_csv = study.stage_dir(run_dir, stage) / "runs.csv"
    atomic_write(runs_csv, lambda tmp: runs.to_csv(tmp, index=False))
    long, markdown = (report.moving_table if moving else report.static_table)(runs)
    labels = ", ".join(object_label(o) for o in objects)
    n_lights = runs["light"].nunique()
    per_cell = n_lights * 9 * trials if moving else len(objects) * n_lights * trials
    n_seeds = f"{len(seeds)} OHPL seed(s), {len(scratch_seeds if scratch_seeds is not None else seeds)} Scratch seed(s)"
    note = (f"Ours: {len(objects)} object(s) ({labels}), {n_seeds}{lights_only(runs, ', ')}, "
            f"{per_cell} run{'s' * (per_cell != 1)} per agent and cell, preset {preset}. Paper: 8 YCB objects, one "
            f"agent, n = {81 if moving else 24}. Cells: success % (binomial SE % over runs, which treats runs of one "
            f"agent as independent: see the intervals over agents).")
    title = ("Table II: moving object reaching, success per object (pooled over lights, starts, trials, seeds)" if moving
             else "Table I: static object reaching, success per start (pooled over objects, lights, trials, seeds)")
    tables = report.write_table(long, markdown, Path(run_dir) / "tables", "table2_moving" if moving else "table1_static",
                                title, note)
    return runs, long, markdown, tables + [runs_csv]
