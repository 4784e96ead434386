"""What an image file's header says before decoding: EXIF values, size, orientation.

Parses the TIFF structure (both byte orders) in JPEG ``APP1 "Exif"`` segments, PNG
``eXIf`` and WebP ``EXIF`` chunks and TIFF files, the JPEG frame header and whether a JPEG
ends; garbage EXIF gives an empty :class:`Exif`. Why not Pillow's reader: docs/image.md.

Orientation maps stored to displayed pixel coordinates (centres at integers),
``[col_d, row_d, 1]ᵀ = orientation_matrix(o, W, H) @ [col_s, row_s, 1]ᵀ``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import math
import os
import struct
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import NamedTuple

import numpy as np

from rectify.errors import InputError
from rectify.files import check_regular_file

__all__ = ["Exif", "read_exif", "orientation_matrix", "apply_orientation"]

_MM_PER_UNIT = {2: 25.4, 3: 10.0, 4: 1.0, 5: 0.001}  # EXIF resolution units: in, cm, mm, µm


@dataclasses.dataclass(frozen=True)
class Exif:
    """The EXIF values rectify uses (tags in ``_IFD0_TAGS``, ``_SUB_TAGS``,
    ``_SUB_TEXT_TAGS``); ``None`` where absent or unusable. ``focal_length_35mm`` is that of
    a 36 × 24 mm frame with the same angle of view; the focal-plane resolutions are pixels
    per ``focal_plane_resolution_unit`` (2 inch, the default, 3 cm, 4 mm, 5 µm) for an image
    of ``pixel_x/y_dimension`` pixels; ``lens_make`` and ``lens_model`` are the Exif
    sub-IFD's LensMake and LensModel (EXIF 2.3), which name an interchangeable lens.
    """

    orientation: int | None = None
    focal_length_mm: float | None = None
    focal_length_35mm: float | None = None
    focal_plane_x_resolution: float | None = None
    focal_plane_y_resolution: float | None = None
    focal_plane_resolution_unit: int | None = None
    pixel_x_dimension: int | None = None
    pixel_y_dimension: int | None = None
    make: str | None = None
    model: str | None = None
    lens_make: str | None = None
    lens_model: str | None = None

    def focal_length_px(self, width: int, height: int) -> float | None:
        """Focal length in pixels for an image of ``width × height``, or ``None``:
        ``focal_length_mm × focal_plane_x_resolution`` (pixels per mm) times
        ``max(width, height) / max(pixel_x_dimension, pixel_y_dimension)`` where recorded
        (so a reduced copy gets its own value), else ``focal_length_35mm / DIAGONAL_35MM ×
        hypot(width, height)`` (:meth:`rectify.camera.PixelFrame.from_focal_35mm`)."""
        if width <= 0 or height <= 0:
            raise InputError(f"expected a positive image size, got {width} x {height}")
        unit = self.focal_plane_resolution_unit
        mm_per_unit = _MM_PER_UNIT.get(2 if unit is None else unit)
        if self.focal_length_mm and self.focal_plane_x_resolution and mm_per_unit:
            f_px = self.focal_length_mm * self.focal_plane_x_resolution / mm_per_unit
            if self.pixel_x_dimension and self.pixel_y_dimension:
                f_px *= max(width, height) / max(self.pixel_x_dimension, self.pixel_y_dimension)
            return f_px
        if self.focal_length_35mm:  # imported here: most reads never need it
            from rectify.camera import PixelFrame

            return PixelFrame.from_focal_35mm(width, height, self.focal_length_35mm).focal_px
        return None


class _Bad(Exception):  # a header structure is truncated or makes no sense
    pass


_TIFF_TYPE_SIZE = {1: 1, 2: 1, 3: 2, 4: 4, 5: 8, 6: 1, 7: 1, 8: 2, 9: 4, 10: 8, 11: 4, 12: 8,
                   13: 4}  # bytes per value of each field type
_TIFF_INT_FORMAT = {1: "B", 3: "H", 4: "I", 6: "b", 8: "h", 9: "i", 13: "I"}
_TIFF_MAX_ENTRIES = 4096
_TIFF_MAX_VALUE_BYTES = 65536
_PARSE_ERRORS = (_Bad, struct.error, ValueError, OverflowError, IndexError, ZeroDivisionError)

# IFD0 tags, then Exif sub-IFD tags, by Exif field
_IFD0_TAGS = {"make": 0x010F, "model": 0x0110}
_SUB_TAGS = {"focal_length_mm": 0x920A, "focal_length_35mm": 0xA405,
             "focal_plane_x_resolution": 0xA20E, "focal_plane_y_resolution": 0xA20F,
             "focal_plane_resolution_unit": 0xA210, "pixel_x_dimension": 0xA002,
             "pixel_y_dimension": 0xA003}
_SUB_TEXT_TAGS = {"lens_make": 0xA433, "lens_model": 0xA434}
_INT_FIELDS = {"focal_plane_resolution_unit", "pixel_x_dimension", "pixel_y_dimension"}
_TAG_ORIENTATION, _TAG_EXIF_IFD, _TAG_WIDTH, _TAG_LENGTH = 0x0112, 0x8769, 0x0100, 0x0101

_Reader = Callable[[int, int], bytes]  # (offset, n) -> exactly n bytes, or raise _Bad


def _reader(f: io.BufferedIOBase) -> _Reader:
    def read(offset: int, n: int) -> bytes:
        f.seek(offset)
        chunk = f.read(n)
        if len(chunk) < n:
            raise _Bad
        return chunk

    return read


class _Entry(NamedTuple):
    type: int
    count: int
    field: bytes  # the 4-byte value-or-offset field
    field_offset: int  # where that field sits in the TIFF source


def _read_ifd(read: _Reader, bo: str, offset: int) -> dict[int, _Entry]:
    """The entries of the IFD at ``offset`` (first occurrence of each tag)."""
    (n,) = struct.unpack(bo + "H", read(offset, 2))
    if n > _TIFF_MAX_ENTRIES:
        raise _Bad
    raw = read(offset + 2, 12 * n)
    entries: dict[int, _Entry] = {}
    for i in range(n):
        tag, typ, count = struct.unpack_from(bo + "HHI", raw, 12 * i)
        field = raw[12 * i + 8 : 12 * i + 12]
        entries.setdefault(tag, _Entry(typ, count, field, offset + 2 + 12 * i + 8))
    return entries


def _entry_bytes(read: _Reader, bo: str, entry: _Entry) -> bytes:
    size = _TIFF_TYPE_SIZE[entry.type] * entry.count
    if size <= 4:
        return entry.field[:size]
    if size > _TIFF_MAX_VALUE_BYTES:
        raise _Bad
    (offset,) = struct.unpack(bo + "I", entry.field)
    return read(offset, size)


def _number(read: _Reader, bo: str, entry: _Entry | None) -> float | None:
    """The first value of a numeric entry, or ``None``."""
    if entry is None or entry.count == 0 or entry.type not in _TIFF_TYPE_SIZE:
        return None
    try:
        data = _entry_bytes(read, bo, entry)
        if entry.type in _TIFF_INT_FORMAT:
            return float(struct.unpack_from(bo + _TIFF_INT_FORMAT[entry.type], data)[0])
        if entry.type in (5, 10):
            num, den = struct.unpack_from(bo + ("II" if entry.type == 5 else "ii"), data)
            return num / den if den else None
        if entry.type in (11, 12):
            value = struct.unpack_from(bo + ("f" if entry.type == 11 else "d"), data)[0]
            return value if math.isfinite(value) else None
    except _PARSE_ERRORS:
        return None
    return None


def _text(read: _Reader, bo: str, entry: _Entry | None) -> str | None:
    if entry is None or entry.type not in (2, 7) or entry.count == 0:
        return None
    try:
        data = _entry_bytes(read, bo, entry)
    except _PARSE_ERRORS:
        return None
    return data.split(b"\0", 1)[0].decode("utf-8", "replace").strip() or None


def _positive(value: float | None) -> float | None:
    return value if value is not None and math.isfinite(value) and value > 0 else None


def _positive_int(value: float | None) -> int | None:
    value = _positive(value)
    return int(value) if value is not None and value == int(value) else None


def _parse_tiff(read: _Reader) -> tuple[Exif, tuple[str, _Entry] | None, tuple[int, int] | None]:
    """The :class:`Exif`, IFD0's ``(byte order, orientation entry)`` and IFD0's size;
    ``_Bad`` if IFD0 cannot be read (a broken Exif sub-IFD only leaves its values out)."""
    head = read(0, 8)
    bo = {b"II": "<", b"MM": ">"}.get(head[:2])
    if bo is None:
        raise _Bad
    magic, ifd0_offset = struct.unpack(bo + "HI", head[2:8])
    if magic != 42:  # 43 is BigTIFF: not parsed
        raise _Bad
    ifd0 = _read_ifd(read, bo, ifd0_offset)
    sub: dict[int, _Entry] = {}
    pointer = _number(read, bo, ifd0.get(_TAG_EXIF_IFD))
    if pointer is not None:
        with contextlib.suppress(*_PARSE_ERRORS):
            sub = _read_ifd(read, bo, int(pointer))
    values = {}
    for name, tag in _SUB_TAGS.items():
        value = _number(read, bo, sub.get(tag))
        values[name] = _positive_int(value) if name in _INT_FIELDS else _positive(value)
    for name, tag in _IFD0_TAGS.items():
        values[name] = _text(read, bo, ifd0.get(tag))
    for name, tag in _SUB_TEXT_TAGS.items():
        values[name] = _text(read, bo, sub.get(tag))
    entry = ifd0.get(_TAG_ORIENTATION)
    orientation = _positive_int(_number(read, bo, entry))
    values["orientation"] = orientation if orientation is not None and orientation <= 8 else None
    width = _positive_int(_number(read, bo, ifd0.get(_TAG_WIDTH)))
    height = _positive_int(_number(read, bo, ifd0.get(_TAG_LENGTH)))
    size = (width, height) if width and height else None
    return Exif(**values), ((bo, entry) if entry is not None else None), size


def _parse_exif_block(data: bytes | None) -> Exif:
    """A raw EXIF block (a TIFF structure, optionally prefixed ``Exif\\0\\0``)."""
    if not data:
        return Exif()
    try:
        return _parse_tiff(_reader(io.BytesIO(data.removeprefix(b"Exif\0\0"))))[0]
    except _PARSE_ERRORS:
        return Exif()


class _JpegFrame(NamedTuple):
    precision: int
    height: int
    width: int
    components: int


class _Probe(NamedTuple):  # what the header bytes tell before decoding
    kind: str | None  # "jpeg", "png", "tiff", "webp" or None
    exif: Exif = Exif()
    size: tuple[int, int] | None = None  # stored (width, height) from the header
    jpeg_frame: _JpegFrame | None = None
    truncated: str | None = None  # why the file is known to be cut short
    tiff_orientation: tuple[str, _Entry] | None = None  # IFD0 orientation entry of a TIFF


_JPEG_NO_EOI = "truncated JPEG: no end-of-image marker"
_SOF_MARKERS = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
_JPEG_STANDALONE = frozenset(range(0xD0, 0xD8)) | {0x01, 0xD8}
_JPEG_TAIL_BYTES = 1 << 20  # where the end-of-image marker is looked for
_CHUNK_CAP = 1 << 20


def _jpeg_marker(f: io.BufferedIOBase) -> int | None:
    """The marker after fill bytes, ``None`` at the end of the file."""
    marker = 0xFF
    while marker == 0xFF:
        byte = f.read(1)
        if not byte:
            return None
        marker = byte[0]
    return marker


def _ends(f: io.BufferedIOBase, scan_start: int, size: int) -> bool:
    """Whether an end-of-image marker follows the scan in the file's last MiB."""
    # from the end: entropy-coded data has 0xFF bytes everywhere, the marker comes last
    for tail in (4096, _JPEG_TAIL_BYTES):
        f.seek(max(scan_start, size - tail))
        if f.read().rfind(b"\xff\xd9") >= 0:
            return True
    return False


