"""The study runner: the six notebooks, in order, under papermill (``ohpl study --params FILE``).

A params file (YAML, read with ``yaml.safe_load``) holds

- reserved keys: ``preset`` (a label stamped on every figure), ``publish`` (copy the run's figures
  and tables into ``figures/`` at the repo root; only the paper preset does), ``publish_dir``,
  ``run_dir`` (default ``runs/<preset>``), ``description``;
- shared parameters, given to every notebook whose ``parameters`` cell declares them;
- ``stages: {<stage>: {...}}``: parameters for one stage, overriding the shared ones.

Every key must be declared by a notebook's ``parameters`` cell: a mistyped one is an error naming
it. Each stage gets a hash of its parameters, its notebook and the hashes of the stages it reads;
when it finishes, ``<run_dir>/.study/<stage>.json`` records the hash and the outputs listed in the
stage's manifest. A re-run skips a stage whose marker matches and whose outputs all exist; an
interrupted stage has no marker and runs again, and its training resumes from the checkpoints
(``train(..., resume=True)``). Executed notebooks are kept in ``<run_dir>/notebooks/``.

The helpers below (objects, stage folders, manifests, resumable training, robot grids) are what
the notebooks call, so that the notebooks only orchestrate and plot.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import shutil
import sys
import time
from dataclasses import asdict
from functools import partial
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
NOTEBOOKS = REPO / "notebooks"
KERNEL = "python3"
STAGES = {  # stage name -> notebook stem, in running order
    "capture": "01_capture",
    "train": "02_train",
    "corruption": "03_corruption",
    "scratch": "04_scratch",
    "static_reach": "05_static_reach",
    "moving_reach": "06_moving_reach",
}
DEPENDS = {  # the stages whose outputs each stage reads
    "capture": (),
    "train": ("capture",),
    "corruption": ("capture", "train"),
    "scratch": (),
    "static_reach": ("train", "scratch"),
    "moving_reach": ("train", "scratch"),
}
RESERVED = ("preset", "publish", "publish_dir", "run_dir", "description", "stages")
INJECTED = ("run_dir", "preset")  # the runner always passes these (when a notebook declares them)
MARKERS = ".study"


class StageFailed(RuntimeError):
    """A stage's notebook raised; the message names the executed notebook and the failing cell."""


# -- parameters -------------------------------------------------------------------------------------

def notebook_parameters(notebook) -> dict:
    """The names and defaults declared by ``notebook``'s one ``parameters`` cell."""
    import papermill

    nb = Path(notebook)
    if not nb.is_file():
        raise ValueError(f"notebook not found: {nb}")
    tagged = [c for c in json.loads(nb.read_text())["cells"] if "parameters" in c.get("metadata", {}).get("tags", [])]
    if len(tagged) != 1:
        raise ValueError(f"{nb} must have exactly one cell tagged 'parameters', it has {len(tagged)}")
    return {name: info["default"] for name, info in papermill.inspect_notebook(str(nb)).items()}


