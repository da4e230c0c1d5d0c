"""The study runner: the notebooks, in order, under papermill (``ohpl study --params FILE``).

A params file (YAML, read with ``yaml.safe_load``) holds

- reserved keys: ``preset`` (a label stamped on every figure), ``publish`` (copy the run's figures
  and tables into ``figures/`` at the repo root; only the paper preset does), ``publish_dir``,
  ``run_dir`` (default ``runs/<preset>``), ``description``, ``ray: {address: HOST:PORT}``,
  ``extends: OTHER.yaml`` (read first, then laid over: ``ohpl.study.params``);
- shared parameters, given to every notebook whose ``parameters`` cell declares them;
- ``stages: {<stage>: {...}}``: parameters for one stage, overriding the shared ones.

Every key must be declared by a notebook's ``parameters`` cell: a mistyped one is an error naming
it. ``seed: N`` is read as ``seeds: [N]``. Each stage's key hashes its parameters, its notebook, the
code it runs (``ohpl.provenance.code_digest.notebook_digest``) and the keys of the stages it reads; when it finishes,
``<run_dir>/.study/<stage>.json`` records the key and the outputs listed in the stage's manifest.
When the jobs run on Ray, each stage starts as soon as the stages it reads are done
(``ohpl.study.overlap``); otherwise one after another. A re-run skips a stage whose marker matches
and whose outputs all exist; an interrupted stage runs again, and its jobs resume (finished agents
and models are reused, when the code that made them is unchanged). The study holds a lock on its
run folder: a second study on it is refused.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Callable

from tqdm.auto import tqdm

from ohpl import progress as study_progress
from ohpl.provenance.bounded import read_json
from ohpl.provenance.code_digest import notebook_digest
from ohpl.provenance.layout import MARKERS, marker_path, progress_dir, running_path
from ohpl.provenance.manifest import check_writable_dir, write_json
from ohpl.provenance.runlock import run_lock
from ohpl.proxy.defaults import AUGMENTED_ARCHS, START_BOXES
from ohpl.study import jobs, overlap
from ohpl.study.notebooks import notebook_parameters, source_digest
from ohpl.study.params import MAX_SEED, _short, load_params, seeds_of
from ohpl.study.stage import NOTEBOOKS, REPO
from ohpl.study.stages import declared

KERNEL = "python3"
STAGES = {name: s.notebook for name, s in declared().items()}  # stage name -> notebook stem, in running order
DEPENDS = {name: s.reads for name, s in declared().items()}  # the stages whose outputs each stage reads
BESIDE = {name: s.beside for name, s in declared().items() if s.beside}  # those a stage may start beside
RESERVED = ("preset", "publish", "publish_dir", "run_dir", "description", "stages", "ray")
INJECTED = ("run_dir", "preset", "progress")  # the runner always passes these (when a notebook declares them)


class StageFailed(RuntimeError):
    """A stage's notebook raised; the message names the executed notebook and the failing cell."""


# -- parameters -------------------------------------------------------------------------------------

