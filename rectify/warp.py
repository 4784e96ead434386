"""Output grids and the plane warp: inverse mapping through a homography, in tiles.

Conventions
-----------
- Image coordinates are ``(col, row)``: x right, y down, pixel centres at integers, origin
  at the centre of the top-left pixel (OpenCV's, so ``cv2.warpPerspective`` needs no
  half-pixel shifts). Object coordinates: x right or east, y up or north.
- An :class:`OutputGrid` has an extent ``(xmin, ymin, xmax, ymax)`` bounding the **pixel
  edges** and a square resolution ``res``: pixel ``(row i, col j)`` has its centre at
  ``(xmin + (j + 0.5) res, ymax - (i + 0.5) res)`` (:attr:`OutputGrid.transform`).
- Homographies apply to homogeneous column vectors on the left and are named for what they
  map: ``image_from_grid @ [j, i, 1]ᵀ ∝ [col, row, 1]ᵀ``. A warp evaluates the mapping at
  every output pixel centre and samples the source there: nothing is inverted to rectify.

The footprint has a hard edge: an output pixel shows the source where its centre maps
into the source's pixel-edge rectangle ``[-0.5, W - 0.5] × [-0.5, H - 0.5]`` on the valid
side of the horizon, the kernel reading replicated edge pixels; elsewhere the background
(:func:`parse_background`). How tiles cut along that edge: docs/warp.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import cv2
import numpy as np

from rectify import sampler
from rectify.checks import as_option, positive
from rectify.errors import DegenerateError, InputError, OptionError, OutputError
from rectify.georef import GeoTransform
from rectify.image.codecs import DEFAULT_MAX_PIXELS, megapixels
from rectify.lens import Lens
from rectify.projective import ProjectiveMapping
from rectify.sampler import Source, interpolation_flags, translation

__all__ = ["GridOptions", "OutputGrid", "warp_array", "sees_source", "parse_background",
           "reduction_factor", "local_scale", "image_extent", "footprint_meets", "footprint_text",
           "source_ring", "ideal_bounds", "LENS_TILE"]

DEFAULT_TILE = 8192
#: Output tile edge through a lens: two float32 maps of 4 MB each per tile.
LENS_TILE = 1024
#: Grids beyond this many pixels are refused before their size is even counted exactly.
_ABSURD_PIXELS = 1e15
#: Output rows whose spans :func:`sees_source` computes at a time.
_SPAN_ROWS = 65536
#: Strips along a footprint edge (:func:`_cover`): rows, fewest rows, pixels wasted at most.
_STRIP, _MIN_STRIP, _WASTE = 128, 4, 16384


_EXTENTS = ("points", "image", "dem")


@dataclass(frozen=True)
class GridOptions:
    """The output grid asked for: an ``extent`` and a ``resolution`` or a ``size``.

    ``extent``: ``"points"``, ``"image"`` (the footprint), ``"dem"`` or None (the DEM's grid,
    ``"points"`` without a DEM), or the pixel edges (a tuple or ``"XMIN,YMIN,XMAX,YMAX"``).
    ``size``: ``(width, height | None)`` or ``"W"``, ``"WxH"``; with neither, the job's default.
    """

    extent: Any = "points"
    resolution: float | None = None
    size: tuple[int, int | None] | None = None

    def __post_init__(self):
        if self.resolution is not None and self.size is not None:
            raise OptionError(("resolution", "size"),
                              "give either a resolution or a size, not both")
        if self.resolution is not None:
            res = as_option(positive, self.resolution, "resolution")
            object.__setattr__(self, "resolution", res)
        if self.size is not None:
            object.__setattr__(self, "size", _parse_size(self.size))
        object.__setattr__(self, "extent", _parse_extent(self.extent))

    def without_dem(self) -> GridOptions:
        """These options for a job without a DEM: None is ``"points"``, ``"dem"`` refused."""
        if self.extent == "dem":
            raise OptionError(("extent",), "'dem' needs a DEM (--dem)")
        return self if self.extent is not None else replace(self, extent="points")


def _parse_extent(extent):
    if not isinstance(extent, str):
        return None if extent is None else _check_extent(extent, "'points', 'image', 'dem' or ")
    text = extent.strip().lower()
    if text in _EXTENTS:
        return text
    return _check_extent(text.split(","), "'points', 'image', 'dem' or ", extent)


def _parse_size(size) -> tuple[int, int | None]:
    given = size
    if isinstance(size, str):
        size = size.lower().split("x")
    try:
        values = [int(v) for v in size if v is not None]
        whole = all(v is None or float(v) == int(v) for v in size)
    except (TypeError, ValueError):
        raise OptionError(("size",), f"expected W or WxH in pixels, got {given!r}") from None
    if not whole or len(values) not in (1, 2) or len(size) > 2 or min(values) < 1:
        raise OptionError(("size",), f"expected W or WxH in positive pixels, got {given!r}")
    return values[0], values[1] if len(values) == 2 else None


@dataclass(frozen=True)
class OutputGrid:
    """A north-up grid of square pixels; ``xmin, ymax``: the upper-left pixel **edges**.

    >>> g = OutputGrid.from_resolution((10.0, 20.0, 14.0, 23.0), 0.5)
    >>> g.width, g.height, g.transform(0, 0), g.transform(-0.5, -0.5)
    (8, 6, (10.25, 22.75), (10.0, 23.0))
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
        """Grid over ``extent`` at ``res``, anchored at its upper-left corner; the size is
        rounded up (1e-6 pixel tolerance), so it may reach one pixel beyond right and below."""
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
        return cls(xmin, ymax, res, max(1, math.ceil(cols - 1e-6)), max(1, math.ceil(rows - 1e-6)))

    @classmethod
    def from_size(cls, extent, width: int, height: int | None = None) -> OutputGrid:
        """Grid of ``width`` (× ``height``) pixels fitting ``extent``; with both, the extent
        is fitted inside and grown symmetrically about its centre along the other axis."""
        xmin, ymin, xmax, ymax = _check_extent(extent)
        if width < 1 or (height is not None and height < 1):
            raise InputError(f"size: expected positive pixel counts, got {width}x{height}")
        if height is None:
            return cls.from_resolution((xmin, ymin, xmax, ymax), (xmax - xmin) / width)
        res = max((xmax - xmin) / width, (ymax - ymin) / height)
        cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
        return cls(cx - width * res / 2, cy + height * res / 2, res, int(width), int(height))

    @property
    def transform(self) -> GeoTransform:
        """Pixel ``(col, row)`` → object ``(x, y)``; ``.matrix`` is ``object_from_grid``."""
        return GeoTransform.from_grid(self.xmin, self.ymax, self.res)

    @property
    def object_from_grid(self) -> np.ndarray:
        return self.transform.matrix

    @property
    def world_file(self) -> tuple[float, float, float, float, float, float]:
        return self.transform.to_world_file()

    def check_size(self, max_pixels: int = DEFAULT_MAX_PIXELS) -> None:
        """Refuse grids above ``max_pixels`` before anything is allocated."""
        if self.pixels > max_pixels:
            raise OutputError(
                f"the output would be {self.width} x {self.height} pixels "
                f"({megapixels(self.pixels)} MP), more than the limit of "
                f"{megapixels(max_pixels)} MP; choose a coarser --resolution, a smaller "
                "--size or --extent, or raise --max-pixels"
            )

    def to_dict(self) -> dict:
        return {"extent": list(self.extent), "resolution": self.res, "width": self.width,
                "height": self.height, "world_file": list(self.world_file)}


