"""Converging verticals: the seed's tilted viewplane as a warp, from known camera angles or
from the vertical vanishing point found in the image.

Reference: G. Hoffmann, *Euler Angles and Projections* (the seed), sections *Camera
Angles*, *Tilted Image Angles*, *Orthogonal Projection*, *Non-Orthogonal Projection* and
*Angle between two Vectors*; :mod:`rectify.camera` holds the pieces used here.

Conventions
-----------
- Vectors are column vectors; a matrix applies on the left; frames are right-handed.
  Rotations are passive coordinate transformations, ``x2 = R21 @ x1``.
- **Image** ``(col, row)``: x right, y down, pixel centres at integer coordinates, origin
  at the centre of the top-left pixel. Line segments are ``(N, 4)`` arrays of
  ``(col1, row1, col2, row2)`` in the full-resolution image as a viewer shows it.
- **Viewplane** ``(r, t)``: r right, t up, origin at the principal point (the image
  centre), measured in pixels at the distance ``d = focal_px`` from the centre of
  projection (:class:`rectify.camera.PixelFrame`): ``r = col - cx``, ``t = cy - row``.
- **Camera frame** ``(u, v, w)``: u right, v along the optical axis, w up; the viewplane
  point ``(r, t)`` is the ray ``(r, d, t)``. The camera is the seed's
  ``C41 = Y(β) X(α) Z(γ)`` (*Camera Angles*) in a frame whose z axis is the world's
  vertical and whose y axis is the façade's normal: elevation α is **tilt** (positive
  looking up), β is **roll** (positive: the camera turned clockwise as seen from behind,
  the scene turned counter-clockwise in the image), γ the azimuth from square-on.
- **Corrected plane** ``(x, y)``: the seed's tilted viewplane ``(f, h)``
  (*Non-Orthogonal Projection*) with ``x = f`` and ``y = aspect · h``, x right, y up, in
  viewplane pixels. It is the "object" plane of the warp: an
  :class:`~rectify.warp.OutputGrid` in these units, 1 unit per output pixel.
- Angles are radians.

The correction
--------------
Three steps take a source pixel to the corrected plane; all are homographies of
homogeneous column vectors:

1. pixels to the viewplane, ``P = PixelFrame.matrix``;
2. remove the roll: ``C41 = Y(β) D41`` and the optical axis is unchanged, so the
   viewplane of the unrolled camera is the viewplane turned back by β,
   ``U = unroll_matrix(β)``;
3. project onto the tilted viewplane ``T41 = Z(ε) X(δ)`` (*Tilted Image Angles*) with
   ``δ = -s·α`` and ``ε = s·pan``, ``T = TiltedViewplane(δ, ε, d).matrix``, and scale its
   vertical axis, ``S = diag(1, aspect, 1)``.

Why δ = -α straightens verticals: the world's vertical ``z1`` has the camera coordinates
``C41 z1 = (-cos α sin β, sin α, cos α cos β)`` (third column of C41), ``(0, sin α, cos α)``
once unrolled, and the tilted plane's normal for ε = 0 is ``(0, cos δ, sin δ)``. Their dot
product is ``sin(α + δ)``: for δ = -α the plane contains the vertical, which then has no
vanishing point on it, and the verticals become lines of constant ``f``
(:class:`~rectify.camera.TiltedViewplane`, Notes). With also ``ε = -γ`` the tilted plane
is parallel to the façade, a front view: ``T41 · X(α) Z(γ) = Z(ε) X(-α) X(α) Z(γ) = I``.
So ``pan = ε = -γ`` is positive when the camera is turned to the right of square-on
(clockwise seen from above), when the façade's horizontals converge to the right.

The warp maps output to source (inverse mapping, :func:`rectify.pipeline.warp_file`)::

    image_from_corrected = P⁻¹ U⁻¹ T⁻¹ S⁻¹
        = PixelFrame.inverse_matrix @ unroll_matrix(β).T
          @ TiltedViewplane.inverse_matrix @ diag(1, 1/aspect, 1)

``P⁻¹`` and ``U⁻¹`` have the last row ``(0, 0, 1)``, so the homogeneous weight of a
corrected point is the seed's inversion denominator::

    E = 1 + (f/d) cos δ sin ε - (h/d) sin δ,        valid where E > 0

and the source pixel ``(r0, t0)`` (unrolled) reaches the corrected plane through the seed's
forward denominator ``D = 1 - (r0/d) tan ε / cos δ + (t0/d) tan δ``. ``D = 0`` is the
correction's horizon: for ε = 0, s = 1 the line ``t0 = d cot α`` through the vertical
vanishing point. Part of the source beyond it would go through infinity and come back
mirrored (the image folds), so :func:`corrected_grid` refuses when ``D <= 0`` at a
corner of the source, and when ``E <= 0`` at a corner of the output grid.

Scale: the tilted viewplane keeps the seed's scale of one at the viewpoint (the image
centre maps to ``(0, 0)``, objects near the tilted plane through it keep their size). The
source near its centre is stretched by ``1/cos ε`` horizontally and ``aspect / cos δ``
vertically, and for ε ≠ 0 sheared by ``-tan ε tan δ`` (the Jacobian of the seed's forward
formulas at ``r = t = 0``). The output grid has one pixel per unit of the corrected plane.

**strength** ``s`` in [0, 1] scales the two angles of the tilted viewplane, ``δ = -s·α``
and ``ε = s·pan``; the roll is always removed in full. Since ``X(δ) X(α) = X((1 - s) α)``,
a partial correction leaves the verticals converging as in a photograph taken with the
elevation ``(1 - s)·α``: fully corrected tall buildings look stretched to many viewers
(darktable-org/darktable#15117), and Adobe Lightroom's Upright stops short of a full
correction for the same reason. ``s = 0`` only levels the image.

**aspect** scales the corrected plane's vertical axis (``y = aspect · h``): values below
1 compensate the apparent vertical stretch of a fully corrected tall façade;
``aspect = cos δ`` undoes the ``1/cos δ`` stretch at the image centre.

Automatic estimation
--------------------
:func:`detect_segments` runs OpenCV's LSD (von Gioi et al., *LSD: a Line Segment Detector*,
IPOL 2012, doi:10.5201/ipol.2012.gjmr-lsd) on a copy reduced by a power of two for speed,
maps the segments exactly to full-resolution coordinates and refines each one on the
full-resolution image (:func:`refine_segments`), so that the estimate does not depend on
the image size (darktable-org/darktable#5225). :func:`vertical_vanishing_point` keeps the
near-vertical segments, finds their vanishing point by RANSAC (Fischler and Bolles 1981,
doi:10.1145/358669.358692) over pairs of segments with a seeded generator, then by length-
weighted least squares on the inliers. It works with directions in the camera frame (the
Gaussian sphere; homogeneous image coordinates scaled by the focal length), so a vanishing
point at infinity (verticals already parallel) is an ordinary direction ``(·, 0, ·)``.
:func:`angles_from_vanishing_point` inverts the third column of C41:
``α = atan2(V_v, √(V_u² + V_w²))``, ``β = atan2(-V_u, V_w)``.
:func:`horizontal_vanishing_point` and :func:`pan_from_vanishing_point` do the same for
the façade's horizontals: ``X(α)ᵀ Y(β)ᵀ C41 x1 = Z(γ) x1 = (cos γ, -sin γ, 0)``.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass

import cv2
import numpy as np

from rectify import raster, rotation
from rectify.camera import PixelFrame, TiltedViewplane, unroll_matrix
from rectify.checks import below_right_angle, number, positive
from rectify.errors import DegenerateError, HorizonError, InputError, OutputError
from rectify.warp import DEFAULT_MAX_PIXELS, OutputGrid, apply_homography, megapixels

__all__ = [
    "VanishingPoint",
    "Estimate",
    "correction_homography",
    "corrected_grid",
    "largest_rectangle",
    "detect_segments",
    "refine_segments",
    "vertical_vanishing_point",
    "horizontal_vanishing_point",
    "angles_from_vanishing_point",
    "pan_from_vanishing_point",
    "estimate_angles",
    "focal_length",
    "DETECT_SIZE",
    "MIN_SUPPORT",
    "MAX_SPREAD",
]

DETECT_SIZE = 2048
"""Longest side, in pixels, above which segments are detected on a reduced copy."""

#: Inset of the source's pixel-centre rectangle for ``crop``, so that no interpolation
#: kernel reaches the background (OpenCV's cubic and Lanczos-4 kernels span 4 and 8 taps).
_CROP_INSET = {"nearest": 0.0, "linear": 0.0, "cubic": 2.0, "lanczos": 4.0}

#: LSD's own resampling scale (its default; the LSD paper's choice against staircase edges).
_LSD_SCALE = 0.8

#: Segments refined at a time (bounds the memory of the intensity profiles).
_REFINE_CHUNK = 256

MIN_SUPPORT = 0.35
"""Share of the candidate segments' length that must support a vanishing point.

