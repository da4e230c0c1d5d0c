"""The study runner: the notebooks, in order, under papermill (``ohpl study --params FILE``).

A params file (YAML, read with ``yaml.safe_load``) holds

- reserved keys: ``preset`` (a label stamped on every figure), ``publish`` (copy the run's figures
  and tables into ``figures/`` at the repo root; only the paper preset does), ``publish_dir``,
  ``run_dir`` (default ``runs/<preset>``), ``description``, ``ray: {address: HOST:PORT}``,
  ``extends: OTHER.yaml`` (read first, then laid over: ``ohpl.params``);
- shared parameters, given to every notebook whose ``parameters`` cell declares them;
- ``stages: {<stage>: {...}}``: parameters for one stage, overriding the shared ones.

Every key must be declared by a notebook's ``parameters`` cell: a mistyped one is an error naming
it. ``seed: N`` is read as ``seeds: [N]``. Each stage's key hashes its parameters, its notebook, the
code it runs (``ohpl.code_digest.notebook_digest``) and the keys of the stages it reads; when it finishes,
``<run_dir>/.study/<stage>.json`` records the key and the outputs listed in the stage's manifest.
When the jobs run on Ray, each stage starts as soon as the stages it reads are done
(``ohpl.stage_overlap``); otherwise one after another. A re-run skips a stage whose marker matches
and whose outputs all exist; an interrupted stage runs again, and its jobs resume (finished agents
and models are reused, when the code that made them is unchanged). The study holds a lock on its
run folder: a second study on it is refused.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import shutil
import sys
import time
from functools import partial
from pathlib import Path

from ohpl.params import load_params, seeds_of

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
    "sweeps": "07_sweeps",
}
DEPENDS = {  # the stages whose outputs each stage reads
    "capture": (),
    "train": ("capture",),
    "corruption": ("capture", "train"),
    "scratch": (),
    "static_reach": ("train", "scratch"),
    "moving_reach": ("train", "scratch", "static_reach"),  # its claims table reads both reach stages
    "sweeps": ("train", "scratch"),
}
BESIDE = {  # upstream stages a stage may run beside: each of its jobs waits for its own agent
    "static_reach": ("train", "scratch"),
    "moving_reach": ("scratch", "static_reach"),  # its claims wait for static's runs; they read train's tables
    "sweeps": ("train", "scratch"),
}
RESERVED = ("preset", "publish", "publish_dir", "run_dir", "description", "stages", "ray")
INJECTED = ("run_dir", "preset", "progress")  # the runner always passes these (when a notebook declares them)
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


def stage_parameters(params: dict, notebooks_dir=NOTEBOOKS, where: str = "params") -> dict[str, dict]:
    """Validate ``params`` against every notebook's parameters cell; returns each stage's parameters
    (shared ones it declares, then its own section), without the injected ones."""
    declared = {s: notebook_parameters(Path(notebooks_dir) / f"{nb}.ipynb") for s, nb in STAGES.items()}
    anywhere = set().union(*declared.values()) - set(INJECTED)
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
            if key not in declared[stage] or key in INJECTED:
                raise _unknown(key, set(declared[stage]) - set(INJECTED), f"stages.{stage} of {where}")
    out = {}
    for stage, names in declared.items():
        values = {k: v for k, v in shared.items() if k in names}
        values.update(seeds_of(sections.get(stage) or {}, f"stages.{stage} of {where}"))
        if "preset" in names:
            values["preset"] = params.get("preset", "custom")
        out[stage] = values
    _check_values(out, where)
    return out


def _check_values(per_stage: dict, where: str) -> None:
    """Refuse a reach stage's bad ``lights``, and the sweeps' bad ``offsets`` or ``speeds``, before
    any stage runs (notebook 07 checks them again, with its defaults)."""
    from ohpl.reach import check_lights
    from ohpl.sweeps import check_values

    for stage in ("static_reach", "moving_reach", "sweeps"):
        values = per_stage.get(stage, {})
        try:
            check_lights(values.get("lights"))
            if stage == "sweeps" and (values.get("offsets") or values.get("speeds")):
                check_values(values.get("offsets"), values.get("speeds"))
        except (TypeError, ValueError) as err:
            raise ValueError(f"{stage} in {where}: {err}") from None


def stage_hashes(stage_params: dict[str, dict], notebooks_dir=NOTEBOOKS) -> dict[str, str]:
    """Each stage's key: its parameters, its notebook's code cells (``ohpl.notebooks.source_digest``:
    not its metadata, outputs or Markdown), the code it runs (the ``ohpl`` modules the notebook
    imports and all they reach) and the keys of the stages it reads."""
    from ohpl.code_digest import notebook_digest
    from ohpl.notebooks import source_digest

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

def marker_path(run_dir, stage) -> Path:
    return Path(run_dir) / MARKERS / f"{stage}.json"


def stage_complete(run_dir, stage, digest) -> bool:
    """True when ``stage`` finished for parameters of key ``digest`` and all its outputs exist, agent
    files aside: those whose SHA-256 the stage recorded may be absent (not every one is in git)."""
    path = marker_path(run_dir, stage)
    if not path.is_file():
        return False
    try:
        mark = json.loads(path.read_text())
    except json.JSONDecodeError:
        return False
    weights = mark.get("weights_sha256", {})  # agent files kept out of git may be absent
    return mark.get("hash") == digest and all((Path(run_dir) / o).exists() or o in weights
                                              for o in mark.get("outputs", []))


def _failure(err, stage: str, executed: Path) -> StageFailed:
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
        raise ValueError(f"'ray' in the params must be a mapping with one key, address, got {section!r}")
    return address or section.get("address")


def run_study(params_file, stages=None, out=None, notebooks_dir=NOTEBOOKS, force=False, address=None,
              progress=True, log=print) -> dict:
    """Run the selected stages (all by default) of the study described by ``params_file``; the
    jobs run on the Ray cluster at ``address`` (or the params' ``ray.address``), else on a Ray
    started here when a stage asks for more than one worker.

    Returns ``{stage: {"status": "ran"|"skipped", "wall_s", "notebook"}}``; raises ValueError for bad
    parameters and StageFailed when a notebook fails."""
    from ohpl import jobs
    from ohpl.manifest import check_writable_dir
    from ohpl.runlock import run_lock

    params = load_params(params_file)
    per_stage = stage_parameters(params, notebooks_dir, where=str(params_file))
    hashes = stage_hashes(per_stage, notebooks_dir)
    selected = _selected(stages)
    address = _ray_address(params, address)
    workers = stage_workers(per_stage, selected)
    run_dir = Path(out or params.get("run_dir") or f"runs/{params.get('preset', 'custom')}").resolve()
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
            report = _run_stages(run_dir, selected, per_stage, hashes, notebooks_dir, force, progress, log,
                                 overlap=bool(address or workers > 1))
        finally:
            jobs.shutdown()
        if params.get("publish"):
            dest = Path(params.get("publish_dir") or REPO / "figures")
            missing = [stage for stage in STAGES if not stage_complete(run_dir, stage, hashes[stage])]
            if missing:  # a part of a run would mix its figures with those of the run published before
                log(f"not published to {dest}: stages {', '.join(missing)} are not complete")
            else:
                log(f"published {publish(run_dir, dest)} files to {dest}")
        _write_timings(run_dir)
    return report


def _run_stages(run_dir, selected, per_stage, hashes, notebooks_dir, force, progress, log, overlap=False) -> dict:
    """Run the selected stages: one after another, or with ``overlap`` (the jobs run on Ray) each as
    soon as the stages it reads are done, or, for those in ``BESIDE``, have started (its jobs then
    wait for their own agents), so that the stages share the cluster's slots and no slot idles
    through a stage's last jobs (Scratch beside training, reach jobs beside the last Scratch agents)."""
    from tqdm.auto import tqdm

    from ohpl import progress as study_progress
    from ohpl import stage_overlap
    from ohpl.manifest import write_json

    run = partial(_run_stage, run_dir, per_stage, hashes, Path(notebooks_dir).resolve(), force, log)
    bar = tqdm(total=len(selected), desc="study", unit="stage", disable=not progress, file=sys.stderr)
    with bar, study_progress.shown(Path(run_dir) / MARKERS / "progress", bar):  # the stages' jobs, done/total
        if not overlap:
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
                write_json(stage_overlap.running_path(run_dir, s), {"started": started})
        try:
            report = stage_overlap.run_overlapped(run, selected, {s: [d for d in reads[s] if d not in beside[s]]
                                                                  for s in selected}, beside, run_dir, bar)
        finally:
            for s in selected:
                stage_overlap.running_path(run_dir, s).unlink(missing_ok=True)
    return {s: report[s] for s in selected}


def _run_stage(run_dir, per_stage, hashes, notebooks_dir, force, log, stage, overlap=False) -> dict:
    import papermill

    from ohpl import stage_overlap
    from ohpl.manifest import write_json

    notebook = Path(notebooks_dir) / f"{STAGES[stage]}.ipynb"
    executed = run_dir / "notebooks" / notebook.name
    if not force and stage_complete(run_dir, stage, hashes[stage]):
        log(f"{stage}: outputs complete for these parameters, skipped")
        return {"status": "skipped", "wall_s": 0.0, "notebook": str(executed)}
    marker_path(run_dir, stage).unlink(missing_ok=True)
    declared = notebook_parameters(notebook)
    parameters = {k: v for k, v in {**per_stage[stage], "run_dir": str(run_dir), "progress": False}.items()
                  if k in declared}
    kernel = {"kernel_manager_class": stage_overlap.tracked_kernel()} if overlap else {"cwd": str(run_dir)}
    t0 = time.perf_counter()
    try:
        papermill.execute_notebook(str(notebook), str(executed), parameters=parameters, kernel_name=KERNEL,
                                   progress_bar=False, **kernel)
    except Exception as err:  # papermill raises PapermillExecutionError, or kernel errors
        raise _failure(err, stage, executed) from None
    finally:
        stage_overlap.forget_kernel()
        stage_overlap.running_path(run_dir, stage).unlink(missing_ok=True)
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
                          f"ohpl.study.finish_stage)")
    return json.loads(path.read_text())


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