def _check_extent(parts, names: str = "", given=None) -> tuple[float, float, float, float]:
    """4 finite numbers with XMIN < XMAX and YMIN < YMAX, or an OptionError on ``extent``."""
    given = parts if given is None else given
    try:
        values = tuple(float(v) for v in parts)
    except (TypeError, ValueError):
        values = ()
    if len(values) != 4:
        raise OptionError(("extent",), f"expected {names}4 numbers XMIN,YMIN,XMAX,YMAX, got "
                          f"{given!r}")
    if not all(math.isfinite(v) for v in values):
        raise OptionError(("extent",), f"expected 4 finite numbers, got {given!r}")
    if not (values[0] < values[2] and values[1] < values[3]):
        raise OptionError(("extent",), f"expected XMIN < XMAX and YMIN < YMAX, got {given!r}")
    return values


# --------------------------------------------------------------------------- matrices


def rectangle_ring(xmin: float, ymin: float, xmax: float, ymax: float, per_side: int
                   ) -> np.ndarray:
    """(4 · per_side, 2) points evenly along a rectangle's edges, in order around it."""
    t = np.linspace(0.0, 1.0, per_side)[:, None]
    corners = np.array([[xmin, ymax], [xmax, ymax], [xmax, ymin], [xmin, ymin], [xmin, ymax]],
                       dtype=np.float64)
    return np.concatenate([a + t * (b - a) for a, b in zip(corners[:-1], corners[1:])])


