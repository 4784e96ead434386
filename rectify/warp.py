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
coordinates are 16-bit), and no full-size coordinate maps are built: peak
memory is source + output + one tile. Output pixels whose point lies beyond the
mapping's horizon (the homogeneous weight ``w`` has the other sign than on the valid
side) are background, never mirrored content.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from rectify.errors import DegenerateError, InputError, OutputError
from rectify.raster import premultiply, unpremultiply

__all__ = [
    "OutputGrid",
    "INTERPOLATIONS",
    "DEFAULT_MAX_PIXELS",
    "warp_array",
    "parse_background",
    "local_scale",
    "reduction_factor",
    "translation",
    "prepare_source",
    "image_border",
    "apply_homography",
]

INTERPOLATIONS = {
    "nearest": cv2.INTER_NEAREST,
    "linear": cv2.INTER_LINEAR,
    "cubic": cv2.INTER_CUBIC,
    "lanczos": cv2.INTER_LANCZOS4,
}
#: Kernel half-widths in source pixels, for the crop margin of a tile.
_KERNEL_RADIUS = {"nearest": 1, "linear": 2, "cubic": 3, "lanczos": 5}

#: Output size refused without an explicit larger ``max_pixels`` (about 1.5 GB as RGB).
DEFAULT_MAX_PIXELS = 500_000_000
DEFAULT_TILE = 8192
_SHRT_MAX = 32767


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
        width = max(1, math.ceil((xmax - xmin) / res - 1e-6))
        height = max(1, math.ceil((ymax - ymin) / res - 1e-6))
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
                f"({self.pixels / 1e6:.1f} MP), more than the limit of {max_pixels / 1e6:.0f} MP"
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
    """OpenCV ``borderValue`` (B, G, R, A order) for a source with ``channels`` channels."""
    if background is None or background == "transparent":
        return (0, 0, 0, 0)
    rgb = background * 3 if len(background) == 1 else background
    if channels == 1:
        # grey output of a colour background: Rec. 601 luma
        return (0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2], 0, 0, 0)
    limit = np.iinfo(dtype).max if np.issubdtype(dtype, np.integer) else None
    for v in rgb:
        if v < 0 or (limit is not None and v > limit):
            raise InputError(f"background: {v:g} is outside 0..{limit} for {np.dtype(dtype)}")
    opaque = limit if limit is not None else 1.0
    return (rgb[2], rgb[1], rgb[0], opaque)


def _full_value(dtype) -> float:
    return float(np.iinfo(dtype).max) if np.issubdtype(dtype, np.integer) else 1.0


# --------------------------------------------------------------------------- warping


