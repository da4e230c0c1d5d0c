"""Results cached on disk under a key of what made them (the agent file, the parameters, the code),
so that a long grid resumes chunk by chunk and a changed input computes afresh."""

from __future__ import annotations

import hashlib
import io
import json
import sys
from pathlib import Path

from ohpl.provenance.bounded import read_bytes, read_json
from ohpl.provenance.manifest import atomic_write, write_json


def file_digest(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


DIGEST = "csv_sha256"  # the key file's record of the cached CSV's bytes
MAX_CACHE_BYTES = 256 << 20


def cached_frame(path, key: dict, compute, log=None):
    """A DataFrame cached at ``path`` (CSV) for parameters ``key``; ``compute()`` makes it afresh.

    The key file ``<name>.key.json`` holds ``key`` and the SHA-256 of the CSV written with it: a
    cached CSV that does not match it (edited, damaged, planted) or does not parse as a table is
    never used: it is computed again, with a one-line warning (``log``, else stderr)."""
    import pandas as pd  # deferred: pandas is slow to import, and only the study's caches need it


    path, meta = Path(path), Path(path).with_suffix(".key.json")
    cached = _read_cached(path, meta, json.loads(json.dumps(key, default=str)))
    if isinstance(cached, pd.DataFrame):
        return cached
    if cached:
        (log or _warn)(f"ohpl: warning: {path} {cached}: computed again")
    df = compute()
    atomic_write(path, lambda tmp: df.to_csv(tmp, index=False))
    write_json(meta, {**key, DIGEST: hashlib.sha256(path.read_bytes()).hexdigest()})
    return df


def _read_cached(path: Path, meta: Path, key: dict):
    """The cached frame, or why it cannot be used ("" when there is none for this key)."""
    import pandas as pd  # deferred: see cached_frame


    if not path.exists() or not meta.exists():
        return ""
    try:
        stored = read_json(meta, "cache key")
        if not isinstance(stored, dict):
            return "has a damaged key file"
        digest = stored.pop(DIGEST, None)
        if stored != key:
            return ""  # made for other parameters or code: computed afresh, no warning
        data = read_bytes(path, "cached runs", MAX_CACHE_BYTES)
    except ValueError as err:
        return f"cannot be read ({err})"
    if digest != hashlib.sha256(data).hexdigest():
        return "does not match the SHA-256 recorded with it" if digest else "has no SHA-256 recorded with it"
    try:
        frame = pd.read_csv(io.BytesIO(data))
    except (ValueError, UnicodeDecodeError, pd.errors.ParserError) as err:
        return f"is not a table ({type(err).__name__})"
    return frame


def _warn(message: str) -> None:
    print(message, file=sys.stderr)
