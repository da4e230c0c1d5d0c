"""What the study's notebooks call, so that the notebooks only orchestrate and plot.

Objects, stage folders and manifests; every agent of a stage (object x arch x seed) as a job
(``ohpl.jobs``: in the notebook's process, or on Ray), resumable, and set aside when it was made
for other parameters or by other code; each agent's corruption runs cached (``ohpl.run_cache``)
so that a stage resumes agent by agent and a new seed computes only its own agents and rows. The
reach stages are ``ohpl.reach``, the sweeps ``ohpl.sweeps``, the runner ``ohpl.runner``.
"""

from __future__ import annotations

import json
from functools import partial
from pathlib import Path

from ohpl.objects import object_label
from ohpl.run_cache import cached_frame
from ohpl.runner import REPO, STAGES
from ohpl.task import T_MAX

SCRATCH_IMPL = "ohpl.scratch:train_scratch"
AUG_ARCH = "aug"  # an OHPL agent of this arch: the full network trained with augmentation (ohpl.augment)


# -- objects, folders, manifests -------------------------------------------------------------------

def resolve_run_dir(run_dir) -> Path:
    """``run_dir`` as given when absolute, else against the repository root (not the notebook's
    folder), so a notebook opened by hand writes where the study would."""
    path = Path(run_dir)
    return path if path.is_absolute() else REPO / path


def resolve_objects(objects=None) -> list[str]:
    """``None``: every available object; an integer N: the first N; else the list as given."""
    from ohpl.objects import default_objects

    if objects is None:
        return default_objects()
    if isinstance(objects, bool):
        raise ValueError(f"objects must be null, a count or a list of names, got {objects!r}")
    if isinstance(objects, int):
        avail = default_objects()
        if not 1 <= objects <= len(avail):
            raise ValueError(f"objects: asked for the first {objects}, but {len(avail)} are available")
        return avail[:objects]
    if isinstance(objects, str):
        return [objects]
    return [str(o) for o in objects]


def stage_dir(run_dir, stage) -> Path:
    d = Path(run_dir) / stage
    d.mkdir(parents=True, exist_ok=True)
    return d


def require(path, stage: str) -> Path:
    """``path`` (an earlier stage's output) or a clear error naming the stage that makes it."""
    path = Path(path)
    if path.exists():
        return path
    manifest = path.parent / "manifest.json"
    if path.suffix == ".pt" and manifest.is_file() and any(
            o.endswith(f"/{path.name}") for o in json.loads(manifest.read_text()).get("weights_sha256", {})):
        raise FileNotFoundError(f"{path} is not here (agent weights beyond the reference agents are kept out of "
                                f"git; {manifest} records its SHA-256): run the {stage} stage again with --force "
                                f"to retrain the missing agents")
    raise FileNotFoundError(f"{path} is missing: run the {stage} stage ({STAGES[stage]}) first")


def require_agent(path, stage: str) -> Path:
    """An agent of an earlier stage: its file, or its record (``ohpl.agent_files``) where the
    weights are elsewhere; else ``require``'s error."""
    from ohpl.agent_files import record_path

    return Path(path) if record_path(path).is_file() else require(path, stage)


def finish_stage(run_dir, stage, params: dict, outputs, renderer=None) -> Path:
    """Write ``<run_dir>/<stage>/manifest.json``: provenance, the outputs (relative to run_dir) and the
    SHA-256 of every agent file among them."""
    from ohpl.agent_files import agent_sha256, record_path
    from ohpl.manifest import provenance, write_json
    from ohpl.objects import object_set

    run_dir = Path(run_dir).resolve()
    rel = []
    for o in outputs:
        o = Path(o).resolve()
        if not (o.exists() or o.suffix == ".pt" and record_path(o).is_file()):  # an agent may be kept elsewhere
            raise FileNotFoundError(f"stage output {o} was not written")
        rel.append(str(o.relative_to(run_dir)))
    rel = sorted(set(rel))
    weights = {o: agent_sha256(run_dir / o) for o in rel if o.endswith(".pt")}
    man = {**provenance(params, renderer), "stage": stage, "object_set": object_set(), "outputs": rel,
           "weights_sha256": weights}  # weights may be kept out of git: these identify them
    path = stage_dir(run_dir, stage) / "manifest.json"
    _warn_if_remade_otherwise(path, man)
    return write_json(path, man)