def in_image(col: np.ndarray, row: np.ndarray, image_size) -> np.ndarray:
    """Which points fall inside the pixel edges of a ``(width, height)`` image."""
    width, height = image_size
    return (col >= -0.5) & (col <= width - 0.5) & (row >= -0.5) & (row <= height - 0.5)


def apply_homography(H: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Apply a 3x3 homography to (N, 2) points; returns the points and their weights ``w``."""
    h = pts @ H[:, :2].T + H[:, 2]
    w = h[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return h[:, :2] / w[:, None], w


def local_scale(image_from_grid: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Source pixels per output pixel at grid points: ``sqrt(|det J|) = sqrt(|det H / w³|)``
    (``J`` the Jacobian of the mapping, ``w`` the homogeneous weight)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    w = p @ image_from_grid[2, :2] + image_from_grid[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.sqrt(np.abs(np.linalg.det(image_from_grid) / w**3))


def power_of_two(limit: float, max_factor: int = 8) -> int:
    """The largest power of two ``<= limit``, at most ``max_factor`` (1 at least)."""
    factor = 1
    while factor * 2 <= min(max_factor, limit):
        factor *= 2
    return factor


def reduction_factor(image_from_grid: np.ndarray, shape: tuple[int, int], max_factor: int = 8,
                     valid_sign: float = 1.0, lens: Lens | None = None) -> int:
    """Power-of-two source reduction that avoids aliasing without blurring any output part:
    the largest power of two ``<= s_min``, the smallest singular value of the Jacobian
    ``J = (A - p cᵀ) / w`` (``H = [[A, b], [cᵀ, d]]``, ``p`` the image point; times the
    lens's at ``p``) over a 9x9 lattice of output points on the valid side. The
    finest-sampled parts set it."""
    h, w = shape
    jj, ii = np.meshgrid(np.linspace(0, w - 1, 9), np.linspace(0, h - 1, 9))
    img, weight = apply_homography(image_from_grid, np.column_stack([jj.ravel(), ii.ravel()]))
    ok = weight * valid_sign > 0
    if lens is not None:
        ok &= lens.reaches(img)
    if not ok.any():
        return 1
    A, c = image_from_grid[:2, :2], image_from_grid[2, :2]
    J = (A[None] - img[ok][:, :, None] * c[None, None, :]) / weight[ok][:, None, None]
    if lens is not None:
        J = lens.jacobian(img[ok]) @ J
    s_min = float(np.min(np.linalg.svd(J, compute_uv=False)[:, -1]))
    return power_of_two(s_min * (1 + 1e-9), max_factor)


def parse_background(text: str | None):
    """``None`` (black), ``"transparent"``, or a colour ``"R,G,B"`` / ``"V"`` as floats.

    ``"none"``/``"alpha"`` are refused: to GDAL users "none" means no background given.
    """
    if text is None:
        return None
    t = text.strip().lower()
    if t == "transparent":
        return "transparent"
    if t in ("none", "alpha"):
        raise InputError(f"background: {text.strip()!r} is ambiguous: use 'transparent' for "
                         "an alpha channel, or leave --background out for black")
    try:
        values = tuple(float(v) for v in t.split(","))
    except ValueError:
        raise InputError(
            f"background: expected 'transparent', a value V or a colour R,G,B, got {text!r}"
        ) from None
    if len(values) not in (1, 3) or not all(math.isfinite(v) for v in values):
        raise InputError(f"background: expected 1 or 3 finite numbers, got {text!r}")
    if any(v < 0 or str(v).startswith("-") for v in values):  # -0 too: no pixel is negative
        raise InputError(f"background: expected values of 0 or more, got {text!r}")
    return values


# --------------------------------------------------------------------------- footprint


def _footprint_constraints(H: np.ndarray, bounds, valid_sign: float) -> np.ndarray:
    """(5, 3) rows ``g``: output points ``p`` that see the source have ``g · p >= 0`` (the
    last strictly): ``s (u - left w)``, ``s (right w - u)``, ``s (v - top w)``,
    ``s (bottom w - v)``, ``s w`` with ``[u, v, w]ᵀ = H p``, ``s`` the valid sign."""
    left, top, right, bottom = bounds
    h0, h1, h2 = H
    return valid_sign * np.array([h0 - left * h2, right * h2 - h0, h1 - top * h2,
                                  bottom * h2 - h1, h2])


def _inside(values: np.ndarray) -> np.ndarray:
    """Which points pass all five constraints, from their (..., 5) values."""
    return np.all(values[..., :4] >= 0, axis=-1) & (values[..., 4] > 0)


def _clip_polygon(poly: np.ndarray, g: np.ndarray) -> np.ndarray:
    """The convex polygon ``poly`` (N, 2) clipped to ``row · [x, y, 1] >= 0`` for each row of
    ``g`` (Sutherland–Hodgman; degenerate polygons, down to a point, are allowed)."""
    for row in g:
        if len(poly) == 0:
            break
        v = poly @ row[:2] + row[2]
        keep = []
        for k in range(len(poly)):
            a, b, va, vb = poly[k - 1], poly[k], v[k - 1], v[k]
            if (va >= 0) != (vb >= 0):
                keep.append(a + (b - a) * (va / (va - vb)))
            if vb >= 0:
                keep.append(b)
        poly = np.array(keep).reshape(-1, 2)
    return poly


#: Four constraints every point meets: with a fifth, :func:`_row_spans` gives its spans alone.
_ALWAYS = [np.array([0.0, 0.0, 1.0])] * 4


def _row_spans(g: np.ndarray, rows: int, cols: int) -> tuple[np.ndarray, np.ndarray]:
    """First and last column of each row of a ``rows × cols`` tile inside the footprint
    (``g`` in tile coordinates; ``a j + (b i + c) >= 0`` bounds ``j`` by the sign of ``a``);
    an empty row has ``lo = cols, hi = cols - 1``."""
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


def _fill_outside(block: np.ndarray, lo: np.ndarray, hi: np.ndarray, rects,
                  fill_block: np.ndarray) -> None:
    """Fill the pixels of ``rects`` outside each row's span ``lo … hi`` (OpenCV's masked
    copy from ``fill_block``, the fill row repeated down a tile's rows)."""
    for r0, r1, c0, c1 in rects:
        j = np.arange(c0, c1 + 1)
        mask = (j < lo[r0:r1, None]) | (j > hi[r0:r1, None])
        dst = block[r0:r1, c0:c1 + 1]
        res = cv2.copyTo(fill_block[:r1 - r0, :c1 + 1 - c0], mask.view(np.uint8), dst)
        if res is not dst:  # OpenCV reallocated: copy the masked pixels in
            dst[mask] = res.reshape(dst.shape)[mask]


def _cover(first: np.ndarray, last: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Rectangles ``(r0, r1, c0, c1)`` (rows ``r0 ≤ i < r1``, columns ``c0 ≤ j ≤ c1``)
    covering the runs ``first[i] … last[i]`` of each row, in strips halved while wasteful."""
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
        if (b - a) * (c1 - c0 + 1) - used > max(_WASTE, used) and b - a > _MIN_STRIP:
            m = (a + b) // 2
            todo += [(m, b), (a, m)]
        else:
            rects.append((a, b, c0, c1))
    return rects


# --------------------------------------------------------------------------- footprint queries


def source_ring(image_size: tuple[int, int], lens: Lens | None = None) -> np.ndarray:
    """The pixel-edge border of a ``(width, height)`` image, 65 points a side; with a
    ``lens``, on the ideal image (the points it cannot undistort left out)."""
    width, height = image_size
    ring = rectangle_ring(-0.5, -0.5, width - 0.5, height - 0.5, 65)
    if lens is None:
        return ring
    ideal = lens.undistort(ring, strict=False)
    ideal = ideal[np.all(np.isfinite(ideal), axis=1)]
    if not len(ideal):
        raise DegenerateError(
            f"the lens model cannot undistort any point of the {width} x {height} image's "
            f"border: its valid radius ({lens.valid_radius:.4g}, where it folds back) lies "
            "inside the frame; check the calibration's distortion coefficients")
    return ideal


def ideal_bounds(image_size: tuple[int, int], lens: Lens | None = None) -> tuple[float, ...]:
    """(left, top, right, bottom) bounding the image's pixel edges, on the ideal image."""
    ring = source_ring(image_size, lens)
    (left, top), (right, bottom) = ring.min(axis=0), ring.max(axis=0)
    return (float(left), float(top), float(right), float(bottom))


def image_extent(mapping: ProjectiveMapping, image_size: tuple[int, int], valid_sign: float,
                 limit: tuple[float, float, float, float], lens: Lens | None = None
                 ) -> tuple[float, float, float, float]:
    """Object extent of the source footprint (border points on the valid side), clipped to
    ``limit``: towards the horizon the footprint grows without bound."""
    obj, _ = _border_on_object(mapping.matrix, source_ring(image_size, lens), valid_sign)
    if not len(obj):
        raise DegenerateError("the whole image lies beyond the mapping's horizon")
    lo, hi = obj.min(axis=0), obj.max(axis=0)
    xmin, ymin = max(lo[0], limit[0]), max(lo[1], limit[1])
    xmax, ymax = min(hi[0], limit[2]), min(hi[1], limit[3])
    if not (xmax > xmin and ymax > ymin):
        raise DegenerateError("the image footprint does not overlap the control points")
    return (xmin, ymin, xmax, ymax)


def footprint_meets(mapping: ProjectiveMapping, image_size: tuple[int, int],
                    extent: tuple[float, float, float, float], lens: Lens | None = None) -> bool:
    """Whether ``extent`` overlaps the image's footprint, both convex in object coordinates
    (with a ``lens``, the footprint of the ideal image's bounding box)."""
    g = _footprint_constraints(np.asarray(mapping.matrix, dtype=np.float64),
                               ideal_bounds(image_size, lens), mapping.front_sign)
    xmin, ymin, xmax, ymax = (float(v) for v in extent)
    box = np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]])
    return len(_clip_polygon(box, g)) > 0


