"""A shared library checked before it is loaded: a truncated ELF file is refused, not mapped.

Loading a truncated ELF object maps pages past the end of the file, and touching them kills the process with
SIGBUS. :func:`check_shared_library` reads the ELF header and checks that the section header table and every
loadable segment lie inside the file, which is what truncation breaks. Files of other formats (Mach-O, PE) are
left to the platform's loader.
"""

from __future__ import annotations

import struct
from pathlib import Path

from cdpr_cosim.errors import UserError

ELF_MAGIC = b"\x7fELF"
PT_LOAD = 1


class BinaryError(UserError, ValueError):
    """A shared library that cannot be loaded safely."""


def check_shared_library(path: Path) -> None:
    """Raise :class:`BinaryError` (naming ``path``) for a missing, empty or truncated ELF shared library."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise BinaryError(f"{path}: cannot read the FMU's binary ({exc.strerror or exc})") from None
    if not data.startswith(ELF_MAGIC):
        if len(data) < 64:
            raise BinaryError(f"{path}: the FMU's binary is {len(data)} bytes, not a shared library")
        return
    if len(data) < 52:
        raise BinaryError(f"{path}: truncated ELF header ({len(data)} bytes)")
    is64, little = data[4] == 2, data[5] == 1
    end = "<" if little else ">"
    try:
        if is64:
            phoff, shoff = struct.unpack_from(end + "QQ", data, 0x20)
            phentsize, phnum, shentsize, shnum = struct.unpack_from(end + "HHHH", data, 0x36)
        else:
            phoff, shoff = struct.unpack_from(end + "II", data, 0x1C)
            phentsize, phnum, shentsize, shnum = struct.unpack_from(end + "HHHH", data, 0x2A)
    except struct.error:
        raise BinaryError(f"{path}: truncated ELF header ({len(data)} bytes)") from None
    size = len(data)
    if phoff + phnum * phentsize > size or shoff + shnum * shentsize > size:
        raise BinaryError(f"{path}: truncated ELF file ({size} bytes; its headers reach beyond the end)")
    for i in range(phnum):
        at = phoff + i * phentsize
        if is64:
            p_type, _flags, p_offset, _vaddr, _paddr, p_filesz = struct.unpack_from(end + "IIQQQQ", data, at)
        else:
            p_type, p_offset, _vaddr, _paddr, p_filesz = struct.unpack_from(end + "IIIII", data, at)
        if p_type == PT_LOAD and p_offset + p_filesz > size:
            raise BinaryError(f"{path}: truncated ELF file ({size} bytes; segment {i} ends at byte "
                              f"{p_offset + p_filesz})")
