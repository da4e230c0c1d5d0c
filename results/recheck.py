"""A run's committed evaluations, recomputed by the code of this checkout and compared.

    python results/recheck.py                              # results/paper, offset 0.12 m
    python results/recheck.py --sweep speed --value 0.04   # into results/recheck/speed_0.04_<blas>.csv

The sample is fixed before anything is recomputed: one sweep job (27 runs) of every seed-0 agent
whose file is present (the reference agents kept in git). Each job is the study's own
(``ohpl.study.stages.sweeps.sweep_runs``), run in a scratch run folder that sees the run's agents and none of
its cached runs; its runs file and cache key are then compared with the committed ones. Writes
one row a job to ``--out`` (default ``results/recheck/<sweep>_<value>_<blas>.csv``) and exits 1 when
any job differs. Run from the repository root.

Each row names the CPU's x86-64 level and the OpenBLAS kernels numpy ran: OpenBLAS picks them by
CPU, and a few of its small products round the last bit of a final distance differently from one
kernel family to another (``OPENBLAS_CORETYPE=Haswell`` runs the AVX2 kernels on an AVX-512 CPU).
"""

from __future__ import annotations

import argparse
import ctypes
import functools
import json
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from ohpl.proxy import fused_filter
from ohpl.study import sweeps
from ohpl.provenance.manifest import atomic_write
from ohpl.provenance.layout import object_label

HERE = Path(__file__).resolve().parent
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


def sample(run_dir: Path) -> list[tuple[str, str, str]]:
    """(method, arch, object) of every seed-0 agent file in the run."""
    found = []
    for method, folder in (("ohpl", "train"), ("scratch", "scratch")):
        for path in sorted((run_dir / folder).glob("*_s0.pt")):
            label, arch = path.name[: -len("_s0.pt")].rsplit("_", 1)
            found.append((method, arch, label))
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


def recheck(run_dir: Path, sweep: str, value: float) -> pd.DataFrame:
    rows = []
    with tempfile.TemporaryDirectory(prefix="ohpl-recheck-") as tmp:
        scratch_run = Path(tmp)
        for folder in ("train", "scratch"):
            (scratch_run / folder).symlink_to((run_dir / folder).resolve())
        for method, arch, obj in tqdm(sample(run_dir), desc=f"{sweep} {value:g}", unit="job"):
            name = f"{sweep}_{value:g}_{method}_{arch}_{object_label(obj)}_s0"
            committed = run_dir / "sweeps" / "runs" / f"{name}.csv"
            key = json.loads(committed.with_suffix(".key.json").read_text())
            values = {"offsets": [value], "speeds": []} if sweep == "offset" else {"offsets": [], "speeds": [value]}
            sweeps.sweep_runs(scratch_run, [obj], [arch], [method], [0], [0], trials=key["trials"],
                              eval_seed=key["seed"], renderer=key["renderer"], robot_urdf=key["robot_urdf"],
                              t_max=key["t_max"], **values)
            fresh = scratch_run / "sweeps" / "runs" / f"{name}.csv"
            rows.append(compare(name, committed, fresh, key))
    return pd.DataFrame(rows)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, default=HERE / "paper")
    parser.add_argument("--sweep", choices=list(sweeps.SWEEPS), default="offset")
    parser.add_argument("--value", type=float, default=0.12)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    args.out = args.out or HERE / "recheck" / f"{args.sweep}_{args.value:g}_{blas_core().lower()}.csv"
    table = recheck(args.run, args.sweep, args.value)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(args.out, lambda tmp: table.to_csv(tmp, index=False))
    same = int(table["same_file"].sum())
    print(table.to_string(index=False))
    print(f"{same} of {len(table)} jobs recomputed byte for byte; {int(table['runs_differing'].sum())} of "
          f"{int(table['runs'].sum())} runs differ ({args.out})")
    return 0 if same == len(table) else 1


if __name__ == "__main__":
    sys.exit(main())