def _scan_jpeg(f: io.BufferedIOBase, size: int) -> _Probe:
    """Walk the marker segments up to the first scan: EXIF, frame header, EOI."""
    exif_block, frame, scan_start, pos = None, None, None, 2
    while pos + 4 <= size:
        f.seek(pos)
        if f.read(1) != b"\xff":
            break
        marker = _jpeg_marker(f)
        if marker is None:
            return _Probe("jpeg", _parse_exif_block(exif_block), jpeg_frame=frame,
                          truncated=_JPEG_NO_EOI)
        pos = f.tell()
        if marker in _JPEG_STANDALONE:
            continue
        length_bytes = f.read(2)
        if marker == 0xD9 or len(length_bytes) < 2:
            break
        (length,) = struct.unpack(">H", length_bytes)
        if length < 2:
            break
        if marker == 0xE1 and exif_block is None:
            payload = f.read(length - 2)
            if payload.startswith(b"Exif\0"):
                exif_block = payload[6:]
        elif marker in _SOF_MARKERS and frame is None:
            header = f.read(6)
            if len(header) == 6:
                frame = _JpegFrame(*struct.unpack(">BHHB", header))
        elif marker == 0xDA:
            scan_start = pos + length
            break
        pos += length
    ended = scan_start is None or _ends(f, scan_start, size)
    truncated = None if ended else _JPEG_NO_EOI
    dims = (frame.width, frame.height) if frame and frame.width and frame.height else None
    return _Probe("jpeg", _parse_exif_block(exif_block), dims, frame, truncated)


