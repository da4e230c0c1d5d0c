import json
import os
import subprocess
import sys
import warnings

import pytest
import torch

from ohpl import threads


def run_python(code):
    """``code`` in a fresh interpreter whose environment sets no OpenMP variable."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("OMP_")}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)


def test_default_is_one_thread_and_the_environment_overrides(monkeypatch):
    monkeypatch.delenv(threads.ENV, raising=False)
    assert threads.configured() == 1
    monkeypatch.setenv(threads.ENV, "3")
    assert threads.configured() == 3
    assert threads.configured(2) == 2  # an explicit count wins over the environment


@pytest.mark.parametrize("value", ["0", "-2", "two", "1.5", ""])
def test_bad_environment_values_are_refused(monkeypatch, value):
    monkeypatch.setenv(threads.ENV, value)
    with pytest.raises(ValueError, match=r"\$OHPL_THREADS must be a positive integer"):
        threads.configured()


@pytest.mark.parametrize("value", [0, -1, 1.5, True, "x", [2]])
def test_bad_arguments_are_refused(value):
    with pytest.raises(ValueError, match="threads must be a positive integer"):
        threads.configured(value)


def test_apply_sets_the_libraries_counts(monkeypatch):
    import cv2

    before = torch.get_num_threads(), cv2.getNumThreads()
    try:
        for n in (2, 1):
            with warnings.catch_warnings():  # this process imported PyTorch first
                warnings.simplefilter("ignore")
                assert threads.apply(n) == n
            assert torch.get_num_threads() == n
            assert cv2.getNumThreads() == n
        assert os.environ["LP_NUM_THREADS"] == os.environ["OMP_NUM_THREADS"] == "1"
        assert os.environ["OMP_WAIT_POLICY"]
    finally:
        torch.set_num_threads(before[0])
        cv2.setNumThreads(before[1])


def test_wait_policy_is_set_before_torch_starts():
    res = run_python("import sys, os; import ohpl.cli\n"
                     "ohpl.cli.threads.set_wait_policy(); print('torch' in sys.modules, os.environ['OMP_WAIT_POLICY'])")
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["False", "PASSIVE"]
    res = run_python("import torch, warnings; from ohpl import threads\nwarnings.simplefilter('error')\n"
                     "try:\n    threads.apply(2)\nexcept UserWarning as w:\n    print('warned', w)")
    assert res.stdout.startswith("warned PyTorch was imported before OMP_WAIT_POLICY"), res.stdout + res.stderr


def test_cli_threads_option_and_bad_values():
    from test_cli import assert_one_line_error, ohpl

    res = ohpl("bench", "--no-robot", "--threads", "0")
    assert_one_line_error(res, "threads must be a positive integer")
    assert_one_line_error(ohpl("bench", "--no-robot", env={**os.environ, threads.ENV: "many"}),
                          "$OHPL_THREADS must be a positive integer")


@pytest.mark.slow
def test_import_ohpl_applies_the_policy_and_records_it():
    env = {k: v for k, v in os.environ.items() if not k.startswith("OMP_") and k != threads.ENV}
    code = ("import ohpl, torch, cv2\nfrom ohpl.provenance import manifest\n"
            "print(torch.get_num_threads(), cv2.getNumThreads(), manifest.provenance()['thread_policy'])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.stdout.split(" ", 2)[:2] == ["1", "1"], out.stdout + out.stderr
    assert "'source': 'default', 'by': 'import ohpl'" in out.stdout
    code = "import torch, ohpl\nprint(torch.get_num_threads())"  # PyTorch imported first: set at the import
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**env, threads.ENV: "2"}).stdout.strip() == "2"


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two cores: the busy process holds one")
def test_after_import_ohpl_an_update_beside_a_busy_process_stays_within_twice_its_quiet_time():
    env = {k: v for k, v in os.environ.items() if not k.startswith("OMP_") and k != threads.ENV}
    code = ("import json, ohpl, torch\nfrom ohpl import bench\n"
            "print(json.dumps({'threads': torch.get_num_threads(), **bench.beside_load(rounds=3, seconds=0.3, "
            "robot=False)}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    res = json.loads(out.stdout.splitlines()[-1])
    assert res["threads"] == 1
    for arch in ("base", "full"):
        assert res[f"beside_load_update_ms_{arch}_slowdown"] <= 2.0, res