def _border_on_object(H: np.ndarray, ring: np.ndarray,
                      valid_sign: float) -> tuple[np.ndarray, bool]:
    """The image border ``ring`` (:func:`source_ring`) on the object plane of the
    object-to-image homography ``H``: the points on the valid side, and whether that is all."""
    H = np.asarray(H, dtype=np.float64)
    try:
        Hinv = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        return np.empty((0, 2)), False
    obj, _ = apply_homography(Hinv, ring)
    w = obj @ H[2, :2] + H[2, 2]
    ok = (w * valid_sign > 0) & np.all(np.isfinite(obj), axis=1)
    return obj[ok], bool(ok.all())


def footprint_text(H: np.ndarray, image_size: tuple[int, int], valid_sign: float,
                   lens: Lens | None = None) -> str:
    """The footprint's bounds for a message, ``" (x … to …, y … to …)"``."""
    obj, whole = _border_on_object(H, source_ring(image_size, lens), valid_sign)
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
    """Whether any output pixel of :func:`warp_array` would show the source (whose pixel
    edges are ``bounds``: left, top, right, bottom), without allocating the output."""
    H = np.asarray(image_from_grid, dtype=np.float64)
    out_h, out_w = (int(v) for v in shape)
    g = _footprint_constraints(H, tuple(float(v) for v in bounds), float(valid_sign))
    poly = np.array([[0, 0], [out_w - 1, 0], [out_w - 1, out_h - 1], [0, out_h - 1]],
                    dtype=np.float64)
    poly = _clip_polygon(poly, g)
    if len(poly) == 0 or not np.all(np.isfinite(poly)):
        return len(poly) > 0
    first = max(0, math.floor(poly[:, 1].min()))
    last = min(out_h - 1, math.ceil(poly[:, 1].max()))
    for r0 in range(first, last + 1, _SPAN_ROWS):
        lo, hi = _row_spans(g @ translation(0, r0), min(_SPAN_ROWS, last + 1 - r0), out_w)
        if np.any(lo <= hi):
            return True
    return False