Calibrated on rendered scenes (``tests/test_verticals.py``): a façade keeps 0.9 to 1.0
of it, and about 0.4 with as much near-vertical clutter drawn over it as it has lines of
its own; near-vertical segments without a common vanishing point give 0.1 to 0.3 when
their directions spread over ±7° or more (narrower spreads are left to
:data:`MAX_SPREAD`)."""

MAX_SPREAD = 0.4
"""Largest RMS residual of the supporting segments, as a fraction of the inlier angle.

Residuals spread uniformly over the inlier window (chance agreement) have the RMS
``1/√3 ≈ 0.58`` of it; rendered façades give 0.1 to 0.3, up to 0.4 with strong JPEG
artefacts or uncorrected barrel distortion."""


# --------------------------------------------------------------------------- validation


def _check_strength(strength) -> float:
    s = number(strength, "strength")
    if not 0.0 <= s <= 1.0:
        raise InputError(f"strength: expected a value in 0..1, got {s:g}")
    return s


def _check_aspect(aspect) -> float:
    return positive(aspect, "aspect")


def _check_segments(segments) -> np.ndarray:
    seg = np.asarray(segments, dtype=np.float64)
    if seg.ndim != 2 or seg.shape[1] != 4:
        raise InputError(f"segments: expected an (N, 4) array of col1, row1, col2, row2, got "
                         f"shape {seg.shape}")
    bad = np.flatnonzero(~np.all(np.isfinite(seg), axis=1))
    if bad.size:
        raise InputError(f"segments: expected finite coordinates, segment {bad[0]} is "
                         f"{seg[bad[0]].tolist()}")
    short = np.flatnonzero(np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]) < 1e-9)
    if short.size:
        raise InputError(f"segments: segment {short[0]} has no length: "
                         f"{seg[short[0]].tolist()}")
    return seg


# --------------------------------------------------------------------------- the correction


def correction_homography(frame: PixelFrame, tilt: float, roll: float = 0.0, pan: float = 0.0,
                          strength: float = 1.0, aspect: float = 1.0) -> np.ndarray:
    """Homography from the corrected plane to the source image, (3, 3).

    ``[col, row, 1]ᵀ ∝ H @ [x, y, 1]ᵀ``: the source pixel of the corrected-plane point
    ``(x, y)`` (x right, y up, viewplane pixels; see the module notes)::

        H = PixelFrame.inverse_matrix @ unroll_matrix(β).T
            @ TiltedViewplane(-s·α, s·pan, d).inverse_matrix @ diag(1, 1/aspect, 1)

    Its homogeneous weight is the seed's ``E`` (*Non-Orthogonal Projection*, inversion),
    positive on the valid side of the horizon, so ``valid_sign = +1``.

    Parameters
    ----------
    frame : PixelFrame
        The source image's size, focal length ``d`` in pixels and principal point.
    tilt : float
        Camera elevation α, radians, positive looking up; |α| < π/2.
    roll : float
        Camera roll β, radians (seed's C41; positive turns the scene counter-clockwise in
        the image). Removed in full whatever the strength.
    pan : float
        ε of the tilted viewplane, radians, |ε| < π/2: ``-γ`` for a camera turned by the
        azimuth γ from square-on, positive when it looks right of square-on.
    strength : float
        ``s`` in [0, 1]: the fraction of the tilted-viewplane angles applied.
    aspect : float
        Scale of the corrected plane's vertical axis, > 0.

    Returns
    -------
    (3, 3) ndarray
        ``image_from_corrected``, with ``H[2, 2] == 1``.

    Raises
    ------
    InputError
        Non-finite values, |tilt| or |pan| >= π/2, strength outside [0, 1], aspect <= 0.
    """
    tilt = below_right_angle(tilt, "tilt")
    roll = number(roll, "roll")
    pan = below_right_angle(pan, "pan")
    s = _check_strength(strength)
    a = _check_aspect(aspect)
    tilted = TiltedViewplane(-s * tilt, s * pan, frame.d)
    scale = np.diag([1.0, 1.0 / a, 1.0])
    return frame.inverse_matrix @ unroll_matrix(roll).T @ tilted.inverse_matrix @ scale


def _corners(width: float, height: float, inset: float, edges: bool) -> np.ndarray:
    lo = -0.5 if edges else inset
    return np.array([[lo, lo], [width - 1 - lo, lo], [width - 1 - lo, height - 1 - lo],
                     [lo, height - 1 - lo]])


def largest_rectangle(polygon) -> tuple[float, float, float, float]:
    """The largest-area axis-aligned rectangle inside a convex polygon.

    The horizontal chord of a convex polygon at height y is ``[L(y), R(y)]`` with ``L``
    convex and ``R`` concave, so a rectangle ``[x0, x1] × [y0, y1]`` fits exactly when
    ``x0 >= max(L(y0), L(y1))`` and ``x1 <= min(R(y0), R(y1))``. The area
    ``(y1 - y0) · (min(R(y0), R(y1)) - max(L(y0), L(y1)))`` is log-concave in
    ``(y0, y1)`` (the rectangles inside a convex set form a convex set in
    ``(x0, x1, y0, y1)`` and ``log`` of the area is concave on it), so a grid search
    refined by zooming in on the best cell converges to the maximum.

    Parameters
    ----------
    polygon : (N, 2) array_like
        Vertices of a convex polygon in order (either sense), N >= 3.

    Returns
    -------
    tuple of float
        ``(x0, y0, x1, y1)``.

    Raises
    ------
    DegenerateError
        The polygon has no area.
    """
    poly = np.asarray(polygon, dtype=np.float64)
    if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3 or not np.all(np.isfinite(poly)):
        raise InputError(f"polygon: expected (N, 2) finite vertices with N >= 3, got shape "
                         f"{poly.shape}")
    a, b = poly, np.roll(poly, -1, axis=0)
    dy = b[:, 1] - a[:, 1]
    sloped = dy != 0.0

    def chord(y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (y[:, None] - a[None, :, 1]) / dy[None, :]
        ok = sloped[None, :] & (t >= -1e-12) & (t <= 1 + 1e-12)
        x = a[None, :, 0] + np.clip(t, 0.0, 1.0) * (b[None, :, 0] - a[None, :, 0])
        left = np.where(ok, x, np.inf).min(axis=1)
        right = np.where(ok, x, -np.inf).max(axis=1)
        return left, right

    ylo, yhi = float(poly[:, 1].min()), float(poly[:, 1].max())
    if not yhi > ylo:
        raise DegenerateError("the valid region of the corrected image has no area")
    lo0, hi0, lo1, hi1 = ylo, yhi, ylo, yhi
    best = (0.0, ylo, ylo)
    for _ in range(40):
        y0s, y1s = np.linspace(lo0, hi0, 65), np.linspace(lo1, hi1, 65)
        l0, r0 = chord(y0s)
        l1, r1 = chord(y1s)
        width = np.minimum(r0[:, None], r1[None, :]) - np.maximum(l0[:, None], l1[None, :])
        area = (y1s[None, :] - y0s[:, None]) * np.maximum(width, 0.0)
        area[~np.isfinite(area) | (y1s[None, :] <= y0s[:, None])] = 0.0
        i, j = np.unravel_index(int(np.argmax(area)), area.shape)
        if area[i, j] > best[0]:
            best = (float(area[i, j]), float(y0s[i]), float(y1s[j]))
        step0, step1 = (hi0 - lo0) / 64, (hi1 - lo1) / 64
        if max(step0, step1) < 1e-7 * (yhi - ylo):
            break
        lo0, hi0 = max(ylo, best[1] - 2 * step0), min(yhi, best[1] + 2 * step0)
        lo1, hi1 = max(ylo, best[2] - 2 * step1), min(yhi, best[2] + 2 * step1)
    if best[0] <= 0.0:
        raise DegenerateError("the valid region of the corrected image has no area")
    y0, y1 = best[1], best[2]
    (l0,), (r0,) = chord(np.array([y0]))
    (l1,), (r1,) = chord(np.array([y1]))
    return (float(max(l0, l1)), y0, float(min(r0, r1)), y1)


def _refuse_size(size: tuple[int, int] | None, max_pixels: float) -> None:
    """Refuse a corrected image of ``size = (width, height)`` pixels (None: unbounded),
    naming what shrinks it here: the generic grid check of :mod:`rectify.warp` would
    advise options of ``rectify warp``."""
    shown = ("unbounded" if size is None
             else f"{size[0]} x {size[1]} px ({megapixels(size[0] * size[1])} MP)")
    raise OutputError(
        f"the corrected image would be {shown}, more than the limit of "
        f"{megapixels(max_pixels)} MP: lower --strength or --aspect, use --crop, or raise "
        "--max-pixels"
    )


def corrected_grid(image_from_corrected: np.ndarray, frame: PixelFrame, *, crop: bool = False,
                   interp: str = "linear", max_pixels: float = DEFAULT_MAX_PIXELS
                   ) -> OutputGrid:
    """The output grid of a correction: 1 corrected-plane unit per pixel.

    By default the grid covers the bounding box of the corrected source (its pixel-edge
    corners mapped to the corrected plane); outside the source is background. With
    ``crop`` it is the largest axis-aligned rectangle whose pixel centres all sample
    inside the source, away from its border by the interpolation kernel
    (:func:`largest_rectangle` on the corrected pixel-centre rectangle).

    Parameters
    ----------
    image_from_corrected : (3, 3) ndarray
        From :func:`correction_homography`.
    frame : PixelFrame
        The source image (its width and height are used).
    crop : bool
        Keep only the largest rectangle of valid pixels.
    interp : str
        The interpolation of the warp, for the crop's inset.
    max_pixels : float
        The largest output accepted, pixels; checked before the grid is built.

    Returns
    -------
    OutputGrid

    Raises
    ------
    HorizonError
        The correction's horizon crosses the source (``D <= 0`` at a corner: the image
        would fold), or the output grid reaches its other horizon (``E <= 0``).
    OutputError
        The grid would have more than ``max_pixels`` pixels.
    """
    H = np.asarray(image_from_corrected, dtype=np.float64)
    corrected_from_image = np.linalg.inv(H)
    w_img, h_img = frame.width, frame.height
    edges = _corners(w_img, h_img, 0.0, edges=True)
    quad, weight = apply_homography(corrected_from_image, edges)
    # forward weight: H @ [quad, 1] = [corner, 1] / weight, so E(quad) = 1 / weight
    if np.any(weight <= 0.0):
        line = corrected_from_image[2]
        cx, cy = frame.principal_point
        dist = abs(line @ [cx, cy, 1.0]) / math.hypot(line[0], line[1])
        raise HorizonError(
            f"the correction's horizon crosses the image {dist:.0f} px from its centre, so the "
            "corrected image would fold; check the tilt, the pan and the focal length "
            f"({frame.focal_px:.6g} px), or reduce the strength"
        )
    if crop:
        inset = _CROP_INSET.get(interp, 0.0)
        if 2 * inset >= min(w_img, h_img) - 1:
            raise DegenerateError(f"the image ({w_img} x {h_img} px) is too small to crop")
        inner = _corners(w_img, h_img, inset, edges=False)
        valid, _ = apply_homography(corrected_from_image, inner)
        if not np.all(np.isfinite(valid)):
            _refuse_size(None, max_pixels)
        x0, y0, x1, y1 = largest_rectangle(valid)
        nx, ny = math.floor(x1 - x0 + 1e-9) + 1, math.floor(y1 - y0 + 1e-9) + 1
        left = x0 + 0.5 * ((x1 - x0) - (nx - 1)) - 0.5
        top = y1 - 0.5 * ((y1 - y0) - (ny - 1)) + 0.5
    else:
        if not np.all(np.isfinite(quad)):
            _refuse_size(None, max_pixels)
        lo, hi = quad.min(axis=0), quad.max(axis=0)
        # whole pixels from the upper-left corner, as OutputGrid.from_resolution counts them
        nx = max(1, math.ceil(hi[0] - lo[0] - 1e-6))
        ny = max(1, math.ceil(hi[1] - lo[1] - 1e-6))
        left, top = float(lo[0]), float(hi[1])
    box = np.array([[left, top - ny], [left + nx, top - ny], [left + nx, top], [left, top]])
    _, e = apply_homography(H, box)
    if np.any(e <= 0.0):
        raise HorizonError(
            "the correction's horizon falls inside the output, which would show what lies "
            "behind the camera; crop, reduce the strength or check the angles"
        )
    if nx * ny > max_pixels:
        _refuse_size((nx, ny), max_pixels)
    return OutputGrid(left, top, 1.0, nx, ny)


# --------------------------------------------------------------------------- segments


def _grey(pixels: np.ndarray) -> np.ndarray:
    """Grey float32 image in 0..255 from a grey, BGR or BGRA image of any rectify dtype."""
    px = np.asarray(pixels)
    if px.ndim == 3 and px.shape[2] == 1:
        px = px[..., 0]
    if px.ndim == 3 and px.shape[2] in (3, 4):
        px = cv2.cvtColor(np.ascontiguousarray(px[..., :3]), cv2.COLOR_BGR2GRAY)
    if px.ndim != 2:
        raise InputError(f"expected an (H, W) or (H, W, 1|3|4) image, got shape {px.shape}")
    if px.dtype == np.uint8:
        return px.astype(np.float32)
    if px.dtype == np.uint16:
        return px.astype(np.float32) / np.float32(257.0)
    if px.dtype == np.float32:
        return np.clip(px * np.float32(255.0), 0, 255).astype(np.float32)
    raise InputError(f"image dtype {px.dtype} is not supported (uint8, uint16, float32)")


def _reduce(grey: np.ndarray, factor: int) -> np.ndarray:
    """Box average over ``factor × factor`` blocks, the last ones padded by repetition:
    reduced pixel k has its centre at full-resolution ``factor·k + (factor - 1)/2``."""
    if factor == 1:
        return grey
    h, w = grey.shape
    ph, pw = -(-h // factor) * factor, -(-w // factor) * factor
    padded = grey
    if (ph, pw) != (h, w):
        padded = cv2.copyMakeBorder(grey, 0, ph - h, 0, pw - w, cv2.BORDER_REPLICATE)
    return cv2.resize(padded, (pw // factor, ph // factor), interpolation=cv2.INTER_AREA)


def _bilinear(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples of ``img`` at ``(x, y) = (col, row)``, clamped to the image."""
    h, w = img.shape
    x = np.clip(x, 0.0, w - 1.0)
    y = np.clip(y, 0.0, h - 1.0)
    x0 = np.minimum(np.floor(x).astype(np.intp), max(w - 2, 0))
    y0 = np.minimum(np.floor(y).astype(np.intp), max(h - 2, 0))
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    fx, fy = x - x0, y - y0
    top = img[y0, x0] * (1 - fx) + img[y0, x1] * fx
    bottom = img[y1, x0] * (1 - fx) + img[y1, x1] * fx
    return top * (1 - fy) + bottom * fy