def _unknown(key: str, known, where: str) -> ValueError:
    close = difflib.get_close_matches(key, list(known), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return ValueError(f"unknown parameter {key!r} in {where}{hint}; known: {', '.join(sorted(known))}")


def stage_parameters(params: dict, notebooks_dir=NOTEBOOKS, where: str = "params") -> dict[str, dict]:
    """Validate ``params`` against every notebook's parameters cell; returns each stage's parameters
    (shared ones it declares, then its own section), without the injected ones."""
    by_stage = {name: s.defaults(notebooks_dir) for name, s in declared().items()}
    anywhere = set().union(*by_stage.values()) - set(INJECTED)
    shared = seeds_of({k: v for k, v in params.items() if k not in RESERVED}, where)
    for key in shared:
        if key not in anywhere:
            raise _unknown(key, anywhere | set(RESERVED), where)
    sections = params.get("stages") or {}
    if not isinstance(sections, dict):
        raise ValueError(f"'stages' in {where} must map stage names to parameters")
    for stage, section in sections.items():
        if stage not in STAGES:
            raise ValueError(f"unknown stage {stage!r} under 'stages' in {where}; stages: {', '.join(STAGES)}")
        if not isinstance(section, dict):
            raise ValueError(f"stages.{stage} in {where} must be a mapping of parameters")
        for key in seeds_of(section, f"stages.{stage} of {where}"):
            if key not in by_stage[stage] or key in INJECTED:
                raise _unknown(key, set(by_stage[stage]) - set(INJECTED), f"stages.{stage} of {where}")
    out = {}
    for stage, names in by_stage.items():
        values = {k: v for k, v in shared.items() if k in names}
        values.update(seeds_of(sections.get(stage) or {}, f"stages.{stage} of {where}"))
        if "preset" in names:
            values["preset"] = params.get("preset", "custom")
        out[stage] = values
    _check_values(out, where, by_stage)
    return out


LIMITS = {  # integer parameters: (lowest, highest)
    "episodes": (1, 10**7), "t_max": (1, 10_000), "trials": (1, 100_000), "eval_trials": (1, 10**6),
    "workers": (1, 4096), "random_steps": (0, 10**8), "fig7_objects": (1, 1000), "window": (1, 10**6),
    "margin": (0, 360), "eval_seed": (0, MAX_SEED),
}
CHOICES = {"archs": ("base", "full", *AUGMENTED_ARCHS), "methods": ("ohpl", "scratch"), "renderer": ("auto", "egl", "tiny"),
           "start_box": START_BOXES}
MAX_ITEMS = 10_000  # items of a list parameter
MAX_CHARS = 4096  # characters of a string parameter


def _check_values(per_stage: dict, where: str, defaults: dict | None = None) -> None:
    """Every parameter of every stage checked before any stage runs: its type (that of the notebook's
    default), range (``LIMITS``), length and choices, then the stage's own check (``Stage.check``:
    the DQN configs, the lights, the sweeps' values)."""
    for stage, values in per_stage.items():
        for key, value in values.items():
            if key in INJECTED:
                continue
            why = _bad_value(key, value, (defaults or {}).get(stage, {}).get(key))
            if why:
                raise ValueError(f"{key} of stage {stage} in {where} {why}, got {_short(value)}")
        check = declared()[stage].check if stage in declared() else None
        try:
            if check:
                check(values)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{stage} in {where}: {err}") from None


def _bad_value(key: str, value, default) -> str | None:
    """Why ``value`` cannot be parameter ``key`` (whose notebook default is ``default``), or None."""
    def integer(v):
        return isinstance(v, int) and not isinstance(v, bool)

    if isinstance(value, str) and len(value) > MAX_CHARS or isinstance(value, (list, dict)) and len(value) > MAX_ITEMS:
        return f"is over the {MAX_CHARS} characters or {MAX_ITEMS} items a parameter may hold"
    if isinstance(default, bool) and not isinstance(value, bool):
        return "must be true or false"
    if integer(default) and not integer(value):
        return "must be an integer"
    if isinstance(default, float) and not (integer(value) or isinstance(value, float) and math.isfinite(value)):
        return "must be a finite number"
    if isinstance(default, (str, list, dict)) and default is not None and not isinstance(value, type(default)):
        return f"must be a {dict(str='string', list='list', dict='mapping')[type(default).__name__]}"
    if key in LIMITS and integer(value) and not LIMITS[key][0] <= value <= LIMITS[key][1]:
        return f"must be from {LIMITS[key][0]} to {LIMITS[key][1]}"
    if key in CHOICES:
        items = value if isinstance(value, list) else [value]
        if not items or any(v not in CHOICES[key] for v in items) or len(set(items)) != len(items):
            return f"must name distinct values of {', '.join(CHOICES[key])}"
    if key in ("blur_kernels", "noise_variances"):
        odd = key == "blur_kernels"
        if any(not (integer(v) and 1 <= v <= 99 and v % 2 == 1) if odd else
               not (isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v <= 10_000) for v in value):
            return "must list odd integers from 1 to 99" if odd else "must list numbers from 0 to 10000"
    return None


def stage_hashes(stage_params: dict[str, dict], notebooks_dir=NOTEBOOKS) -> dict[str, str]:
    """Each stage's key: its parameters, its notebook's code cells (``ohpl.study.notebooks.source_digest``:
    not its metadata, outputs or Markdown), the code it runs (the ``ohpl`` modules the notebook
    imports and all they reach) and the keys of the stages it reads."""
    hashes: dict[str, str] = {}
    for stage, nb in STAGES.items():
        path = Path(notebooks_dir) / f"{nb}.ipynb"
        blob = json.dumps({"params": stage_params[stage], "notebook": source_digest(path),
                           "code": notebook_digest(path), "upstream": [hashes[d] for d in DEPENDS[stage]]},
                          sort_keys=True, default=str)
        hashes[stage] = hashlib.sha256(blob.encode()).hexdigest()[:16]
    return hashes


def stage_depends(stage: str, params: dict) -> tuple[str, ...]:
    """The stages whose outputs ``stage`` reads with these parameters: a reach stage reads the
    Scratch agents only when its ``methods`` include scratch, and the OHPL agents only with ohpl."""
    methods = params.get("methods", ("ohpl", "scratch"))
    drop = {"scratch"} if "scratch" not in methods else set()
    drop |= {"train"} if "ohpl" not in methods and stage.endswith("_reach") else set()
    return tuple(d for d in DEPENDS[stage] if d not in drop)


def stage_workers(stage_params: dict[str, dict], stages) -> int:
    """The most jobs any selected stage runs at once: the slots of a Ray started for the study."""
    counts = [stage_params[s].get("workers", 1) for s in stages]
    for n in counts:
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"workers must be a positive integer, got {n!r}")
    return max(counts, default=1)