# --------------------------------------------------------------------------- warping


def _check_homography(image_from_grid) -> np.ndarray:
    H = np.asarray(image_from_grid, dtype=np.float64)
    if H.shape != (3, 3) or not np.all(np.isfinite(H)):
        raise InputError(f"expected a finite (3, 3) homography, got {H.tolist()}")
    if abs(np.linalg.det(H)) < 1e-300:
        raise DegenerateError("the output-to-image homography is singular")
    return H


def _check_bounds(source_bounds, size: tuple[int, int]) -> tuple[float, ...]:
    if source_bounds is None:
        return (-0.5, -0.5, size[0] - 0.5, size[1] - 0.5)
    bounds = tuple(float(v) for v in source_bounds)
    if (len(bounds) != 4 or not all(math.isfinite(v) for v in bounds)
            or not (bounds[0] < bounds[2] and bounds[1] < bounds[3])):
        raise InputError(f"source bounds: expected finite LEFT < RIGHT, TOP < BOTTOM, "
                         f"got {source_bounds!r}")
    return bounds


def _source_box(bounds, size: tuple[int, int]) -> tuple[int, int, int, int]:
    """The source pixels ``(x0, y0, x1, y1)`` the ``bounds`` reach into: a kernel wholly
    outside them reads only the border."""
    left, top, right, bottom = bounds
    return (max(0, math.floor(left + 0.5)), max(0, math.floor(top + 0.5)),
            min(size[0], math.ceil(right - 0.5) + 1), min(size[1], math.ceil(bottom - 0.5) + 1))