def _warn_if_remade_otherwise(path: Path, manifest: dict) -> None:
    """Warn when an agent file differs from the one the stage recorded for the same parameters (an
    agent retrained after its weights were left out of git should come back bit for bit)."""
    import warnings

    old = json.loads(path.read_text()) if path.is_file() else {}
    if old.get("params") != manifest["params"]:
        return
    differ = sorted(o for o, digest in manifest["weights_sha256"].items()
                    if old.get("weights_sha256", {}).get(o, digest) != digest)
    if differ:
        warnings.warn(f"{len(differ)} agent file(s) differ from those recorded in {path} for the same parameters "
                      f"(other code, thread count or machine?): {', '.join(differ[:5])}", stacklevel=3)


def load_capture(run_dir, obj) -> dict:
    """The capture of ``obj``: ``I``, its box, the test images and their boxes, the renderer."""
    from ohpl.images import check_box, load_image

    d = require(Path(run_dir) / "capture" / object_label(obj), "capture")
    image = load_image(require(d / "image.png", "capture"))
    target = json.loads((d / "target.json").read_text())
    box = check_box([target[k] for k in "xyw"], image.shape)
    test_boxes = json.loads(require(d / "test" / "boxes.json", "capture").read_text())
    return {"dir": d, "image": image, "box": box,
            "test": {name: (d / "test" / f"{name}.png", tuple(b[k] for k in "xyw")) for name, b in test_boxes.items()},
            "renderer": json.loads((d / "manifest.json").read_text()).get("renderer"), "object": target.get("object")}


def agent_path(run_dir, method: str, obj, arch: str, seed: int) -> Path:
    """Where a stage keeps an agent: ``train/`` (OHPL) or ``scratch/`` (Scratch), one file a seed."""
    return Path(run_dir) / agent_stage(method) / f"{object_label(obj)}_{arch}_s{int(seed)}.pt"


def agent_stage(method: str) -> str:
    """The stage that makes a method's agents (and the folder that keeps them): train or scratch."""
    if method not in ("ohpl", "scratch"):
        raise ValueError(f"method must be ohpl or scratch, got {method!r}")
    return "train" if method == "ohpl" else "scratch"


def agents_of(methods, archs, objects, seeds, scratch_seeds=None) -> list[tuple[str, str, str, int]]:
    """Every (method, arch, object, seed) of a reach stage; Scratch has its own seeds when given."""
    return [(m, a, o, s) for m in methods for a in archs for o in objects
            for s in (scratch_seeds if m == "scratch" and scratch_seeds is not None else seeds)]


def train_agent(image, box, config, out, progress=False, log=print, margin: int | None = None, device="cpu",
                augment=None, metadata=None, log_dir=None):
    """``ohpl.agent.train`` with ``resume=True``; an agent file made for other parameters (image,
    box, margin, augmentation, config or code) is moved aside to ``*.stale.pt`` and trained afresh.
    ``metadata`` goes into the agent (the object it learns, ``ohpl.objects.object_record``);
    ``log_dir``: TensorBoard event files (``ohpl.agent.TensorBoardLog``)."""
    from ohpl.agent import localisation_task, train
    from ohpl.agent_files import set_aside, stale_reason
    from ohpl.env import TRAIN_MARGIN
    from ohpl.images import check_box, check_image

    margin = TRAIN_MARGIN if margin is None else margin
    out = Path(out)
    image = check_image(image)
    why, ckpt = stale_reason(out, config, localisation_task(image, check_box(box, image.shape), margin, augment))
    if why:
        set_aside(out, why, log)
    elif ckpt and not ckpt["progress"]["complete"]:
        log(f"{out.name}: resuming at episode {ckpt['progress']['episode']} of {config.episodes}")
    return train(image, box, config, out, resume=True, progress=progress, margin=margin, device=device,
                 augment=augment, extra_metadata=metadata, log_dir=log_dir)


