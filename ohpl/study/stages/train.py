"""Stage train (notebook 02): every OHPL agent (object x arch x seed) trained on its object's one
image and evaluated on the proxy, as one job an agent (``ohpl.study.jobs``: in the notebook's
process, or on Ray), resumable, and set aside when it was made for other parameters or by other
code; each agent's proxy evaluation is cached (``ohpl.provenance.run_cache``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from ohpl.provenance.code_digest import module_digest
from ohpl.provenance.layout import agent_path, history_csv_path, object_label
from ohpl.provenance.run_cache import cached_frame
from ohpl.proxy import agent_files
from ohpl.proxy.agent import DQNConfig, check_config, localisation_task, train
from ohpl.proxy.defaults import AUGMENTED_ARCHS, BATCH_AUGMENTS, DEFAULT_START_BOX, OHPL_AUGMENT
from ohpl.proxy.env import TRAIN_MARGIN
from ohpl.proxy.evaluate import localise
from ohpl.proxy.images import check_box, check_image
from ohpl.proxy.task import success_column
from ohpl.study.estimate import announce
from ohpl.study.jobs import JobOptions, run_jobs
from ohpl.study.stage import Stage
from ohpl.study.training import to_train, training_set


def check(values: dict) -> None:
    if values.get("train_config"):
        check_config(values["train_config"])
        for key in ("start_box", "batch_augment"):
            if key in values["train_config"]:
                raise ValueError(f"train_config must not set {key}: set the stage's start_box, or an arch "
                                 f"({', '.join(AUGMENTED_ARCHS)})")


STAGE = Stage("train", "02_train", reads=("capture",), check=check)


@dataclass(frozen=True)
class Training:
    """What every OHPL agent of the stage is trained and evaluated with: ``episodes``, the proxy
    evaluation's trials, the RoI's ``margin``, the other DQNConfig fields (``config``), the proxy
    evaluation's seed, the ``aug`` agents' augmentation (None: ``ohpl.proxy.augment.DEFAULTS``),
    TensorBoard files or not, and the start boxes' distribution in training and evaluation
    (``ohpl.proxy.starts``)."""

    episodes: int
    eval_trials: int
    margin: int = TRAIN_MARGIN
    config: dict = field(default_factory=dict)
    eval_seed: int = 0
    augment: dict | None = None
    tensorboard: bool = False
    start_box: str = DEFAULT_START_BOX


def train_agent(image, box, config, out, log=print, **train_kw):
    """``ohpl.proxy.agent.train`` with ``resume=True`` (``train_kw``: its keyword arguments: margin,
    augment, progress, device, extra_metadata, log_dir...); an agent file made for other parameters
    (image, box, margin, augmentation, config or code) is moved aside to ``*.stale.pt`` and trained
    afresh."""
    out = Path(out)
    image = check_image(image)
    task = localisation_task(image, check_box(box, image.shape), train_kw.get("margin", TRAIN_MARGIN),
                             train_kw.get("augment"))
    why, ckpt = agent_files.stale_reason(out, config, task)
    if why:
        agent_files.set_aside(out, why, log)
    elif ckpt and not ckpt["progress"]["complete"]:
        log(f"{out.name}: resuming at episode {ckpt['progress']['episode']} of {config.episodes}")
    return train(image, box, config, out, resume=True, **{"progress": False, **train_kw})


def _proxy_job(job: dict) -> dict:
    """Train (or resume) one OHPL agent, then its proxy success on ``I``: one table row. The
    evaluation is cached in ``train/runs/`` under a key of the agent file and the code that runs it."""
    out, training = Path(job["out"]), job["training"]
    task = localisation_task(job["image"], job["box"], training.margin, job["augment"])
    if not agent_files.recorded_only(out, job["config"], task):  # else trained, weights elsewhere
        options = job["options"]
        train_agent(job["image"], job["box"], job["config"], out, margin=training.margin, augment=job["augment"],
                    progress=options.progress, device=options.device, log_dir=job.get("log_dir"),
                    extra_metadata={"object": job["object"]} if job.get("object") else None)
        agent_files.write_record(out)
    hist = pd.read_csv(history_csv_path(out))

    def evaluate():
        agent = agent_files.load_weights(out, job["options"].device)
        res = localise(agent, job["image"], job["box"], trials=training.eval_trials, seed=training.eval_seed + 12345,
                       start_box=training.start_box)
        return pd.DataFrame([{**{success_column(t): round(100 * v["success"], 1) for t, v in res["success"].items()},
                              "mean_steps_to_J>0.8": res["mean_steps_to_success"]}], dtype=float)  # None: NaN

    key = {"agent": agent_files.agent_digest(out), "trials": training.eval_trials, "seed": training.eval_seed,
           "start_box": training.start_box, "code": module_digest("ohpl.proxy.evaluate", "ohpl.proxy.agent")}
    proxy = cached_frame(out.parent / "runs" / f"{out.stem}.proxy.csv", key, evaluate)
    return {"object": job["label"], "arch": job["arch"], "seed": job["config"].seed, "episodes": len(hist),
            "train_steps": int(hist["steps"].sum()), "train_wall_s": round(float(hist["wall_s"].iloc[-1]), 1),
            **proxy.iloc[0].to_dict()}


def _jobs(run_dir, captures: dict, archs, seeds, training: Training, options: JobOptions) -> list[dict]:
    jobs = []
    for obj, cap in captures.items():
        for arch, seed in [(a, s) for a in archs for s in seeds]:
            net, augment = ("full", AUGMENTED_ARCHS[arch]) if arch in AUGMENTED_ARCHS else (arch, None)
            config = DQNConfig.from_dict({**training.config, "arch": net, "episodes": training.episodes, "seed": seed,
                                          "start_box": training.start_box,
                                          "batch_augment": augment if augment in BATCH_AUGMENTS else None})
            out = agent_path(run_dir, "ohpl", obj, arch, seed)
            one = JobOptions(options.workers, options.progress and options.workers == 1, options.device)
            jobs.append({"image": cap["image"], "box": cap["box"], "config": config, "training": training,
                         "arch": arch, "augment": (training.augment or True) if augment == OHPL_AUGMENT else None,
                         "out": out, "label": object_label(obj), "options": one, "object": cap.get("object"),
                         "log_dir": str(Path(run_dir) / "train" / "tensorboard" / out.stem)
                         if training.tensorboard else None})
    return jobs


def train_agents(run_dir, captures: dict, archs, seeds, training: Training, options: JobOptions = JobOptions()):
    """Every OHPL agent (object x arch x seed) trained and evaluated on the proxy, ``options.workers``
    at a time; returns the proxy table (one row an agent) and the agents' files. Arch ``aug``: the
    full network trained with the augmentation ``training.augment``; archs ``drq`` and ``svea``: the
    full network trained with that batch augmentation (``ohpl.proxy.batch_augment``)."""
    jobs = _jobs(run_dir, captures, archs, seeds, training, options)
    announce("OHPL agents", "train", jobs, to_train, options.workers)
    # finished agents first (their evaluations then start at once), then the full-arch agents, which
    # take about 1.5x a base agent's time: the workers finish closer together
    ordered = sorted(jobs, key=lambda job: (to_train(job), job["config"].arch != "full"))
    rows = run_jobs(_proxy_job, ordered, options.workers, training_set("OHPL agents"), options.progress)
    files = [p for job in jobs for p in (job["out"], history_csv_path(job["out"]))]
    return pd.DataFrame(rows).sort_values(["object", "arch", "seed"], ignore_index=True), files