# -- running ------------------------------------------------------------------------------------------

def stage_complete(run_dir, stage, digest) -> bool:
    """True when ``stage`` finished for parameters of key ``digest`` and all its outputs exist, agent
    files aside: those whose SHA-256 the stage recorded may be absent (not every one is in git)."""
    path = marker_path(run_dir, stage)
    if not path.is_file():
        return False
    try:
        mark = read_json(path, "stage marker")
    except ValueError:
        return False
    if not isinstance(mark, dict) or mark.get("hash") != digest:
        return False  # a damaged marker: the stage runs again
    outputs, weights = mark.get("outputs", []), mark.get("weights_sha256", {})  # kept out of git: may be absent
    if not isinstance(outputs, list) or not isinstance(weights, dict) or not all(isinstance(o, str) for o in outputs):
        return False
    return all((Path(run_dir) / o).exists() or o in weights for o in outputs)


def _failure(err, stage: str, executed: Path) -> StageFailed:
    if isinstance(err, OSError):  # the study's own writes (the executed notebook), not a cell's code
        return StageFailed(f"stage {stage} ({STAGES[stage]}) stopped: cannot write {err.filename or executed}: "
                           f"{err.strerror or err}")
    cell = getattr(err, "cell_index", None)
    count = getattr(err, "exec_count", None)
    source = (getattr(err, "source", "") or "").strip().splitlines()
    first = f" starting `{source[0][:80]}`" if source else ""
    what = f"{getattr(err, 'ename', type(err).__name__)}: {getattr(err, 'evalue', err)}"
    where = f"cell {cell} (In [{count}]){first}" if cell is not None else "before any cell ran"
    return StageFailed(f"stage {stage} ({STAGES[stage]}) failed in {where}: {what}\n"
                       f"  executed notebook: {executed}")


def _selected(stages) -> list[str]:
    chosen = list(STAGES) if not stages else list(stages)
    for s in chosen:
        if s not in STAGES:
            raise ValueError(f"unknown stage {s!r}; stages: {', '.join(STAGES)}")
    return [s for s in STAGES if s in chosen]  # always in order


def _ray_address(params: dict, address: str | None) -> str | None:
    section = params.get("ray") or {}
    if not isinstance(section, dict) or set(section) - {"address"}:
        raise ValueError(f"'ray' in the params must be a mapping with one key, address, got {_short(section)}")
    if not isinstance(section.get("address", ""), (str, type(None))):
        raise ValueError(f"ray.address in the params must be a string HOST:PORT, got {_short(section['address'])}")
    return address or section.get("address")


def check_reserved(params: dict, where: str) -> None:
    """The reserved keys' types: ``publish`` a real boolean (the string "false" is not false), the
    others strings (``ray`` is ``_ray_address``'s)."""
    if not isinstance(params.get("publish", False), bool):
        raise ValueError(f"publish in {where} must be true or false, got {_short(params['publish'])}")
    for key in ("preset", "publish_dir", "run_dir", "description"):
        value = params.get(key)
        if value is not None and (not isinstance(value, str) or not value or len(value) > MAX_CHARS):
            raise ValueError(f"{key} in {where} must be a non-empty string, got {_short(value)}")


