"""The study's jobs on Ray: one task per agent to train or model to evaluate.

Every task asks for ``num_cpus`` slots and runs with a fixed thread count (``ohpl.threads``), so
the same seed gives the same agent on any node with the same count. ``connect(address)`` joins a
running cluster; with no address (and none in ``$OHPL_RAY_ADDRESS``) Ray starts on this machine
with ``workers`` slots, listening on 127.0.0.1 only, and a random token. Training job sets are
``defer``red: each of their jobs waits for a slot that has stayed free for ``GRACE_S``, so the
evaluations of the stages beside them (short jobs, which Ray queues) go first, and a finished agent
is evaluated before the next one trains (its weights may be kept out of git: its cached
evaluations are what a run resumed on another machine reuses). The cluster's address is exported in
``$OHPL_RAY_ADDRESS``, so the notebooks' kernels that the study starts join the same cluster.

Tasks write their outputs themselves, atomically, into the run folder: on several nodes that folder
must be shared (the same path on every node, e.g. NFS). A task whose worker or node dies is retried
(``RETRIES`` times) and resumes from its checkpoint; a task that raises is not retried, and its
error stops the run.
"""

from __future__ import annotations

import atexit
import ctypes
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import psutil
from tqdm.auto import tqdm

from ohpl import progress as study_progress
from ohpl.provenance.manifest import neutral_dir
from ohpl.threads import apply, configured

@dataclass(frozen=True)
class JobOptions:
    """How a stage runs its jobs: ``workers`` at once (Ray when more than 1), a progress bar or not,
    and the device its agents run on (cpu, cuda or auto)."""
    workers: int = 1
    progress: bool = False
    device: str = "cpu"


ADDRESS_ENV = "OHPL_RAY_ADDRESS"
RETRIES = 3
CONNECT_TIMEOUT_S = 15
POLL_S = 1.0  # how often waiting jobs are looked at again
GRACE_S = 3 * POLL_S  # how long a free slot stays free before a deferred job takes it
_LOCAL = None  # (the `ray start` process, its temp folder) of a cluster started here


# HTTP/2's client preface and an empty SETTINGS frame: a Ray cluster's GCS (a gRPC server) answers
# with a SETTINGS frame of its own; an HTTP/1 server, or anything else, does not
_H2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])
PROBE_TIMEOUT_S = 5


def _check_reachable(address: str) -> None:
    """A ValueError of one line, within ``CONNECT_TIMEOUT_S + PROBE_TIMEOUT_S``, unless a gRPC
    server (as a Ray cluster's GCS is) answers at ``address``: Ray itself would retry for minutes."""
    host, sep, port = str(address).rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"Ray address must be HOST:PORT, got {str(address)[:80]!r}")
    try:
        with socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S) as sock:
            sock.settimeout(PROBE_TIMEOUT_S)
            sock.sendall(_H2_PREFACE)
            head = b""
            while len(head) < 9:
                chunk = sock.recv(9 - len(head))
                if not chunk:
                    break
                head += chunk
    except socket.timeout:
        raise ValueError(f"cannot reach a Ray cluster at {address}: no answer") from None
    except (OSError, UnicodeError) as err:
        raise ValueError(f"cannot reach a Ray cluster at {address}: {getattr(err, 'strerror', None) or err}") from None
    if len(head) < 9 or head[3] != 4:  # frame type 4: SETTINGS
        raise ValueError(f"{address} is not a Ray cluster: the server there does not answer as Ray's GCS does")


def _free_ports(n: int) -> list[int]:
    socks = [socket.socket() for _ in range(n)]
    try:
        for sock in socks:
            sock.bind(("127.0.0.1", 0))
        return [sock.getsockname()[1] for sock in socks]
    finally:
        for sock in socks:
            sock.close()


NODE_PORTS = ("--dashboard-agent-listen-port", "--dashboard-agent-grpc-port", "--runtime-env-agent-port",
              "--metrics-export-port", "--node-manager-port", "--object-manager-port")


# Ray replaces 127.0.0.1 by this machine's network address, and its servers then listen on every
# interface (ray-project/ray#59110). With this switch off, as Ray has it on macOS, a head and its
# drivers keep 127.0.0.1 and listen on loopback only; a node joining such a head is started with
# the replacement off instead, since the switch also refuses joining nodes.
LOOPBACK = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
_JOIN_ON_LOOPBACK = ("import ray._private.services as s; s.resolve_ip_for_localhost = lambda host: host; "
                     "from ray.scripts.scripts import main; main()")


