"""Stage scratch (notebook 04): every Scratch agent (object x arch x seed) trained in the robot
workspace by the Scratch trainer (``scratch_impl``, by default ``ohpl.robot.scratch.train_scratch``),
one job an agent, resumable from its last checkpoint."""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from functools import partial

from ohpl.provenance.layout import agent_path
from ohpl.proxy import agent_files
from ohpl.proxy.agent import DQNConfig, check_config
from ohpl.robot.scratch import ScratchSetup, scratch_task
from ohpl.study.estimate import announce
from ohpl.study.jobs import JobOptions, run_jobs
from ohpl.study.stage import Stage
from ohpl.study.training import to_train, training_set

SCRATCH_IMPL = "ohpl.robot.scratch:train_scratch"  # the built-in trainer


def check(values: dict) -> None:
    if values.get("scratch_config"):
        check_config(values["scratch_config"])


STAGE = Stage("scratch", "04_scratch", check=check, code=("scratch_impl",))


@dataclass(frozen=True)
class ScratchTraining:
    """What every Scratch agent is trained with: ``episodes``, the other DQNConfig fields
    (``config``) and the workspace (``setup``)."""

    episodes: int
    config: dict = field(default_factory=dict)
    setup: ScratchSetup = ScratchSetup()


def load_scratch_trainer(spec: str):
    """``"module:function"`` -> the function (default ``ohpl.robot.scratch:train_scratch``). This imports
    and runs the named code: a params file that sets ``scratch_impl`` is code, trust it as such."""
    module, _, name = spec.partition(":")
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as err:
        raise ValueError(f"the Scratch trainer {spec!r} is not available ({err}); the scratch stage needs "
                         f"ohpl.robot.scratch.train_scratch (the robot-workspace DQN)") from None
    if not hasattr(mod, name or "train_scratch"):
        raise ValueError(f"{module} has no {name or 'train_scratch'}")
    return getattr(mod, name or "train_scratch")


def scratch_jobs(run_dir, objects, archs, seeds, training: ScratchTraining, options: JobOptions = JobOptions()):
    """One job (the trainer's keyword arguments) per Scratch agent; an agent file made for another
    config, task or code is set aside first."""
    jobs = []
    for obj, arch, seed in [(o, a, s) for o in objects for a in archs for s in seeds]:
        config = DQNConfig.from_dict({**training.config, "arch": arch, "episodes": training.episodes, "seed": seed})
        path = agent_path(run_dir, "scratch", obj, arch, seed)
        agent_files.set_aside_if_stale(path, config, scratch_task(obj, training.setup.robot_urdf,
                                                                  training.setup.random_steps))
        jobs.append({"object": obj, "config": config, "out": path, "setup": training.setup,
                     "progress": options.progress and options.workers == 1, "resume": True, "device": options.device})
    return jobs


def _scratch_job(scratch_impl: str, job: dict) -> str:
    """Train (or resume) one Scratch agent; the built-in trainer's agents are recorded, and one
    recorded with its weights elsewhere is not trained again."""
    builtin = scratch_impl == SCRATCH_IMPL
    setup = job.get("setup", ScratchSetup())
    if builtin and agent_files.recorded_only(job["out"], job["config"], scratch_task(
            job["object"], setup.robot_urdf, setup.random_steps)):
        return str(job["out"])
    load_scratch_trainer(scratch_impl)(**job)
    if builtin:
        agent_files.write_record(job["out"])
    return str(job.get("out"))


def train_scratch_agents(jobs: list[dict], options: JobOptions = JobOptions(), scratch_impl=SCRATCH_IMPL) -> None:
    """Run the Scratch trainer once per job, ``options.workers`` agents at a time; each agent resumes
    from its last checkpoint on the next run. Finished agents first, then the base agents, shorter
    to train than full ones (a run that is stopped has finished more agents)."""
    announce("scratch agents", "scratch", jobs, to_train, options.workers)
    ordered = sorted(jobs, key=lambda job: (to_train(job), getattr(job.get("config"), "arch", None) == "full"))
    run_jobs(partial(_scratch_job, scratch_impl), ordered, options.workers, training_set("scratch agents"),
             options.progress)
