"""Stage corruption (notebook 03, paper Fig. 5): every agent pair (base and full of one object and
seed) localising on the capture's test images, blurred, noisy or under other lights; each pair's
runs cached (``ohpl.provenance.run_cache``) under a key of its agents and the code that runs them."""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import pandas as pd

from ohpl.provenance.code_digest import module_digest
from ohpl.provenance.layout import agent_path, corruption_path, object_label
from ohpl.provenance.run_cache import cached_frame
from ohpl.proxy import corruption
from ohpl.proxy.agent_files import agent_digest, load_weights
from ohpl.proxy.defaults import DEFAULT_START_BOX
from ohpl.proxy.task import T_MAX
from ohpl.robot.deploy import check_lights
from ohpl.study.jobs import JobOptions, JobSet, run_jobs
from ohpl.study.stage import Stage, require_agent
from ohpl.study.stages.capture import load_capture



def check(values: dict) -> None:
    check_lights(values.get("lights"))


STAGE = Stage("corruption", "03_corruption", reads=("capture", "train"), check=check)


@dataclass(frozen=True)
class Corruption:
    """The runs of each agent pair: the conditions (``ohpl.proxy.corruption.conditions``), rollouts
    per test image, their seed, the step limit and the start boxes' distribution (``ohpl.proxy.starts``)."""

    conditions: tuple[str, ...]
    trials: int
    eval_seed: int = 0
    t_max: int = T_MAX
    start_box: str = DEFAULT_START_BOX


def _pair_job(run_dir, spec: Corruption, archs, job):
    obj, seed = job
    cap = load_capture(run_dir, obj)
    paths = {a: require_agent(agent_path(run_dir, "ohpl", obj, a, seed), "train") for a in archs}
    key = {"agents": {a: agent_digest(p) for a, p in paths.items()}, "conditions": list(spec.conditions),
           "trials": spec.trials, "seed": spec.eval_seed, "t_max": spec.t_max,
           "start_box": spec.start_box, "code": module_digest("ohpl.proxy.corruption", "ohpl.proxy.agent")}
    path = corruption_path(run_dir, obj, seed)
    frame = cached_frame(path, key, lambda: corruption.run(
        {a: load_weights(p) for a, p in paths.items()}, cap["test"], object_label(obj), list(spec.conditions),
        spec.trials, spec.eval_seed, t_max=spec.t_max, start_box=spec.start_box))
    return frame.assign(seed=seed), path


def corruption_study(run_dir, objects, archs, seeds, spec: Corruption, options: JobOptions = JobOptions()):
    """Fig. 5's runs for every agent (object x seed, both archs), cached per agent pair; returns the
    runs (with a ``seed`` column) and their files."""
    for obj, seed, arch in [(o, s, a) for o in objects for s in seeds for a in archs]:
        require_agent(agent_path(run_dir, "ohpl", obj, arch, seed), "train")
    run = partial(_pair_job, run_dir, spec, tuple(archs))
    out = run_jobs(run, [(o, s) for o in objects for s in seeds], options.workers, JobSet("corruption", "agent"),
                   options.progress)
    return pd.concat([f for f, _ in out], ignore_index=True), [p for _, p in out]
