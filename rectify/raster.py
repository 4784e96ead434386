"""Reading and writing images through OpenCV's codecs; EXIF; world files; premultiplied alpha.

Conventions
-----------
- Pixel coordinates are ``(col, row)``: x to the right, y down, **pixel centres at integer
  coordinates**, origin at the centre of the top-left pixel (as OpenCV and scikit-image).
  Pixel ``(col c, row r)`` covers ``[c - 0.5, c + 0.5] × [r - 0.5, r + 0.5]``.
- Arrays are indexed ``pixels[row, col]`` and are ``(H, W)`` (grey), ``(H, W, 3)`` or
  ``(H, W, 4)``; colour channels are in **OpenCV order: B, G, R (, A)**, never RGB.
- Pixel types are kept from file to array to file: ``uint8``, ``uint16`` or ``float32``.
  Full scale (and opaque alpha) is 255, 65535 and 1.0 respectively.
- Control points refer to the image **as a viewer shows it**: :func:`read_image` applies
  the EXIF orientation (see :func:`orientation_matrix` for the eight cases) unless told to
  keep the stored pixel order.
- A world file (ESRI, six lines ``A, D, B, E, C, F``) maps pixel ``(col, row)`` to
  ``x = A·col + B·row + C``, ``y = D·col + E·row + F``; ``(C, F)`` is the **centre** of the
  upper-left pixel, consistent with pixel centres at integers. For a north-up raster of
  resolution ``res`` whose pixel edges span ``(xmin, ymin, xmax, ymax)``:
  ``A = res, D = B = 0, E = -res, C = xmin + res/2, F = ymax - res/2``.

Files and codecs
----------------
OpenCV is never given the name of an input: files are read into memory and decoded
with ``cv2.imdecode``. Before decoding, the size the header declares is checked against
a pixel limit (``max_pixels``), so a small file that would decode to gigabytes is
refused at once. Images are written to a temporary file (:class:`rectify.files.OutputSet`)
by ``cv2.imwrite`` when its name is UTF-8, and otherwise, or when ``imwrite`` fails
without saying why, encoded with ``cv2.imencode`` and written by Python: any name the
operating system accepts works, including names that are not valid UTF-8 (on which
OpenCV 5.1's ``imread`` and ``imwrite`` crash the process), and a failed write is
reported with the operating system's reason.

Reduced reading
---------------
``read_image(path, reduce=s)`` returns an image ``s`` times smaller on each axis. Reduced
pixel ``k`` stands for the full-resolution pixels ``s·k … s·k + s - 1`` (their box average,
or for JPEG the decoder's scaled inverse DCT of the same block), so its centre lies at
full-resolution coordinate ``s·k + (s - 1)/2``; in the stored pixel frame a full-resolution
coordinate ``c`` maps to the reduced coordinate::

    c_reduced = (c + 0.5) / s - 0.5

An axis of ``n`` pixels becomes ``ceil(n / s)`` pixels, counted from the stored origin; the
last one covers the remaining ``n - s·(ceil(n / s) - 1)`` pixels, padded by repeating the
edge pixels (the box average does so explicitly; libjpeg's encoder pads its blocks the
same way). When the EXIF orientation reverses an axis whose length is not a multiple of
``s``, the formula holds in the displayed frame up to a shift of ``ceil(n / s) - n / s``
reduced pixels; :attr:`Image.reduced_from_full` is the exact ``(3, 3)`` matrix in the
displayed frame, to compose into a warp's source mapping.

8-bit JPEG files are reduced by the decoder itself (OpenCV's ``IMREAD_REDUCED_*`` modes:
libjpeg's scaled inverse DCT), which is faster and needs far less memory than a full decode;
other files are decoded in full and reduced with ``cv2.resize(..., INTER_AREA)`` (a box
average), premultiplied by alpha for BGRA images.

EXIF
----
A small parser of the TIFF structure inside JPEG ``APP1 "Exif"`` segments, PNG ``eXIf``
chunks, WebP ``EXIF`` chunks, and of TIFF files' own IFD0 with its Exif sub-IFD (both byte
orders). OpenCV 5.1's ``cv2.imreadWithMetadata`` returns the raw EXIF block of JPEG, PNG
and WebP files, but only after a full decode and not for TIFF, while the orientation and
the JPEG frame header are needed before decoding; the parser reads them from the file's
header bytes instead. Unreadable or garbage EXIF gives an empty :class:`Exif`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import math
import numbers
import operator
import os
import struct
import tempfile
import threading
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import cv2
import numpy as np

from rectify.camera import DIAGONAL_35MM
from rectify.errors import DegenerateError, FileFormatError, InputError, OutputError
from rectify.files import MAX_TEXT_BYTES, OutputSet, check_regular_file, check_writable, write_error

__all__ = [
    "Exif",
    "Image",
    "read_exif",
    "read_image",
    "image_size",
    "write_image",
    "check_writable_format",
    "writable_extensions",
    "full_scale",
    "orientation_matrix",
    "apply_orientation",
    "premultiply",
    "unpremultiply",
    "world_file_path",
    "georeferencing_files",
    "write_world_file",
    "read_world_file",
    "write_prj",
    "REDUCTIONS",
    "DEFAULT_MAX_PIXELS",
    "megapixels",
]

REDUCTIONS = (1, 2, 4, 8)
"""The reduction factors :func:`read_image` accepts."""

#: Images larger than this many pixels, decoded or written, are refused unless a larger
#: limit is given (about 1.5 GB as 8-bit RGB).
DEFAULT_MAX_PIXELS = 500_000_000


def megapixels(pixels: int) -> str:
    """A pixel count in megapixels for messages: three significant digits, whole numbers
    from 100 MP (``0.1``, ``2.5``, ``12.3``, ``500``)."""
    mp = pixels / 1e6
    return f"{mp:.0f}" if mp >= 100 else f"{mp:.3g}"

_FULL_SCALE = {np.dtype(np.uint8): 255.0, np.dtype(np.uint16): 65535.0, np.dtype(np.float32): 1.0}
_DTYPE_NAMES = "uint8, uint16 or float32"
_MM_PER_UNIT = {2: 25.4, 3: 10.0, 4: 1.0, 5: 0.001}  # EXIF resolution units: in, cm, mm, µm


def full_scale(dtype: np.dtype | type | str) -> float:
    """The full-scale value of a pixel type: white, and opaque alpha.

    Parameters
    ----------
    dtype : numpy dtype, type or name
        ``uint8``, ``uint16`` or ``float32``, the pixel types rectify reads and writes.

    Returns
    -------
    float
        255.0, 65535.0 or 1.0 respectively.

    Raises
    ------
    InputError
        Any other pixel type, or something that is no dtype.
    """
    try:
        dtype = np.dtype(dtype)
    except TypeError:
        raise InputError(f"expected a pixel type {_DTYPE_NAMES}, got {dtype!r}") from None
    if dtype not in _FULL_SCALE:
        raise InputError(f"expected a pixel type {_DTYPE_NAMES}, got {dtype}")
    return _FULL_SCALE[dtype]


# --------------------------------------------------------------------------------------
# EXIF
# --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Exif:
    """The EXIF values rectify uses; ``None`` where a value is absent or unusable.

    Attributes
    ----------
    orientation : int or None
        Tag 0x0112, 1 to 8 (see :func:`orientation_matrix`); other values give ``None``.
    focal_length_mm : float or None
        Tag 0x920A, the lens focal length in millimetres.
    focal_length_35mm : float or None
        Tag 0xA405, the focal length a 36 × 24 mm frame would need for the same angle of
        view (0, "unknown", gives ``None``).
    focal_plane_x_resolution, focal_plane_y_resolution : float or None
        Tags 0xA20E and 0xA20F, pixels per ``focal_plane_resolution_unit`` on the sensor,
        for an image of ``pixel_x_dimension × pixel_y_dimension`` pixels.
    focal_plane_resolution_unit : int or None
        Tag 0xA210: 2 inch (the EXIF default), 3 centimetre, 4 millimetre, 5 micrometre.
    pixel_x_dimension, pixel_y_dimension : int or None
        Tags 0xA002 and 0xA003, the width and height the camera recorded.
    make, model : str or None
        Tags 0x010F and 0x0110.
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

    def focal_length_px(self, width: int, height: int) -> float | None:
        """Focal length in pixels for an image of ``width × height`` pixels, or ``None``.

        Two sources, in this order:

        1. ``focal_length_mm × focal_plane_x_resolution`` (converted to pixels per mm by
           ``focal_plane_resolution_unit``), rescaled by
           ``max(width, height) / max(pixel_x_dimension, pixel_y_dimension)`` when the
           recorded dimensions are present (so a reduced or resized copy gets its own
           value; the long side makes this independent of the orientation);
        2. ``focal_length_35mm / DIAGONAL_35MM × hypot(width, height)``: the 35 mm
           equivalent refers to the diagonal of a 36 × 24 mm frame,
           :data:`rectify.camera.DIAGONAL_35MM` = hypot(36, 24) = 43.27 mm.

        Parameters
        ----------
        width, height : int
            Size of the image the focal length is wanted for. Without recorded pixel
            dimensions, source 1 assumes this is the size the camera recorded.

        Returns
        -------
        float or None
            The focal length in pixels, ``None`` when the EXIF holds neither source.
        """
        if width <= 0 or height <= 0:
            raise InputError(f"expected a positive image size, got {width} x {height}")
        mm_per_unit = _MM_PER_UNIT.get(
            2 if self.focal_plane_resolution_unit is None else self.focal_plane_resolution_unit
        )
        if self.focal_length_mm and self.focal_plane_x_resolution and mm_per_unit:
            f_px = self.focal_length_mm * self.focal_plane_x_resolution / mm_per_unit
            if self.pixel_x_dimension and self.pixel_y_dimension:
                recorded = max(self.pixel_x_dimension, self.pixel_y_dimension)
                f_px *= max(width, height) / recorded
            return f_px
        if self.focal_length_35mm:
            return self.focal_length_35mm / DIAGONAL_35MM * math.hypot(width, height)
        return None