def _proxy_job(job: dict) -> dict:
    """Train (or resume) one OHPL agent, then its proxy success on ``I``: one table row. The
    evaluation is cached in ``train/runs/`` under a key of the agent file and the code that runs it."""
    import pandas as pd

    from ohpl import agent_files
    from ohpl.agent import history_csv_path, localisation_task
    from ohpl.code_digest import module_digest
    from ohpl.evaluate import localise

    task = localisation_task(job["image"], job["box"], job["margin"], job["augment"])
    if not agent_files.recorded_only(job["out"], job["config"], task):  # else trained, weights elsewhere
        train_agent(job["image"], job["box"], job["config"], job["out"], progress=job["progress"],
                    margin=job["margin"], device=job["device"], augment=job["augment"],
                    metadata={"object": job["object"]} if job.get("object") else None, log_dir=job.get("log_dir"))
        agent_files.write_record(job["out"])
    hist = pd.read_csv(history_csv_path(job["out"]))

    def evaluate():
        agent = agent_files.load_weights(job["out"], job["device"])
        res = localise(agent, job["image"], job["box"], trials=job["eval_trials"], seed=job["eval_seed"] + 12345)
        return pd.DataFrame([{**{f"success J>={t}": round(100 * v["success"], 1) for t, v in res["success"].items()},
                              "mean_steps_to_J>0.8": res["mean_steps_to_success"]}], dtype=float)  # None: NaN

    out = Path(job["out"])
    key = {"agent": agent_files.agent_digest(out), "trials": job["eval_trials"], "seed": job["eval_seed"],
           "code": module_digest("ohpl.evaluate", "ohpl.agent")}
    proxy = cached_frame(out.parent / "runs" / f"{out.stem}.proxy.csv", key, evaluate)
    return {"object": job["label"], "arch": job["arch"], "seed": job["config"].seed, "episodes": len(hist),
            "train_steps": int(hist["steps"].sum()), "train_wall_s": round(float(hist["wall_s"].iloc[-1]), 1),
            **proxy.iloc[0].to_dict()}


def train_agents(run_dir, captures: dict, archs, seeds, episodes: int, margin: int, train_config: dict,
                 eval_trials: int, eval_seed: int = 0, workers: int = 1, progress=False, device="cpu", augment=None,
                 tensorboard: bool = False):
    """Every OHPL agent (object x arch x seed) trained and evaluated on the proxy, ``workers`` at a
    time; returns the proxy table (one row an agent) and the agents' files. Arch ``aug``: the full
    network trained with the augmentation ``augment`` (``ohpl.augment.settings``; None: its defaults).
    ``tensorboard``: each agent's TensorBoard event files in ``train/tensorboard/<agent>/``."""
    import pandas as pd

    from ohpl.agent import DQNConfig, history_csv_path

    jobs = []
    for obj, cap in captures.items():
        for arch in archs:
            for seed in seeds:
                net = "full" if arch == AUG_ARCH else arch
                config = DQNConfig.from_dict({**train_config, "arch": net, "episodes": episodes, "seed": seed})
                aug = (augment or True) if arch == AUG_ARCH else None
                out = agent_path(run_dir, "ohpl", obj, arch, seed)
                jobs.append({"image": cap["image"], "box": cap["box"], "config": config, "margin": margin,
                             "arch": arch, "augment": aug, "out": out, "label": object_label(obj),
                             "eval_trials": eval_trials, "eval_seed": eval_seed, "progress": progress and workers == 1,
                             "device": device, "object": cap.get("object"),
                             "log_dir": str(Path(run_dir) / "train" / "tensorboard" / out.stem) if tensorboard else None})
    from ohpl.estimate import announce
    from ohpl.jobs import run_jobs

    announce("OHPL agents", "train", jobs, _to_train, workers)
    rows = run_jobs(_proxy_job, _longest_first(jobs), workers, "OHPL agents", "agent", progress, defer=_to_train,
                    status=_training_status)
    files = [p for job in jobs for p in (job["out"], history_csv_path(job["out"]))]
    return pd.DataFrame(rows).sort_values(["object", "arch", "seed"], ignore_index=True), files


def _longest_first(jobs: list[dict]) -> list[dict]:
    """Finished agents first (their evaluations then start at once), then the full-arch agents,
    which take about 1.5x a base agent's time: the workers finish closer together."""
    return sorted(jobs, key=lambda job: (_to_train(job), job["config"].arch != "full"))


def _to_train(job: dict) -> bool:
    """Whether the job's agent is still to train (its file and its record absent, or a job of
    another trainer without ``out``): such a job is deferred on Ray (``jobs.run``), the others take
    a moment."""
    from ohpl.agent_files import record_path

    out = job.get("out")
    return out is None or not (Path(out).is_file() or record_path(out).is_file())


