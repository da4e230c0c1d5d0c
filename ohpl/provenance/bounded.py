"""Bounded reads of the files a user names: regular files only (never a FIFO, a device or a folder),
a size cap before reading, JSON and YAML of bounded nesting and size, and image dimensions read from
the file's header before it is decoded. Every refusal is a ValueError of one line naming the file."""

from __future__ import annotations

import json
import os
import stat
import struct
from pathlib import Path

import yaml

MAX_TEXT_BYTES = 1 << 20  # params files, boxes, markers, records and manifests
MAX_IMAGE_BYTES = 16 << 20  # a 360x360 RGB image is at most 389 kB uncompressed
MAX_DEPTH = 64  # nesting of JSON and YAML documents
MAX_NODES = 100_000  # values of a YAML document once its aliases are expanded


def check_file(path, what: str = "file", limit: int | None = None) -> Path:
    """``path`` when it is (or links to) a regular file of at most ``limit`` bytes; else ValueError."""
    path = Path(path)
    try:
        info = path.stat()
    except FileNotFoundError:
        raise ValueError(f"{what} not found: {path}") from None
    except OSError as err:
        raise ValueError(f"cannot read {what} {path}: {err.strerror or err}") from None
    return _checked(path, info, what, limit)


def _checked(path: Path, info: os.stat_result, what: str, limit: int | None) -> Path:
    if stat.S_ISDIR(info.st_mode):
        raise ValueError(f"{what} {path} is a folder, not a file")
    if not stat.S_ISREG(info.st_mode):
        raise ValueError(f"{what} {path} is not a regular file (a FIFO, socket or device): refused")
    if limit is not None and info.st_size > limit:
        raise ValueError(f"{what} {path} is {info.st_size} bytes, over the {limit} byte limit")
    return path


def read_bytes(path, what: str = "file", limit: int = MAX_TEXT_BYTES) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes (opened without blocking on a FIFO,
    checked on the open descriptor, and read no further than the limit)."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except FileNotFoundError:
        raise ValueError(f"{what} not found: {path}") from None
    except OSError as err:
        raise ValueError(f"cannot read {what} {path}: {err.strerror or err}") from None
    with os.fdopen(fd, "rb") as f:
        _checked(path, os.fstat(fd), what, limit)
        data = f.read(limit + 1)
    if len(data) > limit:
        raise ValueError(f"{what} {path} is over the {limit} byte limit")
    return data


def read_text(path, what: str = "file", limit: int = MAX_TEXT_BYTES) -> str:
    try:
        return read_bytes(path, what, limit).decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{what} {path} is not UTF-8 text") from None


def loads_json(text: str, what: str):
    """``json.loads`` with nesting bounded (``MAX_DEPTH``) before parsing; ValueError naming ``what``."""
    depth = deepest = 0
    in_string = escaped = False
    for ch in text:  # brackets outside strings
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    if deepest > MAX_DEPTH:
        raise ValueError(f"{what} is nested over {MAX_DEPTH} levels deep: refused")
    try:
        return json.loads(text)
    except (json.JSONDecodeError, RecursionError) as err:
        raise ValueError(f"{what} is not valid JSON ({err})") from None


def read_json(path, what: str = "JSON file", limit: int = MAX_TEXT_BYTES):
    return loads_json(read_text(path, what, limit), f"{what} {path}")


def load_yaml(text: str, what: str):
    """``yaml.safe_load`` with nesting (``MAX_DEPTH``) and aliases bounded before composing: the
    values an alias would repeat are counted over the node graph, never expanded (``MAX_NODES``)."""
    try:
        depth = 0
        for event in yaml.parse(text, Loader=yaml.SafeLoader):
            if isinstance(event, yaml.CollectionStartEvent):
                depth += 1
                if depth > MAX_DEPTH:
                    raise ValueError(f"{what} is nested over {MAX_DEPTH} levels deep: refused")
            elif isinstance(event, yaml.CollectionEndEvent):
                depth -= 1
        node = yaml.compose(text, Loader=yaml.SafeLoader)
        if node is not None and _expanded_size(node, {}) > MAX_NODES:
            raise ValueError(f"{what} expands to over {MAX_NODES} values (YAML aliases): refused")
        return yaml.safe_load(text)
    except yaml.YAMLError as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        mark = getattr(err, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        raise ValueError(f"cannot parse {what}: {getattr(err, 'problem', None) or first}{where}") from None


def _expanded_size(node, seen: dict) -> int:
    """How many values ``node`` stands for with every alias expanded (memoised on shared nodes)."""
    if id(node) in seen:
        return seen[id(node)]
    size = 1
    if isinstance(node, yaml.SequenceNode):
        size += sum(_expanded_size(child, seen) for child in node.value)
    elif isinstance(node, yaml.MappingNode):
        size += sum(_expanded_size(k, seen) + _expanded_size(v, seen) for k, v in node.value)
    seen[id(node)] = min(size, MAX_NODES + 1)
    return seen[id(node)]


def image_size(head: bytes, path, what: str = "image") -> tuple[int, int]:
    """(width, height) from the header of a PNG, JPEG or BMP file's bytes ``head``, before decoding."""
    if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
        return struct.unpack(">II", head[16:24])
    if head[:2] == b"BM" and len(head) >= 26:
        w, h = struct.unpack("<ii", head[18:26])
        return abs(w), abs(h)
    if head[:2] == b"\xff\xd8":
        return _jpeg_size(head, path, what)
    raise ValueError(f"cannot read {what} {path}: not a PNG, JPEG or BMP file")


def _jpeg_size(data: bytes, path, what: str) -> tuple[int, int]:
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            break
        marker = data[i + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # markers without a length
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2:i + 4])
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC) and i + 9 <= len(data):
            h, w = struct.unpack(">HH", data[i + 5:i + 9])
            return w, h
        i += 2 + length
    raise ValueError(f"{what} {path} is a damaged JPEG file (no frame header)")