def check_code(per_stage: dict, where: str, allow_code: bool, log=print) -> None:
    """Parameters that name code to run (a stage's ``code``) set otherwise than their notebook's
    default, in this file or one it extends, are refused unless ``allow_code``; when allowed, each
    is printed."""
    for stage, values in per_stage.items():
        for key in declared()[stage].code if stage in declared() else ():
            if key in values and values[key] != declared()[stage].defaults().get(key):
                if not allow_code:
                    raise ValueError(f"{key} of stage {stage} in {where} (or a file it extends) names code to run, "
                                     f"{_short(values[key])}: pass --allow-code to run it")
                log(f"{stage}: runs the code that {key} names: {values[key]} (--allow-code)")


PATH_PARAMETERS = ("objects", "robot_urdf", "image", "box")


def absolute_paths(per_stage: dict, cwd=None) -> dict:
    """``per_stage`` with each relative file path among ``PATH_PARAMETERS`` (an object's .urdf or
    .obj, a robot URDF, an image, a target.json) made absolute against ``cwd`` (the working directory
    of the command), so that the notebooks, which start elsewhere, read the files the user named."""
    cwd = Path(cwd or Path.cwd())

    def absolute(value):
        if isinstance(value, list):
            return [absolute(v) for v in value]
        if not isinstance(value, str) or "," in value and not value.endswith(".json"):
            return value  # a name, or a box as "x,y,w"
        path = Path(value).expanduser()
        looks_like_file = path.suffix.lower() in (".urdf", ".obj", ".json", ".png", ".jpg", ".jpeg", ".bmp")
        return str(cwd / path) if looks_like_file and not path.is_absolute() else value

    return {stage: {k: absolute(v) if k in PATH_PARAMETERS else v for k, v in values.items()}
            for stage, values in per_stage.items()}


RUN_ENTRIES = (*STAGES, "notebooks", "figures", "tables", MARKERS, "timings.json")  # what a study writes


def check_run_dir(run_dir: Path, notebooks_dir=NOTEBOOKS) -> None:
    """Before any work: refuse a run folder that is, or holds, the repository (or its tracked files
    other than a committed run's), or where a stage would write over a file no stage made: an
    executed notebook's place taken by another notebook, or, in a folder no study ran in, a figure or
    table that no stage manifest lists."""
    run_dir = Path(run_dir)
    if run_dir == REPO or run_dir in REPO.parents:
        raise ValueError(f"run folder {run_dir} holds the repository {REPO}: its files would be written over; "
                         f"pick another --out (e.g. runs/NAME)")
    foreign = [f for f in _tracked(run_dir) if f.split("/")[0] not in RUN_ENTRIES]
    if foreign:
        raise ValueError(f"run folder {run_dir} holds files tracked by git that no study writes ({foreign[0]}, "
                         f"{len(foreign)} in all): pick another --out")
    for nb in STAGES.values():
        executed = run_dir / "notebooks" / f"{nb}.ipynb"
        if executed.exists() and (executed.resolve() == (Path(notebooks_dir) / f"{nb}.ipynb").resolve()
                                  or not _executed_notebook(executed)):
            raise ValueError(f"{executed} is not a notebook a study executed: a stage would write over it; "
                             f"pick another --out")
    if (run_dir / MARKERS).is_dir():  # a study's run folder: what a stage stopped midway wrote is its own
        return
    made = {o for stage in STAGES for o in _manifest_outputs(run_dir / stage / "manifest.json")}
    for sub in ("figures", "tables"):
        for f in sorted((run_dir / sub).glob("*")) if (run_dir / sub).is_dir() else []:
            if f"{sub}/{f.name}" not in made:
                raise ValueError(f"{f} was made by no stage of this run folder (no stage manifest lists it): a stage "
                                 f"would write over it; pick another --out")