def _chunks(f: io.BufferedIOBase, size: int, png: bool) -> Iterator[tuple[bytes, int]]:
    """``(type, length)`` of each PNG or RIFF (WebP) chunk, ``f`` at its data."""
    pos = 8 if png else 12
    while pos + 8 <= size:
        f.seek(pos)
        head = f.read(8)
        kind, length = struct.unpack(">I4s", head)[::-1] if png else struct.unpack("<4sI", head)
        yield kind, length
        pos += 12 + length if png else 8 + length + (length & 1)


def _scan_png(f: io.BufferedIOBase, size: int) -> _Probe:
    dims, exif = None, Exif()
    for kind, length in _chunks(f, size, png=True):
        if kind == b"IEND":
            return _Probe("png", exif, dims)
        if kind == b"IHDR" and length >= 8:
            dims = struct.unpack(">II", f.read(8))
        elif kind == b"eXIf" and exif == Exif():
            exif = _parse_exif_block(f.read(min(length, _CHUNK_CAP)))
    return _Probe("png", exif, dims, truncated="truncated PNG: no IEND chunk")


def _webp_size(fourcc: bytes, data: bytes) -> tuple[int, int] | None:
    """Canvas size from a ``VP8X``, ``VP8L`` or ``VP8 `` chunk's first bytes."""
    if fourcc == b"VP8X" and len(data) >= 10:
        return (int.from_bytes(data[4:7], "little") + 1, int.from_bytes(data[7:10], "little") + 1)
    if fourcc == b"VP8L" and len(data) >= 5 and data[0] == 0x2F:
        bits = int.from_bytes(data[1:5], "little")
        return ((bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1)
    if fourcc == b"VP8 " and len(data) >= 10 and data[3:6] == b"\x9d\x01\x2a":
        width, height = struct.unpack("<HH", data[6:10])
        return (width & 0x3FFF, height & 0x3FFF)
    return None


def _scan_webp(f: io.BufferedIOBase, size: int) -> _Probe:
    dims, exif = None, Exif()
    for kind, length in _chunks(f, size, png=False):
        if kind == b"EXIF":
            exif = _parse_exif_block(f.read(min(length, _CHUNK_CAP)))
        elif dims is None:
            dims = _webp_size(kind, f.read(min(length, 10)))
    return _Probe("webp", exif, dims)


def _scan_tiff(f: io.BufferedIOBase, size: int) -> _Probe:
    try:
        exif, orientation, dims = _parse_tiff(_reader(f))
    except _PARSE_ERRORS:
        return _Probe("tiff")
    return _Probe("tiff", exif, dims, tiff_orientation=orientation)


_SCANNERS = (  # (magic bytes at offset, scanner)
    (((0, b"\xff\xd8"),), _scan_jpeg),
    (((0, b"\x89PNG\r\n\x1a\n"),), _scan_png),
    (((0, b"II*\0"),), _scan_tiff),
    (((0, b"MM\0*"),), _scan_tiff),
    (((0, b"RIFF"), (8, b"WEBP")), _scan_webp),
)


def _probe(path: Path) -> _Probe:
    """Read the header of the image at ``path``; ``InputError`` when it cannot be read."""
    check_regular_file(path, "image file")
    try:
        f = open(path, "rb")
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror})") from None
    with f:
        size = os.fstat(f.fileno()).st_size
        magic = f.read(12)
        for marks, scan in _SCANNERS:
            if all(magic[at : at + len(m)] == m for at, m in marks):
                try:
                    return scan(f, size)
                except _PARSE_ERRORS:
                    return _Probe(None)
    return _Probe(None)