def detect_segments(pixels: np.ndarray, *, detect_size: int = DETECT_SIZE,
                    min_length: float = 0.02, refine: bool = True) -> np.ndarray:
    """Line segments of an image, in full-resolution pixel coordinates.

    The image is reduced by the smallest power of two ``k`` that brings its longest side
    to ``detect_size`` or below (a box average; reduced pixel ``i`` is centred on
    full-resolution ``k·i + (k - 1)/2``), OpenCV's LSD runs on the reduced copy, its
    segments are mapped back exactly and, with ``refine``, moved onto the
    full-resolution edges by :func:`refine_segments` with a search of ``1.5·k + 1``
    pixels either side.

    Parameters
    ----------
    pixels : ndarray
        ``(H, W)``, ``(H, W, 3)`` BGR or ``(H, W, 4)`` BGRA; uint8, uint16 or float32.
    detect_size : int
        Longest side of the copy LSD sees, >= 64.
    min_length : float
        Shortest segment kept, as a fraction of the image diagonal (independent of the
        image size).
    refine : bool
        Refine at full resolution.

    Returns
    -------
    (N, 4) ndarray
        ``(col1, row1, col2, row2)`` per segment, float64.
    """
    if int(detect_size) < 64:
        raise InputError(f"detect_size: expected at least 64 pixels, got {detect_size}")
    grey = _grey(pixels)
    h, w = grey.shape
    factor = 1
    while max(w, h) > detect_size * factor:
        factor *= 2
    small = _reduce(grey, factor)
    lsd = cv2.createLineSegmentDetector(cv2.LSD_REFINE_STD, _LSD_SCALE)
    found = lsd.detect(np.clip(np.rint(small), 0, 255).astype(np.uint8))[0]
    if found is None:
        return np.zeros((0, 4))
    # LSD smooths and resamples by its scale s and divides its coordinates by s, which
    # with pixel centres at integers is off by 0.5 - 0.5 / s: add that back, then undo
    # the reduction by ``factor`` the same way (c = (c_small + 0.5) factor - 0.5)
    seg = found.reshape(-1, 4).astype(np.float64) + (0.5 / _LSD_SCALE - 0.5)
    seg = seg * factor + (factor - 1) / 2.0
    length = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
    seg = seg[length >= min_length * math.hypot(w, h)]
    if refine and len(seg):
        seg = _refine(grey, seg, 1.5 * factor + 1.0, 64)
    return seg


