"""Reading and writing image files through OpenCV's codecs.

Conventions
-----------
- Arrays are ``pixels[row, col]``, ``(H, W)`` grey, ``(H, W, 3)`` BGR or ``(H, W, 4)``
  BGRA: **OpenCV channel order**, never RGB. The pixel type (``uint8``, ``uint16``,
  ``float32``) and channels are kept from file to array to file.
- :func:`read_image` returns the image **as a viewer shows it**: the EXIF orientation is
  applied unless ``ignore_exif`` (:func:`rectify.image.exif.orientation_matrix`).
- Reduced reading by ``s``: reduced pixel ``k`` stands for full-resolution pixels
  ``s·k … s·k + s - 1``, so in the stored frame ``c_reduced = (c + 0.5) / s - 0.5``; an
  axis of ``n`` pixels becomes ``ceil(n / s)``. :attr:`Image.reduced_from_full` is the
  exact matrix in the displayed frame.

OpenCV never opens an input, nor an output whose name is not UTF-8 (docs/image.md).
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import struct
from pathlib import Path

import cv2
import numpy as np

from rectify.errors import InputError, OutputError
from rectify.files import OutputSet, write_error
from rectify.image.alpha import _DTYPE_NAMES, _FULL_SCALE, premultiply, unpremultiply
from rectify.image.capture import CORRUPT, quiet_opencv
from rectify.image.exif import Exif, _Probe, _probe, apply_orientation, orientation_matrix
from rectify.image.formats import check_writable_format, encoder_params

__all__ = ["Image", "read_image", "image_size", "write_image", "reduce_area", "DEFAULT_MAX_PIXELS",
           "megapixels"]

REDUCTIONS = (1, 2, 4, 8)  # the factors read_image accepts

#: Images larger than this many pixels, decoded or written, are refused unless a larger
#: limit is given (about 1.5 GB as 8-bit RGB).
DEFAULT_MAX_PIXELS = 500_000_000


def megapixels(pixels: int) -> str:
    """A pixel count in megapixels for messages: three significant digits, whole numbers
    from 100 MP (``0.1``, ``2.5``, ``12.3``, ``500``)."""
    mp = pixels / 1e6
    return f"{mp:.0f}" if mp >= 100 else f"{mp:.3g}"


@dataclasses.dataclass(frozen=True, eq=False)
class Image:
    """A decoded image: ``pixels`` as in the module conventions, C-contiguous; ``exif`` the
    file's values (also with ``ignore_exif``); ``orientation`` the one applied (1 when none
    or ignored); ``scale`` the reduction; ``full_size`` the displayed full ``(width, height)``.
    """

    pixels: np.ndarray
    path: Path
    exif: Exif
    orientation: int
    scale: int
    full_size: tuple[int, int]

    def __repr__(self) -> str:
        return (f"Image(path={str(self.path)!r}, shape={self.pixels.shape}, "
                f"dtype={self.pixels.dtype}, orientation={self.orientation}, scale={self.scale})")

    @property
    def height(self) -> int:
        return int(self.pixels.shape[0])

    @property
    def width(self) -> int:
        return int(self.pixels.shape[1])

    @property
    def channels(self) -> int:
        """1 (grey), 3 (BGR) or 4 (BGRA)."""
        return 1 if self.pixels.ndim == 2 else int(self.pixels.shape[2])

    @property
    def reduced_from_full(self) -> np.ndarray:
        """``(3, 3)``: full-resolution to :attr:`pixels` coordinates, displayed frame.

        The stored-frame ``(c + 0.5)/s - 0.5`` carried through the orientation, which adds
        ``ceil(n/s) - n/s`` on each axis it reverses (the reduced grid starts at the stored
        origin). A warp samples :attr:`pixels` through ``reduced_from_full @ image_from_object``.
        """
        s = self.scale
        reduced_from_stored = np.array(
            [[1.0 / s, 0.0, 0.5 / s - 0.5], [0.0, 1.0 / s, 0.5 / s - 0.5], [0.0, 0.0, 1.0]])
        full_w, full_h = self.full_size
        swapped = self.orientation >= 5
        stored_full = (full_h, full_w) if swapped else (full_w, full_h)
        stored_reduced = (self.height, self.width) if swapped else (self.width, self.height)
        return (orientation_matrix(self.orientation, *stored_reduced) @ reduced_from_stored
                @ np.linalg.inv(orientation_matrix(self.orientation, *stored_full)))


#: What OpenCV's allocator and libpng say when memory runs out.
_OUT_OF_MEMORY = ("Insufficient memory", "Failed to allocate", "Out of memory",
                  "out of memory")


def _cannot_decode(path: Path, why: str = "unsupported format or corrupt file") -> InputError:
    return InputError(f"cannot decode {path} as an image ({why})")


def _file_bytes(path: Path, probe: _Probe) -> np.ndarray:
    try:
        data = np.fromfile(path, np.uint8)
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror or e})") from None
    if probe.kind == "tiff" and probe.tiff_orientation is not None:
        # OpenCV's TIFF decoder applies the orientation tag whatever the flags (and fails
        # on 5 to 8): decode a copy whose tag reads 1
        bo, entry = probe.tiff_orientation
        fmt = {3: "H", 4: "I"}.get(entry.type)
        if fmt is not None and entry.count == 1 and entry.field_offset + 4 <= data.size:
            struct.pack_into(bo + fmt, data, entry.field_offset, 1)
    return data


def _decode(path: Path, flags: int, probe: _Probe) -> np.ndarray:
    """Decode in the stored pixel order; codec failures and corrupt data are errors."""
    data = _file_bytes(path, probe)
    pixels, failure = None, ""
    with quiet_opencv() as messages:
        try:
            pixels = cv2.imdecode(data, flags)
        except cv2.error as e:
            failure = str(e)
    del data
    if any(m in line for line in (failure, *messages) for m in _OUT_OF_MEMORY):
        size = "" if probe.size is None else f" for its {probe.size[0]} x {probe.size[1]} pixels"
        raise InputError(f"cannot decode {path}: not enough memory{size}")
    corrupt = [m for m in messages if m.startswith(CORRUPT)]
    if corrupt:  # as GDAL does by default: invented data is no image to survey on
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


def reduce_area(pixels: np.ndarray, s: int) -> np.ndarray:
    """Box-average ``s × s`` blocks from the top-left corner, edge pixels repeated
    (premultiplied with alpha): how :func:`read_image` reduces formats other than JPEG."""
    if s == 1:
        return pixels
    h, w = pixels.shape[:2]
    h_r, w_r = -(-h // s), -(-w // s)
    if h_r * s != h or w_r * s != w:
        pixels = cv2.copyMakeBorder(pixels, 0, h_r * s - h, 0, w_r * s - w,
                                    cv2.BORDER_REPLICATE)
    if pixels.ndim == 3 and pixels.shape[2] == 4:
        reduced = cv2.resize(premultiply(pixels), (w_r, h_r), interpolation=cv2.INTER_AREA)
        return unpremultiply(reduced, dtype=pixels.dtype)
    return cv2.resize(pixels, (w_r, h_r), interpolation=cv2.INTER_AREA)


def _check_decoded_size(path: Path, size: tuple[int, int] | None, reduce: int,
                        by_decoder: bool, max_pixels: int | None) -> None:
    """Refuse an image of stored ``size`` that decodes to more than ``max_pixels``."""
    if max_pixels is None or size is None:
        return
    width, height = size
    if by_decoder:
        width, height = -(-width // reduce), -(-height // reduce)
    if width * height <= max_pixels:
        return
    how = f" decoded at 1/{reduce}" if by_decoder else ""
    raise InputError(
        f"{path}: the image is {size[0]} x {size[1]} pixels by its header"
        f"{how} ({megapixels(width * height)} MP{' decoded' if by_decoder else ''}), more "
        f"than the limit of {megapixels(max_pixels)} MP on pixels decoded; raise "
        "--max-pixels to read it")


def _decode_reduced(path: Path, probe: _Probe, reduce: int) -> np.ndarray:
    """An 8-bit JPEG reduced by libjpeg's scaled inverse DCT while decoding."""
    frame = probe.jpeg_frame
    mode = getattr(cv2, f"IMREAD_REDUCED_{'GRAYSCALE' if frame.components == 1 else 'COLOR'}"
                        f"_{reduce}")
    pixels = _decode(path, mode | cv2.IMREAD_IGNORE_ORIENTATION, probe)
    expected = (-(-frame.height // reduce), -(-frame.width // reduce))
    if pixels.shape[:2] != expected:
        raise _cannot_decode(path, f"the reduced decoder gave {pixels.shape[:2]}, "
                                   f"expected {expected}")
    return _check_pixels(pixels, path)


def _decode_full(path: Path, probe: _Probe, reduce: int,
                 max_pixels: int | None) -> tuple[np.ndarray, tuple[int, int]]:
    """Decoded in full and box-averaged; the stored full ``(width, height)``."""
    pixels = _check_pixels(_decode(path, cv2.IMREAD_UNCHANGED, probe), path)
    stored_full = (pixels.shape[1], pixels.shape[0])
    if probe.size is None:  # a format whose header the parser does not read
        _check_decoded_size(path, stored_full, 1, False, max_pixels)
    return reduce_area(pixels, reduce), stored_full


def _header(path: Path) -> _Probe:
    probe = _probe(path)
    if probe.truncated:
        raise _cannot_decode(path, probe.truncated)
    return probe


def read_image(path: str | os.PathLike, *, ignore_exif: bool = False, reduce: int = 1,
               max_pixels: int | None = DEFAULT_MAX_PIXELS) -> Image:
    """Read an image file (``cv2.IMREAD_UNCHANGED``: 16-bit, float32 and alpha kept);
    :class:`InputError` for a file that cannot be decoded (unknown format, corrupt,
    truncated, out of memory) or holds pixels rectify does not handle.

    Parameters
    ----------
    ignore_exif : bool
        Keep the stored pixel order instead of applying the EXIF orientation.
    reduce : int
        1, 2, 4 or 8 times smaller on each axis (module notes): 8-bit JPEG files by the
        decoder, others by a box average (premultiplied for BGRA).
    max_pixels : int or None
        Refuse, before decoding, an image whose header declares more pixels (counted after
        a JPEG's reduction in the decoder); formats whose header is not parsed are checked
        once decoded. ``None``: no limit.
    """
    path = Path(path)
    if reduce not in REDUCTIONS or isinstance(reduce, bool):
        raise InputError(f"reduce must be one of 1, 2, 4, 8, got {reduce!r}")
    probe = _header(path)
    frame = probe.jpeg_frame
    by_decoder = (reduce > 1 and frame is not None and frame.precision == 8
                  and frame.height > 0 and frame.width > 0)
    _check_decoded_size(path, probe.size, reduce, by_decoder, max_pixels)
    if by_decoder:
        pixels, stored_full = _decode_reduced(path, probe, reduce), (frame.width, frame.height)
    else:
        pixels, stored_full = _decode_full(path, probe, reduce, max_pixels)
    orientation = 1 if ignore_exif else probe.exif.orientation or 1
    full_size = stored_full[::-1] if orientation >= 5 else stored_full
    return Image(pixels=apply_orientation(pixels, orientation), path=path, exif=probe.exif,
                 orientation=orientation, scale=reduce,
                 full_size=(int(full_size[0]), int(full_size[1])))


def image_size(path: str | os.PathLike, *, ignore_exif: bool = False) -> tuple[int, int]:
    """``(width, height)`` as :func:`read_image` shows the image at full resolution.

    From the header (JPEG frame, PNG ``IHDR``, TIFF IFD0, WebP ``VP8X``/``VP8L``/``VP8``)
    without decoding; other formats are decoded. ``ignore_exif``: the stored size.
    """
    path = Path(path)
    probe = _header(path)
    if probe.size is not None:
        width, height = probe.size
        if width < 1 or height < 1:
            raise _cannot_decode(path, f"its header declares {width} x {height} pixels")
    else:
        height, width = _check_pixels(_decode(path, cv2.IMREAD_UNCHANGED, probe),
                                      path).shape[:2]
    if not ignore_exif and (probe.exif.orientation or 1) >= 5:
        width, height = height, width
    return int(width), int(height)


def write_image(path: str | os.PathLike, pixels: np.ndarray, *, overwrite: bool = False,
                quality: int | None = None, outputs: OutputSet | None = None) -> Path:
    """Write pixels to an image file atomically, or into ``outputs`` (its ``overwrite``
    applies); :class:`OutputError` if it cannot be written.

    The format follows the extension; what each holds is checked first
    (:func:`rectify.image.formats.check_writable_format`). ``quality``: JPEG or WebP, 1 to
    100 (default JPEG 95, lossless WebP).
    """
    path = Path(path)
    pixels = np.asarray(pixels)
    if not (pixels.ndim == 2 or (pixels.ndim == 3 and pixels.shape[2] in (3, 4))):
        raise OutputError(f"{path}: cannot write an array of shape {pixels.shape}: expected "
                          "(H, W), (H, W, 3) or (H, W, 4)")
    channels = 1 if pixels.ndim == 2 else pixels.shape[2]
    check_writable_format(path, shape=pixels.shape[:2], dtype=pixels.dtype, channels=channels,
                          quality=quality)
    params = encoder_params(path.suffix.lower(), quality)
    with OutputSet(overwrite) if outputs is None else contextlib.nullcontext(outputs) as into:
        _encode(path, into.new(path), pixels, params)
    return path


def _encode(path: Path, tmp: Path, pixels: np.ndarray, params: list[int]) -> None:
    # OpenCV encodes into the file as it goes, where it can be given the name
    if not (_utf8(tmp) and _opencv(path, cv2.imwrite, os.fspath(tmp), pixels, params)):
        encoded = _opencv(path, cv2.imencode, path.suffix.lower(), pixels, params)
        if encoded is False:
            raise OutputError(f"{path}: OpenCV could not encode the image")
        try:
            tmp.write_bytes(encoded)
        except OSError as e:
            raise write_error(path, e) from None


def _opencv(path: Path, function, *args):
    """``cv2.imwrite`` or ``cv2.imencode`` quietly: True or the bytes on success, False on
    failure; an OpenCV exception is an :class:`OutputError`."""
    with quiet_opencv():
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
    """Whether OpenCV can be given ``path``: its file functions crash on names that are not
    UTF-8, which Python carries as surrogate escapes (the only text UTF-8 cannot encode)."""
    return not any("\ud800" <= c <= "\udfff" for c in os.fspath(path))