def _training_status(job: dict) -> str | None:
    """``E/N episodes`` of a job's agent in training, from the history of its last checkpoint."""
    from ohpl.agent import history_csv_path, partial_path

    out, config = job.get("out"), job.get("config")
    if out is None or config is None:
        return None
    try:
        with history_csv_path(partial_path(out)).open() as f:
            episodes = sum(1 for _ in f) - 1  # the header
    except OSError:  # no checkpoint yet, or the agent is finished
        return None
    return f"{max(episodes, 0)}/{config.episodes} episodes"


def load_scratch_trainer(spec: str):
    """``"module:function"`` -> the function (default ``ohpl.scratch:train_scratch``). This imports
    and runs the named code: a params file that sets ``scratch_impl`` is code, trust it as such."""
    import importlib

    module, _, name = spec.partition(":")
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as err:
        raise ValueError(f"the Scratch trainer {spec!r} is not available ({err}); the scratch stage needs "
                         f"ohpl.scratch.train_scratch (the robot-workspace DQN)") from None
    if not hasattr(mod, name or "train_scratch"):
        raise ValueError(f"{module} has no {name or 'train_scratch'}")
    return getattr(mod, name or "train_scratch")


def _scratch_job(scratch_impl: str, job: dict) -> str:
    """Train (or resume) one Scratch agent; the built-in trainer's agents are recorded, and one
    recorded with its weights elsewhere is not trained again."""
    from ohpl import agent_files
    from ohpl.scratch import RANDOM_STEPS, scratch_task

    builtin = scratch_impl == SCRATCH_IMPL
    if builtin and agent_files.recorded_only(job["out"], job["config"], scratch_task(
            job["object"], job.get("robot_urdf"), job.get("random_steps", RANDOM_STEPS))):
        return str(job["out"])
    load_scratch_trainer(scratch_impl)(**job)
    if builtin:
        agent_files.write_record(job["out"])
    return str(job.get("out"))


def train_scratch_agents(jobs: list[dict], workers: int = 1, scratch_impl=SCRATCH_IMPL, progress=False) -> None:
    """Run the Scratch trainer once per job (its keyword arguments), ``workers`` agents at a time;
    each agent resumes from its last checkpoint on the next run. Finished agents first, then the
    base agents, shorter to train than full ones (a run that is stopped has finished more agents)."""
    from ohpl.estimate import announce
    from ohpl.jobs import run_jobs

    announce("scratch agents", "scratch", jobs, _to_train, workers)
    ordered = sorted(jobs, key=lambda job: (_to_train(job), job.get("arch") == "full"))
    run_jobs(partial(_scratch_job, scratch_impl), ordered, workers, "scratch agents", "agent", progress,
             defer=_to_train, status=_training_status)


# -- corruption -------------------------------------------------------------------------------------------

def _corruption_job(run_dir, conds, trials, eval_seed, t_max, archs, job):
    from ohpl import corruption
    from ohpl.agent_files import agent_digest, load_weights
    from ohpl.code_digest import module_digest

    obj, seed = job
    cap = load_capture(run_dir, obj)
    paths = {a: require_agent(agent_path(run_dir, "ohpl", obj, a, seed), "train") for a in archs}
    key = {"agents": {a: agent_digest(p) for a, p in paths.items()}, "conditions": conds, "trials": trials,
           "seed": eval_seed, "t_max": t_max, "code": module_digest("ohpl.corruption", "ohpl.agent")}
    path = stage_dir(run_dir, "corruption") / f"{object_label(obj)}_s{seed}.csv"
    frame = cached_frame(path, key, lambda: corruption.run({a: load_weights(p) for a, p in paths.items()}, cap["test"],
                                                           object_label(obj), conds, trials, eval_seed, t_max=t_max))
    return frame.assign(seed=seed), path


def corruption_study(run_dir, objects, archs, seeds, conds, trials: int, eval_seed: int, t_max: int,
                     workers: int = 1, progress=False):
    """Fig. 5's runs for every agent (object x seed, both archs), cached per agent pair; returns the
    runs (with a ``seed`` column) and their files."""
    import pandas as pd

    from ohpl.jobs import run_jobs

    for obj in objects:
        for seed in seeds:
            for arch in archs:
                require_agent(agent_path(run_dir, "ohpl", obj, arch, seed), "train")
    run = partial(_corruption_job, run_dir, conds, trials, eval_seed, t_max, tuple(archs))
    out = run_jobs(run, [(o, s) for o in objects for s in seeds], workers, "corruption", "agent", progress)
    return pd.concat([f for f, _ in out], ignore_index=True), [p for _, p in out]
