"""``ohpl export``: an agent's Q-network as ONNX, base and full (the filter through its reference
path), against PyTorch on 100 states (needs the onnx extra, which CI installs)."""

import re
from pathlib import Path

import pytest
from test_cli import assert_one_line_error, ohpl

pytest.importorskip("onnxruntime")
pytest.importorskip("onnxscript")

AGENTS = Path(__file__).resolve().parents[1] / "results" / "paper" / "train"


def test_export_base_through_the_api(tmp_path):
    from ohpl.proxy.export import export_onnx, parity

    res = export_onnx(AGENTS / "mug_base_s0.pt", tmp_path / "base.onnx")
    assert res["arch"] == "base" and (tmp_path / "base.onnx").stat().st_size > 1_000_000
    assert parity(AGENTS / "mug_base_s0.pt", tmp_path / "base.onnx") <= 1e-4


@pytest.mark.slow
def test_export_full_with_the_filter_through_the_cli(tmp_path):
    import onnx

    out = tmp_path / "policy.onnx"
    res = ohpl("export", "--agent", AGENTS / "mug_full_s0.pt", "--onnx", out)
    assert res.returncode == 0 and res.stderr == "", res.stderr
    diff = float(re.search(r"max \|ONNX - PyTorch\| (\S+) on 100 states", res.stdout).group(1))
    assert diff <= 1e-4 and "arch full" in res.stdout
    meta = {p.key: p.value for p in onnx.load(out).metadata_props}
    assert meta["ohpl_arch"] == "full" and meta["ohpl_actions"].split(",")[4] == "move_forward"
    ops = {n.op_type for n in onnx.load(out).graph.node}
    assert "Sigmoid" in ops and not [op for op in ops if op.startswith("ohpl")]  # the filter, as plain ops


@pytest.mark.slow
def test_export_refuses_bad_paths(tmp_path):
    assert_one_line_error(ohpl("export", "--agent", tmp_path / "none.pt", "--onnx", tmp_path / "p.onnx"), "not found")
    assert_one_line_error(ohpl("export", "--agent", AGENTS / "mug_base_s0.pt", "--onnx", tmp_path / "p.txt"),
                          "must name a .onnx file")