class _HomographyPlan:
    """The footprint of one warp, cut tile by tile: crops, row spans, and the sampling."""

    def __init__(self, H, source: Source, bounds, valid_sign: float, interp: str, tile: int):
        self.H, self.source, self.sign = H, source, float(valid_sign)
        self.flags = interpolation_flags(interp)
        self.margin = m = sampler.KERNEL_RADIUS[interp]
        left, top, right, bottom = bounds
        self.g = _footprint_constraints(H, bounds, self.sign)
        self.grown = _footprint_constraints(H, (left - m, top - m, right + m, bottom + m),
                                            self.sign)
        self.shrunk = _footprint_constraints(H, (left + m, top + m, right - m, bottom - m),
                                             self.sign)
        self.box = _source_box(bounds, source.size)
        self.fill_row = source.fill_row(tile)
        self.fill_block = np.broadcast_to(self.fill_row, (tile,) + self.fill_row.shape)

    def crop_of(self, t) -> tuple:
        """The tile's crop (None: background only), and its row spans (None: all inside)
        with whether it lies wholly on the valid side."""
        r0, r1, c0, c1 = t
        rows, cols = r1 - r0, c1 - c0
        g = self.g @ translation(c0, r0)
        corners = np.array([[0, 0], [cols - 1, 0], [cols - 1, rows - 1], [0, rows - 1]],
                           dtype=np.float64)
        # the footprint is convex: with all four corners inside, so is the whole tile
        whole = bool(_inside(corners @ g[:, :2].T + g[:, 2]).all())
        poly = corners if whole else _clip_polygon(corners, g)
        if len(poly) == 0:
            return None, None
        pts, w = apply_homography(self.H @ translation(c0, r0), poly)
        xa, ya, xb, yb = self.box
        if np.all(w * self.sign > 0) and np.all(np.isfinite(pts)):
            first = np.floor(pts.min(axis=0)) - self.margin
            last = np.ceil(pts.max(axis=0)) + self.margin
            crop = (int(max(xa, first[0])), int(max(ya, first[1])),
                    int(min(xb, last[0] + 1)), int(min(yb, last[1] + 1)))
        else:  # a vertex numerically on the horizon
            crop = self.box
        if crop[2] <= crop[0] or crop[3] <= crop[1]:
            return None, None
        spans = None if whole else _row_spans(g, rows, cols)
        if spans is not None and np.all(spans[0] > spans[1]):
            return None, None
        return crop, (spans, bool(np.all(corners @ g[4, :2] + g[4, 2] > 0)))

    def sample(self, block: np.ndarray, t, crop, item) -> None:
        r0, r1, c0, c1 = t
        spans, valid = item
        sample = self.source.crop(crop)
        M = translation(-crop[0], -crop[1]) @ self.H @ translation(c0, r0)
        pre = self.source.premultiplied
        if spans is None:
            sampler.sample_homography(block, sample, M, self.flags, pre)
            return
        # one warp with a constant border is final wherever the kernel lies wholly inside
        # or wholly outside the source; beyond the horizon OpenCV samples mirrored content
        sampler.sample_homography(block, sample, M, self.flags, pre, self.source.border)
        rows, cols = r1 - r0, c1 - c0
        T = translation(c0, r0)
        if not valid:
            v_lo, v_hi = _row_spans(_ALWAYS + [self.g[4] @ T], rows, cols)
            beyond = (_cover(np.zeros_like(v_lo), np.minimum(v_lo - 1, cols - 1))
                      + _cover(np.maximum(v_hi + 1, 0), np.full_like(v_hi, cols - 1)))
            _fill_outside(block, v_lo, v_hi, beyond, self.fill_block)
        self._resample_band(block, sample, M, spans, _row_spans(self.grown @ T, rows, cols),
                            _row_spans(self.shrunk @ T, rows, cols))

    def _resample_band(self, block, sample, M, spans, outer, inner) -> None:
        """Warp the band between the source rectangle grown and shrunk by the kernel radius
        again with replicated edge pixels, cut to the footprint."""
        (o_lo, o_hi), (i_lo, i_hi) = outer, inner
        has_inner = i_lo <= i_hi
        # per row: left of the inner span and right of it, or the whole outer span
        left_last = np.where(has_inner, np.minimum(i_lo - 1, o_hi), o_hi)
        right_first = np.where(has_inner, np.maximum(i_hi + 1, o_lo), o_hi + 1)
        rects = _cover(o_lo, left_last) + _cover(right_first, o_hi)
        for r0, r1, c0, c1 in rects:
            sampler.sample_homography(block[r0:r1, c0:c1 + 1], sample,
                                      M @ translation(c0, r0), self.flags,
                                      self.source.premultiplied)
        _fill_outside(block, *spans, rects, self.fill_block)


