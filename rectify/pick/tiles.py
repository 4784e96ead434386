"""The picture the page shows: a downscaled overview and tiles of a pyramid over the image.

Conventions
-----------
- Image coordinates as :mod:`rectify.image.codecs`: ``(col, row)``, pixel centres at
  integers, y down, the image **as shown** (EXIF orientation applied) unless
  ``ignore_exif`` (QGIS ``.points`` files refer to the stored pixels).
- Level ``L`` of the pyramid has scale ``s = 2**L``: its pixel ``k`` is the box average of
  full-resolution pixels ``s·k … s·k + s - 1`` (the reduction of
  :func:`~rectify.image.codecs.read_image`), so its edges lie at full-resolution pixel edges
  ``s·k - 0.5``. A tile ``(col, row)`` of a level holds its pixels
  ``TILE·col … TILE·col + TILE - 1`` across, and as many down; edge tiles are smaller.
  Level 0 tiles are PNG (the pixels themselves, to pick on), the others JPEG.
- The overview is :func:`~rectify.image.codecs.read_image` reduced by a power of two
  (its ``reduced_from_full`` places it exactly, whatever the orientation).

Only the full-resolution image and the overview are held in memory (about 1.02 times the
decoded image); a tile is cut and reduced when asked for. The full image is decoded in the
background, so that the overview is there at once: from :data:`SEPARATE_DECODE` pixels on
by :func:`read_image` in a child process that hands the pixels over as a ``.npy`` file in
shared memory (``/dev/shm``), mapped here read-only and unlinked at once, because OpenCV's
decoder holds a second full-size buffer while it decodes (its peak is twice the image) and
a long-running server would keep that peak as its own. Should the child fail, the image
is decoded here (the same pixels, or the same error).
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import cv2
import numpy as np

from rectify.errors import InputError
from rectify.image.alpha import full_scale
from rectify.image.codecs import DEFAULT_MAX_PIXELS, Image, read_image, reduce_area

__all__ = ["TILE", "OVERVIEW_SIDE", "SEPARATE_DECODE", "TileSource", "display_bytes"]

#: Side of a tile, in pixels of its level.
TILE = 256
#: The overview is the image reduced by the smallest power of two (up to 8) that brings its
#: longer side to at most this many pixels.
OVERVIEW_SIDE = 1024
#: Images of at least this many pixels are decoded in a child process (module notes).
SEPARATE_DECODE = 8_000_000
_MAX_LEVEL = 3  # scales 1 to 8, as read_image's reductions
_CHILD = ("import sys; from rectify.pick.tiles import _decode_main; "
          "sys.exit(_decode_main(sys.argv[1:]))")
_JPEG_QUALITY = 90


def display_bytes(pixels: np.ndarray, fmt: str = ".jpg") -> bytes:
    """``pixels`` (grey, BGR or BGRA; uint8, uint16 or float32) encoded for a browser as
    8 bits: JPEG, or PNG where there is alpha or ``fmt`` is ``".png"``."""
    if pixels.dtype != np.uint8:
        scale = 255.0 / full_scale(pixels.dtype)
        pixels = np.clip(pixels.astype(np.float32) * scale + 0.5, 0, 255).astype(np.uint8)
    if pixels.ndim == 3 and pixels.shape[2] == 4:
        fmt = ".png"
    params = [cv2.IMWRITE_JPEG_QUALITY, _JPEG_QUALITY] if fmt == ".jpg" else [
        cv2.IMWRITE_PNG_COMPRESSION, 1]
    ok, data = cv2.imencode(fmt, np.ascontiguousarray(pixels), params)
    if not ok:  # pragma: no cover - OpenCV encodes any 8-bit grey, BGR or BGRA array
        raise InputError(f"cannot encode a {pixels.shape} tile as {fmt}")
    return data.tobytes()


def _overview_scale(width: int, height: int) -> int:
    scale = 1
    while max(width, height) > OVERVIEW_SIDE * scale and scale < 8:
        scale *= 2
    return scale


class TileSource:
    """An image file served as an overview and tiles (module notes).

    ``path``: the image; ``size``: its displayed full ``(width, height)`` (from the header);
    ``ignore_exif``: the stored pixel order; ``max_pixels`` as :func:`read_image`.
    """

    def __init__(self, path: str | os.PathLike, size: tuple[int, int], *,
                 ignore_exif: bool = False, max_pixels: int | None = DEFAULT_MAX_PIXELS,
                 separate_decode: int = SEPARATE_DECODE):
        self.path = Path(path)
        self.separate = size[0] * size[1] >= separate_decode
        self.ignore_exif = ignore_exif
        self.max_pixels = max_pixels
        self.size = size
        self.overview: Image = read_image(path, ignore_exif=ignore_exif,
                                          reduce=_overview_scale(*size), max_pixels=max_pixels)
        self._overview_bytes = display_bytes(self.overview.pixels)
        self._full: Image | None = None
        self._failure: Exception | None = None
        self._decoded = threading.Event()
        # not a daemon: the interpreter waits for it before it exits, so that no thread is
        # torn down inside OpenCV (which aborts the process) and the child's file is removed
        self._thread = threading.Thread(target=self._decode, name="rectify-pick-decode")
        self._thread.start()

    def _decode(self) -> None:
        try:
            pixels = None
            if self.separate:
                with contextlib.suppress(Exception):  # else here: the same pixels, or error
                    pixels = _decode_apart(self.path, self.ignore_exif, self.max_pixels,
                                           self.size)
            if pixels is None:
                self._full = read_image(self.path, ignore_exif=self.ignore_exif,
                                        max_pixels=self.max_pixels)
            else:
                ov = self.overview
                self._full = Image(pixels=pixels, path=self.path, exif=ov.exif,
                                   orientation=ov.orientation, scale=1,
                                   full_size=ov.full_size)
        except Exception as exc:  # noqa: BLE001 - raised again to each tile request
            self._failure = exc
        finally:
            self._decoded.set()

    def wait(self) -> None:
        """Wait for the background decode to end, whether it succeeded or not."""
        self._thread.join()

    def full(self, timeout: float | None = None) -> Image:
        """The full-resolution image, once decoded (the decoder's error, if it failed)."""
        if not self._decoded.wait(timeout):
            raise TimeoutError(f"{self.path}: still decoding")
        if self._failure is not None:
            raise self._failure
        return self._full

    @property
    def levels(self) -> int:
        """Number of pyramid levels served as tiles: scales 1, 2, … up to 8."""
        return _MAX_LEVEL + 1

    def describe(self) -> dict:
        """What the page needs to place the overview and ask for tiles."""
        ov = self.overview
        full_from_reduced = np.linalg.inv(ov.reduced_from_full)
        # the reduced image's top-left pixel edge (-0.5, -0.5), in full-resolution edges
        corner = full_from_reduced @ np.array([-0.5, -0.5, 1.0])
        return {"tile": TILE, "levels": self.levels,
                "overview": {"width": ov.width, "height": ov.height, "scale": ov.scale,
                             "origin": [float(corner[0] + 0.5), float(corner[1] + 0.5)]}}

    def overview_bytes(self) -> bytes:
        """The overview, encoded (:func:`display_bytes`)."""
        return self._overview_bytes

    def tile(self, level: int, col: int, row: int) -> bytes:
        """Tile ``(col, row)`` of ``level`` encoded (:func:`display_bytes`); InputError for
        a level or tile outside the pyramid."""
        if not 0 <= level <= _MAX_LEVEL:
            raise InputError(f"tile level {level}: expected 0 to {_MAX_LEVEL}")
        s = 2 ** level
        width, height = self.size
        cols, rows = -(-width // (s * TILE)), -(-height // (s * TILE))
        if not (0 <= col < cols and 0 <= row < rows):
            raise InputError(f"tile ({col}, {row}) of level {level}: expected col 0 to "
                             f"{cols - 1} and row 0 to {rows - 1}")
        pixels = self.full(timeout=120).pixels
        span = s * TILE
        block = pixels[row * span:(row + 1) * span, col * span:(col + 1) * span]
        # full-resolution tiles are lossless, for picking on the pixels themselves
        return display_bytes(reduce_area(block, s), ".png" if level == 0 else ".jpg")


def _decode_apart(path: Path, ignore_exif: bool, max_pixels: int | None,
                  size: tuple[int, int]) -> np.ndarray:
    """:func:`read_image`'s full-resolution pixels, decoded by a child process (module
    notes), as a read-only array mapped from a file that is already unlinked; in the
    temporary folder when ``/dev/shm`` has no room for ``size`` at 8 bytes a pixel."""
    folder = None
    with contextlib.suppress(OSError):
        shm = os.statvfs("/dev/shm")
        if shm.f_bavail * shm.f_frsize > 8 * size[0] * size[1]:
            folder = "/dev/shm"
    fd, name = tempfile.mkstemp(prefix="rectify-pick-", suffix=".npy", dir=folder)
    os.close(fd)
    try:
        done = subprocess.run(
            [sys.executable, "-c", _CHILD, os.fspath(path), name,
             "1" if ignore_exif else "0", str(max_pixels or 0)],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
            check=False)
        if done.returncode != 0:
            why = done.stderr.decode(errors="replace").strip().splitlines()
            raise InputError(why[-1] if why else f"{path}: the decoder failed "
                             f"(exit {done.returncode})")
        return np.load(name, mmap_mode="r")
    finally:
        os.unlink(name)


def _decode_main(argv: list[str]) -> int:
    """The child of :func:`_decode_apart`: ``PATH OUT.npy IGNORE_EXIF MAX_PIXELS``."""
    from rectify.errors import error_text

    path, out, ignore, limit = argv
    try:
        image = read_image(path, ignore_exif=ignore == "1", max_pixels=int(limit) or None)
        with open(out, "wb") as f:
            np.save(f, image.pixels, allow_pickle=False)
    except Exception as exc:  # noqa: BLE001 - one line for the parent's error
        print(error_text(exc), file=sys.stderr)
        return 1
    return 0