def _tracked(folder: Path) -> list[str]:
    """The files of the repository's git index under ``folder``, relative to it ([] outside it)."""
    if REPO not in folder.parents or not (REPO / ".git").exists():
        return []
    try:
        out = subprocess.run(["git", "-C", str(REPO), "ls-files", "-z", "--", str(folder)], capture_output=True,
                             timeout=60, check=True).stdout
    except (OSError, subprocess.SubprocessError):
        return []
    rel = folder.relative_to(REPO).as_posix() + "/"
    return [f[len(rel):] for f in out.decode(errors="replace").split("\0") if f.startswith(rel)]


def _executed_notebook(path: Path) -> bool:
    try:
        return isinstance(meta := read_json(path, "notebook", 64 << 20).get("metadata"), dict) and "papermill" in meta
    except (ValueError, AttributeError):
        return False


def _manifest_outputs(path: Path) -> list[str]:
    try:
        outputs = read_json(path, "stage manifest").get("outputs", []) if path.is_file() else []
    except (ValueError, AttributeError):
        return []
    return [o for o in outputs if isinstance(o, str)] if isinstance(outputs, list) else []


@dataclass(frozen=True)
class StudyOptions:
    """How ``run_study`` runs a study: whether stages that are complete run again (``force``), the
    Ray cluster's address (else the params' ``ray.address``, else a Ray started here when a stage
    asks for more than one worker), whether the code that parameters such as ``scratch_impl`` name
    may run (``allow_code``, ``check_code``), the notebooks' folder, the progress bar, and where
    status lines go."""

    force: bool = False
    address: str | None = None
    allow_code: bool = False
    notebooks_dir: Path = NOTEBOOKS
    progress: bool = True
    log: Callable = print


def run_study(params_file, stages=None, out=None, **options) -> dict:
    """Run the selected stages (all by default) of the study described by ``params_file`` into
    ``out`` (else the params' ``run_dir``); ``options``: ``StudyOptions``' fields.

    Returns ``{stage: {"status": "ran"|"skipped", "wall_s", "notebook"}}``; raises ValueError for bad
    parameters and StageFailed when a notebook fails."""
    opts = StudyOptions(**options)
    notebooks_dir, log = opts.notebooks_dir, opts.log
    params = load_params(params_file)
    check_reserved(params, str(params_file))
    run_dir = Path(out or params.get("run_dir") or f"runs/{params.get('preset', 'custom')}").expanduser().resolve()
    check_run_dir(run_dir, notebooks_dir)
    per_stage = absolute_paths(stage_parameters(params, notebooks_dir, where=str(params_file)))
    check_code(per_stage, str(params_file), opts.allow_code, log)
    hashes = stage_hashes(per_stage, notebooks_dir)
    selected = _selected(stages)
    address = _ray_address(params, opts.address)
    workers = stage_workers(per_stage, selected)
    for s in selected:
        for dep in stage_depends(s, per_stage[s]):
            if dep not in selected and not stage_complete(run_dir, dep, hashes[dep]):
                raise ValueError(f"stage {s} reads the outputs of {dep}, which are not complete in {run_dir} "
                                 f"for these parameters: add {dep} to --stages")
    check_writable_dir(run_dir / "notebooks", "run folder")
    with run_lock(run_dir):
        for stale in (run_dir / MARKERS).glob("*.running"):  # left by a study that was killed
            stale.unlink()
        if address or workers > 1:
            log(f"ray: {jobs.connect(address, workers)}")
            jobs.check_resources(1)  # every job asks for one CPU
        try:
            report = _run_stages(run_dir, selected, per_stage, hashes, notebooks_dir, opts.force, opts.progress, log,
                                 side_by_side=bool(address or workers > 1))
        finally:
            jobs.shutdown()
        if params.get("publish") is True:
            dest = Path(params.get("publish_dir") or REPO / "figures")
            missing = [stage for stage in STAGES if not stage_complete(run_dir, stage, hashes[stage])]
            if missing:  # a part of a run would mix its figures with those of the run published before
                log(f"not published to {dest}: stages {', '.join(missing)} are not complete")
            else:
                log(f"published {publish(run_dir, dest)} files to {dest}")
        _write_timings(run_dir)
    return report