class _Bad(Exception):
    """Internal: a header structure is truncated or makes no sense."""


# TIFF field types: size in bytes of one value.
_TIFF_TYPE_SIZE = {1: 1, 2: 1, 3: 2, 4: 4, 5: 8, 6: 1, 7: 1, 8: 2, 9: 4, 10: 8, 11: 4, 12: 8,
                   13: 4}
_TIFF_INT_FORMAT = {1: "B", 3: "H", 4: "I", 6: "b", 8: "h", 9: "i", 13: "I"}
_TIFF_MAX_ENTRIES = 4096
_TIFF_MAX_VALUE_BYTES = 65536
_PARSE_ERRORS = (_Bad, struct.error, ValueError, OverflowError, IndexError, ZeroDivisionError)

_TAG_IMAGE_WIDTH = 0x0100
_TAG_IMAGE_LENGTH = 0x0101
_TAG_ORIENTATION = 0x0112
_TAG_MAKE = 0x010F
_TAG_MODEL = 0x0110
_TAG_EXIF_IFD = 0x8769
_TAG_FOCAL_LENGTH = 0x920A
_TAG_FOCAL_35MM = 0xA405
_TAG_FOCAL_PLANE_X = 0xA20E
_TAG_FOCAL_PLANE_Y = 0xA20F
_TAG_FOCAL_PLANE_UNIT = 0xA210
_TAG_PIXEL_X = 0xA002
_TAG_PIXEL_Y = 0xA003

_Reader = Callable[[int, int], bytes]


def _bytes_reader(data: bytes) -> _Reader:
    def read(offset: int, n: int) -> bytes:
        if offset < 0 or n < 0 or offset + n > len(data):
            raise _Bad
        return data[offset : offset + n]

    return read


def _file_reader(f: io.BufferedIOBase) -> _Reader:
    def read(offset: int, n: int) -> bytes:
        f.seek(offset)
        chunk = f.read(n)
        if len(chunk) < n:
            raise _Bad
        return chunk

    return read


@dataclasses.dataclass(frozen=True)
class _Entry:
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
    text = data.split(b"\0", 1)[0].decode("utf-8", "replace").strip()
    return text or None


def _positive(value: float | None) -> float | None:
    return value if value is not None and math.isfinite(value) and value > 0 else None


def _positive_int(value: float | None) -> int | None:
    value = _positive(value)
    return int(value) if value is not None and value == int(value) else None


def _parse_tiff(
    read: _Reader,
) -> tuple[Exif, tuple[str, _Entry] | None, tuple[int, int] | None]:
    """Parse a TIFF structure: the :class:`Exif`, IFD0's orientation entry, IFD0's size.

    Raises ``_Bad`` when the header or IFD0 cannot be read; a broken Exif sub-IFD only
    leaves its values out.
    """
    head = read(0, 8)
    if head[:2] == b"II":
        bo = "<"
    elif head[:2] == b"MM":
        bo = ">"
    else:
        raise _Bad
    magic, ifd0_offset = struct.unpack(bo + "HI", head[2:8])
    if magic != 42:  # 43 is BigTIFF: not parsed
        raise _Bad
    ifd0 = _read_ifd(read, bo, ifd0_offset)
    sub: dict[int, _Entry] = {}
    pointer = _number(read, bo, ifd0.get(_TAG_EXIF_IFD))
    if pointer is not None:
        try:
            sub = _read_ifd(read, bo, int(pointer))
        except _PARSE_ERRORS:
            sub = {}

    orientation = _positive_int(_number(read, bo, ifd0.get(_TAG_ORIENTATION)))
    exif = Exif(
        orientation=orientation if orientation is not None and orientation <= 8 else None,
        focal_length_mm=_positive(_number(read, bo, sub.get(_TAG_FOCAL_LENGTH))),
        focal_length_35mm=_positive(_number(read, bo, sub.get(_TAG_FOCAL_35MM))),
        focal_plane_x_resolution=_positive(_number(read, bo, sub.get(_TAG_FOCAL_PLANE_X))),
        focal_plane_y_resolution=_positive(_number(read, bo, sub.get(_TAG_FOCAL_PLANE_Y))),
        focal_plane_resolution_unit=_positive_int(
            _number(read, bo, sub.get(_TAG_FOCAL_PLANE_UNIT))
        ),
        pixel_x_dimension=_positive_int(_number(read, bo, sub.get(_TAG_PIXEL_X))),
        pixel_y_dimension=_positive_int(_number(read, bo, sub.get(_TAG_PIXEL_Y))),
        make=_text(read, bo, ifd0.get(_TAG_MAKE)),
        model=_text(read, bo, ifd0.get(_TAG_MODEL)),
    )
    entry = ifd0.get(_TAG_ORIENTATION)
    width = _positive_int(_number(read, bo, ifd0.get(_TAG_IMAGE_WIDTH)))
    height = _positive_int(_number(read, bo, ifd0.get(_TAG_IMAGE_LENGTH)))
    size = (width, height) if width and height else None
    return exif, ((bo, entry) if entry is not None else None), size


def _parse_exif_block(data: bytes | None) -> Exif:
    """Parse a raw EXIF block (a TIFF structure, optionally prefixed ``Exif\\0\\0``)."""
    if not data:
        return Exif()
    if data.startswith(b"Exif\0\0"):
        data = data[6:]
    try:
        exif, _, _ = _parse_tiff(_bytes_reader(data))
    except _PARSE_ERRORS:
        return Exif()
    return exif


@dataclasses.dataclass(frozen=True)
class _JpegFrame:
    precision: int
    height: int
    width: int
    components: int


@dataclasses.dataclass(frozen=True)
class _Probe:
    """What the header bytes tell before decoding."""

    kind: str | None  # "jpeg", "png", "tiff", "webp" or None
    exif: Exif = Exif()
    size: tuple[int, int] | None = None  # stored (width, height) from the header
    jpeg_frame: _JpegFrame | None = None
    truncated: str | None = None  # why the file is known to be cut short
    tiff_orientation: tuple[str, _Entry] | None = None  # IFD0 orientation entry of a TIFF


_JPEG_NO_EOI = "truncated JPEG: no end-of-image marker"
_SOF_MARKERS = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
_JPEG_STANDALONE = frozenset(range(0xD0, 0xD8)) | {0x01, 0xD8}
_JPEG_TAIL_BYTES = 1 << 20
_CHUNK_CAP = 1 << 20