class _LensPlan:
    """A warp through a lens, tile by tile: output pixel → ideal image (``H``) → distorted
    image (the lens) as one float32 map per tile, from ``cv2.initUndistortRectifyMap`` with
    ``(K⁻¹ H)⁻¹`` as its new camera matrix; pixels beyond the horizon, beyond the lens's
    valid radius or whose centre maps outside the source's ``bounds`` show the fill."""

    def __init__(self, H, lens, source: Source, bounds, valid_sign: float, interp: str):
        self.H, self.lens, self.source, self.sign = H, lens, source, float(valid_sign)
        self.interp = interp
        self.K, self.dist = lens.camera_matrix, lens.distortion
        self.K_inv = np.linalg.inv(self.K)
        self.radius = lens.valid_radius
        self.bounds = bounds
        self.margin = sampler.KERNEL_RADIUS[interp]
        self.box = _source_box(bounds, source.size)

    def crop_of(self, t) -> tuple:
        """The tile's crop (None: background only) and how to sample it: the ray matrix
        ``N`` of a tile wholly inside the source (:meth:`_inner`), else its float maps with
        the pixels to keep (None: all)."""
        r0, r1, c0, c1 = t
        rows, cols = r1 - r0, c1 - c0
        N = self.K_inv @ self.H @ translation(c0, r0)  # tile pixel → normalized ideal ray
        corners = np.array([[0, 0, 1], [cols - 1, 0, 1], [cols - 1, rows - 1, 1],
                            [0, rows - 1, 1]], dtype=np.float64) @ N.T
        w = corners[:, 2] * self.sign
        if np.all(w <= 0):
            return None, None
        # the tile's ideal image is a convex quadrilateral: its farthest point is a corner
        near = np.all(w > 0) and np.hypot(*(corners[:, :2] / corners[:, 2:]).T).max() < self.radius
        inner = self._inner(N, rows, cols) if near and self.interp != "nearest" else None
        if inner is not None:
            return inner, N
        keep = None
        j, i = np.arange(cols, dtype=np.float64), np.arange(rows, dtype=np.float64)[:, None]
        if not np.all(w > 0):
            keep = (N[2, 0] * j + N[2, 1] * i + N[2, 2]) * self.sign > 0
        if not near:
            with np.errstate(divide="ignore", invalid="ignore"):
                z = N[2, 0] * j + N[2, 1] * i + N[2, 2]
                r2 = (((N[0, 0] * j + N[0, 1] * i + N[0, 2]) / z) ** 2
                      + ((N[1, 0] * j + N[1, 1] * i + N[1, 2]) / z) ** 2)
            keep = r2 < self.radius ** 2 if keep is None else keep & (r2 < self.radius ** 2)
        mapx, mapy = cv2.initUndistortRectifyMap(self.K, self.dist, None, np.linalg.inv(N),
                                                 (cols, rows), cv2.CV_32FC1)
        keep, span = self._inside(mapx, mapy, keep)
        if span is None:
            return None, None
        crop = self._crop(*span)
        return (None, None) if crop is None else (crop, (mapx, mapy, keep))

    def _inner(self, N, rows: int, cols: int):
        """The crop of a tile whose border (17 points a side) the lens images at least a
        pixel inside the source bounds, None otherwise: within the valid radius the lens
        maps the tile one to one, so its image lies inside the image of its border."""
        t = np.linspace(0.0, 1.0, 17)[:, None]
        a, b = np.array([cols - 1.0, 0.0]), np.array([0.0, rows - 1.0])
        ring = np.vstack([t * a, a + t * b, b + t * a, t * b])
        h = ring @ N[:, :2].T + N[:, 2]
        d = self.lens.distort((h[:, :2] / h[:, 2:]) @ self.K[:2, :2].T + self.K[:2, 2])
        (xmin, ymin), (xmax, ymax) = d.min(axis=0), d.max(axis=0)
        left, top, right, bottom = self.bounds
        if not (xmin >= left + 1 and xmax <= right - 1 and ymin >= top + 1
                and ymax <= bottom - 1):
            return None
        return self._crop((xmin - 1, xmax + 1), (ymin - 1, ymax + 1))

    def _crop(self, xs, ys):
        m, (xa, ya, xb, yb) = self.margin, self.box
        crop = (max(xa, math.floor(xs[0]) - m), max(ya, math.floor(ys[0]) - m),
                min(xb, math.ceil(xs[1]) + m + 1), min(yb, math.ceil(ys[1]) + m + 1))
        return None if crop[2] <= crop[0] or crop[3] <= crop[1] else crop

    def _inside(self, mapx, mapy, keep):
        """``keep`` with the pixels mapped outside the bounds removed, and the span of the
        kept map values ``((xmin, xmax), (ymin, ymax))`` (None: nothing kept)."""
        def span(mask):
            if mask is not None and not mask.any():
                return None
            m8 = None if mask is None else mask.view(np.uint8)
            return tuple(cv2.minMaxLoc(a, m8)[:2] for a in (mapx, mapy))

        found = span(keep)
        left, top, right, bottom = self.bounds
        if found is None or (found[0][0] >= left and found[0][1] <= right
                             and found[1][0] >= top and found[1][1] <= bottom):
            return keep, found
        with np.errstate(invalid="ignore"):
            inside = (mapx >= left) & (mapx <= right) & (mapy >= top) & (mapy <= bottom)
        keep = inside if keep is None else keep & inside
        return keep, span(keep)

    def sample(self, block: np.ndarray, t, crop, item) -> None:
        if isinstance(item, np.ndarray):  # inside the source: fixed-point maps at once
            K = self.K.copy()
            K[:2, 2] -= crop[:2]
            map1, map2 = cv2.initUndistortRectifyMap(K, self.dist, None, np.linalg.inv(item),
                                                     block.shape[1::-1], cv2.CV_16SC2)
            sampler.sample_fixed(block, self.source, crop, map1, map2, self.interp)
            return
        mapx, mapy, keep = item
        mapx -= crop[0]
        mapy -= crop[1]
        sampler.sample_maps(block, self.source, crop, mapx, mapy, keep, self.interp)


