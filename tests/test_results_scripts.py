"""The scripts under results/ that recompute the committed numbers."""

import importlib.util
import os
import platform
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

RESULTS = Path(__file__).resolve().parent.parent / "results"


def load(name: str):
    spec = importlib.util.spec_from_file_location(name, RESULTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def write_history(path: Path, successes: list[int]) -> None:
    pd.DataFrame({"episode": range(len(successes)), "steps": 50, "success": successes,
                  "wall_s": [1.0 + i for i in range(len(successes))]}).to_csv(path, index=False)


def test_scratch_curves_read_only_the_histories_of_finished_agents(tmp_path, capsys):
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    write_history(scratch / "mug_base_s0.history.csv", [1] * 100)
    (scratch / "mug_base_s0.pt").write_bytes(b"weights")
    write_history(scratch / "mug_base_s1.history.csv", [0] * 50 + [1] * 50)
    (scratch / "mug_base_s1.record.json").write_text("{}")
    write_history(scratch / "mug_full_s1.history.csv", [0] * 100)  # its agent's file and record are gone
    write_history(scratch / "mug_full_s2.partial.history.csv", [0] * 10)
    load("paper_numbers").scratch_curves(tmp_path)
    out = capsys.readouterr().out
    assert "2 agents (1 histories without an agent file or record left out)" in out
    assert "successes per 100 episodes, min-max over agents: 50-100" in out
    assert "base: 2 agents" in out and "full" not in out


@pytest.mark.skipif(platform.machine() != "x86_64", reason="OpenBLAS kernel names are x86-64's here")
def test_recheck_names_the_blas_kernels_numpy_runs():
    code = f"import sys; sys.path.insert(0, {str(RESULTS)!r}); import recheck; print(recheck.blas_core())"
    forced = subprocess.run([sys.executable, "-c", code], env={**os.environ, "OPENBLAS_CORETYPE": "Haswell"},
                            capture_output=True, text=True, check=True).stdout.strip()
    assert forced == "Haswell"
    assert load("recheck").cpu_level() in ("x86-64-v4", "x86-64-v3", "x86_64")