def refine_segments(pixels: np.ndarray, segments, *, search: float = 2.5,
                    samples: int = 64) -> np.ndarray:
    """Move segments onto the edges of a (full-resolution) image, to sub-pixel accuracy.

    Along the middle 80 % of each segment, ``samples`` intensity profiles are taken
    across it (normal ``n``, offsets within ±``search`` pixels in steps of 0.5 px, on
    the image smoothed with a Gaussian of σ = 1 px). In each profile the edge is the
    maximum of the derivative of the segment's polarity (the sign of the mean
    derivative near the segment), located to sub-pixel accuracy by a parabola through
    the maximum and its neighbours. A line is fitted to these edge points by total least
    squares weighted by the edge strength, once more without points farther than
    ``max(0.5, 3·1.4826·MAD)`` pixels from it, and the segment's ends are projected onto
    it. A segment keeps its position when fewer than a third of its profiles find an
    edge or the fitted line turns it by more than ``2·search/length``.

    Parameters
    ----------
    pixels : ndarray
        The image (any form accepted by :func:`detect_segments`).
    segments : (N, 4) array_like
        ``(col1, row1, col2, row2)``.
    search : float
        Half-width of the search across each segment, pixels.
    samples : int
        Profiles per segment, >= 4.

    Returns
    -------
    (N, 4) ndarray
        The refined segments, in the same order.
    """
    return _refine(_grey(pixels), _check_segments(segments), float(search), int(samples))


def _refine(grey: np.ndarray, seg: np.ndarray, search: float, samples: int) -> np.ndarray:
    """:func:`refine_segments` on a grey float32 image in 0..255."""
    samples = max(4, samples)
    img = cv2.GaussianBlur(grey, (0, 0), 1.0)
    out = seg.copy()
    for start in range(0, len(seg), _REFINE_CHUNK):
        part = slice(start, start + _REFINE_CHUNK)
        out[part] = _refine_chunk(img, seg[part], search, samples)
    return out


