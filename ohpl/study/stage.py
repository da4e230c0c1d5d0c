"""A stage of the study, as it declares itself, and what every stage's notebook calls.

A stage is one module in ``ohpl/study/stages/`` that defines ``STAGE = Stage(...)``: its name, its
notebook (whose ``parameters`` cell declares its parameters and their defaults), the stages whose
outputs it reads, those of them it may run beside, and a check of its parameters' values. The
runner finds the declarations (``ohpl.study.stages.declared``) and names no stage: adding a stage
is one module and one notebook.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ohpl.provenance.layout import stage_dir
from ohpl.provenance.manifest import provenance, write_json
from ohpl.proxy.agent_files import agent_sha256, record_path
from ohpl.robot.objects import default_objects, object_set
from ohpl.study.notebooks import FOLDER as NOTEBOOKS
from ohpl.study.notebooks import notebook_defaults, notebook_parameters

REPO = NOTEBOOKS.parent


@dataclass(frozen=True)
class Stage:
    """One stage: ``notebook`` is the stem of its notebook in ``notebooks/``; ``reads`` the stages
    whose outputs it reads; ``beside`` those of them it may start beside (each of its jobs waits for
    its own agent, ``ohpl.study.overlap``); ``check(values)`` raises ValueError for a bad value of its
    parameters, before any stage runs; ``code``: its parameters that name code to run (a params
    file that sets one otherwise than the notebook's default needs ``--allow-code``)."""

    name: str
    notebook: str
    reads: tuple[str, ...] = ()
    beside: tuple[str, ...] = ()
    check: Callable[[dict], None] | None = None
    code: tuple[str, ...] = ()

    def parameters(self, notebooks_dir=None) -> dict:
        """Its parameters and their defaults (as source text), from its notebook's ``parameters`` cell."""
        return notebook_parameters(Path(notebooks_dir or NOTEBOOKS) / f"{self.notebook}.ipynb")

    def defaults(self, notebooks_dir=None) -> dict:
        """Its parameters' default values (``ohpl.study.notebooks.notebook_defaults``)."""
        return notebook_defaults(Path(notebooks_dir or NOTEBOOKS) / f"{self.notebook}.ipynb")

    def recorded(self, namespace: dict, **resolved) -> dict:
        """The parameters its manifest records: every one its notebook's ``parameters`` cell
        declares (but where the run goes and whether bars show), valued from ``namespace`` (the
        notebook's ``globals()``), then the ``resolved`` ones (the objects resolved, the conditions
        made of them) over them."""
        names = self.parameters()
        return {**{k: namespace[k] for k in names if k not in ("run_dir", "progress")}, **resolved}


def resolve_run_dir(run_dir) -> Path:
    """``run_dir`` as given when absolute, else against the repository root (not the notebook's
    folder), so a notebook opened by hand writes where the study would."""
    path = Path(run_dir)
    return path if path.is_absolute() else REPO / path


def resolve_objects(objects=None) -> list[str]:
    """``None``: every available object; an integer N: the first N; else the list as given."""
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
    raise FileNotFoundError(f"{path} is missing: run the {stage} stage first")


def require_agent(path, stage: str) -> Path:
    """An agent of an earlier stage: its file, or its record (``ohpl.proxy.agent_files``) where the
    weights are elsewhere; else ``require``'s error."""
    return Path(path) if record_path(path).is_file() else require(path, stage)


def finish_stage(run_dir, stage, params: dict, outputs, renderer=None) -> Path:
    """Write ``<run_dir>/<stage>/manifest.json``: provenance, the outputs (relative to run_dir) and the
    SHA-256 of every agent file among them."""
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
    old = json.loads(path.read_text()) if path.is_file() else {}
    if old.get("params") != manifest["params"]:
        return
    differ = sorted(o for o, digest in manifest["weights_sha256"].items()
                    if old.get("weights_sha256", {}).get(o, digest) != digest)
    if differ:
        warnings.warn(f"{len(differ)} agent file(s) differ from those recorded in {path} for the same parameters "
                      f"(other code, thread count or machine?): {', '.join(differ[:5])}", stacklevel=3)