def warp_array(
    src: np.ndarray,
    image_from_grid: np.ndarray,
    shape: tuple[int, int],
    *,
    interp: str = "linear",
    background=None,
    valid_sign: float = 1.0,
    tile: int = DEFAULT_TILE,
) -> np.ndarray:
    """Sample ``src`` at ``image_from_grid @ [j, i, 1]`` for every output pixel.

    Parameters
    ----------
    src : (H, W) or (H, W, C) array, uint8, uint16 or float32; C in 1, 3, 4 (BGR(A)).
    image_from_grid : (3, 3) homography from output pixel (col, row) to source (col, row).
    shape : (height, width) of the output.
    interp : ``"nearest"``, ``"linear"``, ``"cubic"`` or ``"lanczos"``.
    background : ``None`` (zeros), ``"transparent"`` (adds an alpha channel: full inside
        the source footprint, 0 outside, fractional on its edge), or R, G, B values.
        Four-channel sources keep their alpha and are warped premultiplied, so no colour
        bleeds from transparent pixels.
    valid_sign : sign of the homogeneous weight ``w`` on the valid side of the horizon;
        output pixels with ``w * valid_sign <= 0`` are background.
    tile : output tile edge in pixels.

    Returns
    -------
    (height, width[, C']) array of the source's dtype; C' = C, or C + 1 with alpha added.
    """
    if interp not in INTERPOLATIONS:
        raise InputError(f"interpolation: expected one of {', '.join(INTERPOLATIONS)}, "
                         f"got {interp!r}")
    H = np.asarray(image_from_grid, dtype=np.float64)
    if H.shape != (3, 3) or not np.all(np.isfinite(H)):
        raise InputError(f"expected a finite (3, 3) homography, got {H.tolist()}")
    if abs(np.linalg.det(H)) < 1e-300:
        raise DegenerateError("the output-to-image homography is singular")
    work, border, fill, has_alpha = prepare_source(src, background)
    out_h, out_w = (int(v) for v in shape)
    out_channels = 1 if work.ndim == 2 else work.shape[2]
    out = np.empty((out_h, out_w) if out_channels == 1 else (out_h, out_w, out_channels),
                   dtype=work.dtype)
    flags = INTERPOLATIONS[interp] | cv2.WARP_INVERSE_MAP
    margin = _KERNEL_RADIUS[interp]
    src_h, src_w = work.shape[:2]

    # tiles still to do, as (r0, r1, c0, c1); one whose source footprint would exceed
    # OpenCV's 16-bit limit is split in four (only near a horizon or far downsampling)
    todo = [(r0, min(out_h, r0 + tile), c0, min(out_w, c0 + tile))
            for r0 in range(0, out_h, tile) for c0 in range(0, out_w, tile)]
    todo.reverse()
    while todo:
        r0, r1, c0, c1 = todo.pop()
        block = out[r0:r1, c0:c1]
        H_tile = H @ translation(c0, r0)
        corners = np.array([[0, 0], [c1 - c0 - 1, 0], [0, r1 - r0 - 1],
                            [c1 - c0 - 1, r1 - r0 - 1]], dtype=np.float64)
        pts, w = apply_homography(H_tile, corners)
        inside = w * valid_sign > 0
        if not inside.any():
            block[...] = fill
            continue
        if inside.all():
            # the tile's image is a convex quadrilateral: its box bounds the footprint
            lo = np.floor(pts.min(axis=0)) - margin
            hi = np.ceil(pts.max(axis=0)) + margin
            x0, y0 = int(max(0, lo[0])), int(max(0, lo[1]))
            x1, y1 = int(min(src_w, hi[0] + 1)), int(min(src_h, hi[1] + 1))
        else:
            x0, y0, x1, y1 = 0, 0, src_w, src_h
        if x1 <= x0 or y1 <= y0:
            block[...] = fill
            continue
        if max(x1 - x0, y1 - y0) >= _SHRT_MAX and max(r1 - r0, c1 - c0) > 1:
            rm, cm = (r0 + r1 + 1) // 2, (c0 + c1 + 1) // 2
            todo.extend(t for t in ((r0, rm, c0, cm), (r0, rm, cm, c1), (rm, r1, c0, cm),
                                    (rm, r1, cm, c1)) if t[0] < t[1] and t[2] < t[3])
            continue
        crop = work[y0:y1, x0:x1]
        M = translation(-x0, -y0) @ H_tile
        # OpenCV writes straight into the output's tile (a strided view, no copy)
        res = cv2.warpPerspective(
            crop, M, (c1 - c0, r1 - r0), dst=block, flags=flags,
            borderMode=cv2.BORDER_CONSTANT, borderValue=border,
        )
        if res is not block:  # OpenCV reallocated: copy the tile in
            block[...] = res.reshape(block.shape)
        if not inside.all():
            jj, ii = np.meshgrid(np.arange(c1 - c0), np.arange(r1 - r0))
            beyond = (H_tile[2, 0] * jj + H_tile[2, 1] * ii + H_tile[2, 2]) * valid_sign <= 0
            block[beyond] = fill
    if has_alpha:
        out = unpremultiply(out, dtype=src.dtype)
    return out


def prepare_source(src: np.ndarray, background):
    """The array a warp samples, OpenCV's border value, the fill value of pixels outside
    the source (beyond a horizon, outside a footprint), and whether alpha is
    premultiplied, for a source image and a :func:`parse_background` value.

    ``"transparent"`` adds a full alpha channel (zero outside the source); a source with
    alpha is sampled premultiplied (float32; :func:`rectify.raster.unpremultiply` undoes
    it), so no colour bleeds from transparent pixels.
    """
    if src.dtype not in (np.uint8, np.uint16, np.float32):
        raise InputError(f"image dtype {src.dtype} is not supported (uint8, uint16, float32)")
    if not (src.ndim == 2 or (src.ndim == 3 and src.shape[2] in (1, 3, 4))):
        raise InputError(f"expected an (H, W) or (H, W, 1|3|4) image, got shape {src.shape}")
    if src.ndim == 3 and src.shape[2] == 1:
        src = src[..., 0]
    channels = 1 if src.ndim == 2 else src.shape[2]
    add_alpha = background == "transparent" and channels in (1, 3)
    has_alpha = channels == 4
    work = src
    if add_alpha:
        if channels == 1:
            work = cv2.cvtColor(src, cv2.COLOR_GRAY2BGR)
        work = np.dstack([work, np.full(src.shape[:2], _full_value(src.dtype), dtype=src.dtype)])
    elif has_alpha:
        work = premultiply(src)
    out_channels = 1 if work.ndim == 2 else work.shape[2]
    border = _border_value(background if not (add_alpha or has_alpha) else None,
                           out_channels, src.dtype)
    return work, border, _fill(border, out_channels, src.dtype), has_alpha


def _fill(border, channels: int, dtype):
    values = np.asarray(border[:channels], dtype=np.float64)
    if np.issubdtype(dtype, np.integer):
        values = np.clip(np.round(values), 0, np.iinfo(dtype).max)
    values = values.astype(dtype)
    return values[0] if channels == 1 else values