def read_exif(path: str | os.PathLike) -> Exif:
    """The EXIF values of a JPEG, PNG, WebP or TIFF file, without decoding its pixels;
    ``Exif()`` for other formats or EXIF that cannot be parsed."""
    return _probe(Path(path)).exif


def _flips(orientation: int) -> tuple[bool, bool, bool]:
    """``(transpose, flip rows, flip cols)`` that show stored pixels as a viewer does."""
    if orientation not in range(1, 9):
        raise InputError(f"expected an EXIF orientation 1 to 8, got {orientation!r}")
    return orientation >= 5, orientation in (3, 4, 7, 8), orientation in (2, 3, 6, 7)


def orientation_matrix(orientation: int, width: int, height: int) -> np.ndarray:
    """The ``(3, 3)`` matrix from stored to displayed pixel coordinates.

    For a stored image ``width`` (W) by ``height`` (H) pixels; ``a`` is the stored array,
    ``aᵀ = a.swapaxes(0, 1)``, and the last column is what :func:`apply_orientation` does:

    =====  =======================  ======================  ========================
    value  stored row 0 / col 0 at  displayed (col, row)    displayed array
    =====  =======================  ======================  ========================
    1      top / left               (c, r)                  ``a``
    2      top / right              (W-1-c, r)              ``a[:, ::-1]``
    3      bottom / right           (W-1-c, H-1-r)          ``a[::-1, ::-1]``
    4      bottom / left            (c, H-1-r)              ``a[::-1, :]``
    5      left / top               (r, c)                  ``aᵀ``
    6      right / top              (H-1-r, c)              ``aᵀ[:, ::-1]``
    7      right / bottom           (H-1-r, W-1-c)          ``aᵀ[::-1, ::-1]``
    8      left / bottom            (r, W-1-c)              ``aᵀ[::-1, :]``
    =====  =======================  ======================  ========================

    6 is a camera held with its grip up: the viewer turns the stored image a quarter turn
    clockwise on the screen (x right, y down); 8 a quarter turn anticlockwise.
    """
    transpose, flip_rows, flip_cols = _flips(orientation)
    m = np.eye(3)[[1, 0, 2]] if transpose else np.eye(3)
    shown_w, shown_h = (height, width) if transpose else (width, height)
    for row, flip, size in ((0, flip_cols, shown_w), (1, flip_rows, shown_h)):
        if flip:  # 0.0 - x: no negative zeros
            m[row, :2], m[row, 2] = 0.0 - m[row, :2], size - 1
    return m


def apply_orientation(pixels: np.ndarray, orientation: int) -> np.ndarray:
    """The stored ``(H, W[, C])`` pixels as a viewer shows them, C-contiguous (a copy
    unless ``orientation`` is 1)."""
    transpose, flip_rows, flip_cols = _flips(orientation)
    a = pixels.swapaxes(0, 1) if transpose else pixels
    return np.ascontiguousarray(a[::-1 if flip_rows else 1, ::-1 if flip_cols else 1])
