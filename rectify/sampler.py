"""The one tiled sampler: output tiles, each sampled from its own crop of the source.

Image coordinates are ``(col, row)``, pixel centres at integers (OpenCV's). A tile is
``(r0, r1, c0, c1)``, output rows ``r0 <= i < r1`` and columns ``c0 <= j < c1``; a crop
``(x0, y0, x1, y1)``, source columns ``x0 <= x < x1`` and rows ``y0 <= y < y1``. Sampling is
inverse mapping, by a homography (``cv2.warpPerspective``) or per-pixel coordinates
(``cv2.remap`` on 1/32-pixel fixed-point maps). A crop reaching ``SHRT_MAX`` splits its tile
(opencv/opencv#26860); sources are prepared one crop at a time (docs/warp.md).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import cv2
import numpy as np

from rectify.errors import InputError
from rectify.image.alpha import full_scale, premultiply, unpremultiply

__all__ = ["INTERPOLATIONS", "SHRT_MAX", "Source", "plan_tiles", "interpolation_flags",
           "crop_around", "sample_homography", "sample_points", "sample_maps", "sample_fixed",
           "translation"]

SHRT_MAX = 32767
INTERPOLATIONS = {
    "nearest": cv2.INTER_NEAREST,
    "linear": cv2.INTER_LINEAR,
    "cubic": cv2.INTER_CUBIC,
    "lanczos": cv2.INTER_LANCZOS4,
}
#: Kernel half-widths in source pixels (crop margins; the band along a footprint's edge).
KERNEL_RADIUS = {"nearest": 1, "linear": 2, "cubic": 3, "lanczos": 5}
#: Tile edge when crops are prepared (16 MB of float32 BGRA per tile buffer).
PREPARED_TILE = 1024
#: Map coordinate of output pixels not to be sampled: outside any crop, within 16 bits.
_OUTSIDE = -1.0e4

Tile = Crop = tuple[int, int, int, int]


def interpolation_flags(interp: str) -> int:
    """OpenCV's flag for ``"nearest"``, ``"linear"``, ``"cubic"`` or ``"lanczos"``."""
    if interp not in INTERPOLATIONS:
        raise InputError(f"interpolation: expected one of {', '.join(INTERPOLATIONS)}, "
                         f"got {interp!r}")
    return INTERPOLATIONS[interp]


def translation(dx: float, dy: float) -> np.ndarray:
    return np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])


def _border_value(background, channels: int, dtype) -> tuple:
    """The background as OpenCV's ``borderValue`` (B, G, R, A): zeros, or a colour in the
    dtype's range as Rec. 601 luma on grey and with full alpha on BGRA."""
    if background is None or background == "transparent":
        return (0, 0, 0, 0)
    rgb = background * 3 if len(background) == 1 else background
    full = full_scale(dtype)
    limit = full if np.issubdtype(dtype, np.integer) else math.inf
    for v in rgb:
        if not 0 <= v <= limit:
            raise InputError(f"background: {v:g} is outside 0..{limit:g} for {np.dtype(dtype)}")
    if channels == 1:
        return (0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2], 0, 0, 0)
    return (rgb[2], rgb[1], rgb[0], full)


@dataclass(frozen=True, eq=False)
class Source:
    """A source checked for sampling: a crop is sampled as it is, with an alpha plane added
    (``"transparent"``), or premultiplied (BGRA, float32: no colour bleeds from transparent
    pixels); ``fill`` is the value of pixels that show no source, in the source's dtype."""

    pixels: np.ndarray
    premultiplied: bool
    add_alpha: bool
    channels: int
    border: tuple
    fill: np.ndarray

    @classmethod
    def of(cls, src: np.ndarray, background) -> Source:
        """``src`` (uint8, uint16, float32; (H, W[, 1|3|4])), background as parse_background's."""
        if src.dtype not in (np.uint8, np.uint16, np.float32):
            raise InputError(f"image dtype {src.dtype} is not supported (uint8, uint16, "
                             "float32)")
        if not (src.ndim == 2 or (src.ndim == 3 and src.shape[2] in (1, 3, 4))):
            raise InputError(f"expected an (H, W) or (H, W, 1|3|4) image, got shape "
                             f"{src.shape}")
        if src.ndim == 3 and src.shape[2] == 1:
            src = src[..., 0]
        channels = 1 if src.ndim == 2 else src.shape[2]
        add_alpha = channels != 4 and background == "transparent"
        channels = 4 if add_alpha else channels
        border = _border_value(background, channels, src.dtype)
        fill = np.asarray(border[:channels], dtype=np.float64)
        if np.issubdtype(src.dtype, np.integer):
            fill = np.clip(np.round(fill), 0, np.iinfo(src.dtype).max)
        fill = fill.astype(src.dtype)
        return cls(src, src.ndim == 3 and src.shape[2] == 4, add_alpha, channels, border,
                   fill[0] if channels == 1 else fill)

    @property
    def prepared(self) -> bool:
        return self.premultiplied or self.add_alpha

    @property
    def size(self) -> tuple[int, int]:  # (width, height)
        return self.pixels.shape[1], self.pixels.shape[0]

    def output(self, shape: tuple[int, int]) -> np.ndarray:
        """An uninitialised output of ``shape`` (rows, cols) in the source's dtype."""
        return np.empty(shape if self.channels == 1 else (*shape, self.channels),
                        dtype=self.pixels.dtype)

    def fill_row(self, cols: int) -> np.ndarray:
        """``cols`` fill pixels, contiguous: copying slices of it beats broadcasting a value."""
        row = np.empty((cols,) + self.fill.shape, dtype=self.pixels.dtype)
        row[...] = self.fill
        return row

    def crop(self, crop: Crop) -> np.ndarray:
        """The array sampled for a crop of the source."""
        x0, y0, x1, y1 = crop
        pixels = self.pixels[y0:y1, x0:x1]
        if self.add_alpha:
            alpha = np.full(pixels.shape[:2], full_scale(pixels.dtype), dtype=pixels.dtype)
            return np.dstack([*([pixels] * 3 if pixels.ndim == 2 else [pixels]), alpha])
        return premultiply(pixels) if self.premultiplied else pixels


