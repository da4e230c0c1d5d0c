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
import os
import struct
from pathlib import Path

SYMBOL = b"useShadowMap"


def _symbol(path: str, name: bytes) -> tuple[int, int] | None:
    """``(value, size)`` of a symbol in a 64-bit little-endian ELF file's ``.symtab``, or None."""
    data = Path(path).read_bytes()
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


def _first_segment_vaddr(path: str) -> int:
    """Virtual address of the ELF's loadable segment at file offset 0 (its load bias origin)."""
    data = Path(path).read_bytes()
    phoff, = struct.unpack_from("<Q", data, 0x20)
    phentsize, phnum = struct.unpack_from("<HH", data, 0x36)
    for i in range(phnum):
        kind, _, offset, vaddr = struct.unpack_from("<IIQQ", data, phoff + i * phentsize)
        if kind == 1 and offset == 0:  # PT_LOAD
            return vaddr
    raise ValueError(f"{path}: no loadable segment at offset 0")


def _load_address(path: str) -> int | None:
    """Start of the mapping of ``path`` at file offset 0 in this process, or None."""
    real = os.path.realpath(path)
    for line in Path("/proc/self/maps").read_text().splitlines():
        fields = line.split(maxsplit=5)
        if len(fields) == 6 and fields[5] == real and int(fields[2], 16) == 0:
            return int(fields[0].split("-")[0], 16)
    return None


def disable_shadow_map(plugin_path: str) -> bool:
    """Clear the loaded EGL plugin's ``useShadowMap``; True if it is now off."""
    try:
        found = _symbol(plugin_path, SYMBOL)
        base = _load_address(plugin_path)
        if found is None or base is None or found[1] != 1:
            return False
        flag = ctypes.c_uint8.from_address(base + found[0] - _first_segment_vaddr(plugin_path))
        if flag.value not in (0, 1):  # not a bool: the wrong address, leave it alone
            return False
        flag.value = 0
        return True
    except (OSError, ValueError, struct.error):
        return False