def _refine_chunk(img: np.ndarray, seg: np.ndarray, search: float, samples: int
                  ) -> np.ndarray:
    p1, p2 = seg[:, :2], seg[:, 2:]
    d = p2 - p1
    length = np.hypot(d[:, 0], d[:, 1])
    e = d / np.maximum(length, 1e-12)[:, None]
    n = np.column_stack([-e[:, 1], e[:, 0]])
    s = 0.1 + 0.8 * np.arange(samples) / (samples - 1)
    centres = p1[:, None, :] + s[None, :, None] * d[:, None, :]  # (N, K, 2)
    half = search + 1.0
    offsets = np.arange(-half, half + 1e-9, 0.5)  # (J,)
    pts = centres[:, :, None, :] + offsets[None, None, :, None] * n[:, None, None, :]
    prof = _bilinear(img, pts[..., 0], pts[..., 1])  # (N, K, J)
    der = prof[:, :, 2:] - prof[:, :, :-2]  # per pixel, at offsets[1:-1]
    off_d = offsets[1:-1]
    near = np.abs(off_d) <= 1.0
    polarity = np.sign(der[:, :, near].sum(axis=(1, 2)))
    polarity[polarity == 0] = 1.0
    sd = der * polarity[:, None, None]
    idx = np.argmax(sd, axis=2)
    peak = np.take_along_axis(sd, idx[..., None], axis=2)[..., 0]
    inner = (idx > 0) & (idx < sd.shape[2] - 1)
    left = np.take_along_axis(sd, np.clip(idx - 1, 0, None)[..., None], axis=2)[..., 0]
    right = np.take_along_axis(sd, np.clip(idx + 1, None, sd.shape[2] - 1)[..., None],
                               axis=2)[..., 0]
    curv = left - 2 * peak + right
    with np.errstate(divide="ignore", invalid="ignore"):
        shift = np.where(curv < 0, 0.5 * (left - right) / curv, 0.0)
    offset = off_d[idx] + 0.5 * np.clip(shift, -0.5, 0.5)
    strong = peak > np.maximum(2.0, 0.3 * np.median(peak, axis=1, keepdims=True))
    valid = inner & strong
    edge = centres + offset[..., None] * n[:, None, :]

    def fit(weight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        wsum = weight.sum(axis=1)
        c = (weight[..., None] * edge).sum(axis=1) / np.maximum(wsum, 1e-12)[:, None]
        q = edge - c[:, None, :]
        sxx = (weight * q[..., 0] ** 2).sum(axis=1)
        syy = (weight * q[..., 1] ** 2).sum(axis=1)
        sxy = (weight * q[..., 0] * q[..., 1]).sum(axis=1)
        theta = 0.5 * np.arctan2(2 * sxy, sxx - syy)
        return c, np.column_stack([np.cos(theta), np.sin(theta)])

    weight = np.where(valid, peak, 0.0)
    c, u = fit(weight)
    normal = np.column_stack([-u[:, 1], u[:, 0]])
    dist = np.abs(((edge - c[:, None, :]) * normal[:, None, :]).sum(axis=2))
    # median absolute deviation of each segment's valid distances (0 where none is valid)
    masked = np.where(valid, dist, np.inf)
    count = valid.sum(axis=1)
    order = np.sort(masked, axis=1)
    rows = np.arange(len(seg))
    med = np.where(count > 0, order[rows, np.maximum(count - 1, 0) // 2], 0.0)
    dev = np.sort(np.where(valid, np.abs(dist - med[:, None]), np.inf), axis=1)
    mad = np.where(count > 0, dev[rows, np.maximum(count - 1, 0) // 2], 0.0)
    limit = np.maximum(0.5, 3 * 1.4826 * mad)
    valid &= dist <= limit[:, None]
    weight = np.where(valid, peak, 0.0)
    c, u = fit(weight)
    turn = np.abs(np.arcsin(np.clip(e[:, 0] * u[:, 1] - e[:, 1] * u[:, 0], -1, 1)))
    good = (valid.sum(axis=1) >= max(4, samples // 3)) & (
        turn <= 2 * search / np.maximum(length, 1e-12))
    out = seg.copy()
    for k, p in ((0, p1), (2, p2)):
        proj = c + ((p - c) * u).sum(axis=1)[:, None] * u
        out[good, k:k + 2] = proj[good]
    return out


# --------------------------------------------------------------------------- vanishing points


@dataclass(frozen=True)
class VanishingPoint:
    """A vanishing point found from line segments.

    Attributes
    ----------
    direction : (3,) ndarray
        Unit vector in the camera frame ``(u, v, w)`` of the lines' common direction,
        with ``w >= 0`` for a vertical and ``u >= 0`` for a horizontal vanishing point.
    point : (3,) ndarray
        The same as homogeneous image coordinates ``(col, row, 1)·λ``, unit norm,
        ``point[2] >= 0``; ``point[2] == 0`` for a vanishing point at infinity.
    candidates : (N,) bool ndarray
        The segments considered (within the angle limit).
    inliers : (N,) bool ndarray
        The segments supporting the vanishing point.
    residuals : (N,) ndarray
        Angle in the image, radians, between each candidate and the line from its midpoint
        to the vanishing point (NaN for other segments).
    lengths : (N,) ndarray
        Segment lengths, pixels (the least-squares weights).
    """

    direction: np.ndarray
    point: np.ndarray
    candidates: np.ndarray
    inliers: np.ndarray
    residuals: np.ndarray
    lengths: np.ndarray

    @property
    def n_candidates(self) -> int:
        return int(self.candidates.sum())

    @property
    def n_inliers(self) -> int:
        return int(self.inliers.sum())

    @property
    def support(self) -> float:
        """The inliers' share of the candidates' summed length, 0..1."""
        total = float(np.sum(self.lengths[self.candidates]))
        return float(np.sum(self.lengths[self.inliers])) / total if total > 0 else 0.0

    @property
    def spread(self) -> float:
        """Length-weighted RMS of the inliers' residuals, radians."""
        w = self.lengths[self.inliers]
        r = self.residuals[self.inliers]
        return float(np.sqrt(np.sum(w * r**2) / np.sum(w))) if len(w) else math.nan

    @property
    def is_at_infinity(self) -> bool:
        return bool(abs(self.point[2]) < 1e-12)

    def to_dict(self) -> dict:
        return {
            "point": [float(v) for v in self.point],
            "direction": [float(v) for v in self.direction],
            "candidates": self.n_candidates,
            "supporting": self.n_inliers,
            "support_fraction": self.support,
            "spread_deg": math.degrees(self.spread),
            "max_residual_deg": (math.degrees(float(np.max(self.residuals[self.inliers])))
                                 if self.n_inliers else None),
        }


def _rays(points: np.ndarray, frame: PixelFrame) -> np.ndarray:
    """Camera-frame rays ``(r, d, t) / d`` of pixel points, (N, 3)."""
    cx, cy = frame.principal_point
    d = frame.d
    return np.column_stack([(points[:, 0] - cx) / d, np.ones(len(points)),
                            (cy - points[:, 1]) / d])


def _pixel_point(direction: np.ndarray, frame: PixelFrame) -> np.ndarray:
    """Homogeneous pixel point(s) of camera-frame direction(s) ``V``, (..., 3).

    ``r = d V_u / V_v``, ``t = d V_w / V_v``, so ``[r, t, 1] ∝ [d V_u, d V_w, V_v]`` and
    ``[col, row, 1] ∝ PixelFrame.inverse_matrix @ [r, t, 1]`` (seed, *Orthogonal
    Projection*, central projection)."""
    v = np.asarray(direction, dtype=np.float64)
    rt = np.stack([frame.d * v[..., 0], frame.d * v[..., 2], v[..., 1]], axis=-1)
    return rt @ frame.inverse_matrix.T


def _image_residuals(points: np.ndarray, mid: np.ndarray, unit: np.ndarray) -> np.ndarray:
    """Angle between each segment (midpoint ``mid``, direction ``unit``) and the line from
    its midpoint to each homogeneous point: ``atan2(|a × b|, |a · b|)`` (seed, *Angle
    between two Vectors*), folded to [0, π/2]. ``points`` (K, 3) → (K, N)."""
    p = points[:, None, :]
    to = p[..., :2] - mid[None, :, :] * p[..., 2:3]
    cross = to[..., 0] * unit[None, :, 1] - to[..., 1] * unit[None, :, 0]
    dot = to[..., 0] * unit[None, :, 0] + to[..., 1] * unit[None, :, 1]
    return np.arctan2(np.abs(cross), np.abs(dot))


def _vanishing_point(seg: np.ndarray, frame: PixelFrame, candidates: np.ndarray, *,
                     inlier_angle: float, iterations: int, min_segments: int,
                     min_support: float, max_spread: float, seed: int,
                     what: str) -> VanishingPoint:
    n_all = len(seg)
    mid = 0.5 * (seg[:, :2] + seg[:, 2:])
    vec = seg[:, 2:] - seg[:, :2]
    lengths = np.hypot(vec[:, 0], vec[:, 1])
    unit = vec / np.maximum(lengths, 1e-12)[:, None]
    idx = np.flatnonzero(candidates)
    if len(idx) < min_segments:
        raise DegenerateError(
            f"found {len(idx)} {what} line segments, expected at least {min_segments} to "
            "locate their vanishing point; give the angles instead"
        )
    # interpretation planes: the normal of the plane through the centre of projection and
    # the segment, in the camera frame; a direction V of the lines satisfies n · V = 0
    normals = np.cross(_rays(seg[idx, :2], frame), _rays(seg[idx, 2:], frame))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    c_mid, c_unit, c_len = mid[idx], unit[idx], lengths[idx]

    rng = np.random.default_rng(seed)
    prob = c_len / c_len.sum()
    i = rng.choice(len(idx), size=iterations, p=prob)
    j = rng.choice(len(idx), size=iterations, p=prob)
    hyp = np.cross(normals[i], normals[j])
    norm = np.linalg.norm(hyp, axis=1)
    keep = (i != j) & (norm > 1e-9)
    if not keep.any():
        raise DegenerateError(f"the {len(idx)} {what} line segments lie on one line; "
                              "their vanishing point is undetermined")
    hyp = hyp[keep] / norm[keep, None]
    best_score, best = -1.0, None
    for chunk in range(0, len(hyp), 256):
        res = _image_residuals(_pixel_point(hyp[chunk:chunk + 256], frame), c_mid, c_unit)
        score = ((res < inlier_angle) * c_len[None, :]).sum(axis=1)
        k = int(np.argmax(score))
        if score[k] > best_score:
            best_score, best = float(score[k]), hyp[chunk + k]

    direction = best
    inl = _image_residuals(_pixel_point(direction[None], frame), c_mid, c_unit)[0] < inlier_angle
    for _ in range(10):
        if inl.sum() < 2:
            break
        # weighted least squares on the sphere: minimise Σ w (n · V)², |V| = 1, with
        # w = length / sin²(arc from the midpoint's ray to V), which makes n · V an image
        # angle to first order (sin(dist to the great circle) = sin(arc) · sin(angle))
        rays = _rays(c_mid[inl], frame)
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        sin2 = np.sum(np.cross(rays, direction) ** 2, axis=1)
        w = c_len[inl] / np.maximum(sin2, 1e-6)
        scatter = (normals[inl] * w[:, None]).T @ normals[inl]
        evals, evecs = np.linalg.eigh(scatter)
        if evals[1] <= 1e-5 * evals[2]:
            raise DegenerateError(
                f"the {inl.sum()} {what} line segments supporting the vanishing point lie on "
                "nearly one line; their vanishing point is undetermined"
            )
        new = evecs[:, 0]
        new = new if new @ direction >= 0 else -new
        new_inl = _image_residuals(_pixel_point(new[None], frame), c_mid,
                                   c_unit)[0] < inlier_angle
        converged = np.array_equal(new_inl, inl) and float(new @ direction) > 1 - 1e-15
        direction, inl = new, new_inl
        if converged:
            break
    residuals = np.full(n_all, np.nan)
    residuals[idx] = _image_residuals(_pixel_point(direction[None], frame), c_mid, c_unit)[0]
    inliers = np.zeros(n_all, dtype=bool)
    inliers[idx] = residuals[idx] < inlier_angle
    if inliers.sum() < min_segments:
        raise DegenerateError(
            f"only {int(inliers.sum())} of {len(idx)} {what} line segments agree on a "
            f"vanishing point, expected at least {min_segments}; give the angles instead"
        )
    point = _pixel_point(direction, frame)
    point = point / np.linalg.norm(point)
    if point[2] < 0:
        point = -point
    vp = VanishingPoint(direction=direction, point=point, candidates=candidates.copy(),
                        inliers=inliers, residuals=residuals, lengths=lengths)
    _check_consensus(vp, inlier_angle, min_support, max_spread, what)
    return vp


def _check_consensus(vp: VanishingPoint, inlier_angle: float, min_support: float,
                     max_spread: float, what: str) -> None:
    """Refuse a vanishing point that chance alignments could have produced.

    Segments with no common vanishing point still let RANSAC find one that a few of them
    pass within ``inlier_angle`` of: a small share of the candidates (each agrees by
    chance with probability about ``2·inlier_angle`` over the width of their angle
    distribution), whose residuals fill the window (uniform residuals in
    ``[0, inlier_angle]`` have the RMS ``inlier_angle/√3 ≈ 0.58·inlier_angle``). Lines
    that truly converge give the opposite: most of the candidates' length, with
    residuals at the level of the segments' angle noise, well inside the window.
    """
    support, spread = vp.support, vp.spread
    if support >= min_support and spread <= max_spread * inlier_angle:
        return
    raise DegenerateError(
        f"the {what} lines do not meet in one vanishing point: {vp.n_inliers} of "
        f"{vp.n_candidates} segments support it, {100 * support:.0f} % of their "
        f"length (expected at least {100 * min_support:.0f} %), with a spread of "
        f"{math.degrees(spread):.3f}° (expected at most "
        f"{math.degrees(max_spread * inlier_angle):.3g}°); give the angles instead"
    )


def vertical_vanishing_point(segments, frame: PixelFrame, *, max_angle: float = math.radians(30),
                             inlier_angle: float = math.radians(1.0), iterations: int = 2000,
                             min_segments: int = 8, min_support: float = MIN_SUPPORT,
                             max_spread: float = MAX_SPREAD, seed: int = 0) -> VanishingPoint:
    """The vanishing point of the near-vertical segments.

    1. Candidates: segments within ``max_angle`` of the image's vertical axis.
    2. RANSAC: ``iterations`` pairs drawn with probability proportional to length (seeded
       generator); each pair's interpretation-plane normals ``n_i = ray_1 × ray_2`` give
       the hypothesis ``V = n_i × n_j``; its score is the summed length of the candidates
       whose image angle to the line from their midpoint to the vanishing point is below
       ``inlier_angle``.
    3. Least squares on the inliers: ``V`` minimising ``Σ w_i (n_i · V)²`` with
       ``|V| = 1`` (the eigenvector of the smallest eigenvalue of ``Σ w_i n_i n_iᵀ``),
       ``w_i`` the length divided by ``sin²`` of the arc from the segment's midpoint to
       ``V``, repeated with the new inliers until they no longer change.
    4. Consensus: the inliers must carry at least ``min_support`` of the candidates'
       summed length, and the length-weighted RMS of their residuals
       (:attr:`VanishingPoint.spread`) must stay within ``max_spread · inlier_angle``.
       Segments without a common vanishing point fail one or the other: RANSAC still
       finds chance alignments among them, but of a small share of the candidates, or
       with residuals filling the inlier window (their RMS approaches
       ``inlier_angle/√3``), not concentrated at the segments' angle noise.

    Directions in the camera frame are homogeneous image coordinates scaled by the focal
    length, so parallel segments (a vanishing point at infinity) need no special case.

    Parameters
    ----------
    segments : (N, 4) array_like
        ``(col1, row1, col2, row2)``, full-resolution pixels.
    frame : PixelFrame
        The image's principal point and focal length.
    max_angle, inlier_angle : float
        Radians.
    iterations : int
        RANSAC hypotheses.
    min_segments : int
        Fewest candidates, and fewest inliers, accepted.
    min_support : float
        Smallest share, 0..1, of the candidates' summed length that the inliers must carry.
    max_spread : float
        Largest RMS residual of the inliers, as a fraction of ``inlier_angle``.
    seed : int
        Seed of the RANSAC generator.

    Returns
    -------
    VanishingPoint
        With ``direction[2] >= 0`` (pointing up).

    Raises
    ------
    DegenerateError
        Fewer than ``min_segments`` candidates or inliers, inliers on nearly one line, or
        no consensus (step 4).
    """
    seg = _check_segments(segments)
    vec = seg[:, 2:] - seg[:, :2]
    from_vertical = np.arctan2(np.abs(vec[:, 0]), np.abs(vec[:, 1]))
    vp = _vanishing_point(seg, frame, from_vertical < max_angle, inlier_angle=inlier_angle,
                          iterations=int(iterations), min_segments=int(min_segments),
                          min_support=float(min_support), max_spread=float(max_spread),
                          seed=seed, what="near-vertical")
    if vp.direction[2] < 0:
        vp = dataclasses.replace(vp, direction=-vp.direction)
    return vp


def horizontal_vanishing_point(segments, frame: PixelFrame, *, roll: float = 0.0,
                               exclude=None, max_angle: float = math.radians(40),
                               inlier_angle: float = math.radians(1.0), iterations: int = 2000,
                               min_segments: int = 8, min_support: float = MIN_SUPPORT,
                               max_spread: float = MAX_SPREAD, seed: int = 0
                               ) -> VanishingPoint:
    """The vanishing point of the near-horizontal segments (the façade's horizontals).

    As :func:`vertical_vanishing_point`, with the candidates within ``max_angle`` of the
    horizon once the roll β is removed (segment directions in the viewplane turned by
    :func:`~rectify.camera.unroll_matrix`), less the segments in ``exclude`` (for
    example the vertical vanishing point's inliers), and the same consensus test.

    Returns
    -------
    VanishingPoint
        With ``direction[0] >= 0`` (pointing right).
    """
    seg = _check_segments(segments)
    vec = seg[:, 2:] - seg[:, :2]
    c, s = math.cos(number(roll, "roll")), math.sin(roll)
    dr, dt = vec[:, 0], -vec[:, 1]
    r0, t0 = c * dr + s * dt, -s * dr + c * dt
    candidates = np.arctan2(np.abs(t0), np.abs(r0)) < max_angle
    if exclude is not None:
        candidates &= ~np.asarray(exclude, dtype=bool)
    vp = _vanishing_point(seg, frame, candidates, inlier_angle=inlier_angle,
                          iterations=int(iterations), min_segments=int(min_segments),
                          min_support=float(min_support), max_spread=float(max_spread),
                          seed=seed, what="near-horizontal")
    if vp.direction[0] < 0:
        vp = dataclasses.replace(vp, direction=-vp.direction)
    return vp


def _direction(vp, frame: PixelFrame) -> np.ndarray:
    """Camera-frame unit direction of a VanishingPoint or a homogeneous pixel point."""
    if isinstance(vp, VanishingPoint):
        return vp.direction
    p = np.asarray(vp, dtype=np.float64)
    if p.shape != (3,) or not np.all(np.isfinite(p)) or not np.any(p):
        raise InputError(f"vanishing point: expected a non-zero homogeneous (col, row, w), "
                         f"got {p.tolist()}")
    r, t, w = frame.matrix @ p
    v = np.array([r, frame.d * w, t])
    return v / np.linalg.norm(v)


def angles_from_vanishing_point(vp, frame: PixelFrame) -> tuple[float, float]:
    """Tilt α and roll β of the camera whose verticals meet at ``vp``.

    The world's vertical in the camera frame is the third column of the seed's C41
    (*Camera Angles*), ``V = (-cos α sin β, sin α, cos α cos β)``; taking the sign of V
    with ``V_w >= 0`` (|α|, |β| < π/2)::

        α = atan2(V_v, √(V_u² + V_w²))        β = atan2(-V_u, V_w)

    A vanishing point at infinity (parallel verticals) gives α = 0.

    Parameters
    ----------
    vp : VanishingPoint or (3,) array_like
        The vanishing point, or its homogeneous pixel coordinates ``(col, row, w)``.
    frame : PixelFrame
        Principal point and focal length.

    Returns
    -------
    tuple of float
        ``(tilt, roll)``, radians.

    Raises
    ------
    DegenerateError
        The vanishing point is at the principal point (looking straight up or down) or
        on the image's horizontal through it (a roll of 90°).
    """
    v = _direction(vp, frame)
    if v[2] < 0:
        v = -v
    if v[2] < 1e-9:
        raise DegenerateError(
            "the vertical vanishing point is at the principal point or level with it: the "
            "camera looks straight up or down, or is turned by 90°"
        )
    return float(math.atan2(v[1], math.hypot(v[0], v[2]))), float(math.atan2(-v[0], v[2]))


def pan_from_vanishing_point(vp, frame: PixelFrame, tilt: float, roll: float
                             ) -> tuple[float, float]:
    """Pan ε = -γ from the vanishing point of the façade's horizontals.

    The façade's horizontal ``x1 = (1, 0, 0)`` has the camera coordinates ``H = C41 x1``;
    undoing the roll and the elevation, ``h = X(α)ᵀ Y(β)ᵀ H = Z(γ) x1 = (cos γ, -sin γ, 0)``
    (passive rotations of *Coordinate Rotations*), so with the sign of h chosen so that
    ``h_1 >= 0``::

        ε = -γ = atan2(h_2, h_1)

    ``asin(h_3)`` is the angle by which the horizontals' direction misses the horizontal
    plane of the given tilt and roll, zero for consistent estimates.

    Returns
    -------
    tuple of float
        ``(pan, elevation)``, radians.
    """
    v = _direction(vp, frame)
    h = rotation.x(number(tilt, "tilt")).T @ rotation.y(number(roll, "roll")).T @ v
    if h[0] < 0:
        h = -h
    if math.hypot(h[0], h[1]) < 1e-9:
        raise DegenerateError("the horizontal vanishing point is the world's vertical")
    return float(math.atan2(h[1], h[0])), float(math.asin(float(np.clip(h[2], -1.0, 1.0))))


@dataclass(frozen=True)
class Estimate:
    """Angles found in an image by :func:`estimate_angles`, radians.

    Attributes
    ----------
    tilt, roll : float
        α and β (given ones when only the pan was estimated).
    vertical : VanishingPoint or None
        The vertical vanishing point; None when the tilt and roll were given.
    detected : int
        Segments :func:`detect_segments` found.
    pan : float or None
        ε = -γ (:func:`pan_from_vanishing_point`); None unless estimated.
    horizontal : VanishingPoint or None
        The horizontal vanishing point; None unless the pan was estimated.
    horizontal_elevation : float or None
        Angle of the horizontals' direction out of the horizontal plane (0 when the two
        vanishing points agree); None unless the pan was estimated.
    """

    tilt: float
    roll: float
    vertical: VanishingPoint | None
    detected: int
    pan: float | None = None
    horizontal: VanishingPoint | None = None
    horizontal_elevation: float | None = None


def estimate_angles(pixels: np.ndarray, frame: PixelFrame, *, pan: bool = False,
                    tilt: float | None = None, roll: float | None = None,
                    detect_size: int = DETECT_SIZE, seed: int = 0) -> Estimate:
    """Tilt and roll (and with ``pan`` the pan) of the camera that took ``pixels``.

    :func:`detect_segments`, then :func:`vertical_vanishing_point` and
    :func:`angles_from_vanishing_point`; with ``pan``, :func:`horizontal_vanishing_point`
    on the segments that do not support the vertical one, and
    :func:`pan_from_vanishing_point`. With ``tilt`` and ``roll`` given, only the pan is
    estimated, from them.

    Parameters
    ----------
    pixels : ndarray
        The full-resolution image, as :func:`detect_segments` accepts it.
    frame : PixelFrame
        Its size must match ``pixels``.
    pan : bool
        Also estimate the pan from the horizontal vanishing point.
    tilt, roll : float or None
        Known tilt and roll, radians (both or neither; they require ``pan``).
    detect_size : int
        See :func:`detect_segments`.
    seed : int
        RANSAC seed.

    Raises
    ------
    DegenerateError
        Too few supporting segments (see :func:`vertical_vanishing_point`).
    """
    h, w = np.asarray(pixels).shape[:2]
    if (w, h) != (frame.width, frame.height):
        raise InputError(f"the image is {w} x {h} px but the frame is {frame.width} x "
                         f"{frame.height}")
    known = tilt is not None or roll is not None
    if known and (tilt is None or roll is None or not pan):
        raise InputError("known angles: give both tilt and roll, and estimate the pan")
    seg = detect_segments(pixels, detect_size=detect_size)
    vertical = None
    if known:
        tilt, roll = below_right_angle(tilt, "tilt"), number(roll, "roll")
    else:
        vertical = vertical_vanishing_point(seg, frame, seed=seed)
        tilt, roll = angles_from_vanishing_point(vertical, frame)
    if not pan:
        return Estimate(tilt, roll, vertical, len(seg))
    horizontal = horizontal_vanishing_point(
        seg, frame, roll=roll, exclude=None if vertical is None else vertical.inliers,
        seed=seed)
    eps, elevation = pan_from_vanishing_point(horizontal, frame, tilt, roll)
    return Estimate(tilt, roll, vertical, len(seg), eps, horizontal, elevation)


# --------------------------------------------------------------------------- files


def focal_length(image_path: str | os.PathLike, width: int, height: int, *,
                 focal_px: float | None = None, focal_mm: float | None = None,
                 sensor_width_mm: float | None = None) -> tuple[float, str]:
    """Focal length in pixels of an image and where it came from.

    In this order: ``focal_px``; ``focal_mm · width / sensor_width_mm``
    (:meth:`PixelFrame.from_focal_mm`); the EXIF FocalLength with FocalPlaneXResolution,
    else FocalLengthIn35mmFilm over the 43.27 mm diagonal
    (:data:`rectify.camera.DIAGONAL_35MM`)
    (:meth:`rectify.raster.Exif.focal_length_px`).

    Returns
    -------
    tuple
        ``(focal_px, source)`` with source ``"focal_px"``, ``"focal_mm"``,
        ``"exif FocalLength"`` or ``"exif FocalLengthIn35mmFilm"``.

    Raises
    ------
    InputError
        No source, or ``focal_mm`` without ``sensor_width_mm`` (or the reverse), or more
        than one given.
    """
    if focal_px is not None and (focal_mm is not None or sensor_width_mm is not None):
        raise InputError("give the focal length in pixels or in mm with the sensor width, "
                         "not both")
    if focal_px is not None:
        return PixelFrame(width, height, focal_px).focal_px, "focal_px"
    if (focal_mm is None) != (sensor_width_mm is None):
        raise InputError("a focal length in mm needs the sensor width in mm along the "
                         "image's width (--focal-mm F --sensor-width-mm W)")
    if focal_mm is not None:
        frame = PixelFrame.from_focal_mm(width, height, focal_mm, sensor_width_mm)
        return frame.focal_px, "focal_mm"
    exif = raster.read_exif(image_path)
    found = exif.focal_length_px(width, height)
    if found is None:
        raise InputError(
            f"{image_path}: no focal length: give it in pixels (--focal-px F), or in mm with "
            "the sensor width (--focal-mm F --sensor-width-mm W), or use an image whose EXIF "
            "has FocalLength with FocalPlaneXResolution, or FocalLengthIn35mmFilm"
        )
    direct = dataclasses.replace(exif, focal_length_35mm=None).focal_length_px(width, height)
    source = "exif FocalLength" if direct is not None else "exif FocalLengthIn35mmFilm"
    return float(found), source


def __getattr__(name):  # temporary, while callers move to rectify.jobs
    if name in ('correct_file', 'VerticalsResult'):
        from rectify import jobs
        return getattr(jobs, name)
    raise AttributeError("module {__name__!r} has no attribute {name!r}")
