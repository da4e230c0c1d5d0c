"""Switch off the shadow-map pass of pybullet's EGL renderer (it doubles the cost of a frame on CPU).

The plugin renders every frame twice: once into a 4096x4096 16-bit shadow map, then the image.
Its ``shadow`` argument is ignored, and on Mesa's llvmpipe clearing and filling that map costs
8-15 ms a frame whatever the image size (``REPRODUCTION.md``: 27 -> 13 ms for the 360x360
hand-eye view). The pass is governed by the renderer's global ``bool useShadowMap``, a local
symbol of the plugin's shared object: this module finds it in the ELF symbol table, checks it,
and clears it in the loaded library. The image keeps its diffuse lighting from the chosen light;
it loses the (faint) cast shadows and the specular highlight. If the symbol is not where expected
(another pybullet build), nothing is changed and the caller is told so.
"""

from __future__ import annotations

import ctypes
import functools
import os
import struct
from pathlib import Path

SYMBOL = b"useShadowMap"


def _symbol(data: bytes, name: bytes) -> tuple[int, int] | None:
    """``(value, size)`` of a symbol in a 64-bit little-endian ELF image's ``.symtab``, or None."""
    if data[:6] != b"\x7fELF\x02\x01":
        return None
    shoff, = struct.unpack_from("<Q", data, 0x28)
    shentsize, shnum = struct.unpack_from("<HH", data, 0x3A)
    sections = [struct.unpack_from("<IIQQQQIIQQ", data, shoff + i * shentsize) for i in range(shnum)]
    for _, kind, _, _, offset, size, link, _, _, entsize in sections:
        if kind != 2 or not entsize:  # SHT_SYMTAB
            continue
        strtab = sections[link][4]
        for at in range(offset, offset + size, entsize):
            st_name, _, _, _, value, sym_size = struct.unpack_from("<IBBHQQ", data, at)
            end = data.index(b"\0", strtab + st_name)
            if data[strtab + st_name:end] == name:
                return value, sym_size
    return None


def _first_segment_vaddr(data: bytes) -> int:
    """Virtual address of an ELF image's loadable segment at file offset 0 (its load bias origin)."""
    phoff, = struct.unpack_from("<Q", data, 0x20)
    phentsize, phnum = struct.unpack_from("<HH", data, 0x36)
    for i in range(phnum):
        kind, _, offset, vaddr = struct.unpack_from("<IIQQ", data, phoff + i * phentsize)
        if kind == 1 and offset == 0:  # PT_LOAD
            return vaddr
    raise ValueError("no loadable segment at offset 0")


@functools.lru_cache(maxsize=None)
def _flag_offset(real_path: str) -> int | None:
    """Offset of the one-byte ``useShadowMap`` from the library's load address, or None
    (the 12 MB plugin is parsed once per process, not at every EGL client)."""
    data = Path(real_path).read_bytes()
    found = _symbol(data, SYMBOL)
    if found is None or found[1] != 1:
        return None
    return found[0] - _first_segment_vaddr(data)


def _load_address(path: str) -> int | None:
    """Start of the mapping of ``path`` at file offset 0 in this process, or None."""
    real = os.path.realpath(path)
    for line in Path("/proc/self/maps").read_text().splitlines():
        fields = line.split(maxsplit=5)
        if len(fields) == 6 and fields[5] == real and int(fields[2], 16) == 0:
            return int(fields[0].split("-")[0], 16)
    return None


def _flag(plugin_path: str) -> ctypes.c_uint8 | None:
    """The loaded plugin's ``useShadowMap`` byte, or None if it cannot be found safely."""
    offset, base = _flag_offset(os.path.realpath(plugin_path)), _load_address(plugin_path)
    if offset is None or base is None:
        return None
    flag = ctypes.c_uint8.from_address(base + offset)
    return flag if flag.value in (0, 1) else None  # not a bool: the wrong address, leave it alone


def disable_shadow_map(plugin_path: str) -> bool:
    """Clear the loaded EGL plugin's ``useShadowMap``; True if it is now off."""
    try:
        flag = _flag(plugin_path)
    except (OSError, ValueError, struct.error):
        return False
    if flag is None:
        return False
    flag.value = 0
    return True