def _run_stages(run_dir, selected, per_stage, hashes, notebooks_dir, force, progress, log, side_by_side=False) -> dict:
    """Run the selected stages: one after another, or ``side_by_side`` (the jobs run on Ray) each as
    soon as the stages it reads are done, or, for those in ``BESIDE``, have started (its jobs then
    wait for their own agents), so that the stages share the cluster's slots and no slot idles
    through a stage's last jobs (Scratch beside training, reach jobs beside the last Scratch agents)."""
    run = partial(_run_stage, run_dir, per_stage, hashes, Path(notebooks_dir).resolve(), force, log)
    bar = tqdm(total=len(selected), desc="study", unit="stage", disable=not progress, file=sys.stderr)
    with bar, study_progress.shown(progress_dir(run_dir), bar):  # the stages' jobs, done/total
        if not side_by_side:
            report = {}
            for stage in selected:
                bar.set_postfix_str(stage)
                report[stage] = run(stage)
                bar.update()
            return report
        reads = {s: [d for d in stage_depends(s, per_stage[s]) if d in selected] for s in selected}
        beside = {s: [d for d in reads[s] if d in BESIDE.get(s, ())] for s in selected}
        started = time.time()
        for s in selected:  # before any stage starts: a stage beside it never takes an older agent for new
            if force or not stage_complete(run_dir, s, hashes[s]):
                write_json(running_path(run_dir, s), {"started": started})
        try:
            report = overlap.run_overlapped(run, selected, {s: [d for d in reads[s] if d not in beside[s]]
                                                                  for s in selected}, beside, run_dir, bar)
        finally:
            for s in selected:
                running_path(run_dir, s).unlink(missing_ok=True)
    return {s: report[s] for s in selected}


def _run_stage(run_dir, per_stage, hashes, notebooks_dir, force, log, stage, side_by_side=False) -> dict:
    import papermill  # loaded only when a stage runs (the parameter checks need none of it)

    notebook = Path(notebooks_dir) / f"{STAGES[stage]}.ipynb"
    executed = run_dir / "notebooks" / notebook.name
    if not force and stage_complete(run_dir, stage, hashes[stage]):
        log(f"{stage}: outputs complete for these parameters, skipped")
        return {"status": "skipped", "wall_s": 0.0, "notebook": str(executed)}
    marker_path(run_dir, stage).unlink(missing_ok=True)
    declared = notebook_parameters(notebook)
    parameters = {k: v for k, v in {**per_stage[stage], "run_dir": str(run_dir), "progress": False}.items()
                  if k in declared}
    kernel = overlap.tracked_kernel() if side_by_side else overlap.sandboxed_kernel()
    t0 = time.perf_counter()
    try:
        papermill.execute_notebook(str(notebook), str(executed), parameters=parameters, kernel_name=KERNEL,
                                   progress_bar=False, kernel_manager_class=kernel)
    except Exception as err:  # papermill raises PapermillExecutionError, or kernel errors
        raise _failure(err, stage, executed) from None
    finally:
        overlap.forget_kernel()
        running_path(run_dir, stage).unlink(missing_ok=True)
    wall = time.perf_counter() - t0
    manifest = _stage_manifest(run_dir, stage)
    write_json(marker_path(run_dir, stage), {"hash": hashes[stage], "params": parameters,
                                             "outputs": manifest.get("outputs", []),
                                             "weights_sha256": manifest.get("weights_sha256", {}),
                                             "wall_s": round(wall, 1), "notebook": str(executed),
                                             "finished": time.strftime("%Y-%m-%dT%H:%M:%S")})
    log(f"{stage}: done in {wall:.0f} s ({executed})")
    return {"status": "ran", "wall_s": wall, "notebook": str(executed)}


def _stage_manifest(run_dir: Path, stage: str) -> dict:
    path = Path(run_dir) / stage / "manifest.json"
    if not path.is_file():
        raise StageFailed(f"stage {stage} finished without writing {path} (its notebook must call "
                          f"ohpl.study.stage.finish_stage)")
    manifest = read_json(path, "stage manifest", 64 << 20)
    if not isinstance(manifest, dict) or not isinstance(manifest.get("outputs", []), list):
        raise StageFailed(f"stage {stage} wrote a damaged {path} (no list of outputs)")
    return manifest


def _write_timings(run_dir: Path):
    rows = {}
    for stage in STAGES:
        p = marker_path(run_dir, stage)
        try:
            mark = read_json(p, "stage marker") if p.is_file() else None
        except ValueError:
            mark = None
        if isinstance(mark, dict):
            rows[stage] = mark.get("wall_s")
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