def _scan_jpeg(f: io.BufferedIOBase, size: int) -> _Probe:
    """Walk the JPEG marker segments up to the first scan: EXIF, frame header, EOI."""
    exif_block: bytes | None = None
    frame: _JpegFrame | None = None
    scan_start: int | None = None
    pos = 2
    while pos + 4 <= size:
        f.seek(pos)
        if f.read(1) != b"\xff":
            break
        marker = 0xFF
        while marker == 0xFF:  # fill bytes
            byte = f.read(1)
            if not byte:
                return _Probe("jpeg", _parse_exif_block(exif_block), jpeg_frame=frame,
                              truncated=_JPEG_NO_EOI)
            marker = byte[0]
        pos = f.tell()
        if marker in _JPEG_STANDALONE:
            continue
        if marker == 0xD9:
            break
        length_bytes = f.read(2)
        if len(length_bytes) < 2:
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
    truncated = None
    if scan_start is not None:
        tail_start = max(scan_start, size - _JPEG_TAIL_BYTES)
        f.seek(tail_start)
        if b"\xff\xd9" not in f.read():
            truncated = _JPEG_NO_EOI
    size = (frame.width, frame.height) if frame and frame.width and frame.height else None
    return _Probe("jpeg", _parse_exif_block(exif_block), size, frame, truncated)


def _scan_png(f: io.BufferedIOBase, size: int) -> _Probe:
    pos = 8
    dims: tuple[int, int] | None = None
    exif = Exif()
    while pos + 8 <= size:
        f.seek(pos)
        length, ctype = struct.unpack(">I4s", f.read(8))
        if ctype == b"IEND":
            return _Probe("png", exif, dims)
        if ctype == b"IHDR" and length >= 8:
            dims = struct.unpack(">II", f.read(8))
        elif ctype == b"eXIf" and exif == Exif():
            exif = _parse_exif_block(f.read(min(length, _CHUNK_CAP)))
        pos += 12 + length
    return _Probe("png", exif, dims, truncated="truncated PNG: no IEND chunk")


def _webp_size(fourcc: bytes, data: bytes) -> tuple[int, int] | None:
    """Canvas size from a WebP ``VP8X``, ``VP8L`` or ``VP8 `` chunk's first bytes."""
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
    pos = 12
    dims: tuple[int, int] | None = None
    exif = Exif()
    while pos + 8 <= size:
        f.seek(pos)
        fourcc, length = struct.unpack("<4sI", f.read(8))
        if fourcc == b"EXIF":
            exif = _parse_exif_block(f.read(min(length, _CHUNK_CAP)))
        elif dims is None:
            dims = _webp_size(fourcc, f.read(min(length, 10)))
        pos += 8 + length + (length & 1)
    return _Probe("webp", exif, dims)


def _scan_tiff(f: io.BufferedIOBase) -> _Probe:
    try:
        exif, orientation, dims = _parse_tiff(_file_reader(f))
    except _PARSE_ERRORS:
        return _Probe("tiff")
    return _Probe("tiff", exif, dims, tiff_orientation=orientation)


def _open_for_reading(path: Path) -> io.BufferedReader:
    # a FIFO or a device would block the open or never end the read: refused first
    check_regular_file(path, "image file")
    try:
        return open(path, "rb")
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror})") from None


def _probe(path: Path) -> _Probe:
    with _open_for_reading(path) as f:
        size = os.fstat(f.fileno()).st_size
        magic = f.read(12)
        try:
            if magic[:2] == b"\xff\xd8":
                return _scan_jpeg(f, size)
            if magic[:8] == b"\x89PNG\r\n\x1a\n":
                return _scan_png(f, size)
            if magic[:4] in (b"II*\0", b"MM\0*"):
                return _scan_tiff(f)
            if magic[:4] == b"RIFF" and magic[8:12] == b"WEBP":
                return _scan_webp(f, size)
        except _PARSE_ERRORS:
            return _Probe(None)
    return _Probe(None)


def read_exif(path: str | os.PathLike) -> Exif:
    """Read the EXIF values of an image file without decoding its pixels.

    Parameters
    ----------
    path : str or path-like
        A JPEG, PNG, WebP or TIFF file; other formats give an empty :class:`Exif`.

    Returns
    -------
    Exif
        The parsed values; an empty ``Exif()`` when the file has no EXIF or the EXIF
        cannot be parsed.

    Raises
    ------
    InputError
        The file does not exist or cannot be read.
    """
    return _probe(Path(path)).exif


# --------------------------------------------------------------------------------------
# Orientation
# --------------------------------------------------------------------------------------

_ORIENTATION_AFFINE = {
    # orientation: (display col, display row) as rows of [a, b, k_w, k_h] meaning
    # a*col + b*row + k_w*(W - 1) + k_h*(H - 1) for a stored image W wide, H high
    1: ((1, 0, 0, 0), (0, 1, 0, 0)),
    2: ((-1, 0, 1, 0), (0, 1, 0, 0)),
    3: ((-1, 0, 1, 0), (0, -1, 0, 1)),
    4: ((1, 0, 0, 0), (0, -1, 0, 1)),
    5: ((0, 1, 0, 0), (1, 0, 0, 0)),
    6: ((0, -1, 0, 1), (1, 0, 0, 0)),
    7: ((0, -1, 0, 1), (-1, 0, 1, 0)),
    8: ((0, 1, 0, 0), (-1, 0, 1, 0)),
}


def _check_orientation(orientation: int) -> int:
    if orientation not in _ORIENTATION_AFFINE:
        raise InputError(f"expected an EXIF orientation 1 to 8, got {orientation!r}")
    return int(orientation)


def orientation_matrix(orientation: int, width: int, height: int) -> np.ndarray:
    """The ``(3, 3)`` matrix from stored to displayed pixel coordinates.

    ``[col_d, row_d, 1]ᵀ = M @ [col_s, row_s, 1]ᵀ`` for a stored image ``width`` (W) by
    ``height`` (H) pixels, with pixel centres at integers. The eight EXIF cases, with what
    the stored row 0 and column 0 become on screen, and the array operation
    :func:`apply_orientation` performs (``a`` stored, ``aᵀ = a.swapaxes(0, 1)``):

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

    Value 6 is the usual portrait photograph of a camera held with its grip up: the viewer
    turns the stored image a quarter turn clockwise as seen on the screen (x right, y
    down); value 8 a quarter turn anticlockwise.

    Parameters
    ----------
    orientation : int
        EXIF orientation, 1 to 8.
    width, height : int
        Size of the stored image in pixels.

    Returns
    -------
    numpy.ndarray
        ``(3, 3)`` float64 matrix; the displayed image is ``H × W`` for 5 to 8.
    """
    rows = _ORIENTATION_AFFINE[_check_orientation(orientation)]
    m = np.zeros((3, 3))
    for i, (a, b, k_w, k_h) in enumerate(rows):
        m[i] = (a, b, k_w * (width - 1) + k_h * (height - 1))
    m[2, 2] = 1.0
    return m


def apply_orientation(pixels: np.ndarray, orientation: int) -> np.ndarray:
    """Show a stored pixel array as a viewer would, for an EXIF orientation 1 to 8.

    Parameters
    ----------
    pixels : numpy.ndarray
        ``(H, W)`` or ``(H, W, C)`` stored pixels.
    orientation : int
        EXIF orientation; the eight cases are tabulated in :func:`orientation_matrix`.

    Returns
    -------
    numpy.ndarray
        The displayed pixels, C-contiguous (a copy unless ``orientation`` is 1).
    """
    orientation = _check_orientation(orientation)
    a = pixels.swapaxes(0, 1) if orientation >= 5 else pixels
    flip_cols = orientation in (2, 3, 6, 7)
    flip_rows = orientation in (3, 4, 7, 8)
    a = a[::-1 if flip_rows else 1, ::-1 if flip_cols else 1]
    return np.ascontiguousarray(a)