def plan_tiles(shape: tuple[int, int], tile: int,
               crop_of: Callable[[Tile], tuple[Crop | None, object]]
               ) -> Iterator[tuple[Tile, Crop | None, object]]:
    """Tiles of a ``shape`` (rows, cols) output, row by row, with their crops.

    ``crop_of(tile)`` gives the tile's source crop (None when it samples nothing) and what
    else its caller needs; a tile whose crop reaches :data:`SHRT_MAX` is split in four
    (near a horizon, or far downsampling), down to single pixels.
    """
    rows, cols = shape
    todo = [(r0, min(rows, r0 + tile), c0, min(cols, c0 + tile))
            for r0 in range(0, rows, tile) for c0 in range(0, cols, tile)][::-1]
    while todo:
        t = r0, r1, c0, c1 = todo.pop()
        crop, item = crop_of(t)
        if (crop is not None and max(crop[2] - crop[0], crop[3] - crop[1]) >= SHRT_MAX
                and max(r1 - r0, c1 - c0) > 1):
            rm, cm = (r0 + r1 + 1) // 2, (c0 + c1 + 1) // 2
            todo.extend(q for q in ((rm, r1, cm, c1), (rm, r1, c0, cm), (r0, rm, cm, c1),
                                    (r0, rm, c0, cm)) if q[0] < q[1] and q[2] < q[3])
            continue
        yield t, crop, item


def crop_around(xs: np.ndarray, ys: np.ndarray, margin: int, size: tuple[int, int]) -> Crop:
    """The crop of a ``size`` (width, height) source holding points ``(xs, ys)`` and
    ``margin`` pixels around them."""
    x0 = max(0, int(np.floor(xs.min())) - margin)
    y0 = max(0, int(np.floor(ys.min())) - margin)
    x1 = min(size[0], int(np.ceil(xs.max())) + margin + 1)
    y1 = min(size[1], int(np.ceil(ys.max())) + margin + 1)
    return x0, y0, x1, y1


def _into(dst: np.ndarray, res: np.ndarray, premultiplied: bool) -> None:
    if premultiplied:
        dst[...] = unpremultiply(res.reshape(dst.shape), dtype=dst.dtype, overwrite=True)
    elif res is not dst:  # OpenCV reallocated: copy the pixels in
        dst[...] = res.reshape(dst.shape)


def sample_homography(dst: np.ndarray, sample: np.ndarray, M: np.ndarray, flags: int,
                      premultiplied: bool, border: tuple | None = None) -> None:
    """Warp ``sample`` through ``M`` (dst pixel → sample pixel) into ``dst``.

    Past the sample's edge its edge pixels are replicated, or, given ``border``, that
    constant is used. OpenCV writes into ``dst``'s (strided) view without a copy.
    """
    rows, cols = dst.shape[:2]
    mode = cv2.BORDER_REPLICATE if border is None else cv2.BORDER_CONSTANT
    res = cv2.warpPerspective(sample, M, (cols, rows), dst=None if premultiplied else dst,
                              flags=flags | cv2.WARP_INVERSE_MAP, borderMode=mode,
                              borderValue=border or (0, 0, 0, 0))
    _into(dst, res, premultiplied)


def sample_points(dst: np.ndarray, source: Source, crop: Crop, src_x: np.ndarray,
                  src_y: np.ndarray, keep: np.ndarray | None, interp: str) -> None:
    """Sample ``source`` at ``(src_x, src_y)`` (one per ``dst`` pixel) where ``keep`` (None:
    everywhere), the fill elsewhere; edge pixels replicated past the crop."""
    x0, y0 = crop[:2]
    sample_maps(dst, source, crop, (src_x - x0).astype(np.float32),
                (src_y - y0).astype(np.float32), keep, interp)


def sample_maps(dst: np.ndarray, source: Source, crop: Crop, mapx: np.ndarray,
                mapy: np.ndarray, keep: np.ndarray | None, interp: str) -> None:
    """:func:`sample_points` with float32 maps relative to the crop, which it may change."""
    if keep is not None:
        mapx[~keep] = _OUTSIDE
        mapy[~keep] = _OUTSIDE
    map1, map2 = cv2.convertMaps(mapx, mapy, cv2.CV_16SC2, nninterpolation=interp == "nearest")
    sample_fixed(dst, source, crop, map1, map2, interp)
    if keep is not None:
        dst[~keep] = source.fill


def sample_fixed(dst: np.ndarray, source: Source, crop: Crop, map1: np.ndarray,
                 map2: np.ndarray, interp: str) -> None:
    """:func:`sample_maps` with OpenCV's fixed-point maps (``CV_16SC2`` and its 1/32-pixel
    table indices), every pixel kept."""
    res = cv2.remap(source.crop(crop), map1, map2, interpolation_flags(interp),
                    dst=None if source.premultiplied else dst, borderMode=cv2.BORDER_REPLICATE)
    _into(dst, res, source.premultiplied)
