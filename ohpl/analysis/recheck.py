"""A run's committed sweep runs, recomputed by the code of this checkout and compared (what ``ohpl
recheck`` writes).

The sample is fixed before anything is recomputed: one sweep job (27 runs) of every seed-0 agent
whose file is present (the reference agents kept in git). Each job is recomputed by the study's own
code (a ``recompute`` the caller passes: the analysis never runs the study) in a scratch run
folder that sees the run's agents and none of its cached runs; its runs file and cache key are then
compared with the committed ones.

Each row names the CPU's x86-64 level and the OpenBLAS kernels numpy ran: OpenBLAS picks them by
CPU, and a few of its small products round the last bit of a final distance differently from one
kernel family to another (``OPENBLAS_CORETYPE=Haswell`` runs the AVX2 kernels on an AVX-512 CPU).
"""

from __future__ import annotations

import ctypes
import functools
import json
import platform
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from ohpl.provenance.layout import METHODS, agent_stage, parse_agent_name, sweep_runs_path
from ohpl.proxy import fused_filter

COLUMNS = ["success", "steps", "distance"]


@functools.cache
def cpu_level() -> str:
    """This CPU's best x86-64 level (``x86-64-v4``: AVX-512, ``x86-64-v3``: AVX2), else its machine name."""
    return fused_filter.marches()[0] or platform.machine()


@functools.cache
def blas_core() -> str:
    """The OpenBLAS kernel family numpy runs here (its bundled library's name for it), or "unknown"."""
    libs = sorted(Path(np.__file__).parent.with_name("numpy.libs").glob("libscipy_openblas*.so"))
    try:
        name = ctypes.CDLL(str(libs[0])).scipy_openblas_get_corename64_
    except (IndexError, OSError, AttributeError):
        return "unknown"
    name.restype = ctypes.c_char_p
    return name().decode()


def sample(run_dir) -> list[tuple[str, str, str, int]]:
    """(method, arch, object, seed) of every seed-0 agent file in the run."""
    found = []
    for method in METHODS:
        for path in sorted((Path(run_dir) / agent_stage(method)).glob("*_s0.pt")):
            name = parse_agent_name(path.name)
            if name:
                found.append((method, name["arch"], name["object"], 0))
    return found


def compare(name: str, committed: Path, fresh: Path, key: dict) -> dict:
    """One job's committed runs against its fresh ones: same key, same bytes, and how many runs differ
    (in success, in steps; the largest gap in final distance)."""
    old, new = pd.read_csv(committed), pd.read_csv(fresh)
    if list(old[["light", "start", "trial"]].itertuples(index=False)) != list(
            new[["light", "start", "trial"]].itertuples(index=False)):
        raise ValueError(f"{name}: the fresh runs are not the committed grid")
    return {"job": name, "runs": len(new), "same_key": json.loads(fresh.with_suffix(".key.json").read_text()) == key,
            "same_file": committed.read_bytes() == fresh.read_bytes(),
            "runs_differing": int((old[COLUMNS] != new[COLUMNS]).any(axis=1).sum()),
            "success_differing": int((old["success"] != new["success"]).sum()),
            "steps_differing": int((old["steps"] != new["steps"]).sum()),
            "distance_max_gap": float((old["distance"] - new["distance"]).abs().max()),
            "success_committed": int(old["success"].sum()), "success_now": int(new["success"].sum()),
            "renderer": ",".join(sorted(set(new["renderer"]))), "cpu": cpu_level(), "blas": blas_core()}


def recheck(run_dir, sweep: str, value: float, recompute, progress=iter) -> pd.DataFrame:
    """One row a job of ``sample(run_dir)`` at ``value`` of ``sweep``: ``recompute(scratch_run, model,
    sweep, value, key)`` writes the job's runs into ``scratch_run`` by the key its committed runs
    were cached under; ``progress`` wraps the jobs (a tqdm bar, say)."""
    run_dir, rows = Path(run_dir), []
    with tempfile.TemporaryDirectory(prefix="ohpl-recheck-") as tmp:
        scratch_run = Path(tmp)
        for folder in METHODS.values():
            (scratch_run / folder).symlink_to((run_dir / folder).resolve())
        for model in progress(sample(run_dir)):
            committed = sweep_runs_path(run_dir, sweep, value, model)
            if not committed.is_file():
                raise ValueError(f"{committed} is missing: the run has no {sweep} {value:g} job of {model}")
            key = json.loads(committed.with_suffix(".key.json").read_text())
            recompute(scratch_run, model, sweep, value, key)
            rows.append(compare(committed.stem, committed, sweep_runs_path(scratch_run, sweep, value, model), key))
    return pd.DataFrame(rows)
