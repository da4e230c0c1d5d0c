"""The study's jobs on a Ray cluster of two nodes, both on 127.0.0.1, each with its own temp folder:
the same runs as the same study run in one process, and a study that survives losing a node.

Each test starts its cluster with ``ray start`` and stops every process of it (found by its temp
folders, with their descendants) when it ends, whatever happens, and checks that none outlives it."""

import os
import secrets
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd
import pytest
import yaml

from ohpl.study import jobs, runner

pytestmark = pytest.mark.slow


@pytest.fixture
def cluster(monkeypatch):
    """A head (1 CPU) and a worker node (1 CPU) on 127.0.0.1 with a token of their own."""
    monkeypatch.setenv("RAY_AUTH_MODE", "token")
    monkeypatch.setenv("RAY_AUTH_TOKEN", secrets.token_hex(32))
    monkeypatch.setenv(jobs.LOOPBACK, "0")  # this process and its kernels drive a loopback cluster
    monkeypatch.delenv(jobs.ADDRESS_ENV, raising=False)
    temps = [tempfile.mkdtemp(prefix="ohpl-rayt-h"), tempfile.mkdtemp(prefix="ohpl-rayt-w")]
    port = jobs._free_ports(1)[0]
    address = f"127.0.0.1:{port}"
    try:
        subprocess.run(jobs.node_command(temps[0], 1, head_port=port), check=True, capture_output=True, timeout=180)
        subprocess.run(jobs.node_command(temps[1], 1, address=address), check=True, capture_output=True, timeout=180)
        started = {pid for temp in temps for pid in jobs.node_pids(temp)}
        yield {"address": address, "worker_temp": temps[1], "temps": temps}
    finally:
        for temp in reversed(temps):
            jobs.kill_node(temp)
        jobs.shutdown()
    end = time.monotonic() + 10
    while running(started) and time.monotonic() < end:
        time.sleep(0.5)
    assert not running(started), f"processes of the cluster outlive it: {running(started)}"  # its agents too


def running(pids) -> list[int]:
    """Those of ``pids`` still running (not exited, not zombies)."""
    import psutil

    alive = []
    for pid in pids:
        try:
            if psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
                alive.append(pid)
        except psutil.NoSuchProcess:
            continue
    return alive


def listening(pids) -> set[str]:
    """The local addresses that processes ``pids`` listen on (TCP)."""
    import psutil

    found = set()
    for pid in pids:
        try:
            found |= {c.laddr.ip for c in psutil.Process(pid).net_connections("inet") if c.status == psutil.CONN_LISTEN}
        except psutil.Error:  # gone since
            continue
    return found


LOOPBACK_ADDRESSES = {"127.0.0.1", "::ffff:127.0.0.1"}


def _params(path: Path, run_dir: Path, workers: int, episodes: int = 3) -> Path:
    params = {
        "preset": "ray", "run_dir": str(run_dir), "objects": ["mug"], "archs": ["base"], "seeds": [0, 1],
        "stages": {
            "capture": {"fig7_objects": 1},
            "train": {"episodes": episodes, "eval_trials": 2, "workers": workers,
                      "train_config": {"learning_starts": 40, "checkpoint_every": 1}},
            "static_reach": {"methods": ["ohpl"], "trials": 1, "t_max": 2, "workers": workers},
        },
    }
    path.write_text(yaml.safe_dump(params))
    return path


STAGES = ["capture", "train", "static_reach"]


def test_a_study_on_a_two_node_cluster_gives_the_local_runs(cluster, tmp_path):
    local = runner.run_study(_params(tmp_path / "local.yaml", tmp_path / "local", 1), STAGES, progress=False,
                             log=lambda m: None)
    assert set(local) == set(STAGES)
    remote = runner.run_study(_params(tmp_path / "ray.yaml", tmp_path / "ray", 2), STAGES, progress=False,
                              address=cluster["address"], log=lambda m: None)
    assert all(r["status"] == "ran" for r in remote.values())
    a, b = (pd.read_csv(tmp_path / d / "static_reach" / "runs.csv") for d in ("local", "ray"))
    assert len(a) == 2 * 27 and sorted(set(a["seed"])) == [0, 1]
    pd.testing.assert_frame_equal(a, b)
    ips = listening([pid for temp in cluster["temps"] for pid in jobs.node_pids(temp)])
    assert ips and ips <= LOOPBACK_ADDRESSES, ips  # both nodes, their workers included


def test_the_cluster_a_study_starts_listens_on_loopback_only(monkeypatch):
    monkeypatch.delenv(jobs.ADDRESS_ENV, raising=False)
    monkeypatch.delenv(jobs.LOOPBACK, raising=False)
    try:
        jobs.connect(workers=1)
        assert jobs.run(abs, [-3]) == [3]  # in a worker of the cluster
        ips = listening(jobs.node_pids(jobs._LOCAL[1]) + [os.getpid()])
        assert ips and ips <= LOOPBACK_ADDRESSES, ips
    finally:
        jobs.shutdown()


def test_a_study_survives_losing_a_worker_node(cluster, tmp_path):
    run_dir = tmp_path / "run"
    params = _params(tmp_path / "p.yaml", run_dir, 2, episodes=12)
    runner.run_study(params, ["capture"], progress=False, address=cluster["address"], log=lambda m: None)
    partials = lambda: list((run_dir / "train").glob("*.partial.pt")) if (run_dir / "train").is_dir() else []
    import threading

    killed = []

    def kill_when_both_train():
        end = time.monotonic() + 300
        while len(partials()) < 2 and time.monotonic() < end:
            time.sleep(0.2)
        killed.append((len(partials()), jobs.kill_node(cluster["worker_temp"])))  # the node and its job, mid-training

    killer = threading.Thread(target=kill_when_both_train)
    killer.start()
    report = runner.run_study(params, ["train", "static_reach"], progress=False, address=cluster["address"],
                              log=lambda m: None)
    killer.join()
    assert killed[0][0] == 2 and killed[0][1] > 0  # both agents were training when the node went
    assert report["train"]["status"] == "ran"
    agents = sorted(p.name for p in (run_dir / "train").glob("*.pt"))
    assert agents == ["mug_base_s0.pt", "mug_base_s1.pt"]  # each once, no partial or stale file left
    runs = pd.read_csv(run_dir / "static_reach" / "runs.csv")
    assert len(runs) == 2 * 27 and not runs.duplicated(["seed", "light", "start", "trial"]).any()


def test_an_unreachable_address_or_a_cluster_without_cpus_is_one_line(tmp_path, monkeypatch):
    monkeypatch.delenv(jobs.ADDRESS_ENV, raising=False)
    params = _params(tmp_path / "p.yaml", tmp_path / "run", 2)
    port = jobs._free_ports(1)[0]
    start = time.monotonic()
    out = subprocess.run([str(Path(sys.executable).with_name("ohpl")), "study", "--params", str(params), "--address",
                          f"127.0.0.1:{port}"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and time.monotonic() - start < 60
    assert out.stderr.strip().count("\n") == 0 and f"127.0.0.1:{port}" in out.stderr, out.stderr
    with pytest.raises(ValueError, match="no node of the Ray cluster .* has the 4 CPU"):
        jobs.connect(workers=1)
        try:
            jobs.check_resources(4)
        finally:
            jobs.shutdown()