# --------------------------------------------------------------------------------------
# Reading images
# --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class Image:
    """A decoded image, as a viewer shows it unless read with ``ignore_exif=True``.

    Attributes
    ----------
    pixels : numpy.ndarray
        ``(H, W)`` grey, ``(H, W, 3)`` BGR or ``(H, W, 4)`` BGRA (OpenCV channel order),
        dtype ``uint8``, ``uint16`` or ``float32`` as stored in the file; C-contiguous.
    path : pathlib.Path
        The file it was read from.
    exif : Exif
        The file's EXIF values (read even when ``ignore_exif=True``).
    orientation : int
        The EXIF orientation that was applied to the stored pixels; 1 when the file has
        none or it was ignored.
    scale : int
        The reduction factor applied: 1, 2, 4 or 8 (see the module notes on its geometry).
    full_size : tuple of int
        ``(width, height)`` of the displayed image at full resolution.
    """

    pixels: np.ndarray
    path: Path
    exif: Exif
    orientation: int
    scale: int
    full_size: tuple[int, int]

    def __repr__(self) -> str:
        return (
            f"Image(path={str(self.path)!r}, shape={self.pixels.shape}, "
            f"dtype={self.pixels.dtype}, orientation={self.orientation}, scale={self.scale})"
        )

    @property
    def height(self) -> int:
        """Number of rows of :attr:`pixels`."""
        return int(self.pixels.shape[0])

    @property
    def width(self) -> int:
        """Number of columns of :attr:`pixels`."""
        return int(self.pixels.shape[1])

    @property
    def channels(self) -> int:
        """1 (grey), 3 (BGR) or 4 (BGRA)."""
        return 1 if self.pixels.ndim == 2 else int(self.pixels.shape[2])

    @property
    def reduced_from_full(self) -> np.ndarray:
        """``(3, 3)`` matrix from full-resolution to :attr:`pixels` coordinates.

        Both in the displayed frame, ``(col, row, 1)`` column vectors. It is
        ``diag(1/s, 1/s, 1)`` with the offset ``0.5/s - 0.5`` of the stored-frame formula
        ``(c + 0.5)/s - 0.5``, plus ``ceil(n/s) - n/s`` on each displayed axis the
        orientation reversed (the reduced grid starts at the stored origin). The identity
        for ``scale == 1``. A warp whose mapping gives full-resolution source coordinates
        samples :attr:`pixels` through ``reduced_from_full @ image_from_object``.
        """
        s = self.scale
        stored_from_reduced_grid = np.array(
            [[1.0 / s, 0.0, 0.5 / s - 0.5], [0.0, 1.0 / s, 0.5 / s - 0.5], [0.0, 0.0, 1.0]]
        )
        full_w, full_h = self.full_size
        swapped = self.orientation >= 5
        stored_full = (full_h, full_w) if swapped else (full_w, full_h)
        stored_reduced = (self.height, self.width) if swapped else (self.width, self.height)
        display_from_stored_full = orientation_matrix(self.orientation, *stored_full)
        display_from_stored_reduced = orientation_matrix(self.orientation, *stored_reduced)
        return (
            display_from_stored_reduced
            @ stored_from_reduced_grid
            @ np.linalg.inv(display_from_stored_full)
        )


_REDUCED_COLOR = {2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4,
                  8: cv2.IMREAD_REDUCED_COLOR_8}
_REDUCED_GREY = {2: cv2.IMREAD_REDUCED_GRAYSCALE_2, 4: cv2.IMREAD_REDUCED_GRAYSCALE_4,
                 8: cv2.IMREAD_REDUCED_GRAYSCALE_8}


#: The first words of what the codec libraries print on file descriptor 2: libjpeg's
#: warnings (the ``JWRN_*`` messages of its ``jerror.h``) and libpng's warnings and errors.
_CODEC_MESSAGES = (
    "Corrupt JPEG data", "Premature end of JPEG file", "Unknown Adobe color transform",
    "Inconsistent progression sequence", "Warning: unknown JFIF revision",
    "Invalid SOS parameters", "Application transferred too many scanlines", "libpng ",
)

#: What libjpeg and libpng print for data they had to guess (the image would contain grey
#: filler) or could not decode.
_CORRUPT = ("Corrupt JPEG data", "Premature end of JPEG file", "libpng error")


@dataclasses.dataclass
class _Capture:
    """Descriptor 2 pointed at an unnamed temporary file; OpenCV's log level before."""

    log_level: int
    file: io.BufferedRandom | None = None  # None: descriptor 2 was left alone
    saved_fd: int = -1  # a duplicate of the real descriptor 2


_capture_lock = threading.Lock()
_capture: _Capture | None = None
_capture_users = 0


def _start_capture() -> _Capture:
    logging = cv2.utils.logging
    capture = _Capture(logging.getLogLevel())
    logging.setLogLevel(logging.LOG_LEVEL_SILENT)
    file = saved = None
    try:
        file = tempfile.TemporaryFile()
        saved = os.dup(2)
        os.dup2(file.fileno(), 2)
    except OSError:  # no descriptor 2 to redirect, or no temporary file: nothing captured
        if saved is not None:
            os.close(saved)
        if file is not None:
            file.close()
        return capture
    capture.file, capture.saved_fd = file, saved
    return capture


def _end_capture(capture: _Capture) -> bytes:
    """Point descriptor 2 back where it was; what it received meanwhile."""
    cv2.utils.logging.setLogLevel(capture.log_level)
    if capture.file is None:
        return b""
    try:
        os.dup2(capture.saved_fd, 2)
    finally:
        os.close(capture.saved_fd)
        try:
            data = _read_from(capture.file, 0)
        finally:
            capture.file.close()
    return data


def _read_from(file: io.BufferedRandom, offset: int) -> bytes:
    """What the capture file holds from ``offset`` on, leaving the shared position alone."""
    size = os.fstat(file.fileno()).st_size
    return os.pread(file.fileno(), max(0, size - offset), offset) if size > offset else b""


def _split_codec_lines(data: bytes) -> tuple[list[str], bytes]:
    """The codec messages among captured lines, and the other lines as they were."""
    codec: list[str] = []
    other: list[bytes] = []
    for line in data.splitlines(keepends=True):
        text = line.decode("utf-8", "replace").strip()
        if text.startswith(_CODEC_MESSAGES):
            codec.append(text)
        else:
            other.append(line)
    return codec, b"".join(other)


def _write_fd2(data: bytes) -> None:
    with contextlib.suppress(OSError):
        view = memoryview(data)
        while view:
            view = view[os.write(2, view):]


@contextlib.contextmanager
def _quiet_opencv() -> Iterator[list[str]]:
    """Silence OpenCV's log and capture what its codec libraries print, while a codec runs.

    Meant to enclose a single ``cv2.imdecode`` or ``cv2.imencode`` call and nothing else.
    OpenCV's own log is switched off; libjpeg and libpng print their warnings straight to
    file descriptor 2 (no OpenCV function reports them: ``cv2.imdecodeWithMetadata`` returns
    metadata only, and OpenCV's log never sees them), so that descriptor is pointed at an
    unnamed temporary file and the codec messages it received while the block ran are
    yielded as a list of lines, filled when the block ends. Failures and corrupt data become
    rectify errors with their own message: the command line promises a single ``error:``
    line.

    Descriptor 2 is pointed back when the block ends, however it ends, and any other line
    that reached it meanwhile (another thread's output, say) is written to it then rather
    than lost; only a crash inside the codec call itself loses what its crash handler
    prints to descriptor 2 (the exit status still tells). Nested and concurrent uses share
    one capture, set up by the first and undone by the last; each receives the codec
    messages printed while its own block ran, so with several threads decoding at once a
    message may be reported to another of them as well, but never missed.
    """
    global _capture, _capture_users
    with _capture_lock:
        if _capture is None:
            _capture = _start_capture()
        capture = _capture
        _capture_users += 1
        start = 0 if capture.file is None else os.fstat(capture.file.fileno()).st_size
    mine: list[str] = []
    try:
        yield mine
    finally:
        with _capture_lock:
            _capture_users -= 1
            if _capture_users == 0:
                _capture = None
                data = _end_capture(capture)
                codec, _ = _split_codec_lines(data[start:])
                _, other = _split_codec_lines(data)
                _write_fd2(other)
            elif capture.file is not None:
                codec, _ = _split_codec_lines(_read_from(capture.file, start))
            else:
                codec = []
            mine.extend(codec)


#: What OpenCV's allocator and libpng say when memory runs out.
_OUT_OF_MEMORY = ("Insufficient memory", "Failed to allocate", "Out of memory",
                  "out of memory")