def warp_array(src: np.ndarray, image_from_grid: np.ndarray, shape: tuple[int, int], *,
               interp: str = "linear", background=None, valid_sign: float = 1.0,
               tile: int = DEFAULT_TILE,
               source_bounds: tuple[float, float, float, float] | None = None,
               lens: Lens | None = None) -> np.ndarray:
    """Sample ``src`` at ``image_from_grid @ [j, i, 1]`` for every output pixel of ``shape``
    (rows, cols), in ``src``'s dtype (BGRA with a ``"transparent"`` background); with a
    ``lens``, that point is ideal (pinhole) and the lens distorts it first.

    Parameters
    ----------
    src : (H, W[, C]) uint8, uint16 or float32 array, C in 1, 3, 4 (BGR(A))
    background : None, "transparent" or R, G, B values (:func:`parse_background`)
    valid_sign : the sign of ``w`` on the valid side of the horizon
    tile : output tile edge (at most 1024 when crops are prepared)
    source_bounds : (left, top, right, bottom), what counts as source instead of the
        pixel edges (e.g. the full image's edges in a reduced decode)
    lens : the source's lens, at its pixel size (tiles of at most :data:`LENS_TILE`)
    """
    interpolation_flags(interp)  # the name is checked first
    H = _check_homography(image_from_grid)
    source = Source.of(src, background)
    bounds = _check_bounds(source_bounds, source.size)
    out_h, out_w, tile = int(shape[0]), int(shape[1]), int(tile)
    if tile < 1:
        raise InputError(f"tile: expected a positive number of pixels, got {tile}")
    if source.prepared:
        tile = min(tile, sampler.PREPARED_TILE)
    if lens is not None:
        tile = min(tile, LENS_TILE)
        plan = _LensPlan(H, lens, source, bounds, valid_sign, interp)
    else:
        plan = _HomographyPlan(H, source, bounds, valid_sign, interp,
                               min(tile, max(out_h, out_w)))
    fill_row = source.fill_row(min(tile, out_w))
    out = source.output((out_h, out_w))
    for t, crop, item in sampler.plan_tiles((out_h, out_w), tile, plan.crop_of):
        block = out[t[0]:t[1], t[2]:t[3]]
        if crop is None:
            block[...] = fill_row[:t[3] - t[2]]
        else:
            plan.sample(block, t, crop, item)
    return out
