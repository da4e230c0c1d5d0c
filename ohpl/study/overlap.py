"""Stages side by side: each stage's notebook in a thread of its own, started as soon as the stages
it reads are done, or have started for a stage whose jobs wait for their own agents
(a stage's ``beside``, ``agent_ready``); their jobs share one Ray cluster. A failing stage or an
interrupt stops every running stage's kernel (finished jobs are kept; the next run resumes)."""

from __future__ import annotations

import concurrent.futures as cf
import json
import os
import threading
import time
from functools import lru_cache

from ohpl.provenance.layout import agent_path, agent_stage, record_path, running_path
from ohpl.provenance.manifest import neutral_dir
from ohpl.study.stage import require_agent

KERNELS: dict = {}  # the kernel managers of the stages running now, by thread


def agent_ready(run_dir, model) -> bool:
    """Whether a job may use the agent of ``model`` (method, arch, object, seed) now. While the stage
    that makes it runs beside this one, only an agent that stage recorded is taken (an older one may
    be stale and about to be set aside); otherwise its file or record must be there
    (``stage.require_agent``)."""
    method, arch, obj, seed = model
    stage = agent_stage(method)
    path = agent_path(run_dir, method, obj, arch, seed)
    try:
        started = float(json.loads(running_path(run_dir, stage).read_text())["started"])
    except (FileNotFoundError, json.JSONDecodeError, KeyError):
        require_agent(path, stage)
        return True
    record = record_path(path)
    return record.is_file() and record.stat().st_mtime >= started


def wait_until_done(run_dir, stage, poll_s: float = 1.0) -> None:
    """Return once ``stage`` no longer runs beside the caller (at once where it does not)."""
    while running_path(run_dir, stage).exists():
        time.sleep(poll_s)


@lru_cache(maxsize=None)
def sandboxed_kernel():
    """A kernel manager class whose kernels import only the installed package and its
    dependencies: each starts in a fresh empty folder of this process, with ``PYTHONSAFEPATH=1``
    (neither its working directory nor the run folder is put on ``sys.path``) and without relative
    ``PYTHONPATH`` entries, so that a ``pandas.py`` left in a run folder is never imported. The
    kernel logs only its errors (not the warning, one per kernel, that its local TCP sockets are
    unencrypted: they listen on 127.0.0.1 with a random key)."""
    from jupyter_client.manager import AsyncKernelManager  # loaded only when a stage's kernel starts

    class SandboxedKernel(AsyncKernelManager):
        async def _async_pre_start_kernel(self, **kw):
            kw["cwd"] = str(neutral_dir())
            kw["env"] = kernel_env(kw.get("env") or os.environ)
            kw["extra_arguments"] = [*(kw.get("extra_arguments") or []), "--IPKernelApp.log_level=ERROR"]
            return await super()._async_pre_start_kernel(**kw)

    return SandboxedKernel


def kernel_env(env) -> dict:
    """``env`` with ``PYTHONSAFEPATH=1`` and only the absolute entries of ``PYTHONPATH``."""
    env = {**env, "PYTHONSAFEPATH": "1"}
    kept = [p for p in env.pop("PYTHONPATH", "").split(os.pathsep) if os.path.isabs(p)]
    return {**env, "PYTHONPATH": os.pathsep.join(kept)} if kept else env


@lru_cache(maxsize=None)
def tracked_kernel():
    """A sandboxed kernel manager class (``sandboxed_kernel``) that registers each instance, so that
    the runner can stop a stage's kernel from another thread when a stage fails or the study is
    interrupted."""
    class TrackedKernel(sandboxed_kernel()):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            KERNELS[threading.get_ident()] = self

    return TrackedKernel


def stop_kernels() -> None:
    """SIGTERM to every running stage's kernel that is still alive."""
    for km in list(KERNELS.values()):
        process = getattr(km.provisioner, "process", None) if km.provisioner is not None else None
        if process is not None and process.poll() is None:
            process.terminate()


def run_overlapped(run, selected, needs: dict, beside: dict, run_dir, bar) -> dict:
    """``run(stage, side_by_side=True)`` for every selected stage, each once ``needs[stage]`` are done and
    ``beside[stage]`` have started; returns their reports. The first failure (or an interrupt)
    stops the running stages' kernels and is raised once their threads have ended."""
    report, running, todo, first_error = {}, {}, list(selected), None
    pool = cf.ThreadPoolExecutor(max_workers=len(selected), thread_name_prefix="stage")
    try:
        while todo or running:
            ready = [s for s in todo if all(d in report for d in needs[s]) and not set(beside[s]) & set(todo)]
            for stage in ready if first_error is None else []:
                todo.remove(stage)
                running[pool.submit(run, stage, side_by_side=True)] = stage
            if not running:
                break
            done, _ = cf.wait(running, timeout=1.0, return_when=cf.FIRST_COMPLETED)
            for future in done:
                stage = running.pop(future)
                try:
                    report[stage] = future.result()
                    bar.update()
                except BaseException as err:
                    if first_error is None:
                        first_error = err
                        stop_kernels()  # the other stages stop too; their finished jobs are kept
        if first_error is not None:
            raise first_error
        return report
    except BaseException:
        stop_kernels()
        raise
    finally:
        pool.shutdown(wait=True)


def forget_kernel() -> None:
    """Called by a stage's thread when its notebook has ended."""
    KERNELS.pop(threading.get_ident(), None)
