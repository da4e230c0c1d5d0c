"""The optional groups of ``ohpl bench``: their keys and their guards (no timing assertions)."""

import builtins
import json

import pytest

from ohpl import bench
from test_cli import assert_one_line_error, ohpl


def test_busy_core_process_is_killed_after_the_block():
    with bench.busy_core(limit_s=30) as proc:
        assert proc.poll() is None  # spinning
    assert proc.poll() is not None


def test_busy_core_is_killed_when_the_block_raises():
    with pytest.raises(RuntimeError):
        with bench.busy_core(limit_s=30) as proc:
            raise RuntimeError("interrupted")
    assert proc.poll() is not None


@pytest.mark.slow
def test_beside_load_keys(ycb_dir):
    figures = bench.beside_load(rounds=1, seconds=0.05)
    for name in ("update_ms_base", "update_ms_full", "reach_episode_s"):
        for kind in ("quiet", "busy", "slowdown"):
            assert figures[f"beside_load_{name}_{kind}"] > 0, (name, kind)


def test_cli_passes_the_optional_groups(monkeypatch, capsys):
    from ohpl.cli import main

    seen = {}
    monkeypatch.setattr(bench, "bench", lambda **kw: seen.update(kw) or {"loadavg": 1.0})
    assert main(["bench", "--json", "--no-robot", "--beside-load", "--parts"]) == 0
    assert seen == {"robot": False, "beside": True, "parts": True, "peer": None, "peer_episodes": 200}
    assert json.loads(capsys.readouterr().out) == {"loadavg": 1.0}


@pytest.mark.slow
def test_scratch_step_parts(ycb_dir):
    from ohpl.robot.bench import step_parts
    from ohpl.robot.env import ReachEnv

    env = ReachEnv("mug")
    try:
        parts = step_parts(env, n=2)
    finally:
        env.close()
    for key in ("scratch_ik_ms", "scratch_render_ms", "scratch_observation_ms", "scratch_render_84_ms",
                "scratch_env_step_ms"):
        assert parts[key] > 0, key
    assert parts["scratch_ik_solves_per_move"] >= 1


@pytest.mark.slow
def test_small_render_difference_covers_every_start_and_light(ycb_dir):
    from ohpl.robot.bench import small_render_difference

    d = small_render_difference(["mug"])
    assert d["small_render_views"] == 27  # 9 starts x 3 lights
    assert 0 <= d["small_render_mean"] <= d["small_render_max"] <= 255
    assert 0 <= d["small_render_identical_share"] <= 1
    assert d["small_render_mug_max"] == d["small_render_max"]


def test_peer_needs_its_library(monkeypatch):
    from ohpl.proxy import peer

    real_import = builtins.__import__

    def no_sb3(name, *args, **kw):
        if name.startswith("stable_baselines3"):
            raise ImportError(name)
        return real_import(name, *args, **kw)

    monkeypatch.setattr(builtins, "__import__", no_sb3)
    with pytest.raises(ValueError, match=r"needs stable-baselines3, which is not installed: pip install"):
        peer.check_peer("sb3")


@pytest.mark.slow
def test_peer_cli_guards():
    assert_one_line_error(ohpl("bench", "--peer", "rllib"), "unknown peer 'rllib'; valid: sb3")
    assert_one_line_error(ohpl("bench", "--peer", "sb3", "--peer-episodes", "0"), "--peer-episodes")
    code = "import sys; sys.modules['stable_baselines3'] = None; from ohpl.cli import main; sys.exit(main(sys.argv[1:]))"
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-c", code, "bench", "--peer", "sb3"], capture_output=True, text=True)
    assert_one_line_error(res, "pip install 'stable-baselines3==")


def test_peer_comparison_keys():
    pytest.importorskip("stable_baselines3")
    from ohpl.proxy.peer import compare

    figures = compare("sb3", episodes=2, trials=2)
    assert figures["peer_steps"] >= 2
    for key in ("peer_ohpl_s_per_1k_steps", "peer_sb3_s_per_1k_steps", "peer_sb3_over_ohpl_time"):
        assert figures[key] > 0, key
    assert 0 <= figures["peer_ohpl_success"] <= 1 and 0 <= figures["peer_sb3_success"] <= 1


def test_filter_parts_report_time_and_gflops_beside_the_base_convs():
    from ohpl.bench import filter_parts

    out = filter_parts(batch=2, seconds=0.01)
    for name in ("filter_forward", "filter_forward_backward", "base_convs_forward", "base_convs_forward_backward"):
        assert out[f"{name}_ms"] > 0 and out[f"{name}_gflops"] > 0, name
    assert out["matmul_512_gflops"] > 0


def test_bench_reports_the_fallback_beside_the_default(monkeypatch):
    monkeypatch.setattr(bench, "env_steps_per_s", lambda: 1.0)
    times = {"update_ms_base": [10.0, 40.0, 20.0], "update_ms_full_numba": [30.0, 50.0, 60.0]}
    monkeypatch.setattr(bench, "update_rounds", lambda variants, rounds: {
        name: times.get(name, [25.0, 45.0, 50.0]) for name in variants})
    monkeypatch.setattr(bench, "act_ms", lambda arch: 1.0)
    monkeypatch.setattr(bench, "filter_parts", lambda: {})
    out = bench.bench(robot=False)
    assert out["fallback_impl"] == "numba"
    assert out["update_ms_full_fallback"] == out["update_ms_full_numba"] == 50.0
    # the median over rounds of each round's ratio (3, 1.25, 3), not the ratio of the medians (2.5)
    assert out["fallback_over_base"] == pytest.approx(3.0)
    assert out["full_over_base"] == pytest.approx(2.5 if out["filter_impl"] == "fused" else 3.0)
