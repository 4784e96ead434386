"""Output grids and the one warp of the project: inverse mapping through a homography.

Conventions
-----------
- Image coordinates are ``(col, row)``: x to the right, y down, pixel centres at integer
  coordinates, origin at the centre of the top-left pixel (OpenCV's convention, so
  ``cv2.warpPerspective`` needs no half-pixel shifts).
- Object coordinates: x right or east, y up or north, in object units (metres on a
  façade, map units on a map).
- An :class:`OutputGrid` has an extent ``(xmin, ymin, xmax, ymax)`` bounding the **pixel
  edges** and a square resolution ``res`` (object units per pixel). Output pixel
  ``(row i, col j)`` has its centre at ``(xmin + (j + 0.5) res, ymax - (i + 0.5) res)``;
  the world file carries the centre of the upper-left pixel.
- Homographies apply to homogeneous column vectors on the left and are named for what
  they map: ``image_from_grid @ [j, i, 1]ᵀ ∝ [col, row, 1]ᵀ``. Every warp here evaluates
  the mapping at each output pixel centre and samples the source there (inverse
  mapping, ``WARP_INVERSE_MAP``): no mapping is ever inverted to rectify.

The warp runs in tiles. Each tile's footprint in the source is cropped before OpenCV sees
it, so no OpenCV call sees more than a tile of output or its footprint of source (OpenCV's
``remap`` asserts sizes below ``SHRT_MAX``, opencv/opencv#26860, and its fixed-point
coordinates are 16-bit), and no full-size coordinate maps are built. The output is
allocated once, in the source's dtype; what a source needs before it is sampled (a
premultiplied BGRA source, an alpha plane for ``"transparent"``) is done to one tile's crop
at a time: peak memory is source + output + one tile's work arrays.

The source's footprint has a hard edge: an output pixel shows the source where its
centre maps into the source's pixel-edge rectangle ``[-0.5, W - 0.5] × [-0.5, H - 0.5]``
on the valid side of the mapping's horizon, and is background elsewhere. Inside, the
interpolation kernel reads replicated edge pixels where it reaches past the source, so
values are not faded towards the background along the edge. Beyond the horizon (the
homogeneous weight ``w`` has the other sign than on the valid side) pixels are
background, never mirrored content. With ``w`` of the valid sign, each bound of the
rectangle is a linear inequality in the output pixel ``(j, i)`` (multiply it by ``w``),
so the footprint is a convex polygon, and each output row meets it in one run of pixels.
A tile inside it is sampled once; a tile its edge crosses is sampled once with a constant
border (exact wherever the kernel lies wholly inside or wholly outside the source), and
only the thin band along the edge is sampled again with replicated edge pixels and cut
to the footprint, so the edge costs little more than OpenCV's own constant border.

Backgrounds (:func:`parse_background`): ``None`` is zeros; ``"transparent"`` gives a grey
or BGR source an alpha channel (full inside the footprint, 0 outside); a colour is
checked against the dtype's range for every channel count, taken as Rec. 601 luma on a
grey source, and is opaque on a BGRA source: the outside is filled with R, G, B and full
alpha, as gdalwarp initialises it with one ``-dstnodata`` value per band, alpha included,
while ``None`` leaves it transparent. The source's own transparent pixels stay
transparent either way (the background fills the outside; nothing is composited).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from rectify.errors import DegenerateError, InputError, OutputError
from rectify.projective import ProjectiveMapping
from rectify.raster import (  # noqa: F401 - the pixel limit is the raster module's too
    DEFAULT_MAX_PIXELS,
    full_scale,
    megapixels,
    premultiply,
    unpremultiply,
)

__all__ = [
    "image_extent",
    "footprint_meets",
    "footprint_text",
    "OutputGrid",
    "INTERPOLATIONS",
    "DEFAULT_MAX_PIXELS",
    "warp_array",
    "sees_source",
    "parse_background",
    "local_scale",
    "reduction_factor",
    "translation",
    "prepare_source",
    "image_border",
    "apply_homography",
    "megapixels",
]

INTERPOLATIONS = {
    "nearest": cv2.INTER_NEAREST,
    "linear": cv2.INTER_LINEAR,
    "cubic": cv2.INTER_CUBIC,
    "lanczos": cv2.INTER_LANCZOS4,
}
#: Kernel half-widths in source pixels: the crop margin of a tile, and the half-width of the
#: band along the footprint's edge where the kernel reaches past the source.
_KERNEL_RADIUS = {"nearest": 1, "linear": 2, "cubic": 3, "lanczos": 5}

DEFAULT_TILE = 8192
_SHRT_MAX = 32767
#: Grids beyond this many pixels are refused before their size is even counted exactly.
_ABSURD_PIXELS = 1e15


@dataclass(frozen=True)
class OutputGrid:
    """A north-up raster grid in object coordinates, square pixels.

    ``xmin, ymin, xmax, ymax`` bound the pixel edges; ``width * res == xmax - xmin`` and
    ``height * res == ymax - ymin`` hold exactly by construction.
    """

    xmin: float
    ymax: float
    res: float
    width: int
    height: int

    def __post_init__(self):
        for name in ("xmin", "ymax", "res"):
            if not math.isfinite(getattr(self, name)):
                raise InputError(f"output grid: {name} must be finite, got {getattr(self, name)}")
        if not self.res > 0:
            raise InputError(f"output grid: resolution must be positive, got {self.res}")
        if self.width < 1 or self.height < 1:
            raise InputError(f"output grid: size must be at least 1x1, got {self.width}x"
                             f"{self.height}")

    @property
    def xmax(self) -> float:
        return self.xmin + self.width * self.res

    @property
    def ymin(self) -> float:
        return self.ymax - self.height * self.res

    @property
    def extent(self) -> tuple[float, float, float, float]:
        return (self.xmin, self.ymin, self.xmax, self.ymax)

    @property
    def pixels(self) -> int:
        return self.width * self.height

    @classmethod
    def from_resolution(cls, extent, res: float) -> OutputGrid:
        """Grid over ``extent`` at resolution ``res``, anchored at its upper-left corner.

        The size is rounded up to whole pixels (``ceil((xmax - xmin) / res)``, with a
        tolerance of 1e-6 pixel so that an exact fit is not grown), so the grid covers
        the extent and may reach at most one pixel beyond it to the right and bottom.
        """
        xmin, ymin, xmax, ymax = _check_extent(extent)
        res = float(res)
        if not (math.isfinite(res) and res > 0):
            raise InputError(f"resolution: expected a positive number, got {res}")
        cols, rows = (xmax - xmin) / res, (ymax - ymin) / res
        if not (math.isfinite(cols) and math.isfinite(rows)) or cols * rows > _ABSURD_PIXELS:
            raise OutputError(
                f"the output would be {cols:.3g} x {rows:.3g} pixels; choose a coarser "
                "--resolution or a smaller --extent"
            )
        width = max(1, math.ceil(cols - 1e-6))
        height = max(1, math.ceil(rows - 1e-6))
        return cls(xmin, ymax, res, width, height)

    @classmethod
    def from_size(cls, extent, width: int, height: int | None = None) -> OutputGrid:
        """Grid of ``width`` (× ``height``) square pixels fitting ``extent``.

        With the width alone, ``res = (xmax - xmin) / width`` and the height follows. With
        both, the extent is fitted inside ``width × height`` (the larger of the two
        ratios is the resolution) and grown symmetrically about its centre along the
        other axis.
        """
        xmin, ymin, xmax, ymax = _check_extent(extent)
        if width < 1 or (height is not None and height < 1):
            raise InputError(f"size: expected positive pixel counts, got {width}x{height}")
        if height is None:
            res = (xmax - xmin) / width
            return cls.from_resolution((xmin, ymin, xmax, ymax), res)
        res = max((xmax - xmin) / width, (ymax - ymin) / height)
        cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
        return cls(cx - width * res / 2, cy + height * res / 2, res, int(width), int(height))

    @property
    def object_from_grid(self) -> np.ndarray:
        """3x3 matrix: ``[x, y, 1]ᵀ = object_from_grid @ [col, row, 1]ᵀ`` (pixel centres)."""
        r = self.res
        return np.array(
            [[r, 0.0, self.xmin + 0.5 * r], [0.0, -r, self.ymax - 0.5 * r], [0.0, 0.0, 1.0]]
        )

    @property
    def world_file(self) -> tuple[float, float, float, float, float, float]:
        """ESRI world file lines A, D, B, E, C, F (C, F: centre of the upper-left pixel)."""
        r = self.res
        return (r, 0.0, 0.0, -r, self.xmin + 0.5 * r, self.ymax - 0.5 * r)

    def check_size(self, max_pixels: int = DEFAULT_MAX_PIXELS) -> None:
        """Refuse grids above ``max_pixels`` before anything is allocated."""
        if self.pixels > max_pixels:
            raise OutputError(
                f"the output would be {self.width} x {self.height} pixels "
                f"({megapixels(self.pixels)} MP), more than the limit of "
                f"{megapixels(max_pixels)} MP"
                "; choose a coarser --resolution, a smaller --size or --extent, or raise "
                "--max-pixels"
            )

    def to_dict(self) -> dict:
        return {
            "extent": list(self.extent),
            "resolution": self.res,
            "width": self.width,
            "height": self.height,
            "world_file": list(self.world_file),
        }


def _check_extent(extent) -> tuple[float, float, float, float]:
    try:
        xmin, ymin, xmax, ymax = (float(v) for v in extent)
    except (TypeError, ValueError):
        raise InputError(f"extent: expected XMIN,YMIN,XMAX,YMAX, got {extent!r}") from None
    if not all(math.isfinite(v) for v in (xmin, ymin, xmax, ymax)):
        raise InputError(f"extent: expected finite numbers, got {extent!r}")
    if not (xmax > xmin and ymax > ymin):
        raise InputError(
            f"extent: expected XMIN < XMAX and YMIN < YMAX, got {xmin:g},{ymin:g},{xmax:g},"
            f"{ymax:g}"
        )
    return xmin, ymin, xmax, ymax


# --------------------------------------------------------------------------- matrices


def image_border(width: int, height: int, per_side: int) -> np.ndarray:
    """(4 · per_side, 2) points ``(col, row)`` along the edges of an image's outer pixel
    edges (the rectangle from ``(-0.5, -0.5)`` to ``(width - 0.5, height - 0.5)``):
    top, bottom, left, right, ``per_side`` evenly spaced points each, corners included."""
    t = np.linspace(0.0, 1.0, per_side)
    xs, ys = -0.5 + t * width, -0.5 + t * height
    return np.concatenate([
        np.column_stack([xs, np.full_like(xs, -0.5)]),
        np.column_stack([xs, np.full_like(xs, height - 0.5)]),
        np.column_stack([np.full_like(ys, -0.5), ys]),
        np.column_stack([np.full_like(ys, width - 0.5), ys]),
    ])


def translation(dx: float, dy: float) -> np.ndarray:
    """3x3 matrix adding ``(dx, dy)``."""
    return np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])


def apply_homography(H: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Apply a 3x3 homography to (N, 2) points; returns the points and their weights ``w``."""
    h = pts @ H[:, :2].T + H[:, 2]
    w = h[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return h[:, :2] / w[:, None], w


def local_scale(image_from_grid: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Source pixels per output pixel at grid points: ``sqrt(|det J|)`` of the mapping.

    ``J`` is the Jacobian of ``(col, row)`` with respect to the grid ``(j, i)``; for
    ``H = [[A, b], [cᵀ, d]]`` and ``w = cᵀp + d`` it is ``det J = det(H) / w³``.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    w = p @ image_from_grid[2, :2] + image_from_grid[2, 2]
    det = np.linalg.det(image_from_grid)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.sqrt(np.abs(det / w**3))


def reduction_factor(image_from_grid: np.ndarray, shape: tuple[int, int], max_factor: int = 8,
                     valid_sign: float = 1.0) -> int:
    """Power-of-two source reduction that avoids aliasing without blurring any output part.

    At a 9x9 lattice of output points the Jacobian ``J = (A - p cᵀ) / w`` of the mapping
    (``H = [[A, b], [cᵀ, d]]``, ``p`` the image point, ``w`` its weight) gives the source
    pixels per output pixel along the output's finest-sampled direction: the smaller
    singular value of ``J``. With ``s_min`` its minimum over the lattice, the factor is
    the largest power of two ``<= s_min`` (at most ``max_factor``): reduction starts once
    the output is 2x coarser than the source in every direction everywhere, and no
    region is sampled more coarsely than the output needs. Where the scale varies across
    the output (a steep perspective) the finer parts set the factor, so the coarser ones
    may still alias; points beyond the horizon are ignored.
    """
    h, w = shape
    jj, ii = np.meshgrid(np.linspace(0, w - 1, 9), np.linspace(0, h - 1, 9))
    pts = np.column_stack([jj.ravel(), ii.ravel()])
    img, weight = apply_homography(image_from_grid, pts)
    ok = weight * valid_sign > 0
    if not ok.any():
        return 1
    A, c = image_from_grid[:2, :2], image_from_grid[2, :2]
    J = (A[None] - img[ok][:, :, None] * c[None, None, :]) / weight[ok][:, None, None]
    s_min = float(np.min(np.linalg.svd(J, compute_uv=False)[:, -1]))
    factor = 1
    while factor * 2 <= min(max_factor, s_min * (1 + 1e-9)):
        factor *= 2
    return factor


# --------------------------------------------------------------------------- background


def parse_background(text: str | None):
    """``None`` (black), ``"transparent"``, or a colour ``"R,G,B"`` / ``"V"`` → value.

    Returns ``None``, the string ``"transparent"``, or a tuple of floats in R, G, B order.
    """
    if text is None:
        return None
    t = text.strip().lower()
    if t in ("transparent", "none", "alpha"):
        return "transparent"
    try:
        values = tuple(float(v) for v in t.split(","))
    except ValueError:
        raise InputError(
            f"background: expected 'transparent', a value V or a colour R,G,B, got {text!r}"
        ) from None
    if len(values) not in (1, 3) or not all(math.isfinite(v) for v in values):
        raise InputError(f"background: expected 1 or 3 finite numbers, got {text!r}")
    return values


def _border_value(background, channels: int, dtype) -> tuple:
    """The background in OpenCV's ``borderValue`` order (B, G, R, A) for an array of
    ``channels`` channels and ``dtype``.

    ``None`` and ``"transparent"`` are zeros (black, or transparent where there is an
    alpha channel). A colour is refused unless every component is within the dtype's range
    (0 … 255, 0 … 65535; float32: 0 or more), whatever the channel count; a grey array
    takes its Rec. 601 luma, a BGRA array the colour with full alpha (opaque; it is the
    same premultiplied, as alpha is full).
    """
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


# --------------------------------------------------------------------------- sources

#: How a source is sampled: as it is, with a full alpha plane added (``"transparent"``
#: on grey or BGR), or premultiplied by its own alpha (BGRA, sampled as float32).
_AS_IS, _ADD_ALPHA, _PREMULTIPLIED = "as is", "add alpha", "premultiplied"

#: Output tile edge when the sampled array is prepared per crop (alpha added or
#: premultiplied): bounds the crop's copy and the float32 tile buffers (16 MB as BGRA).
_PREPARED_TILE = 1024

#: Rows per strip where a tile is crossed by the footprint's edge (:func:`_cover`), and how
#: far strips are halved: down to ``_MIN_STRIP`` rows, while a strip's rectangle holds more
#: than ``_WASTE`` pixels outside the runs it covers.
_STRIP = 128
_MIN_STRIP = 4
_WASTE = 16384


def _source_plan(src: np.ndarray, background):
    """Check a source and its background: the source (2-D when grey), how it is sampled,
    the number of channels of the output, and the background as :func:`_border_value`."""
    if src.dtype not in (np.uint8, np.uint16, np.float32):
        raise InputError(f"image dtype {src.dtype} is not supported (uint8, uint16, float32)")
    if not (src.ndim == 2 or (src.ndim == 3 and src.shape[2] in (1, 3, 4))):
        raise InputError(f"expected an (H, W) or (H, W, 1|3|4) image, got shape {src.shape}")
    if src.ndim == 3 and src.shape[2] == 1:
        src = src[..., 0]
    channels = 1 if src.ndim == 2 else src.shape[2]
    if channels == 4:
        mode, out_channels = _PREMULTIPLIED, 4
    elif background == "transparent":
        mode, out_channels = _ADD_ALPHA, 4
    else:
        mode, out_channels = _AS_IS, channels
    return src, mode, out_channels, _border_value(background, out_channels, src.dtype)


def _prepare(pixels: np.ndarray, mode: str) -> np.ndarray:
    """The array sampled for ``pixels`` (the whole source or a crop of it)."""
    if mode == _ADD_ALPHA:
        alpha = np.full(pixels.shape[:2], full_scale(pixels.dtype), dtype=pixels.dtype)
        colour = [pixels] * 3 if pixels.ndim == 2 else [pixels]
        return np.dstack([*colour, alpha])
    if mode == _PREMULTIPLIED:
        return premultiply(pixels)
    return pixels


def prepare_source(src: np.ndarray, background):
    """The whole source prepared for sampling, with its border and fill values.

    ``"transparent"`` adds a full alpha channel (zero outside the source); a source with
    alpha is sampled premultiplied (float32; :func:`rectify.raster.unpremultiply` undoes
    it), so no colour bleeds from transparent pixels. A colour background is refused when
    a component is outside the dtype's range (every channel count alike); on a source with
    alpha it is opaque (full alpha), the same premultiplied or not, so the fill value
    serves both the premultiplied work array and the output. This prepares the whole
    source at once (for a DEM remap); :func:`warp_array` prepares one tile's crop at a
    time instead.

    Parameters
    ----------
    src : (H, W) or (H, W, C) array
        uint8, uint16 or float32; C in 1, 3, 4 (BGR(A)).
    background : None, "transparent" or R, G, B values
        As from :func:`parse_background`.

    Returns
    -------
    work : ndarray
        The array to sample: ``src`` itself, ``src`` with an alpha plane, or ``src``
        premultiplied (float32).
    border : tuple
        OpenCV's ``borderValue`` (B, G, R, A) for ``work``.
    fill : scalar or (C',) array
        The value of pixels outside the source (beyond a horizon, outside a footprint),
        in ``src``'s dtype.
    premultiplied : bool
        Whether ``work`` is premultiplied and the result needs ``unpremultiply``.
    """
    src, mode, channels, border = _source_plan(src, background)
    return _prepare(src, mode), border, _fill(border, channels, src.dtype), mode == _PREMULTIPLIED


def _fill(border, channels: int, dtype):
    values = np.asarray(border[:channels], dtype=np.float64)
    if np.issubdtype(dtype, np.integer):
        values = np.clip(np.round(values), 0, np.iinfo(dtype).max)
    values = values.astype(dtype)
    return values[0] if channels == 1 else values


# --------------------------------------------------------------------------- footprint


def _footprint_constraints(H: np.ndarray, bounds, valid_sign: float) -> np.ndarray:
    """(5, 3) rows ``g`` of the half-planes ``g · [j, i, 1] >= 0`` whose intersection is
    the set of output points that see the source.

    With ``[u, v, w]ᵀ = H p`` and ``s`` the valid sign, the point ``(u / w, v / w)`` lies in
    ``[left, right] × [top, bottom]`` on the valid side (``s w > 0``) exactly where
    ``s (u - left w)``, ``s (right w - u)``, ``s (v - top w)``, ``s (bottom w - v)`` are
    ``>= 0`` and ``s w > 0`` (the last row, strict): multiplying by ``s w`` turns each
    bound into a linear function of ``p``, so the footprint is a convex polygon.
    """
    left, top, right, bottom = bounds
    h0, h1, h2 = H
    return valid_sign * np.array([h0 - left * h2, right * h2 - h0, h1 - top * h2,
                                  bottom * h2 - h1, h2])


def _inside(values: np.ndarray) -> np.ndarray:
    """Which points pass all five constraints, from their (..., 5) values."""
    return np.all(values[..., :4] >= 0, axis=-1) & (values[..., 4] > 0)


def _clip_polygon(poly: np.ndarray, g: np.ndarray) -> np.ndarray:
    """The convex polygon ``poly`` (N, 2) clipped to ``g · [x, y, 1] >= 0``
    (Sutherland–Hodgman; any degenerate polygon, down to a point, is allowed)."""
    if len(poly) == 0:
        return poly
    v = poly @ g[:2] + g[2]
    keep = []
    for k in range(len(poly)):
        a, b, va, vb = poly[k - 1], poly[k], v[k - 1], v[k]
        if (va >= 0) != (vb >= 0):
            keep.append(a + (b - a) * (va / (va - vb)))
        if vb >= 0:
            keep.append(b)
    return np.array(keep).reshape(-1, 2)


#: Four constraints that every point meets: with a fifth, :func:`_row_spans` gives the
#: spans of that one alone.
_ALWAYS = [np.array([0.0, 0.0, 1.0])] * 4


def _row_spans(g: np.ndarray, rows: int, cols: int) -> tuple[np.ndarray, np.ndarray]:
    """First and last column of each row of a ``rows × cols`` tile inside the footprint
    (constraints ``g`` in tile coordinates); an empty row has ``lo = cols, hi = cols - 1``.

    For a row ``i`` each constraint ``a j + (b i + c) >= 0`` bounds ``j`` from below
    (``a > 0``) or above (``a < 0``), or holds for the whole row or none (``a = 0``).
    """
    i = np.arange(rows, dtype=np.float64)
    lo = np.zeros(rows)
    hi = np.full(rows, cols - 1.0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for k, (a, b, c) in enumerate(g):
            t = -(b * i + c)  # a j >= t (strict for the horizon, k == 4)
            if a > 0:
                lo = np.maximum(lo, np.floor(t / a) + 1 if k == 4 else np.ceil(t / a))
            elif a < 0:
                hi = np.minimum(hi, np.ceil(t / a) - 1 if k == 4 else np.floor(t / a))
            else:
                hi = np.where(0 > t if k == 4 else 0 >= t, hi, -1.0)
    empty = ~(lo <= hi)
    lo = np.where(empty, cols, np.clip(lo, 0, cols)).astype(np.int64)
    hi = np.where(empty, cols - 1, np.clip(hi, -1, cols - 1)).astype(np.int64)
    return lo, hi


def _fill_row(fill, cols: int, dtype) -> np.ndarray:
    """One output row of ``fill``, contiguous: assigning slices of it copies memory at
    full speed, where broadcasting a multi-channel value runs pixel by pixel."""
    fill = np.asarray(fill, dtype=dtype)
    row = np.empty((cols,) + fill.shape, dtype=dtype)
    row[...] = fill
    return row


def _sample_into(dst: np.ndarray, sample: np.ndarray, M: np.ndarray, flags: int,
                 premultiplied: bool, border: tuple | None = None) -> None:
    """Warp ``sample`` through ``M`` (dst pixel → sample pixel) into ``dst``; past the
    sample's border its edge pixels are replicated, or, given ``border``, that constant
    (OpenCV's ``borderValue``) is used. Premultiplied samples are divided back into
    ``dst``'s dtype."""
    rows, cols = dst.shape[:2]
    mode = cv2.BORDER_REPLICATE if border is None else cv2.BORDER_CONSTANT
    value = (0, 0, 0, 0) if border is None else border
    if premultiplied:
        res = cv2.warpPerspective(sample, M, (cols, rows), flags=flags, borderMode=mode,
                                  borderValue=value)
        dst[...] = unpremultiply(res.reshape(dst.shape), dtype=dst.dtype)
        return
    # OpenCV writes straight into the output's view (strided, no copy)
    res = cv2.warpPerspective(sample, M, (cols, rows), dst=dst, flags=flags, borderMode=mode,
                              borderValue=value)
    if res is not dst:  # OpenCV reallocated: copy the pixels in
        dst[...] = res.reshape(dst.shape)


def _fill_where(dst: np.ndarray, mask: np.ndarray, fill_block: np.ndarray) -> None:
    """Set ``dst`` to the fill value where ``mask`` (2-D, bool) is true (OpenCV's masked
    copy from ``fill_block``, the fill row repeated down a tile's rows without a copy)."""
    rows, cols = mask.shape
    res = cv2.copyTo(fill_block[:rows, :cols], mask.view(np.uint8), dst)
    if res is not dst:  # OpenCV reallocated: copy the masked pixels in
        np.copyto(dst, res.reshape(dst.shape), where=mask.reshape(mask.shape + (1,) * (
            dst.ndim - 2)))


def _cover(first: np.ndarray, last: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Rectangles ``(r0, r1, c0, c1)`` (rows ``r0 ≤ i < r1``, columns ``c0 ≤ j ≤ c1``)
    covering the runs ``first[i] … last[i]`` of each row (none where ``first > last``).

    Rows go in strips of :data:`_STRIP`; a strip whose bounding rectangle holds more than
    :data:`_WASTE` pixels, and more than its runs, outside its runs is halved, down to
    :data:`_MIN_STRIP` rows: a steep or nearly horizontal edge gets short strips, a
    nearly vertical one long strips, and few pixels are sampled twice.
    """
    rects = []
    todo = [(a, min(len(first), a + _STRIP)) for a in range(0, len(first), _STRIP)][::-1]
    while todo:
        a, b = todo.pop()
        ok = np.flatnonzero(first[a:b] <= last[a:b])
        if len(ok) == 0:
            continue
        a, b = a + int(ok[0]), a + int(ok[-1]) + 1
        starts, ends = first[a:b], last[a:b]
        seen = starts <= ends
        c0, c1 = int(starts[seen].min()), int(ends[seen].max())
        used = int((ends[seen] - starts[seen] + 1).sum())
        waste = (b - a) * (c1 - c0 + 1) - used
        if waste > max(_WASTE, used) and b - a > _MIN_STRIP:
            m = (a + b) // 2
            todo += [(m, b), (a, m)]
        else:
            rects.append((a, b, c0, c1))
    return rects


def _sample_edge_tile(block: np.ndarray, sample: np.ndarray, M: np.ndarray, spans, outer,
                      inner, horizon, fill_block: np.ndarray, border: tuple, flags: int,
                      premultiplied: bool) -> None:
    """Fill a tile that the footprint's edge (or the horizon) crosses.

    ``spans``, ``outer`` and ``inner`` are the row spans (:func:`_row_spans`) of the
    footprint and of the source rectangle grown and shrunk by the kernel radius, on the
    valid side; ``horizon`` the spans of the valid side, or None when the whole tile is
    on it. One warp with a constant border gives every pixel whose kernel lies wholly
    inside the source (``inner``) or wholly outside it (beyond ``outer``: the border
    value, which is the fill) its final value; beyond the horizon pixels are filled.
    Only the band between ``inner`` and ``outer``, along the edge, is warped again with
    replicated edge pixels and cut to the footprint, in rectangles that :func:`_cover`
    fits to the band's runs on the left and on the right of each row.
    """
    _sample_into(block, sample, M, flags, premultiplied, border)
    lo, hi = spans
    if horizon is not None:  # beyond it OpenCV samples mirrored content
        v_lo, v_hi = horizon
        j_last = block.shape[1] - 1
        for r0, r1, c0, c1 in (_cover(np.zeros_like(v_lo), np.minimum(v_lo - 1, j_last))
                               + _cover(np.maximum(v_hi + 1, 0), np.full_like(v_hi, j_last))):
            j = np.arange(c0, c1 + 1)
            _fill_where(block[r0:r1, c0:c1 + 1],
                        (j < v_lo[r0:r1, None]) | (j > v_hi[r0:r1, None]), fill_block)
    (o_lo, o_hi), (i_lo, i_hi) = outer, inner
    has_inner = i_lo <= i_hi
    # the band in each row: left of the inner span and right of it, or the whole outer
    # span where the row misses the inner rectangle
    left_last = np.where(has_inner, np.minimum(i_lo - 1, o_hi), o_hi)
    right_first = np.where(has_inner, np.maximum(i_hi + 1, o_lo), o_hi + 1)
    for r0, r1, c0, c1 in _cover(o_lo, left_last) + _cover(right_first, o_hi):
        sub = block[r0:r1, c0:c1 + 1]
        _sample_into(sub, sample, M @ translation(c0, r0), flags, premultiplied)
        j = np.arange(c0, c1 + 1)
        _fill_where(sub, (j < lo[r0:r1, None]) | (j > hi[r0:r1, None]), fill_block)


# --------------------------------------------------------------------------- warping

#: Output rows whose spans :func:`sees_source` computes at a time.
_SPAN_ROWS = 65536


def image_extent(mapping: ProjectiveMapping, image_size: tuple[int, int], valid_sign: float,
                 limit: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    """Object extent of the whole source footprint, clipped where it nears the horizon.

    The image border (pixel edges, 64 points a side) is mapped to the object plane; only
    points on the control points' side of the horizon count, and the result is clipped
    to ``limit`` (the control points' box grown 4 times its size each way), because
    towards the horizon the footprint grows without bound.
    """
    obj, _ = _border_on_object(mapping.matrix, image_size, valid_sign)
    if not len(obj):
        raise DegenerateError("the whole image lies beyond the mapping's horizon")
    lo, hi = obj.min(axis=0), obj.max(axis=0)
    xmin, ymin = max(lo[0], limit[0]), max(lo[1], limit[1])
    xmax, ymax = min(hi[0], limit[2]), min(hi[1], limit[3])
    if not (xmax > xmin and ymax > ymin):
        raise DegenerateError("the image footprint does not overlap the control points")
    return (xmin, ymin, xmax, ymax)


def footprint_meets(mapping: ProjectiveMapping, image_size: tuple[int, int],
                    extent: tuple[float, float, float, float], samples: int = 65) -> bool:
    """Whether the image's footprint reaches the object ``extent``: a point of the
    extent's border or interior (a ``samples`` x ``samples`` lattice) maps into the image
    in front of the camera, or a point of the image border maps into the extent."""
    xmin, ymin, xmax, ymax = extent
    gx, gy = np.meshgrid(np.linspace(xmin, xmax, samples), np.linspace(ymin, ymax, samples))
    im = mapping(np.column_stack([gx.ravel(), gy.ravel()]))  # NaN beyond the horizon
    w, h = image_size
    inside = ((im[:, 0] >= -0.5) & (im[:, 0] <= w - 0.5)
              & (im[:, 1] >= -0.5) & (im[:, 1] <= h - 0.5))
    if inside.any():
        return True
    obj, _ = _border_on_object(mapping.matrix, image_size, mapping.front_sign)
    return bool(np.any((obj[:, 0] >= xmin) & (obj[:, 0] <= xmax)
                       & (obj[:, 1] >= ymin) & (obj[:, 1] <= ymax)))


def _border_on_object(H: np.ndarray, image_size: tuple[int, int],
                      valid_sign: float) -> tuple[np.ndarray, bool]:
    """The image border (pixel edges, 64 points a side) on the object plane of the
    object-to-image homography ``H``: the points on the valid side of the horizon
    (``valid_sign``), and whether that is all of them."""
    H = np.asarray(H, dtype=np.float64)
    border = image_border(*image_size, 65)
    try:
        Hinv = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        return np.empty((0, 2)), False
    h = border @ Hinv[:, :2].T + Hinv[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        obj = h[:, :2] / h[:, 2:3]
    w = obj @ H[2, :2] + H[2, 2]
    ok = (w * valid_sign > 0) & np.all(np.isfinite(obj), axis=1)
    return obj[ok], bool(ok.all())


def footprint_text(H: np.ndarray, image_size: tuple[int, int], valid_sign: float) -> str:
    obj, whole = _border_on_object(H, image_size, valid_sign)
    if not len(obj):
        return " (the whole image lies beyond the horizon)"
    lo, hi = obj.min(axis=0), obj.max(axis=0)
    span = float(np.max(hi - lo))
    digits = max(0, 3 - math.floor(math.log10(span))) if span > 0 else 3
    bounds = (f"x {lo[0]:.{digits}f} to {hi[0]:.{digits}f}, "
              f"y {lo[1]:.{digits}f} to {hi[1]:.{digits}f}")
    return f" ({bounds})" if whole else f" ({bounds}, and beyond towards the horizon)"


def sees_source(image_from_grid: np.ndarray, shape: tuple[int, int], *, bounds,
                valid_sign: float = 1.0) -> bool:
    """Whether any output pixel of :func:`warp_array` would show the source.

    Exactly the pixels whose centre maps into ``bounds`` (left, top, right, bottom: the
    source's pixel edges) on the valid side of the horizon: the footprint polygon is
    clipped to the output rectangle and its rows are scanned for a pixel centre, without
    allocating the output. Cost: the rows the footprint spans, a few numbers each.
    """
    H = np.asarray(image_from_grid, dtype=np.float64)
    out_h, out_w = (int(v) for v in shape)
    g = _footprint_constraints(H, tuple(float(v) for v in bounds), float(valid_sign))
    poly = np.array([[0, 0], [out_w - 1, 0], [out_w - 1, out_h - 1], [0, out_h - 1]],
                    dtype=np.float64)
    for row in g:
        poly = _clip_polygon(poly, row)
    if len(poly) == 0 or not np.all(np.isfinite(poly)):
        return len(poly) > 0
    first = max(0, math.floor(poly[:, 1].min()))
    last = min(out_h - 1, math.ceil(poly[:, 1].max()))
    for r0 in range(first, last + 1, _SPAN_ROWS):
        rows = min(_SPAN_ROWS, last + 1 - r0)
        lo, hi = _row_spans(g @ translation(0, r0), rows, out_w)
        if np.any(lo <= hi):
            return True
    return False



def warp_array(
    src: np.ndarray,
    image_from_grid: np.ndarray,
    shape: tuple[int, int],
    *,
    interp: str = "linear",
    background=None,
    valid_sign: float = 1.0,
    tile: int = DEFAULT_TILE,
    source_bounds: tuple[float, float, float, float] | None = None,
) -> np.ndarray:
    """Sample ``src`` at ``image_from_grid @ [j, i, 1]`` for every output pixel.

    An output pixel shows the source where the point its centre maps to lies inside the
    source's pixel-edge rectangle ``[-0.5, W - 0.5] × [-0.5, H - 0.5]`` (edges included)
    on the valid side of the horizon, and is background elsewhere: a hard edge. Inside,
    the interpolation kernel reads replicated edge pixels where it reaches past the
    source, so the footprint keeps the source's values up to its edge (a uniform source
    stays uniform) and never fades into the background.

    Parameters
    ----------
    src : (H, W) or (H, W, C) array
        uint8, uint16 or float32; C in 1, 3, 4 (BGR(A)).
    image_from_grid : (3, 3) array
        Homography from output pixel (col, row) to source (col, row).
    shape : (height, width)
        Of the output.
    interp : ``"nearest"``, ``"linear"``, ``"cubic"`` or ``"lanczos"``
    background : None, "transparent" or R, G, B values (:func:`parse_background`)
        The value outside the footprint. ``None``: zeros (on a BGRA source: transparent).
        ``"transparent"``: a grey or BGR source gains an alpha channel, full inside the
        footprint and 0 outside. A colour: on a BGRA source it is opaque (full alpha)
        outside the footprint, while the source's own transparent pixels stay
        transparent; a component outside the dtype's range is an :class:`InputError`.
        BGRA sources are sampled premultiplied, so no colour bleeds from transparent
        pixels.
    valid_sign : float
        Sign of the homogeneous weight ``w`` on the valid side of the horizon; output
        pixels with ``w * valid_sign <= 0`` are background.
    tile : int
        Output tile edge in pixels; at most 1024 when the sampled array is prepared per
        tile (BGRA sources, ``"transparent"``), which bounds its work buffers.
    source_bounds : (left, top, right, bottom), optional
        The rectangle in ``src``'s (col, row) that counts as source, in place of its
        pixel edges ``(-0.5, -0.5, W - 0.5, H - 0.5)``: e.g. the full image's edges in a
        reduced decode whose size was rounded up.

    Returns
    -------
    (height, width[, C']) array
        Of the source's dtype; C' = C, or 4 when an alpha channel was added. Peak memory
        is the source, the output and one tile's work arrays.
    """
    if interp not in INTERPOLATIONS:
        raise InputError(f"interpolation: expected one of {', '.join(INTERPOLATIONS)}, "
                         f"got {interp!r}")
    H = np.asarray(image_from_grid, dtype=np.float64)
    if H.shape != (3, 3) or not np.all(np.isfinite(H)):
        raise InputError(f"expected a finite (3, 3) homography, got {H.tolist()}")
    if abs(np.linalg.det(H)) < 1e-300:
        raise DegenerateError("the output-to-image homography is singular")
    src, mode, out_channels, border = _source_plan(src, background)
    src_h, src_w = src.shape[:2]
    if source_bounds is None:
        bounds = (-0.5, -0.5, src_w - 0.5, src_h - 0.5)
    else:
        bounds = tuple(float(v) for v in source_bounds)
        if (len(bounds) != 4 or not all(math.isfinite(v) for v in bounds)
                or not (bounds[0] < bounds[2] and bounds[1] < bounds[3])):
            raise InputError(f"source bounds: expected finite LEFT < RIGHT, TOP < BOTTOM, "
                             f"got {source_bounds!r}")
    out_h, out_w = (int(v) for v in shape)
    tile = int(tile)
    if tile < 1:
        raise InputError(f"tile: expected a positive number of pixels, got {tile}")
    out = np.empty((out_h, out_w) if out_channels == 1 else (out_h, out_w, out_channels),
                   dtype=src.dtype)
    if mode != _AS_IS:
        tile = min(tile, _PREPARED_TILE)
    fill_row = _fill_row(_fill(border, out_channels, src.dtype), min(tile, out_w), src.dtype)
    fill_block = np.broadcast_to(fill_row, (min(tile, out_h),) + fill_row.shape)
    flags = INTERPOLATIONS[interp] | cv2.WARP_INVERSE_MAP
    margin = _KERNEL_RADIUS[interp]
    constraints = _footprint_constraints(H, bounds, float(valid_sign))
    left, top, right, bottom = bounds
    # the pixels the bounds reach into: no crop extends past them, so a kernel wholly
    # outside the bounds reads only OpenCV's border
    xa, ya = max(0, math.floor(left + 0.5)), max(0, math.floor(top + 0.5))
    xb = min(src_w, math.ceil(right - 0.5) + 1)
    yb = min(src_h, math.ceil(bottom - 0.5) + 1)
    grown = _footprint_constraints(H, (left - margin, top - margin, right + margin,
                                       bottom + margin), float(valid_sign))
    shrunk = _footprint_constraints(H, (left + margin, top + margin, right - margin,
                                        bottom - margin), float(valid_sign))

    # tiles still to do, as (r0, r1, c0, c1); one whose source footprint would exceed
    # OpenCV's 16-bit limit is split in four (only near a horizon or far downsampling)
    todo = [(r0, min(out_h, r0 + tile), c0, min(out_w, c0 + tile))
            for r0 in range(0, out_h, tile) for c0 in range(0, out_w, tile)]
    todo.reverse()
    while todo:
        r0, r1, c0, c1 = todo.pop()
        rows, cols = r1 - r0, c1 - c0
        block = out[r0:r1, c0:c1]
        H_tile = H @ translation(c0, r0)
        g = constraints @ translation(c0, r0)
        corners = np.array([[0, 0], [cols - 1, 0], [cols - 1, rows - 1], [0, rows - 1]],
                           dtype=np.float64)
        # the footprint is convex: with all four corners inside, so is the whole tile
        whole = bool(_inside(corners @ g[:, :2].T + g[:, 2]).all())
        poly = corners
        if not whole:
            for row in g:
                poly = _clip_polygon(poly, row)
        if len(poly) == 0:
            block[...] = fill_row[:cols]
            continue
        # with all four corners on the valid side, so is the whole tile
        valid = bool(np.all(corners @ g[4, :2] + g[4, 2] > 0))
        pts, w = apply_homography(H_tile, poly)
        if np.all(w * valid_sign > 0) and np.all(np.isfinite(pts)):
            first = np.floor(pts.min(axis=0)) - margin
            last = np.ceil(pts.max(axis=0)) + margin
            x0, y0 = int(max(xa, first[0])), int(max(ya, first[1]))
            x1, y1 = int(min(xb, last[0] + 1)), int(min(yb, last[1] + 1))
        else:  # a vertex numerically on the horizon
            x0, y0, x1, y1 = xa, ya, xb, yb
        if x1 <= x0 or y1 <= y0:
            block[...] = fill_row[:cols]
            continue
        spans = None if whole else _row_spans(g, rows, cols)
        if spans is not None and np.all(spans[0] > spans[1]):
            block[...] = fill_row[:cols]
            continue
        if max(x1 - x0, y1 - y0) >= _SHRT_MAX and max(rows, cols) > 1:
            rm, cm = (r0 + r1 + 1) // 2, (c0 + c1 + 1) // 2
            todo.extend(t for t in ((r0, rm, c0, cm), (r0, rm, cm, c1), (rm, r1, c0, cm),
                                    (rm, r1, cm, c1)) if t[0] < t[1] and t[2] < t[3])
            continue
        sample = _prepare(src[y0:y1, x0:x1], mode)
        M = translation(-x0, -y0) @ H_tile
        premultiplied = mode == _PREMULTIPLIED
        if spans is None:
            _sample_into(block, sample, M, flags, premultiplied)
        else:
            T = translation(c0, r0)
            horizon = None if valid else _row_spans(_ALWAYS + [g[4]], rows, cols)
            _sample_edge_tile(block, sample, M, spans, _row_spans(grown @ T, rows, cols),
                              _row_spans(shrunk @ T, rows, cols), horizon, fill_block,
                              border, flags, premultiplied)
    return out