def _cannot_decode(path: Path, why: str = "unsupported format or corrupt file") -> InputError:
    return InputError(f"cannot decode {path} as an image ({why})")


def _decode(path: Path, flags: int, probe: _Probe) -> np.ndarray:
    """Decode in the stored pixel order (never letting OpenCV apply an orientation)."""
    try:
        data = np.fromfile(path, np.uint8)
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror or e})") from None
    if probe.kind == "tiff" and probe.tiff_orientation is not None:
        # OpenCV's TIFF decoder applies the orientation tag itself, whatever the flags
        # (and fails on 5 to 8): decode a copy whose tag reads 1.
        bo, entry = probe.tiff_orientation
        fmt = {3: "H", 4: "I"}.get(entry.type)
        if fmt is not None and entry.count == 1 and entry.field_offset + 4 <= data.size:
            struct.pack_into(bo + fmt, data, entry.field_offset, 1)
    pixels, failure = None, ""
    with _quiet_opencv() as messages:
        try:
            pixels = cv2.imdecode(data, flags)
        except cv2.error as e:
            failure = str(e)
    del data
    if any(m in failure for m in _OUT_OF_MEMORY) or any(
            m in line for line in messages for m in _OUT_OF_MEMORY):
        size = "" if probe.size is None else f" for its {probe.size[0]} x {probe.size[1]} pixels"
        raise InputError(f"cannot decode {path}: not enough memory{size}")
    corrupt = [m for m in messages if m.startswith(_CORRUPT)]
    if corrupt:
        # as GDAL does by default: data the decoder had to invent is no image to survey on
        raise _cannot_decode(path, corrupt[0].rstrip("."))
    if pixels is None or pixels.size == 0:
        raise _cannot_decode(path)
    return pixels


def _check_pixels(pixels: np.ndarray, path: Path) -> np.ndarray:
    if pixels.dtype not in _FULL_SCALE:
        raise InputError(f"{path}: unsupported pixel type {pixels.dtype}: expected "
                         f"{_DTYPE_NAMES}")
    if pixels.ndim == 3 and pixels.shape[2] == 1:
        pixels = pixels[:, :, 0]
    if pixels.ndim == 3 and pixels.shape[2] not in (3, 4):
        raise InputError(f"{path}: unsupported image with {pixels.shape[2]} channels: expected "
                         "1 (grey), 3 (BGR) or 4 (BGRA)")
    return pixels


