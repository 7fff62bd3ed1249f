"""The variables of a MATLAB 5 file from their headers alone, and a copy of the file with only some of them.

``scipy.io.whosmat`` and ``scipy.io.loadmat(variable_names=...)`` decompress every compressed variable they pass,
so a small file holding a large (highly compressible) member costs its full size in memory before anything
can be refused. :func:`mat_index` reads each top-level element's tag and, of a compressed one, only the first
few hundred decompressed bytes (the array's flags, dimensions and name); :func:`mat_subset` copies the
128-byte file header and the raw bytes of the chosen elements into memory, for ``loadmat`` to read only those.

Format: MAT-File Format, MathWorks, version 5 (the 128-byte header ends with the endian indicator ``IM`` or
``MI``; then tagged data elements: type (uint32), size in bytes (uint32), data padded to 8 bytes;
type 14 is an uncompressed array (miMATRIX), type 15 a zlib stream (miCOMPRESSED) holding one miMATRIX).
"""

from __future__ import annotations

import io
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

MI_INT8, MI_INT32, MI_UINT32, MI_MATRIX, MI_COMPRESSED = 1, 5, 6, 14, 15
_HEADER = 128
_PEEK = 512  # decompressed bytes enough for an array's flags, up to 32 dimensions and a 63-character name
_MAX_ELEMENTS = 100_000


class MatFormatError(ValueError):
    """Not a MATLAB 5 file, or a damaged one."""


@dataclass(frozen=True)
class MatVariable:
    """A top-level variable: ``name``, ``shape`` (its dimensions), and where its element lies in the file
    (``offset`` of the tag, ``length`` of tag + data, bytes)."""

    name: str
    shape: tuple[int, ...]
    offset: int
    length: int


def _array_header(data: bytes, endian: str) -> tuple[str, tuple[int, ...]]:
    """(name, dimensions) from the start of a miMATRIX element's data (its subelements: flags, dims, name)."""
    pos = 0

    def subelement() -> tuple[int, bytes]:
        nonlocal pos
        if pos + 8 > len(data):
            raise MatFormatError("an array header is cut short")
        kind, size = struct.unpack_from(endian + "II", data, pos)
        if kind >> 16:  # the small element format: size in the upper half, data in the next 4 bytes
            size, kind = kind >> 16, kind & 0xFFFF
            value = data[pos + 4:pos + 4 + size]
            pos += 8
        else:
            value = data[pos + 8:pos + 8 + size]
            pos += 8 + (size + 7) // 8 * 8
        if len(value) != size:
            raise MatFormatError("an array header is cut short")
        return kind, value

    kind, _ = subelement()
    if kind != MI_UINT32:
        raise MatFormatError("an array has no flags")
    kind, dims = subelement()
    if kind != MI_INT32 or not dims or len(dims) % 4:
        raise MatFormatError("an array has no dimensions")
    shape = struct.unpack(endian + f"{len(dims) // 4}i", dims)
    kind, name = subelement()
    if kind != MI_INT8:
        raise MatFormatError("an array has no name")
    return name.decode("ascii", "replace"), tuple(int(d) for d in shape)


def mat_index(path: Path) -> list[MatVariable]:
    """Every top-level variable of a MATLAB 5 file, read from headers only (MatFormatError if damaged)."""
    out = []
    with open(path, "rb") as fh:
        header = fh.read(_HEADER)
        if len(header) < _HEADER or header[126:128] not in (b"IM", b"MI"):
            raise MatFormatError("not a MATLAB 5 file")
        endian = "<" if header[126:128] == b"IM" else ">"
        size = fh.seek(0, io.SEEK_END)
        offset = _HEADER
        while offset + 8 <= size:
            if len(out) >= _MAX_ELEMENTS:
                raise MatFormatError(f"more than {_MAX_ELEMENTS} variables")
            fh.seek(offset)
            kind, nbytes = struct.unpack(endian + "II", fh.read(8))
            length = 8 + (nbytes if kind == MI_COMPRESSED else (nbytes + 7) // 8 * 8)
            if offset + 8 + nbytes > size:
                raise MatFormatError("a variable runs past the end of the file")
            if kind == MI_COMPRESSED:
                stream, inner = zlib.decompressobj(), b""
                left = nbytes
                while len(inner) < 8 + _PEEK and left > 0:
                    chunk = fh.read(min(left, 4096))
                    left -= len(chunk)
                    try:
                        inner += stream.decompress(stream.unconsumed_tail + chunk, 8 + _PEEK - len(inner))
                    except zlib.error as exc:
                        raise MatFormatError(f"a compressed variable is damaged ({exc})") from None
                if len(inner) < 8 or struct.unpack_from(endian + "I", inner)[0] != MI_MATRIX:
                    raise MatFormatError("a compressed variable holds no array")
                data = inner[8:]
            elif kind == MI_MATRIX:
                data = fh.read(min(nbytes, _PEEK))
            else:
                raise MatFormatError(f"a top-level element of type {kind} is no variable")
            name, shape = _array_header(data, endian)
            out.append(MatVariable(name, shape, offset, length))
            offset += length
    return out


def mat_subset(path: Path, variables: list[MatVariable]) -> io.BytesIO:
    """The file's header and the elements of ``variables`` (from :func:`mat_index`), as an in-memory file."""
    buf = io.BytesIO()
    with open(path, "rb") as fh:
        buf.write(fh.read(_HEADER))
        for var in variables:
            fh.seek(var.offset)
            buf.write(fh.read(var.length))
    buf.seek(0)
    return buf
