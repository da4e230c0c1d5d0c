"""A run's committed evaluations, recomputed by the code of this checkout and compared.

    python results/recheck.py                              # results/paper, offset 0.12 m
    python results/recheck.py --sweep speed --value 0.04   # into results/recheck/speed_0.04.csv

The sample is fixed before anything is recomputed: one sweep job (27 runs) of every seed-0 agent
whose file is present (the reference agents kept in git). Each job is the study's own
(``ohpl.sweeps.sweep_runs``), run in a scratch run folder that sees the run's agents and none of
its cached runs; its runs file and cache key are then compared with the committed ones. Writes
one row a job to ``--out`` (default ``results/recheck/<sweep>_<value>.csv``) and exits 1 when any
job differs. Run from the repository root.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import pandas as pd
from tqdm import tqdm

from ohpl import sweeps
from ohpl.manifest import atomic_write
from ohpl.objects import object_label

HERE = Path(__file__).resolve().parent
COLUMNS = ["success", "steps", "distance"]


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
            "renderer": ",".join(sorted(set(new["renderer"])))}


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
    args.out = args.out or HERE / "recheck" / f"{args.sweep}_{args.value:g}.csv"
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