def node_command(temp: str, cpus: int, head_port: int | None = None, address: str | None = None) -> list[str]:
    """``ray start`` for a node on 127.0.0.1 only, with its own temp folder and every port fixed: a
    head listening on ``head_port``, or a node joining the head at ``address``. Drivers of such a
    cluster need ``$RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` (``connect`` then keeps them on loopback)."""
    args = ["start", "--disable-usage-stats", "--num-cpus", str(cpus), "--temp-dir", temp]
    if head_port:
        cmd = ["env", f"{LOOPBACK}=0", str(Path(sys.executable).with_name("ray")), *args, "--node-ip-address",
               "127.0.0.1", "--head", "--port", str(head_port), "--include-dashboard", "false"]
    else:  # its address is found from the head's, 127.0.0.1
        cmd = ["env", "-u", LOOPBACK, sys.executable, "-c", _JOIN_ON_LOOPBACK, *args, "--address", address]
    for name, port in zip(NODE_PORTS, _free_ports(len(NODE_PORTS))):
        cmd += [name, str(port)]
    return cmd


def start_local(workers: int, temp_dir: str | None = None, timeout_s: float = 180) -> str:
    """Start a one-node Ray cluster on 127.0.0.1 with ``workers`` CPU slots (``ray start --head
    --block`` in a process of its own, every port fixed: Ray's agents then need no port files, whose
    15 s wait fails on a busy machine); returns its address. ``stop_local`` stops it."""
    global _LOCAL
    if int(workers) < 1:
        raise ValueError(f"workers must be at least 1, got {workers!r}")
    temp = temp_dir or tempfile.mkdtemp(prefix="ohpl-ray-")
    gcs = _free_ports(1)[0]
    cmd = node_command(temp, int(workers), head_port=gcs) + ["--block"]
    # a token of its own: only processes given it (the study's driver and kernels) may join; they
    # stay on loopback, as the cluster does
    os.environ.update({"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(32), LOOPBACK: "0"})
    log = open(Path(temp) / "ray-start.log", "wb")
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True,
                            preexec_fn=_die_with_parent)
    _LOCAL = (proc, temp)
    atexit.register(stop_local)  # a notebook's kernel that started it stops it when it exits
    address = f"127.0.0.1:{gcs}"
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if proc.poll() is not None:
            stop_local()
            tail = (Path(temp) / "ray-start.log").read_text(errors="replace").strip().splitlines()[-1:]
            raise ValueError(f"Ray did not start on this machine: {tail[0] if tail else 'no output'}")
        try:
            socket.create_connection(("127.0.0.1", gcs), timeout=1).close()
            return address
        except OSError:
            time.sleep(0.5)
    stop_local()
    raise ValueError(f"Ray did not start on this machine within {timeout_s:.0f} s")


def _die_with_parent() -> None:
    """In the child: SIGTERM when the process that started it dies (a kernel killed on interrupt),
    which makes ``ray start --block`` stop its cluster."""
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def stop_local() -> None:
    """Stop the cluster ``start_local`` started: its ``ray start`` process, then whatever of its
    processes (found by its temp folder, and their descendants) outlives it."""
    global _LOCAL
    if _LOCAL is None:
        return
    proc, temp = _LOCAL
    _LOCAL = None
    for name in ("RAY_AUTH_MODE", "RAY_AUTH_TOKEN", LOOPBACK):
        os.environ.pop(name, None)
    found = node_pids(temp)
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            pass
    _kill(set(found) | set(node_pids(temp)))  # the descendants found before the raylet stopped
    shutil.rmtree(temp, ignore_errors=True)


def _pids_with(text: str) -> list[int]:
    """Processes whose command line contains ``text`` (Linux /proc)."""
    found = []
    for entry in Path("/proc").glob("[0-9]*"):
        try:
            if text.encode() in (entry / "cmdline").read_bytes() and int(entry.name) != os.getpid():
                found.append(int(entry.name))
        except OSError:
            continue
    return found


def node_pids(temp: str) -> list[int]:
    """The processes of the Ray node(s) with temp folder ``temp``: those whose command line names it
    and their descendants (the raylet's agents and workers rename themselves ``ray::...`` and name
    no folder; once the raylet is gone they are no longer found, so collect them before)."""
    found = set(_pids_with(temp))
    for pid in list(found):
        try:
            found.update(child.pid for child in psutil.Process(pid).children(recursive=True))
        except psutil.NoSuchProcess:
            continue
    found.discard(os.getpid())
    return sorted(found)


def kill_node(temp: str) -> int:
    """SIGKILL every process of the node(s) with temp folder ``temp``; returns how many there were."""
    return _kill(node_pids(temp))


def _kill(pids) -> int:
    """SIGKILL ``pids``; returns how many there were."""
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return len(pids)


def _reload_ray_config() -> None:
    """Ray reads RAY_AUTH_MODE and RAY_AUTH_TOKEN, and ``LOOPBACK``, once per process and caches the
    token: read them again, for a process that joins a second cluster."""
    from ray._private import ray_constants  # Ray loads only where jobs run on a cluster
    from ray._raylet import AuthenticationTokenLoader, Config

    Config.initialize("")
    AuthenticationTokenLoader.instance().reset_cache()
    ray_constants.ENABLE_RAY_CLUSTER = ray_constants.env_bool(LOOPBACK, not ray_constants.IS_WINDOWS_OR_OSX)


def connect(address: str | None = None, workers: int = 1) -> str:
    """Join the Ray cluster at ``address`` (else ``$OHPL_RAY_ADDRESS``), or start one here with
    ``workers`` CPU slots; returns the cluster's address."""
    import ray  # Ray loads only where jobs run on a cluster

    if ray.is_initialized():
        return os.environ.get(ADDRESS_ENV, "")
    address = address or os.environ.get(ADDRESS_ENV) or start_local(workers)
    _check_reachable(address)
    if Path("~/.ray/auth_token").expanduser().is_file() or os.environ.get("RAY_AUTH_TOKEN"):
        os.environ.setdefault("RAY_AUTH_MODE", "token")  # a cluster's token is at hand: present it
    _reload_ray_config()
    local = {"_node_ip_address": "127.0.0.1"} if address.rpartition(":")[0] in ("127.0.0.1", "localhost") else {}

    cwd = os.getcwd()
    os.chdir(neutral_dir())  # Ray puts its driver's working directory on its workers' sys.path
    try:
        _init(ray, address, local)
    finally:
        os.chdir(cwd)
    os.environ[ADDRESS_ENV] = address
    return address


def _init(ray, address: str, local: dict, register_s: float = 60) -> None:
    """``ray.init``, again while the cluster's GCS answers but its node is still registering (a
    cluster just started on a busy machine); any other failure is one ValueError line."""
    end = time.monotonic() + register_s
    while True:
        try:
            ray.init(address=address, log_to_driver=False, configure_logging=False, **local)
            return
        except (ConnectionError, TimeoutError, RuntimeError) as err:
            if "No node info found" in str(err.__cause__) and time.monotonic() < end:
                time.sleep(1)
                continue
            first = (str(err).strip().splitlines() or [type(err).__name__])[0]
            raise ValueError(f"cannot join the Ray cluster at {address}: {first[:200]}") from None


def shutdown() -> None:
    """Leave the cluster (and stop the one ``connect`` started here)."""
    import ray  # Ray loads only where jobs run on a cluster

    if ray.is_initialized():
        ray.shutdown()
    stop_local()
    os.environ.pop(ADDRESS_ENV, None)


def check_resources(num_cpus: float) -> None:
    """A ValueError unless a live node of the connected cluster has ``num_cpus`` CPUs."""
    import ray  # Ray loads only where jobs run on a cluster

    nodes = [n for n in ray.nodes() if n.get("Alive")]
    if not any(n.get("Resources", {}).get("CPU", 0) >= num_cpus for n in nodes):
        largest = max((n.get("Resources", {}).get("CPU", 0) for n in nodes), default=0)
        raise ValueError(f"no node of the Ray cluster at {os.environ.get(ADDRESS_ENV)} has the {num_cpus:g} CPU(s) "
                         f"a job needs (the largest has {largest:g})")


def _call(fn, job, threads: int):
    apply(threads)
    return fn(job)


def _slot_kept_free(num_cpus: float, since: list) -> bool:
    """For a deferred job set: whether a slot has been free for ``GRACE_S`` (``since[0]``: when it
    was first seen free, or None)."""
    import ray  # Ray loads only where jobs run on a cluster

    if ray.available_resources().get("CPU", 0) < num_cpus:
        since[0] = None
        return False
    now = time.monotonic()
    since[0] = since[0] or now
    if now - since[0] < GRACE_S:
        return False
    since[0] = None  # the next deferred job waits afresh, once Ray has counted this one
    return True


@dataclass(frozen=True)
class JobSet:
    """A set of jobs as it shows and paces itself: its bar's name and unit; ``ready(job)``: the job
    is submitted once true (polled every ``POLL_S``; it may raise to stop the run); ``defer(job)``:
    true for a job that waits for a slot that has stayed free for ``GRACE_S`` (other job sets go
    first); ``status(job)``: how far a submitted job is (a short text or None), shown beside the count."""

    desc: str = "jobs"
    unit: str = "job"
    ready: Callable | None = None
    defer: Callable | None = None
    status: Callable | None = None


def run(fn, jobs: list, job_set: JobSet = JobSet(), *, num_cpus: float = 1, threads: int = 1, progress=False,
        bar_file=None) -> list:
    """``fn(job)`` for every job as Ray tasks on the connected cluster, paced as ``job_set`` says;
    the results in the jobs' order. ``fn`` must pickle (a module-level function or a partial of one)."""
    import ray  # Ray loads only where jobs run on a cluster

    if not jobs:
        return []
    check_resources(num_cpus)
    env = {"OMP_NUM_THREADS": str(threads), "OMP_WAIT_POLICY": "PASSIVE", "LP_NUM_THREADS": str(threads),
           "PYTHONPATH": os.pathsep.join(p for p in sys.path if p and Path(p).is_dir())}  # the driver's code
    task = ray.remote(num_cpus=num_cpus, max_retries=RETRIES, runtime_env={"env_vars": env})(_call)
    refs, waiting, free_since = {}, list(range(len(jobs))), [None]
    results = [None] * len(jobs)
    desc, ready, defer = job_set.desc, job_set.ready, job_set.defer
    with tqdm(total=len(jobs), desc=desc, unit=job_set.unit, disable=not progress, file=bar_file) as bar:
        finished, pending, running = 0, [], ""
        study_progress.report(desc, finished, len(jobs))
        try:
            while pending or waiting:
                for i in [i for i in waiting if ready is None or ready(jobs[i])]:
                    if defer is not None and defer(jobs[i]) and not _slot_kept_free(num_cpus, free_since):
                        break
                    waiting.remove(i)
                    pending.append(ref := task.remote(fn, jobs[i], threads))
                    refs[ref] = i
                if not pending:
                    time.sleep(POLL_S)
                    continue
                done, pending = ray.wait(pending, num_returns=1, timeout=POLL_S)
                for ref in done:
                    results[refs[ref]] = _result(ref)
                    bar.update()
                    finished += 1  # not bar.n: a disabled bar does not count
                now = _running(job_set.status, [jobs[refs[ref]] for ref in pending])
                if done or now != running:
                    running = now
                    study_progress.report(desc, finished, len(jobs), running)
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
    return results


def _running(status, jobs: list) -> str:
    """The submitted jobs' ``status`` texts, joined (none without ``status``)."""
    if status is None:
        return ""
    return ", ".join(text for job in jobs if (text := status(job)))


def _result(ref):
    import ray  # Ray loads only where jobs run on a cluster
    from ray.exceptions import RayTaskError  # as above

    try:
        return ray.get(ref)
    except RayTaskError as err:  # the job's own exception, raised here as itself
        cause = err.as_instanceof_cause()
        raise (cause.cause if getattr(cause, "cause", None) is not None else cause) from None


def run_jobs(fn, jobs: list, workers: int = 1, job_set: JobSet = JobSet(), progress=False,
             threads: int | None = None) -> list:
    """``fn(job)`` for every job: in this process when ``workers == 1`` and no cluster is set,
    else as Ray tasks (``connect``, then ``run``), paced as ``job_set`` says. Results in the jobs'
    order."""
    threads = configured(threads)
    if int(workers) < 1:
        raise ValueError(f"workers must be at least 1, got {workers!r}")
    if int(workers) == 1 and not os.environ.get(ADDRESS_ENV):
        apply(threads)
        results = []
        desc, ready = job_set.desc, job_set.ready
        with tqdm(total=len(jobs), desc=desc, unit=job_set.unit, disable=not progress) as bar, \
                study_progress.set_bar(bar):
            for job in jobs:  # one bar for the set: its jobs show how far they are on it
                study_progress.report(desc, len(results), len(jobs))
                while ready is not None and not ready(job):
                    time.sleep(POLL_S)
                results.append(fn(job))
                bar.update()
        study_progress.report(desc, len(results), len(jobs))
        return results
    connect(workers=workers)
    return run(fn, jobs, job_set, threads=threads, progress=progress)
