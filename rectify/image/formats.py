"""What each output format holds, checked before anything is decoded, warped or encoded.

===========  ==============================  =======  ==================
extension    pixel types; channels           quality  longest side, px
===========  ==============================  =======  ==================
.png         uint8, uint16; 1, 3, 4          —        1 000 000
.tif, .tiff  uint8, uint16, float32; all     jpeg¹    —
.jpg, .jpeg  uint8; 1, 3                     1–100    65 500
.webp        uint8; 3, 4 (if OpenCV has it)  1–100    16 383
===========  ==============================  =======  ==================

Side limits are libpng's default user limits (applied when writing too), libjpeg's
``JPEG_MAX_DIMENSION`` and libwebp's ``WEBP_MAX_DIMENSION``. OpenCV writes classic TIFF
(32-bit offsets) and float32 TIFF uncompressed, so float32 pixel data of 4 GiB or more
is refused. Extensions compare case-insensitively; channels are 1 grey, 3 BGR, 4 BGRA.

¹ A TIFF's compression (:data:`TIFF_COMPRESSIONS`) is chosen for ``.tif`` only; JPEG
compression holds 8-bit grey or BGR and takes a quality.
"""

from __future__ import annotations

import numbers
import operator
import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from rectify.errors import InputError, OptionError, OutputError
from rectify.image.alpha import _DTYPE_NAMES, _FULL_SCALE

__all__ = ["writable_extensions", "check_writable_format", "encoder_params"]

_JPEG = (".jpg", ".jpeg")
_BASE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".tif", ".tiff")
_FORMAT_NAMES = {".png": "PNG", ".jpg": "JPEG", ".jpeg": "JPEG", ".tif": "TIFF",
                 ".tiff": "TIFF", ".webp": "WebP"}
_MAX_SIDE = {".jpg": 65500, ".jpeg": 65500, ".webp": 16383, ".png": 1_000_000}
_TIFF_MAX_BYTES = 1 << 32
_TIFF = (".tif", ".tiff")
#: What a TIFF written by :mod:`rectify.image.geotiff` may be compressed with.
TIFF_COMPRESSIONS = ("deflate", "lzw", "jpeg", "none")


def writable_extensions() -> tuple[str, ...]:
    """The extensions :func:`~rectify.image.codecs.write_image` accepts (``.webp`` if built)."""
    if cv2.haveImageWriter("x.webp"):
        return (*_BASE_EXTENSIONS, ".webp")
    return _BASE_EXTENSIONS


def _index(value, what: str) -> int:
    try:
        if isinstance(value, bool):
            raise TypeError
        return operator.index(value)
    except TypeError:
        raise InputError(f"{what}: expected an integer, got {value!r}") from None


def _check_extension(path: Path) -> str:
    ext = path.suffix.lower()
    accepted = writable_extensions()
    if ext in accepted:
        return ext
    expected = f"expected one of {', '.join(accepted)}"
    if ext == ".gif":
        raise OutputError(f"{path}: cannot write .gif: GIF holds at most 256 colours, so "
                          f"it would not keep the pixels: use .png ({expected})")
    raise OutputError(f"{path}: cannot write {ext or 'a file without extension'}: {expected}")


def _check_dtype(path: Path, dtype) -> np.dtype:
    try:
        dtype = np.dtype(dtype)
    except TypeError:
        raise OutputError(f"{path}: cannot write pixels of type {dtype!r}: expected "
                          f"{_DTYPE_NAMES}") from None
    if dtype not in _FULL_SCALE:
        raise OutputError(f"{path}: cannot write {dtype} pixels: expected {_DTYPE_NAMES}")
    return dtype


def _check_channels(path: Path, channels) -> int:
    channels = _index(channels, "channels")
    if channels not in (1, 3, 4):
        raise OutputError(f"{path}: cannot write {channels}-channel pixels: expected 1 "
                          "(grey), 3 (BGR) or 4 (BGRA)")
    return channels


def _check_shape(path: Path, shape) -> tuple[int, int]:
    if not isinstance(shape, Sequence) or len(shape) != 2:
        raise InputError(f"shape: expected (height, width), got {shape!r}")
    height, width = (_index(v, "shape") for v in shape)
    if height < 0 or width < 0:
        raise InputError(f"shape: expected (height, width) >= 0, got {shape!r}")
    if height == 0 or width == 0:
        raise OutputError(f"{path}: cannot write an empty image of shape {(height, width)}")
    return height, width