def _reduce_area(pixels: np.ndarray, s: int) -> np.ndarray:
    """Box-average ``s × s`` blocks from the top-left corner, edge pixels repeated."""
    h, w = pixels.shape[:2]
    h_r, w_r = -(-h // s), -(-w // s)
    if h_r * s != h or w_r * s != w:
        pixels = cv2.copyMakeBorder(pixels, 0, h_r * s - h, 0, w_r * s - w,
                                    cv2.BORDER_REPLICATE)
    if pixels.ndim == 3 and pixels.shape[2] == 4:
        reduced = cv2.resize(premultiply(pixels), (w_r, h_r), interpolation=cv2.INTER_AREA)
        return unpremultiply(reduced, dtype=pixels.dtype)
    return cv2.resize(pixels, (w_r, h_r), interpolation=cv2.INTER_AREA)


def _check_decoded_size(path: Path, probe: _Probe, reduce: int, by_decoder: bool,
                        max_pixels: int | None) -> None:
    """Refuse, before decoding, an image whose declared size decodes to more pixels than
    ``max_pixels`` (a JPEG reduced by its decoder counts reduced)."""
    if max_pixels is None or probe.size is None:
        return
    width, height = probe.size
    if by_decoder:
        width, height = -(-width // reduce), -(-height // reduce)
    if width * height <= max_pixels:
        return
    how = f" decoded at 1/{reduce}" if by_decoder else ""
    raise InputError(
        f"{path}: the image is {probe.size[0]} x {probe.size[1]} pixels by its header"
        f"{how} ({megapixels(width * height)} MP{' decoded' if by_decoder else ''}), more "
        f"than the limit of {megapixels(max_pixels)} MP on pixels decoded; raise "
        "--max-pixels to read it")


def read_image(path: str | os.PathLike, *, ignore_exif: bool = False, reduce: int = 1,
               max_pixels: int | None = DEFAULT_MAX_PIXELS) -> Image:
    """Read an image file through OpenCV, keeping its pixel type and channels.

    Parameters
    ----------
    path : str or path-like
        Any format OpenCV decodes (PNG, JPEG, TIFF, WebP, …). Decoded with
        ``cv2.IMREAD_UNCHANGED``: 16-bit, float32 and alpha are kept.
    ignore_exif : bool
        Keep the stored pixel order instead of applying the EXIF orientation.
    reduce : int
        1, 2, 4 or 8: return an image this many times smaller on each axis, of
        ``ceil(W / reduce) × ceil(H / reduce)`` pixels; the geometry is in the module
        notes and :attr:`Image.reduced_from_full`. 8-bit JPEG files are reduced while
        decoding, others with a box average.
    max_pixels : int or None
        Refuse, before decoding, an image whose header declares more pixels than this
        (counted after a JPEG's reduction in the decoder, the only one that saves
        memory); None: no limit. Formats whose size the header parser does not read are
        checked once decoded.

    Returns
    -------
    Image
        Pixels ``(H, W)`` grey, ``(H, W, 3)`` BGR or ``(H, W, 4)`` BGRA, in OpenCV channel
        order, dtype ``uint8``, ``uint16`` or ``float32``, as a viewer shows the image.

    Raises
    ------
    InputError
        ``IMAGE: no such file``; a file that cannot be decoded (unknown format, corrupt or
        truncated); a pixel type other than uint8, uint16, float32; a channel count other
        than 1, 3 or 4; ``reduce`` not one of 1, 2, 4, 8; more pixels than ``max_pixels``;
        not enough memory to decode it.
    """
    path = Path(path)
    if reduce not in REDUCTIONS or isinstance(reduce, bool):
        raise InputError(f"reduce must be one of 1, 2, 4, 8, got {reduce!r}")
    probe = _probe(path)
    if probe.truncated:
        raise _cannot_decode(path, probe.truncated)
    frame = probe.jpeg_frame
    by_decoder = (reduce > 1 and frame is not None and frame.precision == 8
                  and frame.height > 0 and frame.width > 0)
    _check_decoded_size(path, probe, reduce, by_decoder, max_pixels)
    if by_decoder:
        modes = _REDUCED_GREY if frame.components == 1 else _REDUCED_COLOR
        pixels = _decode(path, modes[reduce] | cv2.IMREAD_IGNORE_ORIENTATION, probe)
        stored_full = (frame.width, frame.height)
        expected = (-(-frame.height // reduce), -(-frame.width // reduce))
        if pixels.shape[:2] != expected:
            raise _cannot_decode(path, f"the reduced decoder gave {pixels.shape[:2]}, "
                                       f"expected {expected}")
    else:
        pixels = _decode(path, cv2.IMREAD_UNCHANGED, probe)
    pixels = _check_pixels(pixels, path)
    if not by_decoder:
        stored_full = (pixels.shape[1], pixels.shape[0])
        if probe.size is None:
            _check_decoded_size(path, dataclasses.replace(probe, size=stored_full), 1, False,
                                max_pixels)
        if reduce > 1:
            pixels = _reduce_area(pixels, reduce)

    orientation = _applied_orientation(probe, ignore_exif)
    pixels = apply_orientation(pixels, orientation)
    full_size = stored_full[::-1] if orientation >= 5 else stored_full
    return Image(pixels=pixels, path=path, exif=probe.exif, orientation=orientation,
                 scale=reduce, full_size=(int(full_size[0]), int(full_size[1])))


def _applied_orientation(probe: _Probe, ignore_exif: bool) -> int:
    return 1 if ignore_exif or probe.exif.orientation is None else probe.exif.orientation


def image_size(path: str | os.PathLike, *, ignore_exif: bool = False) -> tuple[int, int]:
    """``(width, height)`` of an image as :func:`read_image` shows it at full resolution.

    Read from the file header (JPEG frame header, PNG ``IHDR``, TIFF IFD0, WebP ``VP8X``,
    ``VP8L`` or ``VP8`` chunk) without decoding the pixels; other formats are decoded.
    A file whose header is sound may still fail to decode in :func:`read_image`.

    Parameters
    ----------
    path : str or path-like
        The image file.
    ignore_exif : bool
        Give the stored size instead of the displayed one (they differ for EXIF
        orientations 5 to 8).

    Returns
    -------
    tuple of int
        ``(width, height)`` in pixels.

    Raises
    ------
    InputError
        As :func:`read_image`, for a missing file or one that cannot be decoded.
    """
    path = Path(path)
    probe = _probe(path)
    if probe.truncated:
        raise _cannot_decode(path, probe.truncated)
    if probe.size is not None:
        width, height = probe.size
        if width < 1 or height < 1:
            raise _cannot_decode(path, f"its header declares {width} x {height} pixels")
    else:
        pixels = _check_pixels(_decode(path, cv2.IMREAD_UNCHANGED, probe), path)
        height, width = pixels.shape[:2]
    if _applied_orientation(probe, ignore_exif) >= 5:
        width, height = height, width
    return int(width), int(height)


# --------------------------------------------------------------------------------------
# Writing images
# --------------------------------------------------------------------------------------

_JPEG = (".jpg", ".jpeg")
_BASE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".tif", ".tiff")
_FORMAT_NAMES = {".png": "PNG", ".jpg": "JPEG", ".jpeg": "JPEG", ".tif": "TIFF",
                 ".tiff": "TIFF", ".webp": "WebP"}

#: The longest side each format holds as OpenCV's codecs write it: libjpeg's
#: ``JPEG_MAX_DIMENSION``, libwebp's ``WEBP_MAX_DIMENSION`` and libpng's default user
#: limits ``PNG_USER_WIDTH_MAX`` and ``PNG_USER_HEIGHT_MAX`` (which libpng applies when
#: writing too).
_MAX_SIDE = {".jpg": 65500, ".jpeg": 65500, ".webp": 16383, ".png": 1_000_000}

#: OpenCV writes classic TIFF (32-bit file offsets) and float32 pixels uncompressed.
_TIFF_MAX_BYTES = 1 << 32


def writable_extensions() -> tuple[str, ...]:
    """The extensions :func:`write_image` accepts: ``.webp`` too when OpenCV encodes it."""
    if cv2.haveImageWriter("x.webp"):
        return (*_BASE_EXTENSIONS, ".webp")
    return _BASE_EXTENSIONS


def _describe(dtype: np.dtype | None, channels: int | None) -> str:
    kind = None if channels is None else {1: "grey", 3: "BGR", 4: "BGRA"}[channels]
    return " ".join(str(v) for v in (kind, dtype) if v is not None)


def _index(value, what: str) -> int:
    try:
        if isinstance(value, bool):
            raise TypeError
        return operator.index(value)
    except TypeError:
        raise InputError(f"{what}: expected an integer, got {value!r}") from None


def _larger_formats(side: int) -> str:
    return ".png or .tif" if side <= _MAX_SIDE[".png"] else ".tif"


def check_writable_format(
    path: str | os.PathLike,
    *,
    shape: tuple[int, int] | None = None,
    dtype: np.dtype | type | str | None = None,
    channels: int | None = None,
    quality: int | None = None,
) -> Path:
    """Refuse an image the format chosen by ``path``'s extension cannot hold unchanged.

    All the rules of :func:`write_image` (which calls this function), so that an output can
    be refused before any decoding or warping: each rule is checked as far as the values
    given allow, and a value left out (``None``) is assumed acceptable. The file system is
    not looked at (see :func:`rectify.files.check_writable` for that).

    ===========  ==============================  =======  ==================
    extension    pixel types; channels           quality  longest side, px
    ===========  ==============================  =======  ==================
    .png         uint8, uint16; 1, 3, 4          —        1 000 000
    .tif, .tiff  uint8, uint16, float32; all     —        —
    .jpg, .jpeg  uint8; 1, 3                     1–100    65 500
    .webp        uint8; 3, 4 (if OpenCV has it)  1–100    16 383
    ===========  ==============================  =======  ==================

    The side limits are those of libpng (its default user limit, applied when writing too),
    libjpeg and libwebp. OpenCV writes classic TIFF, whose 32-bit offsets cannot reach past
    4 GiB, and float32 TIFF uncompressed: float32 pixel data of 4 GiB or more is refused
    (LZW-compressed uint8 and uint16 TIFF files have no size known in advance). Extensions
    are compared case-insensitively. Channels are 1 (grey), 3 (BGR) and 4 (BGRA).

    Parameters
    ----------
    path : str or path-like
        The output file; only its extension is used.
    shape : tuple of int, optional
        ``(height, width)`` of the image in pixels (numpy order, ``pixels.shape[:2]``).
    dtype : numpy dtype, type or name, optional
        The pixel type: ``uint8``, ``uint16`` or ``float32``.
    channels : int, optional
        1 (grey), 3 (BGR) or 4 (BGRA).
    quality : int, optional
        JPEG or WebP quality, 1 to 100; refused for other formats.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    OutputError
        No extension or one not in :func:`writable_extensions` (the message lists them;
        ``.gif`` says why), a pixel type other than uint8, uint16 or float32, a channel
        count other than 1, 3 or 4, an empty image, a quality for PNG or TIFF or one
        outside 1 to 100, a pixel type or channel count the format cannot hold (JPEG:
        alpha, 16-bit or float; WebP: grey, 16-bit or float; PNG: float), a side longer
        than the format holds, float32 TIFF pixel data of 4 GiB or more.
    InputError
        ``shape`` is not two non-negative integers, or ``channels`` no integer.
    """
    path = Path(path)
    ext = path.suffix.lower()
    accepted = writable_extensions()
    if ext not in accepted:
        expected = f"expected one of {', '.join(accepted)}"
        if ext == ".gif":
            raise OutputError(f"{path}: cannot write .gif: GIF holds at most 256 colours, so "
                              f"it would not keep the pixels: use .png ({expected})")
        raise OutputError(f"{path}: cannot write {ext or 'a file without extension'}: "
                          f"{expected}")
    name = _FORMAT_NAMES[ext]

    if dtype is not None:
        try:
            dtype = np.dtype(dtype)
        except TypeError:
            raise OutputError(f"{path}: cannot write pixels of type {dtype!r}: expected "
                              f"{_DTYPE_NAMES}") from None
        if dtype not in _FULL_SCALE:
            raise OutputError(f"{path}: cannot write {dtype} pixels: expected {_DTYPE_NAMES}")
    if channels is not None:
        channels = _index(channels, "channels")
        if channels not in (1, 3, 4):
            raise OutputError(f"{path}: cannot write {channels}-channel pixels: expected 1 "
                              "(grey), 3 (BGR) or 4 (BGRA)")
    if shape is not None:
        if not isinstance(shape, Sequence) or len(shape) != 2:
            raise InputError(f"shape: expected (height, width), got {shape!r}")
        height, width = (_index(v, "shape") for v in shape)
        if height < 0 or width < 0:
            raise InputError(f"shape: expected (height, width) >= 0, got {shape!r}")
        if height == 0 or width == 0:
            raise OutputError(f"{path}: cannot write an empty image of shape "
                              f"{(height, width)}")
    what = _describe(dtype, channels)

    if ext in _JPEG or ext == ".webp":
        if dtype is not None and dtype != np.uint8:
            other = ".tif" if dtype.kind == "f" else ".png or .tif"
            raise OutputError(f"{path}: {name} holds 8-bit pixels only, got {what}: use {other}")
        if quality is not None and (isinstance(quality, bool)
                                    or not isinstance(quality, numbers.Integral)
                                    or not 1 <= quality <= 100):
            raise OutputError(f"{path}: quality must be an integer 1 to 100, got {quality!r}")
    elif quality is not None:
        raise OutputError(f"{path}: quality applies to .jpg, .jpeg and .webp only, not {ext}")
    if ext in _JPEG and channels == 4:
        raise OutputError(f"{path}: JPEG has no alpha channel, got {what}: use .png or "
                          ".tif, or drop the alpha")
    if ext == ".webp" and channels == 1:
        raise OutputError(f"{path}: WebP stores no grey images, got {what}: use .png")
    if ext == ".png" and dtype == np.float32:
        raise OutputError(f"{path}: PNG holds no float pixels, got {what}: use .tif")

    if shape is not None:
        side = max(height, width)
        if ext in _MAX_SIDE and side > _MAX_SIDE[ext]:
            raise OutputError(f"{path}: {name} holds at most {_MAX_SIDE[ext]} pixels on a "
                              f"side, got {width} x {height} pixels: use "
                              f"{_larger_formats(side)}")
        if ext in (".tif", ".tiff") and dtype == np.float32:
            size = height * width * (channels or 1) * dtype.itemsize
            if size >= _TIFF_MAX_BYTES:
                raise OutputError(f"{path}: float32 TIFF holds less than 4 GiB of pixels "
                                  f"(OpenCV writes them uncompressed), got {width} x "
                                  f"{height} {what} pixels, {size / 2**30:.1f} GiB: write "
                                  "a smaller image")
    return path


def _encoder_params(ext: str, quality: int | None) -> list[int]:
    """The ``cv2.imencode`` parameters, for an extension and quality already checked."""
    if ext in _JPEG:
        return [cv2.IMWRITE_JPEG_QUALITY, 95 if quality is None else int(quality)]
    if ext == ".webp":
        return [cv2.IMWRITE_WEBP_QUALITY, 101 if quality is None else int(quality)]
    return []


def write_image(path: str | os.PathLike, pixels: np.ndarray, *, overwrite: bool = False,
                quality: int | None = None, outputs: OutputSet | None = None) -> Path:
    """Write pixels to an image file, atomically.

    OpenCV writes a temporary file beside ``path`` that is renamed onto it on success, so
    a failure or Ctrl-C leaves neither a partial file nor the temporary one. Where the
    path is not UTF-8 (OpenCV's file functions crash on such names), or OpenCV fails to
    write (it does not say why), the pixels are encoded in memory with ``cv2.imencode``
    and the bytes written here, so that the operating system's reason (no space left,
    quota, read-only file system) is reported. The formats and what they hold are
    tabulated in :func:`check_writable_format`, which this function applies first.

    Parameters
    ----------
    path : str or path-like
        Target file; the format follows the extension (case-insensitive).
    pixels : numpy.ndarray
        ``(H, W)`` grey, ``(H, W, 3)`` BGR or ``(H, W, 4)`` BGRA, in OpenCV channel order;
        ``uint8``, ``uint16`` or ``float32``.
    overwrite : bool
        Replace an existing file.
    quality : int, optional
        JPEG or WebP quality, 1 to 100: JPEG 95 and lossless WebP when not given; refused
        for other formats.
    outputs : rectify.files.OutputSet, optional
        Write into this set of files, renamed into place by its commit (``overwrite`` is
        then the set's); by default the image is a set of its own.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    OutputError
        The file exists and ``overwrite`` is false, or its folder does not; pixels the
        format cannot hold unchanged (the rules of :func:`check_writable_format`); an
        array of another shape; OpenCV fails to encode; the file cannot be written
        (``PATH: cannot write: REASON``).
    """
    path = Path(path)
    pixels = np.asarray(pixels)
    if not (pixels.ndim == 2 or (pixels.ndim == 3 and pixels.shape[2] in (3, 4))):
        raise OutputError(f"{path}: cannot write an array of shape {pixels.shape}: expected "
                          "(H, W), (H, W, 3) or (H, W, 4)")
    channels = 1 if pixels.ndim == 2 else pixels.shape[2]
    check_writable_format(path, shape=pixels.shape[:2], dtype=pixels.dtype, channels=channels,
                          quality=quality)
    if outputs is None:
        check_writable(path, overwrite)
        with OutputSet(overwrite) as own:
            return _encode_into(own, path, pixels, quality)
    return _encode_into(outputs, path, pixels, quality)


def _encode_into(outputs: OutputSet, path: Path, pixels: np.ndarray,
                 quality: int | None) -> Path:
    """Encode checked pixels into a new temporary file of ``outputs`` for ``path``."""
    params = _encoder_params(path.suffix.lower(), quality)
    tmp = outputs.new(path)
    # OpenCV writes the file itself, encoding as it goes, where it can be given the name
    if not (_utf8(tmp) and _opencv(path, cv2.imwrite, os.fspath(tmp), pixels, params)):
        encoded = _opencv(path, cv2.imencode, path.suffix.lower(), pixels, params)
        if encoded is False:
            raise OutputError(f"{path}: OpenCV could not encode the image")
        try:
            tmp.write_bytes(encoded)
        except OSError as e:
            raise write_error(path, e) from None
    return path


def _opencv(path: Path, function, *args):
    """``cv2.imwrite`` or ``cv2.imencode`` quietly: True or the encoded bytes on
    success, False on failure; an OpenCV exception is an :class:`OutputError`."""
    with _quiet_opencv():
        try:
            result = function(*args)
        except cv2.error as e:
            failure = str(e).strip().splitlines()[-1] if str(e).strip() else "OpenCV error"
            raise OutputError(f"{path}: OpenCV could not write the image: {failure}") from None
    if isinstance(result, tuple):
        ok, encoded = result
        return encoded if ok else False
    return bool(result)


def _utf8(path: Path) -> bool:
    """Whether OpenCV can be given ``path``: its file name functions crash (segfault) on
    names that are not UTF-8 (which Python carries as surrogate escapes)."""
    try:
        os.fspath(path).encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


# --------------------------------------------------------------------------------------
# Premultiplied alpha
# --------------------------------------------------------------------------------------


def _check_bgra(pixels: np.ndarray, what: str) -> None:
    if pixels.ndim != 3 or pixels.shape[2] != 4:
        raise InputError(f"{what}: expected BGRA pixels of shape (H, W, 4), got {pixels.shape}")


def premultiply(pixels: np.ndarray) -> np.ndarray:
    """Multiply the colour of BGRA pixels by their alpha, as float32.

    ``B, G, R ← B·α/m, G·α/m, R·α/m`` where ``m`` is the full scale of the dtype (255,
    65535, 1.0); alpha is kept. Interpolating premultiplied colour lets no colour of
    transparent pixels bleed into their neighbours.

    Parameters
    ----------
    pixels : numpy.ndarray
        ``(H, W, 4)`` BGRA, ``uint8``, ``uint16`` or ``float32``.

    Returns
    -------
    numpy.ndarray
        ``(H, W, 4)`` float32 in the input's scale (alpha ``0 … m``): float32 keeps every
        uint8 and uint16 value, so :func:`unpremultiply` restores them exactly where
        alpha > 0.
    """
    pixels = np.asarray(pixels)
    _check_bgra(pixels, "premultiply")
    if pixels.dtype not in _FULL_SCALE:
        raise InputError(f"premultiply: expected {_DTYPE_NAMES} pixels, got {pixels.dtype}")
    out = pixels.astype(np.float32)
    out[..., :3] *= out[..., 3:4] * np.float32(1.0 / full_scale(pixels.dtype))
    return out


def unpremultiply(pixels: np.ndarray, *, dtype: np.dtype | type) -> np.ndarray:
    """Divide premultiplied BGRA colour by alpha; the inverse of :func:`premultiply`.

    ``B, G, R ← B·m/α, G·m/α, R·m/α`` where alpha > 0, and 0 where alpha ≤ 0. Alpha is
    clipped to ``0 … m`` first (interpolation can overshoot); for integer dtypes the
    values are rounded and clipped to ``0 … m``.

    Parameters
    ----------
    pixels : numpy.ndarray
        ``(H, W, 4)`` premultiplied BGRA in the scale of ``dtype``, e.g. from
        :func:`premultiply` or a warp of its output.
    dtype : numpy dtype
        ``uint8``, ``uint16`` or ``float32``: the pixel type to return, which fixes the
        full scale ``m`` (255, 65535, 1.0).

    Returns
    -------
    numpy.ndarray
        ``(H, W, 4)`` of ``dtype``. After :func:`premultiply`, uint8 and uint16 pixels
        come back exactly where alpha > 0; float32 pixels to the rounding of one float32
        product (relative 6e-8).
    """
    pixels = np.asarray(pixels)
    _check_bgra(pixels, "unpremultiply")
    dtype = np.dtype(dtype)
    if dtype not in _FULL_SCALE:
        raise InputError(f"unpremultiply: expected dtype {_DTYPE_NAMES}, got {dtype}")
    full = full_scale(dtype)
    work = pixels.astype(np.float32, copy=True)
    alpha = np.clip(work[..., 3:4], 0.0, full, out=work[..., 3:4])
    colour = work[..., :3]
    np.divide(colour * np.float32(full), alpha, out=colour, where=alpha > 0)
    colour[np.broadcast_to(alpha <= 0, colour.shape)] = 0.0
    if dtype.kind == "u":
        np.clip(np.rint(work, out=work), 0.0, full, out=work)
    return work.astype(dtype, copy=False)


# --------------------------------------------------------------------------------------
# World files
# --------------------------------------------------------------------------------------


def world_file_path(image_path: str | os.PathLike) -> Path:
    """The ESRI world-file path beside an image.

    The first and last letters of the extension and ``w``: ``.png → .pgw``,
    ``.jpg``/``.jpeg → .jgw``, ``.tif``/``.tiff → .tfw``, ``.webp → .wpw``; an upper-case
    extension gives an upper-case one (``.TIF → .TFW``); no extension gives ``.wld``.

    Parameters
    ----------
    image_path : str or path-like

    Returns
    -------
    pathlib.Path
    """
    path = Path(image_path)
    ext = path.suffix
    if len(ext) < 2:
        return path.with_name(path.name + ".wld")
    w = "W" if ext[1:].isupper() else "w"
    return path.with_suffix("." + ext[1] + ext[-1] + w)


def _finite_six(params: Sequence[float]) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in params)
    except (TypeError, ValueError):
        raise InputError(f"world file: expected 6 numbers (A, D, B, E, C, F), got "
                         f"{params!r}") from None
    if len(values) != 6:
        raise InputError(f"world file: expected 6 numbers (A, D, B, E, C, F), got "
                         f"{len(values)}")
    for name, value in zip("ADBECF", values):
        if not math.isfinite(value):
            raise InputError(f"world file: {name} must be finite, got {value!r}")
    return values


def write_world_file(image_path: str | os.PathLike, params: Sequence[float], *,
                     overwrite: bool = False, outputs: OutputSet | None = None) -> Path:
    """Write the ESRI world file beside an image (path from :func:`world_file_path`).

    Parameters
    ----------
    image_path : str or path-like
        The image the world file describes.
    params : sequence of 6 float
        ``(A, D, B, E, C, F)``: ``x = A·col + B·row + C``, ``y = D·col + E·row + F``, with
        ``(C, F)`` the centre of the upper-left pixel. Written one per line with ``repr``
        precision, so :func:`read_world_file` returns the same floats.
    overwrite : bool
        Replace an existing world file.
    outputs : rectify.files.OutputSet, optional
        Write into this set of files (see :func:`write_image`).

    Returns
    -------
    pathlib.Path
        The world file written.

    Raises
    ------
    InputError
        Not six finite numbers.
    DegenerateError
        ``A·E - B·D == 0``: the pixel grid would collapse onto a line.
    OutputError
        The world file exists and ``overwrite`` is false.
    """
    a, d, b, e, c, f = _finite_six(params)
    if a * e - b * d == 0.0:
        raise DegenerateError(f"world file: A·E - B·D is 0 for (A, D, B, E) = "
                              f"{(a, d, b, e)}: the pixel grid collapses")
    text = "".join(f"{v!r}\n" for v in (a, d, b, e, c, f))
    return _write_text(world_file_path(image_path), text, overwrite, outputs)


def _write_text(path: Path, text: str, overwrite: bool, outputs: OutputSet | None) -> Path:
    if outputs is not None:
        return outputs.write_text(path, text)
    with OutputSet(overwrite) as own:
        return own.write_text(path, text)


def georeferencing_files(image_path: str | os.PathLike) -> list[Path]:
    """The world files that GDAL reads for an image, in the order it looks for them.

    ``GDALReadWorldFile`` (the PNG, JPEG, TIFF, GIF, BMP, WebP drivers) tries the
    extension's first and last letters and ``w`` (``x.png`` → ``x.pgw``), the extension
    and ``w`` (``x.pngw``), then ``.wld``, each in lower and in upper case, and takes the
    first that exists.

    Parameters
    ----------
    image_path : str or path-like

    Returns
    -------
    list of pathlib.Path
        Without repeats; ``[x.wld, x.WLD]`` for an image without extension.
    """
    path = Path(image_path)
    ext = path.suffix[1:]
    names = [ext[0] + ext[-1] + "w", ext + "w"] if len(ext) >= 2 else []
    found = []
    for name in [*names, "wld"]:
        found += [path.with_suffix("." + name.lower()), path.with_suffix("." + name.upper())]
    return list(dict.fromkeys(found))


def _world_file_candidates(path: Path) -> list[Path]:
    ext = path.suffix.lower()
    if ext == ".wld" or (len(ext) > 2 and ext.endswith("w")):
        return [path]
    candidates = [world_file_path(path), path.with_name(path.name + "w"),
                  path.with_suffix(".wld")]
    return list(dict.fromkeys(candidates))


def read_world_file(path: str | os.PathLike) -> tuple[float, float, float, float, float, float]:
    """Read an ESRI world file, given itself or the image it belongs to.

    Parameters
    ----------
    path : str or path-like
        A world file (extension ``.wld`` or ending in ``w``: ``.tfw``, ``.pgw``, ``.tifw``,
        …) or an image, beside which ``world_file_path(image)`` (``.tfw``, ``.pgw``,
        ``.jgw``, …), the image name plus ``w`` (``.tifw``, ``.pngw``) and ``.wld`` are
        looked for in this order.

    Returns
    -------
    tuple of 6 float
        ``(A, D, B, E, C, F)``, ``(C, F)`` the centre of the upper-left pixel.

    Raises
    ------
    InputError
        No world file found.
    FileFormatError
        Not six lines of one finite number each (the message names the file and line);
        blank lines at the end are allowed.
    """
    path = Path(path)
    candidates = _world_file_candidates(path)
    found = next((p for p in candidates if p.is_file()), None)
    if found is None:
        if candidates == [path]:
            raise InputError(f"{path}: no such file")
        names = ", ".join(p.name for p in candidates)
        raise InputError(f"{path}: no world file beside it (looked for {names})")
    check_regular_file(found, "world file", max_bytes=MAX_TEXT_BYTES)
    try:
        text = found.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise FileFormatError(f"{found}: not a text file, expected a world file") from None
    except OSError as e:
        raise InputError(f"{found}: cannot read ({e.strerror})") from None
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    if len(lines) != 6:
        raise FileFormatError(f"{found}: expected 6 lines (A, D, B, E, C, F), got "
                              f"{len(lines)}")
    values = []
    for number, line in enumerate(lines, start=1):
        try:
            value = float(line.strip())
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise FileFormatError(f"{found}, line {number}: expected a number, got "
                                  f"{line.strip()!r}")
        values.append(value)
    return tuple(values)


def write_prj(image_path: str | os.PathLike, wkt: str, *, overwrite: bool = False,
              outputs: OutputSet | None = None) -> Path:
    """Write the CRS of an image as WKT to the ``.prj`` file beside it.

    Parameters
    ----------
    image_path : str or path-like
        The image; the file written is ``image_path`` with the extension ``.prj``.
    wkt : str
        The coordinate reference system as WKT (e.g. from a QGIS ``.points`` file's
        ``#CRS:`` line), written as given with surrounding whitespace removed.
    overwrite : bool
        Replace an existing ``.prj`` file.
    outputs : rectify.files.OutputSet, optional
        Write into this set of files (see :func:`write_image`).

    Returns
    -------
    pathlib.Path
        The ``.prj`` file written.

    Raises
    ------
    InputError
        ``wkt`` is empty.
    OutputError
        The file exists and ``overwrite`` is false.
    """
    if not isinstance(wkt, str) or not wkt.strip():
        raise InputError(f"prj: expected WKT text, got {wkt!r}")
    return _write_text(Path(image_path).with_suffix(".prj"), wkt.strip() + "\n", overwrite,
                       outputs)