def _unknown(key: str, known, where: str) -> ValueError:
    close = difflib.get_close_matches(key, list(known), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return ValueError(f"unknown parameter {key!r} in {where}{hint}; known: {', '.join(sorted(known))}")


def load_params(path) -> dict:
    import yaml

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"params file not found: {path}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise ValueError(f"cannot parse {path}: {err}".replace("\n", " ")) from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ValueError(f"{path} must hold a mapping of parameters, got {type(data).__name__}")
    return data


def stage_parameters(params: dict, notebooks_dir=NOTEBOOKS, where: str = "params") -> dict[str, dict]:
    """Validate ``params`` against every notebook's parameters cell; returns each stage's parameters
    (shared ones it declares, then its own section), without ``run_dir``."""
    declared = {s: notebook_parameters(Path(notebooks_dir) / f"{nb}.ipynb") for s, nb in STAGES.items()}
    anywhere = set().union(*declared.values()) - set(INJECTED)
    for key in params:
        if key not in RESERVED and key not in anywhere:
            raise _unknown(key, anywhere | set(RESERVED), where)
    sections = params.get("stages") or {}
    if not isinstance(sections, dict):
        raise ValueError(f"'stages' in {where} must map stage names to parameters")
    for stage, section in sections.items():
        if stage not in STAGES:
            raise ValueError(f"unknown stage {stage!r} under 'stages' in {where}; stages: {', '.join(STAGES)}")
        if not isinstance(section, dict):
            raise ValueError(f"stages.{stage} in {where} must be a mapping of parameters")
        for key in section:
            if key not in declared[stage] or key in INJECTED:
                raise _unknown(key, set(declared[stage]) - set(INJECTED), f"stages.{stage} of {where}")
    out = {}
    for stage, names in declared.items():
        values = {k: v for k, v in params.items() if k in names and k not in RESERVED}
        values.update(sections.get(stage) or {})
        if "preset" in names:
            values["preset"] = params.get("preset", "custom")
        out[stage] = values
    return out


def stage_hashes(stage_params: dict[str, dict], notebooks_dir=NOTEBOOKS) -> dict[str, str]:
    """Each stage's hash: its parameters, its notebook's bytes, the hashes of what it reads, the
    checkpoint format for the stages that train agents (a new format retrains them) and the scene
    version for those that render the workspace first (a new scene captures and trains again)."""
    from ohpl.agent import FORMAT
    from ohpl.robot.scene import SCENE

    hashes: dict[str, str] = {}
    for stage, nb in STAGES.items():
        blob = json.dumps({"params": stage_params[stage],
                           "notebook": hashlib.sha256((Path(notebooks_dir) / f"{nb}.ipynb").read_bytes()).hexdigest(),
                           "upstream": [hashes[d] for d in DEPENDS[stage]],
                           "agent_format": FORMAT if stage in ("train", "scratch") else None,
                           "scene": SCENE if stage in ("capture", "scratch") else None},
                          sort_keys=True, default=str)
        hashes[stage] = hashlib.sha256(blob.encode()).hexdigest()[:16]
    return hashes


# -- running ------------------------------------------------------------------------------------------

def marker_path(run_dir, stage) -> Path:
    return Path(run_dir) / MARKERS / f"{stage}.json"


def stage_complete(run_dir, stage, digest) -> bool:
    """True when ``stage`` finished for parameters of hash ``digest`` and all its outputs exist."""
    path = marker_path(run_dir, stage)
    if not path.is_file():
        return False
    try:
        mark = json.loads(path.read_text())
    except json.JSONDecodeError:
        return False
    return mark.get("hash") == digest and all((Path(run_dir) / o).exists() for o in mark.get("outputs", []))


def _failure(err, stage: str, executed: Path) -> StageFailed:
    cell = getattr(err, "cell_index", None)
    count = getattr(err, "exec_count", None)
    source = (getattr(err, "source", "") or "").strip().splitlines()
    first = f" starting `{source[0][:80]}`" if source else ""
    what = f"{getattr(err, 'ename', type(err).__name__)}: {getattr(err, 'evalue', err)}"
    where = f"cell {cell} (In [{count}]){first}" if cell is not None else "before any cell ran"
    return StageFailed(f"stage {stage} ({STAGES[stage]}) failed in {where}: {what}\n"
                       f"  executed notebook: {executed}")


def run_study(params_file, stages=None, out=None, notebooks_dir=NOTEBOOKS, force=False,
              progress=True, log=print) -> dict:
    """Run the selected stages (all by default) of the study described by ``params_file``.

    Returns ``{stage: {"status": "ran"|"skipped", "wall_s", "notebook"}}``; raises ValueError for bad
    parameters and StageFailed when a notebook fails."""
    import papermill
    from tqdm.auto import tqdm

    params = load_params(params_file)
    per_stage = stage_parameters(params, notebooks_dir, where=str(params_file))
    hashes = stage_hashes(per_stage, notebooks_dir)
    selected = list(STAGES) if not stages else list(stages)
    for s in selected:
        if s not in STAGES:
            raise ValueError(f"unknown stage {s!r}; stages: {', '.join(STAGES)}")
    selected = [s for s in STAGES if s in selected]  # always in order
    run_dir = Path(out or params.get("run_dir") or f"runs/{params.get('preset', 'custom')}").resolve()
    for s in selected:
        for dep in DEPENDS[s]:
            if dep not in selected and not stage_complete(run_dir, dep, hashes[dep]):
                raise ValueError(f"stage {s} reads the outputs of {dep}, which are not complete in {run_dir} "
                                 f"for these parameters: add {dep} to --stages")
    (run_dir / "notebooks").mkdir(parents=True, exist_ok=True)
    report = {}
    bar = tqdm(selected, desc="study", unit="stage", disable=not progress, file=sys.stderr)
    for stage in bar:
        bar.set_postfix_str(stage)
        executed = run_dir / "notebooks" / f"{STAGES[stage]}.ipynb"
        if not force and stage_complete(run_dir, stage, hashes[stage]):
            report[stage] = {"status": "skipped", "wall_s": 0.0, "notebook": str(executed)}
            log(f"{stage}: outputs complete for these parameters, skipped")
            continue
        marker_path(run_dir, stage).unlink(missing_ok=True)
        parameters = {**per_stage[stage], "run_dir": str(run_dir)}
        declared = notebook_parameters(Path(notebooks_dir) / f"{STAGES[stage]}.ipynb")
        parameters = {k: v for k, v in parameters.items() if k in declared}
        t0 = time.perf_counter()
        try:
            papermill.execute_notebook(str(Path(notebooks_dir) / f"{STAGES[stage]}.ipynb"), str(executed),
                                       parameters=parameters, kernel_name=KERNEL, progress_bar=False,
                                       cwd=str(run_dir))
        except Exception as err:  # papermill raises PapermillExecutionError, or kernel errors
            raise _failure(err, stage, executed) from None
        wall = time.perf_counter() - t0
        outputs = _manifest_outputs(run_dir, stage)
        from ohpl.manifest import write_json

        write_json(marker_path(run_dir, stage), {"hash": hashes[stage], "params": parameters, "outputs": outputs,
                                                 "wall_s": round(wall, 1), "notebook": str(executed),
                                                 "finished": time.strftime("%Y-%m-%dT%H:%M:%S")})
        report[stage] = {"status": "ran", "wall_s": wall, "notebook": str(executed)}
        log(f"{stage}: done in {wall:.0f} s ({executed})")
    if params.get("publish"):
        dest = Path(params.get("publish_dir") or REPO / "figures")
        n = publish(run_dir, dest)
        log(f"published {n} files to {dest}")
    _write_timings(run_dir)
    return report


def _manifest_outputs(run_dir: Path, stage: str) -> list[str]:
    path = Path(run_dir) / stage / "manifest.json"
    if not path.is_file():
        raise StageFailed(f"stage {stage} finished without writing {path} (its notebook must call "
                          f"ohpl.study.finish_stage)")
    return list(json.loads(path.read_text()).get("outputs", []))


def _write_timings(run_dir: Path):
    from ohpl.manifest import write_json

    rows = {}
    for stage in STAGES:
        p = marker_path(run_dir, stage)
        if p.is_file():
            rows[stage] = json.loads(p.read_text()).get("wall_s")
    write_json(run_dir / "timings.json", rows)


def publish(run_dir, dest) -> int:
    """Copy the run's figures and tables into ``dest`` (the paper preset's ``figures/``)."""
    dest = Path(dest)
    n = 0
    for sub in ("figures", "tables"):
        for f in sorted((Path(run_dir) / sub).glob("*")):
            if f.is_file():
                target = dest / f.name if sub == "figures" else dest / "tables" / f.name
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(f, target)
                n += 1
    return n


# -- helpers the notebooks call ----------------------------------------------------------------------------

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


def object_label(name: str) -> str:
    """A file-safe name for an object (paths become their stem)."""
    return Path(name).stem if name.lower().endswith((".urdf", ".obj")) else name


def stage_dir(run_dir, stage) -> Path:
    d = Path(run_dir) / stage
    d.mkdir(parents=True, exist_ok=True)
    return d


def require(path, stage: str) -> Path:
    """``path`` (an earlier stage's output) or a clear error naming the stage that makes it."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path} is missing: run the {stage} stage ({STAGES[stage]}) first")
    return path


def finish_stage(run_dir, stage, params: dict, outputs, renderer=None) -> Path:
    """Write ``<run_dir>/<stage>/manifest.json``: provenance and the outputs (relative to run_dir)."""
    from ohpl.manifest import provenance, write_json
    from ohpl.objects import object_set

    run_dir = Path(run_dir).resolve()
    rel = []
    for o in outputs:
        o = Path(o).resolve()
        if not o.exists():
            raise FileNotFoundError(f"stage output {o} was not written")
        rel.append(str(o.relative_to(run_dir)))
    man = {**provenance(params, renderer), "stage": stage, "object_set": object_set(), "outputs": sorted(set(rel))}
    return write_json(stage_dir(run_dir, stage) / "manifest.json", man)


def load_capture(run_dir, obj) -> dict:
    """The capture of ``obj``: ``I``, its box, the test images and their boxes, the renderer."""
    from ohpl.images import check_box, load_image

    d = require(Path(run_dir) / "capture" / object_label(obj), "capture")
    image = load_image(require(d / "image.png", "capture"))
    box = check_box([json.loads((d / "target.json").read_text())[k] for k in "xyw"], image.shape)
    test_boxes = json.loads(require(d / "test" / "boxes.json", "capture").read_text())
    return {"dir": d, "image": image, "box": box,
            "test": {name: (d / "test" / f"{name}.png", tuple(b[k] for k in "xyw")) for name, b in test_boxes.items()},
            "renderer": json.loads((d / "manifest.json").read_text()).get("renderer")}


def train_agent(image, box, config, out, progress=False, log=print, margin: int | None = None):
    """``ohpl.agent.train`` with ``resume=True``; an agent file made for other parameters (image,
    box, margin or config) is moved aside to ``*.stale.pt`` and trained afresh, never silently reused."""
    from ohpl.agent import localisation_task, train
    from ohpl.env import TRAIN_MARGIN
    from ohpl.images import check_box, check_image

    margin = TRAIN_MARGIN if margin is None else margin
    out = Path(out)
    image = check_image(image)
    why, ckpt = _stale_reason(out, config, localisation_task(image, check_box(box, image.shape), margin))
    if why:
        _set_aside(out, why, log)
    elif ckpt and not ckpt["progress"]["complete"]:
        log(f"{out.name}: resuming at episode {ckpt['progress']['episode']} of {config.episodes}")
    return train(image, box, config, out, resume=True, progress=progress, margin=margin)


def set_aside_if_stale(out, config, task: dict | None = None, log=print) -> bool:
    """Move an agent file made for another config or ``task``, or in an older checkpoint format, to
    ``*.stale.pt``, so that it is trained afresh and never silently reused (a resume refuses it)."""
    why, _ = _stale_reason(Path(out), config, task)
    if why:
        _set_aside(Path(out), why, log)
    return bool(why)


def _stale_reason(out: Path, config, task: dict | None = None) -> tuple[str | None, dict | None]:
    """(why ``out`` or its partial checkpoint must not be reused or None, the checkpoint read)."""
    from ohpl.agent import OutdatedCheckpoint, checkpoint_source, read_checkpoint

    source = checkpoint_source(out)
    if not source.exists():
        return None, None
    try:
        ckpt = read_checkpoint(source)
    except OutdatedCheckpoint:
        return "by an older ohpl", None
    same = ckpt["config"] == asdict(config) and task in (None, ckpt["task"])
    return (None if same else "for other parameters"), ckpt


def _set_aside(out: Path, why: str, log) -> None:
    from ohpl.agent import history_csv_path, partial_path

    stale = out.with_suffix(".stale.pt")
    for src, dst in ((out, stale), (partial_path(out), partial_path(stale))):
        for path, aside in ((src, dst), (history_csv_path(src), history_csv_path(dst))):
            if path.exists():
                path.replace(aside)
    log(f"{out.name}: made {why}, moved to {stale.name}; training afresh")


def load_scratch_trainer(spec: str):
    """``"module:function"`` -> the function (default ``ohpl.scratch:train_scratch``)."""
    import importlib

    module, _, name = spec.partition(":")
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as err:
        raise RuntimeError(f"the Scratch trainer {spec!r} is not available ({err}); the scratch stage needs "
                           f"ohpl.scratch.train_scratch (the robot-workspace DQN)") from None
    if not hasattr(mod, name or "train_scratch"):
        raise RuntimeError(f"{module} has no {name or 'train_scratch'}")
    return getattr(mod, name or "train_scratch")


def _worker_init(threads: int) -> None:
    import os
    import sys

    import torch

    if sys.platform.startswith("linux"):  # die with the parent (a kernel killed on interrupt), not run on
        import ctypes
        import signal

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    os.environ["LP_NUM_THREADS"] = str(threads)  # llvmpipe reads it when the EGL plugin loads
    torch.set_num_threads(threads)


def _indexed(fn, item):
    index, job = item
    return index, fn(job)


def in_workers(fn, jobs: list, workers: int = 1, desc="jobs", unit="job", progress=False) -> list:
    """``fn(job)`` for every job, ``workers`` processes at a time; the results in the jobs' order.

    With ``workers > 1`` each job runs in a process of its own with ``cpu_count // workers``
    threads for PyTorch and llvmpipe: one job's render then overlaps another's network, where one
    process waits for one then the other. A job's numbers depend on its inputs and its thread
    count, not on the other workers. ``fn`` must pickle (a module-level function or a partial of
    one). A job's error or an interrupt stops every worker at once.
    """
    import multiprocessing
    import os

    from tqdm.auto import tqdm

    if int(workers) < 1:
        raise ValueError(f"workers must be at least 1, got {workers!r}")
    results = [None] * len(jobs)
    with tqdm(total=len(jobs), desc=desc, unit=unit, disable=not progress) as bar:
        if int(workers) == 1:
            for index, job in enumerate(jobs):
                results[index] = fn(job)
                bar.update()
        else:
            threads = max(1, (os.cpu_count() or 1) // int(workers))
            context = multiprocessing.get_context("spawn")
            with context.Pool(int(workers), _worker_init, (threads,)) as pool:  # exit terminates them
                for index, result in pool.imap_unordered(partial(_indexed, fn), enumerate(jobs)):  # re-raises
                    results[index] = result
                    bar.update()
    return results


def _scratch_job(scratch_impl: str, job: dict) -> str:
    load_scratch_trainer(scratch_impl)(**job)
    return str(job["out"])


def train_scratch_agents(jobs: list[dict], workers: int = 1, scratch_impl="ohpl.scratch:train_scratch",
                         progress=False) -> None:
    """Run the Scratch trainer once per job (its keyword arguments), ``workers`` agents at a time
    (``in_workers``); each agent resumes from its last checkpoint on the next run. The full-arch
    agents go first: each takes about 1.5x a base agent's time, and starting the longest first
    lets the workers finish closer together."""
    longest_first = sorted(jobs, key=lambda job: job.get("arch") != "full")
    in_workers(partial(_scratch_job, scratch_impl), longest_first, workers, "scratch agents", "agent", progress)


def cached_frame(path, key: dict, compute):
    """A DataFrame cached at ``path`` (CSV) for parameters ``key``: long grids resume chunk by chunk."""
    import pandas as pd

    from ohpl.manifest import atomic_write, write_json

    path, meta = Path(path), Path(path).with_suffix(".key.json")
    if path.is_file() and meta.is_file() and json.loads(meta.read_text()) == json.loads(json.dumps(key, default=str)):
        return pd.read_csv(path)
    df = compute()
    atomic_write(path, lambda tmp: df.to_csv(tmp, index=False))
    write_json(meta, key)
    return df


def file_digest(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def reach_runs(policy, obj, moving=False, trials=1, seed=0, renderer="auto", robot_urdf=None,
               t_max=50, lights=None, starts=None, progress=None):
    """Every (light, start, trial) episode of ``policy`` reaching ``obj``: one DataFrame row each."""
    import pandas as pd

    from ohpl.robot import scene as sc
    from ohpl.robot.deploy import run_episode
    from ohpl.robot.env import ReachEnv
    from ohpl.robot.sim import LIGHTS

    env = ReachEnv(obj, "moving" if moving else "static", renderer=renderer, robot_urdf=robot_urdf, max_steps=t_max)
    rows = []
    try:
        for light in lights or tuple(LIGHTS):
            for start in starts or tuple(sc.STARTS):
                for k in range(int(trials)):
                    ep = run_episode(env, policy, seed + k, {"start": start, "light": light})
                    rows.append({"object": object_label(obj), "light": light, "start": start, "trial": k,
                                 "success": int(ep["success"]), "steps": ep["steps"],
                                 "distance": ep["distance"], "renderer": env.renderer})
                    if progress:
                        progress()
    finally:
        env.close()
    return pd.DataFrame(rows)


# -- command line ---------------------------------------------------------------------------------------------

def add_command(subparsers) -> None:
    """Register ``ohpl study`` (called by ``ohpl.cli.build_parser``)."""
    st = subparsers.add_parser("study", help="run the study's notebooks in order with papermill")
    st.add_argument("--params", required=True, help="YAML parameters (params/quick.yaml, params/paper.yaml)")
    st.add_argument("--stages", nargs="+", default=None, help=f"stages to run (default all): {', '.join(STAGES)}")
    st.add_argument("--out", default=None, help="run folder (default: the params' run_dir, else runs/<preset>)")
    st.add_argument("--force", action="store_true", help="run the stages even when their outputs are complete")
    st.set_defaults(func=run_command)


def run_command(args) -> int:
    try:
        report = run_study(args.params, args.stages, args.out, force=args.force)
    except StageFailed as err:
        print(f"ohpl: error: {err}", file=sys.stderr)
        return 1
    total = sum(r["wall_s"] for r in report.values())
    print(f"study finished: {len(report)} stages, {total:.0f} s")
    return 0


def agent_path(run_dir, method: str, obj, arch: str) -> Path:
    """Where a stage keeps an agent: ``train/`` (OHPL) or ``scratch/`` (Scratch)."""
    if method not in ("ohpl", "scratch"):
        raise ValueError(f"method must be ohpl or scratch, got {method!r}")
    return Path(run_dir) / ("train" if method == "ohpl" else "scratch") / f"{object_label(obj)}_{arch}.pt"


def reach_study(run_dir, stage: str, objects, archs, methods, moving: bool, trials: int, seed: int,
                renderer="auto", robot_urdf=None, t_max=50, progress=False, workers: int = 1):
    """Every model (method x arch x object) over the 9 starts x 3 lights x ``trials``, ``workers``
    models at a time; each model's runs are cached in ``<stage>/runs/`` so an interrupted stage
    resumes model by model."""
    import pandas as pd

    models = [(m, a, o) for m in methods for a in archs for o in objects]
    for method, arch, obj in models:  # every agent is there before any model runs
        require(agent_path(run_dir, method, obj, arch), "train" if method == "ohpl" else "scratch")
    run = partial(_reach_model, run_dir, stage, moving, trials, seed, renderer, robot_urdf, t_max)
    frames = in_workers(run, models, workers, stage, "model", progress)
    return pd.concat([df.assign(method=m, arch=a) for df, (m, a, _) in zip(frames, models)], ignore_index=True)


def _reach_model(run_dir, stage, moving, trials, seed, renderer, robot_urdf, t_max, model):
    from ohpl.agent import load_agent

    method, arch, obj = model
    path = agent_path(run_dir, method, obj, arch)
    key = {"agent": file_digest(path), "moving": moving, "trials": trials, "seed": seed, "renderer": renderer,
           "robot_urdf": robot_urdf, "t_max": t_max}
    agent = load_agent(path)
    return cached_frame(stage_dir(run_dir, stage) / "runs" / f"{method}_{arch}_{object_label(obj)}.csv", key,
                        lambda: reach_runs(agent.act, obj, moving, trials, seed, renderer, robot_urdf, t_max))