def check_tiff_compression(compress: str, dtype=None, channels: int | None = None) -> None:
    """``OptionError`` for a compression not in :data:`TIFF_COMPRESSIONS`, or JPEG of
    pixels it cannot hold (``dtype`` and ``channels`` when known)."""
    if compress not in TIFF_COMPRESSIONS:
        raise OptionError(("compress",), f"expected one of {', '.join(TIFF_COMPRESSIONS)}, "
                          f"got {compress!r}")
    dtype = None if dtype is None else np.dtype(dtype)
    if compress == "jpeg" and ((dtype is not None and dtype != np.uint8) or channels == 4):
        kind = {1: "grey", 3: "BGR", 4: "BGRA"}.get(channels)
        what = " ".join(str(v) for v in (kind, dtype) if v is not None)
        raise OptionError(("compress",), f"JPEG holds 8-bit grey or colour without alpha, got "
                          f"{what}: use deflate")


def _check_content(path: Path, ext: str, dtype: np.dtype | None, channels: int | None,
                   quality, what: str, compress: str | None = None) -> None:
    """Pixel type, channels, quality and compression against what the format holds."""
    name = _FORMAT_NAMES[ext]
    if compress is not None:
        if compress not in TIFF_COMPRESSIONS or ext in _TIFF:
            check_tiff_compression(compress, dtype, channels)
        else:
            raise OptionError(("compress",), f"{path}: compression applies to .tif outputs, "
                              f"not {ext}")
    if ext in _JPEG or ext == ".webp" or compress == "jpeg":
        if dtype is not None and dtype != np.uint8:
            other = ".tif" if dtype.kind == "f" else ".png or .tif"
            raise OutputError(f"{path}: {name} holds 8-bit pixels only, got {what}: use {other}")
        if quality is not None and (isinstance(quality, bool)
                                    or not isinstance(quality, numbers.Integral)
                                    or not 1 <= quality <= 100):
            raise OutputError(f"{path}: quality must be an integer 1 to 100, got {quality!r}")
    elif quality is not None:
        raise OutputError(f"{path}: quality applies to .jpg, .jpeg, .webp and JPEG-compressed "
                          f".tif only, not {ext}")
    if ext in _JPEG and channels == 4:
        raise OutputError(f"{path}: JPEG has no alpha channel, got {what}: use .png or "
                          ".tif, or drop the alpha")
    if ext == ".webp" and channels == 1:
        raise OutputError(f"{path}: WebP stores no grey images, got {what}: use .png")
    if ext == ".png" and dtype == np.float32:
        raise OutputError(f"{path}: PNG holds no float pixels, got {what}: use .tif")


def _check_size(path: Path, ext: str, shape: tuple[int, int], dtype: np.dtype | None,
                channels: int | None, what: str) -> None:
    height, width = shape
    side = max(height, width)
    if ext in _MAX_SIDE and side > _MAX_SIDE[ext]:
        larger = ".png or .tif" if side <= _MAX_SIDE[".png"] else ".tif"
        raise OutputError(f"{path}: {_FORMAT_NAMES[ext]} holds at most {_MAX_SIDE[ext]} "
                          f"pixels on a side, got {width} x {height} pixels: use {larger}")
    if ext in (".tif", ".tiff") and dtype == np.float32:
        size = height * width * (channels or 1) * dtype.itemsize
        if size >= _TIFF_MAX_BYTES:
            raise OutputError(f"{path}: float32 TIFF holds less than 4 GiB of pixels (OpenCV "
                              f"writes them uncompressed), got {width} x {height} {what} "
                              f"pixels, {size / 2**30:.1f} GiB: write a smaller image")


def check_writable_format(
    path: str | os.PathLike,
    *,
    shape: tuple[int, int] | None = None,
    dtype: np.dtype | type | str | None = None,
    channels: int | None = None,
    quality: int | None = None,
    compress: str | None = None,
) -> Path:
    """``path``, or :class:`OutputError` saying what to use instead for an image the format
    of its extension cannot hold unchanged (the module table; ``None``: acceptable), and
    :class:`OptionError` for a ``compress`` it does not take.

    ``shape`` is ``(height, width)``; the file system is not looked at.
    """
    path = Path(path)
    ext = _check_extension(path)
    dtype = None if dtype is None else _check_dtype(path, dtype)
    channels = None if channels is None else _check_channels(path, channels)
    shape = None if shape is None else _check_shape(path, shape)
    kind = None if channels is None else {1: "grey", 3: "BGR", 4: "BGRA"}[channels]
    what = " ".join(str(v) for v in (kind, dtype) if v is not None)
    _check_content(path, ext, dtype, channels, quality, what, compress)
    if shape is not None:
        _check_size(path, ext, shape, dtype, channels, what)
    return path


def encoder_params(ext: str, quality: int | None) -> list[int]:
    """The ``cv2.imencode`` parameters for a checked extension and quality."""
    if ext in _JPEG:
        return [cv2.IMWRITE_JPEG_QUALITY, 95 if quality is None else int(quality)]
    if ext == ".webp":
        return [cv2.IMWRITE_WEBP_QUALITY, 101 if quality is None else int(quality)]
    return []
