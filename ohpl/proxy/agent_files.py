"""A run's agent files: a finished agent's record, and agents made otherwise set aside.

The record (``<name>.record.json``, beside the history) holds the SHA-256 of the agent's file and
what it was made for (config and task); it is kept in git where the weights are not.

With the record and the evaluations cached under the agent's digest (``<stage>/runs/``, also in
git), a run resumed on another machine reuses those evaluations without the weights and does not
train the agent again; only an evaluation that is not cached needs the file back (retrained bit for
bit from its seed, or restored: the record's SHA-256 identifies it).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path

from ohpl.provenance.bounded import read_json
from ohpl.provenance.layout import history_csv_path, partial_path, record_path
from ohpl.provenance.manifest import write_json


def write_record(out) -> dict:
    """Record the finished agent in ``out`` (from its checkpoint: config and task as trained)."""
    from ohpl.proxy.agent import read_checkpoint  # deferred: PyTorch, which reading records needs not load

    ckpt = read_checkpoint(out)
    record = {"sha256": hashlib.sha256(Path(out).read_bytes()).hexdigest(), "config": ckpt["config"],
              "task": ckpt["task"]}
    write_json(record_path(out), record)
    return record


def read_record(out) -> dict | None:
    path = record_path(out)
    if not path.is_file():
        return None
    record = read_json(path, "agent record")
    if not isinstance(record, dict) or not isinstance(record.get("sha256"), str) or len(record["sha256"]) != 64 \
            or not isinstance(record.get("config"), dict) or not isinstance(record.get("task"), dict):
        raise ValueError(f"agent record {path} is damaged (it needs the agent's sha256, config and task): "
                         f"delete it to train the agent again")
    return record


def recorded_only(out, config, task: dict) -> bool:
    """True when ``out`` is not here, nor its partial checkpoint, but its record says it was trained
    for this ``config`` and ``task``: the agent is finished, and its weights are elsewhere."""
    record = read_record(out)
    if record is None or Path(out).exists() or partial_path(out).exists():
        return False
    same = json.loads(json.dumps([asdict(config), task], default=str))
    return [record["config"], record["task"]] == same


def agent_sha256(out) -> str:
    """The SHA-256 of the agent: of its file, else the one its record holds; FileNotFoundError
    when neither is here."""
    if Path(out).is_file():
        return hashlib.sha256(Path(out).read_bytes()).hexdigest()
    record = read_record(out)
    if record is None:
        raise FileNotFoundError(f"{out} is missing and has no record {record_path(out).name}")
    return record["sha256"]


def agent_digest(out) -> str:
    """The agent's digest as the evaluation caches key it (``run_cache.file_digest``)."""
    return agent_sha256(out)[:16]


def load_weights(out, device="cpu"):
    """The agent in ``out``, for an evaluation that is not cached; where only its record is here,
    a clear error saying how to get the file back."""
    from ohpl.proxy.agent import load_agent  # deferred: PyTorch (see write_record)

    if not Path(out).is_file() and (record := read_record(out)) is not None:
        raise FileNotFoundError(
            f"{out} (SHA-256 {record['sha256']}) is not on this machine and this evaluation of it is not cached: "
            f"restore the file, or delete {record_path(out).name} to train the agent again")
    return load_agent(out, device)


def set_aside_if_stale(out, config, task: dict | None = None, log=print) -> bool:
    """Move an agent file made for another config or ``task`` (which names the code that trains
    it), or in an older checkpoint format, to ``*.stale.pt``, so that it is trained afresh."""
    why, _ = stale_reason(Path(out), config, task)
    if why:
        set_aside(Path(out), why, log)
    return bool(why)


def stale_reason(out: Path, config, task: dict | None = None) -> tuple[str | None, dict | None]:
    """(why ``out`` or its partial checkpoint must not be reused or None, the checkpoint read)."""
    from ohpl.proxy.agent import OutdatedCheckpoint, checkpoint_source, read_checkpoint  # deferred: PyTorch

    source = checkpoint_source(out)
    if not source.exists():
        return None, None
    try:
        ckpt = read_checkpoint(source)
    except OutdatedCheckpoint:
        return "by an older ohpl", None
    if task is not None and ckpt["task"].get("code") != task.get("code"):
        return "by other code", ckpt
    same = ckpt["config"] == asdict(config) and task in (None, ckpt["task"])
    return (None if same else "for other parameters"), ckpt


def set_aside(out: Path, why: str, log) -> None:

    stale, n = out.with_suffix(".stale.pt"), 1
    while any(p.exists() for p in (stale, partial_path(stale))):  # an earlier stale agent is kept too
        n += 1
        stale = out.with_suffix(f".stale{n}.pt")
    for src, dst in ((out, stale), (partial_path(out), partial_path(stale))):
        for path, aside in ((src, dst), (history_csv_path(src), history_csv_path(dst)),
                            (record_path(src), record_path(dst))):
            if path.exists():
                path.replace(aside)
    log(f"{out.name}: made {why}, moved to {stale.name}; training afresh")
