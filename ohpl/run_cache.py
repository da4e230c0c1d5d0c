"""Results cached on disk under a key of what made them (the agent file, the parameters, the code),
so that a long grid resumes chunk by chunk and a changed input computes afresh."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path


def file_digest(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def cached_frame(path, key: dict, compute):
    """A DataFrame cached at ``path`` (CSV) for parameters ``key``; ``compute()`` makes it afresh."""
    import pandas as pd

    from ohpl.manifest import atomic_write, write_json

    path, meta = Path(path), Path(path).with_suffix(".key.json")
    if path.is_file() and meta.is_file() and json.loads(meta.read_text()) == json.loads(json.dumps(key, default=str)):
        return pd.read_csv(path)
    df = compute()
    atomic_write(path, lambda tmp: df.to_csv(tmp, index=False))
    write_json(meta, key)
    return df
