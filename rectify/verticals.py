"""Converging verticals: the paper's tilted viewplane as a warp, from known camera angles or
from the vertical vanishing point found in the image (maths only; files: :mod:`rectify.jobs`).

Reference: G. Hoffmann, *Euler Angles and Projections* (the paper), sections *Camera
Angles*, *Tilted Image Angles*, *Orthogonal Projection*, *Non-Orthogonal Projection* and
*Angle between two Vectors*; the derivations, and why strength and aspect are there, are in
``docs/verticals.md``.

Conventions
-----------
- Column vectors, matrices on the left, right-handed frames; rotations are passive,
  ``x2 = R21 @ x1``. Angles in radians.
- **Image** ``(col, row)``: x right, y down, pixel centres at integers. Segments are
  ``(N, 4)`` arrays ``(col1, row1, col2, row2)`` in the full-resolution image as shown.
- **Viewplane** ``(r, t)``: r right, t up, origin at the principal point, in pixels at
  ``d = focal_px`` (:class:`rectify.camera.PixelFrame`): ``r = col - cx``, ``t = cy - row``.
- **Camera frame** ``(u, v, w)``: u right, v along the optical axis, w up; ``(r, t)`` is the
  ray ``(r, d, t)``. The camera is the paper's ``C41 = Y(β) X(α) Z(γ)`` in a frame with z
  the world's vertical and y the façade's normal: α is **tilt** (positive looking up), β
  **roll** (positive: the scene turned counter-clockwise in the image), γ the azimuth.
- **Corrected plane** ``(x, y) = (f, aspect · h)``: the paper's tilted viewplane ``(f, h)``
  (*Non-Orthogonal Projection*), x right, y up, one unit per output pixel.
- **Lens frame** (a known camera, :func:`lens_frame`): the lens's ideal (undistorted) image
  with its rows scaled by ``fx/fy`` about ``cy``, square pixels at ``d = fx`` about
  ``(cx, cy)``. Segments are undistorted into it; the correction ends in it, and
  ``ideal_from_frame`` then the lens's ``distort`` lead on to the source.

The correction, output to source (inverse mapping)::

    image_from_corrected = PixelFrame.inverse_matrix @ unroll_matrix(β).T
                           @ TiltedViewplane(δ, ε, d).inverse_matrix @ diag(1, 1/aspect, 1)

with ``δ = -s·α``, ``ε = s·pan`` (``s`` the strength, 0..1; the roll is removed in full).
δ = -α puts the world's vertical in the tilted plane, so verticals become lines of constant
``f``; ε = -γ makes the plane parallel to the façade. The weight of a corrected point is
the paper's inversion denominator ``E = 1 + (f/d) cos δ sin ε - (h/d) sin δ`` (valid where
``E > 0``); a source pixel reaches the plane through ``D = 1 - (r0/d) tan ε / cos δ +
(t0/d) tan δ``, and ``D <= 0`` at a source corner would fold the image.

Estimation: LSD segments (von Gioi et al., IPOL 2012, doi:10.5201/ipol.2012.gjmr-lsd), a
RANSAC vanishing point (Fischler and Bolles 1981, doi:10.1145/358669.358692) on the Gaussian
sphere, then the angles from the third column of C41.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np

from rectify import rotation
from rectify.camera import PixelFrame, TiltedViewplane, unroll_matrix
from rectify.checks import below_right_angle, number, positive
from rectify.errors import DegenerateError, HorizonError, InputError, OutputError
from rectify.lens import Lens
from rectify.warp import DEFAULT_MAX_PIXELS, OutputGrid, apply_homography, megapixels

__all__ = ["VanishingPoint", "Estimate", "correction_homography", "corrected_grid",
           "largest_rectangle", "detect_segments", "vertical_vanishing_point",
           "horizontal_vanishing_point", "angles_from_vanishing_point",
           "pan_from_vanishing_point", "focal_from_vanishing_points", "convergence",
           "estimate_focal", "estimate_angles", "lens_frame", "undistort_segments"]

#: Longest side, in pixels, above which segments are detected on a reduced copy.
DETECT_SIZE = 2048

#: Inset of the source's pixel-centre rectangle for ``crop``, so that no interpolation
#: kernel reaches the background (OpenCV's cubic and Lanczos-4 kernels span 4 and 8 taps).
_CROP_INSET = {"nearest": 0.0, "linear": 0.0, "cubic": 2.0, "lanczos": 4.0}

#: Points per side of the source's outline through a lens (undistorted, it is curved).
_OUTLINE_SAMPLES = 32

#: LSD's own resampling scale (its default; the LSD paper's choice against staircase edges).
_LSD_SCALE = 0.8

#: Segments refined at a time (bounds the memory of the intensity profiles).
_REFINE_CHUNK = 256

#: Least share of the candidates' length supporting a vanishing point (docs/verticals.md).
MIN_SUPPORT = 0.35
#: Largest RMS residual of the supporting segments, as a fraction of the inlier angle.
MAX_SPREAD = 0.4
#: RANSAC: residual of an inlier, pairs drawn, fewest candidates and inliers.
_INLIER_ANGLE, _ITERATIONS, _MIN_SEGMENTS = math.radians(1.0), 2000, 8
#: Plausible focal lengths found from vanishing points, in image diagonals.
FOCAL_RANGE = (0.3, 5.0)
#: Least :func:`convergence` of both line families for a focal length from their vanishing
#: points (parallel lines give 1; docs/verticals.md).
MIN_CONVERGENCE = 3.0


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
    """``image_from_corrected`` (3, 3), ``H[2, 2] == 1``: the module's formula.

    ``|tilt|, |pan| < π/2``; its weight is the paper's ``E``, positive on the valid side.
    """
    tilt = below_right_angle(tilt, "tilt")
    roll = number(roll, "roll")
    pan = below_right_angle(pan, "pan")
    s = number(strength, "strength")
    if not 0.0 <= s <= 1.0:
        raise InputError(f"strength: expected a value in 0..1, got {s:g}")
    a = positive(aspect, "aspect")
    tilted = TiltedViewplane(-s * tilt, s * pan, frame.d)
    scale = np.diag([1.0, 1.0 / a, 1.0])
    return frame.inverse_matrix @ unroll_matrix(roll).T @ tilted.inverse_matrix @ scale


def lens_frame(lens: Lens) -> tuple[PixelFrame, np.ndarray]:
    """The frame in which the verticals of a camera with ``lens`` are found and corrected,
    and ``ideal_from_frame`` (3, 3), to the lens's ideal (undistorted) image.

    The frame has square pixels at the focal length ``fx`` about the principal point
    ``(cx, cy)``: its rows are the ideal image's scaled by ``fx/fy`` about ``cy``, so that
    ``(r, fx, t)`` is the ray of the normalized point ``(x, y)`` as ``fx (x, 1, -y)``.
    """
    if not isinstance(lens, Lens):
        raise InputError(f"lens: expected a rectify.lens.Lens, got {type(lens).__name__}")
    frame = PixelFrame(lens.width, lens.height, lens.fx, (lens.cx, lens.cy))
    k = lens.fy / lens.fx
    return frame, np.array([[1.0, 0.0, 0.0], [0.0, k, lens.cy * (1.0 - k)], [0.0, 0.0, 1.0]])


def _to_frame(lens: Lens, points: np.ndarray) -> np.ndarray:
    """Distorted image points (N, 2) → :func:`lens_frame` pixels."""
    ideal = lens.undistort(points)
    return np.column_stack([ideal[:, 0], lens.cy + (lens.fx / lens.fy) * (ideal[:, 1] - lens.cy)])


def undistort_segments(segments, lens: Lens) -> np.ndarray:
    """Segments (N, 4) of the distorted image with their ends in :func:`lens_frame`
    pixels. A curved edge is found as short segments, each nearly straight, whose ends lie
    on the edge: undistorted, they lie on its straight image."""
    seg = _check_segments(segments)
    return _to_frame(lens, seg.reshape(-1, 2)).reshape(-1, 4)


def _outline(frame: PixelFrame, lo: float, lens: Lens | None) -> np.ndarray:
    """The rectangle ``lo .. size - 1 - lo`` of the source in ``frame`` pixels: its corners,
    or through a ``lens`` :data:`_OUTLINE_SAMPLES` points a side, undistorted."""
    corners = _corners(frame.width, frame.height, lo)
    if lens is None:
        return corners
    t = np.arange(_OUTLINE_SAMPLES)[:, None] / _OUTLINE_SAMPLES
    sides = [a + t * (b - a) for a, b in zip(corners, np.roll(corners, -1, axis=0),
                                             strict=True)]
    return _to_frame(lens, np.vstack(sides))


def _corners(width: float, height: float, lo: float) -> np.ndarray:
    return np.array([[lo, lo], [width - 1 - lo, lo], [width - 1 - lo, height - 1 - lo],
                     [lo, height - 1 - lo]])


def _chords(poly: np.ndarray):
    """``chord(y) -> (L(y), R(y))``: the horizontal chords of a convex polygon."""
    a, b = poly, np.roll(poly, -1, axis=0)
    dy = b[:, 1] - a[:, 1]
    sloped = dy != 0.0

    def chord(y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (y[:, None] - a[None, :, 1]) / dy[None, :]
        ok = sloped[None, :] & (t >= -1e-12) & (t <= 1 + 1e-12)
        x = a[None, :, 0] + np.clip(t, 0.0, 1.0) * (b[None, :, 0] - a[None, :, 0])
        return np.where(ok, x, np.inf).min(axis=1), np.where(ok, x, -np.inf).max(axis=1)

    return chord


def largest_rectangle(polygon) -> tuple[float, float, float, float]:
    """``(x0, y0, x1, y1)``, the largest axis-aligned rectangle in a convex polygon (N, 2).

    With the chord ``[L(y), R(y)]`` at height y (L convex, R concave), the area
    ``(y1 - y0) · (min(R(y0), R(y1)) - max(L(y0), L(y1)))`` is log-concave in ``(y0, y1)``,
    so a grid search zooming in on its best cell converges to the maximum.
    """
    poly = np.asarray(polygon, dtype=np.float64)
    if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3 or not np.all(np.isfinite(poly)):
        raise InputError(f"polygon: expected (N, 2) finite vertices with N >= 3, got shape "
                         f"{poly.shape}")
    chord = _chords(poly)
    ylo, yhi = float(poly[:, 1].min()), float(poly[:, 1].max())
    area, y0, y1 = _best_rows(chord, ylo, yhi) if yhi > ylo else (0.0, ylo, ylo)
    if area <= 0.0:
        raise DegenerateError("the valid region of the corrected image has no area")
    (l0,), (r0,) = chord(np.array([y0]))
    (l1,), (r1,) = chord(np.array([y1]))
    return (float(max(l0, l1)), y0, float(min(r0, r1)), y1)


def _best_rows(chord, ylo: float, yhi: float) -> tuple[float, float, float]:
    """``(area, y0, y1)`` of the largest rectangle, by a zooming 65 x 65 grid search."""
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
    return best


def _refuse_size(size: tuple[int, int] | None, max_pixels: float) -> None:
    """Refuse a corrected image of ``size`` (None: unbounded), naming the options to shrink it."""
    shown = ("unbounded" if size is None
             else f"{size[0]} x {size[1]} px ({megapixels(size[0] * size[1])} MP)")
    raise OutputError(
        f"the corrected image would be {shown}, more than the limit of "
        f"{megapixels(max_pixels)} MP: lower --strength or --aspect, use --crop, or raise "
        "--max-pixels"
    )


def corrected_grid(image_from_corrected: np.ndarray, frame: PixelFrame, *, crop: bool = False,
                   interp: str = "linear", max_pixels: float = DEFAULT_MAX_PIXELS,
                   lens: Lens | None = None) -> OutputGrid:
    """The output grid of a correction, one corrected-plane unit per pixel: the corrected
    source's bounding box, or with ``crop`` the largest rectangle sampling inside the source
    clear of the ``interp`` kernel. HorizonError where ``D <= 0`` at a corner (a fold) or
    ``E <= 0`` in the grid; OutputError above ``max_pixels``.

    With ``lens`` (``frame`` its :func:`lens_frame`) the source's outline is the undistorted
    one, curved: the crop is then the largest rectangle in its convex hull, shrunk about
    its centre until no point of the outline lies inside.
    """
    H = np.asarray(image_from_corrected, dtype=np.float64)
    corrected_from_image = np.linalg.inv(H)
    quad = _unfolded_outline(corrected_from_image, frame, lens)
    if crop:
        left, top, nx, ny = _cropped_box(corrected_from_image, frame, interp, max_pixels, lens)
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


def _unfolded_outline(corrected_from_image: np.ndarray, frame: PixelFrame,
                      lens: Lens | None) -> np.ndarray:
    """The source's pixel-edge outline (:func:`_outline`) on the corrected plane, or a
    HorizonError when the horizon crosses the source (a weight ``1/E <= 0``)."""
    quad, weight = apply_homography(corrected_from_image, _outline(frame, -0.5, lens))
    if np.all(weight > 0.0):
        return quad
    line = corrected_from_image[2]
    cx, cy = frame.principal_point
    dist = abs(line @ [cx, cy, 1.0]) / math.hypot(line[0], line[1])
    raise HorizonError(
        f"the correction's horizon crosses the image {dist:.0f} px from its centre, so the "
        "corrected image would fold; check the tilt, the pan and the focal length "
        f"({frame.focal_px:.6g} px), or reduce the strength"
    )


def _cropped_box(corrected_from_image: np.ndarray, frame: PixelFrame, interp: str,
                 max_pixels: float, lens: Lens | None) -> tuple[float, float, int, int]:
    """``(left, top, nx, ny)``: the largest rectangle in the corrected, kernel-inset
    pixel-centre rectangle of the source, centred on whole pixels."""
    w_img, h_img = frame.width, frame.height
    inset = _CROP_INSET.get(interp, 0.0)
    if 2 * inset >= min(w_img, h_img) - 1:
        raise DegenerateError(f"the image ({w_img} x {h_img} px) is too small to crop")
    valid, _ = apply_homography(corrected_from_image, _outline(frame, inset, lens))
    if not np.all(np.isfinite(valid)):
        _refuse_size(None, max_pixels)
    x0, y0, x1, y1 = largest_rectangle(valid) if lens is None else _inscribed(valid)
    nx, ny = math.floor(x1 - x0 + 1e-9) + 1, math.floor(y1 - y0 + 1e-9) + 1
    left = x0 + 0.5 * ((x1 - x0) - (nx - 1)) - 0.5
    top = y1 - 0.5 * ((y1 - y0) - (ny - 1)) + 0.5
    return left, top, nx, ny


def _inscribed(outline: np.ndarray) -> tuple[float, float, float, float]:
    """A rectangle inside a closed outline (N, 2) that need not be convex: the largest one
    in its convex hull, scaled about its centre to leave every outline point outside."""
    hull = cv2.convexHull(outline.astype(np.float32), returnPoints=False).ravel()
    x0, y0, x1, y1 = largest_rectangle(outline[hull])
    centre, half = np.array([x0 + x1, y0 + y1]) / 2, np.array([x1 - x0, y1 - y0]) / 2
    reach = np.max(np.abs(outline - centre) / half, axis=1)  # < 1: inside the rectangle
    scale = min(1.0, float(reach.min())) * (1 - 1e-9)
    (x0, y0), (x1, y1) = centre - scale * half, centre + scale * half
    return float(x0), float(y0), float(x1), float(y1)


# --------------------------------------------------------------------------- segments


def _grey(pixels: np.ndarray) -> np.ndarray:
    """Grey float32 in 0..255, whatever the dtype."""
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
    """Line segments ``(N, 4)`` of a grey, BGR or BGRA image, in full-resolution pixels.

    LSD runs on a copy box-averaged by the smallest power of two ``k`` that brings the
    longest side to ``detect_size`` or below; segments shorter than ``min_length`` of the
    diagonal are dropped, the others with ``refine`` moved onto the full-resolution edges.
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


def _refine(grey: np.ndarray, seg: np.ndarray, search: float, samples: int) -> np.ndarray:
    """Move segments onto the edges of a grey image (float32, 0..255), to sub-pixel accuracy.

    ``samples`` (>= 4) profiles across the middle 80 % of each segment (±``search`` px,
    0.5 px steps, image smoothed with σ = 1 px) locate the edge at the derivative's
    maximum of the segment's polarity (a parabola through the peak); a line fitted to
    them by total least squares weighted by edge strength, then again without points
    beyond ``max(0.5, 3·1.4826·MAD)`` px, takes the segment's ends. A segment stays put
    when fewer than a third of its profiles find an edge or the line turns it by more
    than ``2·search/length``.
    """
    samples = max(4, samples)
    img = cv2.GaussianBlur(grey, (0, 0), 1.0)
    out = seg.copy()
    for start in range(0, len(seg), _REFINE_CHUNK):
        part = slice(start, start + _REFINE_CHUNK)
        out[part] = _refine_chunk(img, seg[part], search, samples)
    return out


def _edge_points(img: np.ndarray, seg: np.ndarray, search: float, samples: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The sub-pixel edge across each segment at ``samples`` places along it: the points
    (N, K, 2), their strength and which are valid (N, K)."""
    d = seg[:, 2:] - seg[:, :2]
    e = d / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)[:, None]
    n = np.column_stack([-e[:, 1], e[:, 0]])
    s = 0.1 + 0.8 * np.arange(samples) / (samples - 1)
    centres = seg[:, None, :2] + s[None, :, None] * d[:, None, :]  # (N, K, 2)
    half = search + 1.0
    offsets = np.arange(-half, half + 1e-9, 0.5)  # (J,)
    pts = centres[:, :, None, :] + offsets[None, None, :, None] * n[:, None, None, :]
    prof = _bilinear(img, pts[..., 0], pts[..., 1])  # (N, K, J)
    der = prof[:, :, 2:] - prof[:, :, :-2]  # per pixel, at offsets[1:-1]
    off_d = offsets[1:-1]
    polarity = np.sign(der[:, :, np.abs(off_d) <= 1.0].sum(axis=(1, 2)))
    polarity[polarity == 0] = 1.0
    sd = der * polarity[:, None, None]
    idx = np.argmax(sd, axis=2)

    def at(k):
        return np.take_along_axis(sd, np.clip(k, 0, sd.shape[2] - 1)[..., None], axis=2)[..., 0]

    peak, left, right = at(idx), at(idx - 1), at(idx + 1)
    curv = left - 2 * peak + right
    with np.errstate(divide="ignore", invalid="ignore"):
        shift = np.where(curv < 0, 0.5 * (left - right) / curv, 0.0)
    offset = off_d[idx] + 0.5 * np.clip(shift, -0.5, 0.5)
    inner = (idx > 0) & (idx < sd.shape[2] - 1)
    strong = peak > np.maximum(2.0, 0.3 * np.median(peak, axis=1, keepdims=True))
    return centres + offset[..., None] * n[:, None, :], peak, inner & strong


def _fit_lines(edge: np.ndarray, weight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted total-least-squares lines through each row of points: centre, direction."""
    wsum = weight.sum(axis=1)
    c = (weight[..., None] * edge).sum(axis=1) / np.maximum(wsum, 1e-12)[:, None]
    q = edge - c[:, None, :]
    sxx = (weight * q[..., 0] ** 2).sum(axis=1)
    syy = (weight * q[..., 1] ** 2).sum(axis=1)
    sxy = (weight * q[..., 0] * q[..., 1]).sum(axis=1)
    theta = 0.5 * np.arctan2(2 * sxy, sxx - syy)
    return c, np.column_stack([np.cos(theta), np.sin(theta)])


def _median(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Each row's lower median over its valid entries (0 where none is valid)."""
    count = valid.sum(axis=1)
    order = np.sort(np.where(valid, values, np.inf), axis=1)
    mid = order[np.arange(len(values)), np.maximum(count - 1, 0) // 2]
    return np.where(count > 0, mid, 0.0)


def _refine_chunk(img: np.ndarray, seg: np.ndarray, search: float, samples: int
                  ) -> np.ndarray:
    points, strength, valid = _edge_points(img, seg, search, samples)
    c, u = _fit_lines(points, np.where(valid, strength, 0.0))
    normal = np.column_stack([-u[:, 1], u[:, 0]])
    dist = np.abs(((points - c[:, None, :]) * normal[:, None, :]).sum(axis=2))
    mad = _median(np.abs(dist - _median(dist, valid)[:, None]), valid)
    valid = valid & (dist <= np.maximum(0.5, 3 * 1.4826 * mad)[:, None])
    c, u = _fit_lines(points, np.where(valid, strength, 0.0))
    d = seg[:, 2:] - seg[:, :2]
    length = np.hypot(d[:, 0], d[:, 1])
    e = d / np.maximum(length, 1e-12)[:, None]
    turn = np.abs(np.arcsin(np.clip(e[:, 0] * u[:, 1] - e[:, 1] * u[:, 0], -1, 1)))
    good = (valid.sum(axis=1) >= max(4, samples // 3)) & (
        turn <= 2 * search / np.maximum(length, 1e-12))
    out = seg.copy()
    for k in (0, 2):
        p = seg[:, k:k + 2]
        out[good, k:k + 2] = (c + ((p - c) * u).sum(axis=1)[:, None] * u)[good]
    return out


# --------------------------------------------------------------------------- vanishing points


@dataclass(frozen=True)
class VanishingPoint:
    """A vanishing point found from line segments.

    ``direction``: unit vector in the camera frame ``(u, v, w)``, ``w >= 0`` for a vertical
    and ``u >= 0`` for a horizontal one; ``point``: the same in homogeneous image
    coordinates, unit norm, ``point[2] >= 0``. ``residuals``: the image angle, radians,
    between each candidate and the line from its midpoint to the point (NaN for the others).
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
    """Homogeneous pixel point(s) of camera-frame direction(s) ``V``, (..., 3):
    ``[r, t, 1] ∝ [d V_u, d V_w, V_v]`` (the paper's central projection, *Orthogonal
    Projection*), then ``PixelFrame.inverse_matrix``."""
    v = np.asarray(direction, dtype=np.float64)
    rt = np.stack([frame.d * v[..., 0], frame.d * v[..., 2], v[..., 1]], axis=-1)
    return rt @ frame.inverse_matrix.T


class _Lines(NamedTuple):
    """The candidate segments: midpoints, unit directions, lengths and the normals of
    their interpretation planes (through the centre of projection and the segment; a
    direction V of the lines has ``n · V = 0``)."""

    mid: np.ndarray
    unit: np.ndarray
    length: np.ndarray
    normals: np.ndarray

    def residuals(self, directions: np.ndarray, frame: PixelFrame) -> np.ndarray:
        """Angle between each segment and the line from its midpoint to each direction's
        vanishing point, ``atan2(|a × b|, |a · b|)`` (the paper's *Angle between two
        Vectors*), in [0, π/2]; (K, 3) directions → (K, N)."""
        p = _pixel_point(directions, frame)[:, None, :]
        to = p[..., :2] - self.mid[None, :, :] * p[..., 2:3]
        cross = to[..., 0] * self.unit[None, :, 1] - to[..., 1] * self.unit[None, :, 0]
        dot = to[..., 0] * self.unit[None, :, 0] + to[..., 1] * self.unit[None, :, 1]
        return np.arctan2(np.abs(cross), np.abs(dot))


def _lines(seg: np.ndarray, frame: PixelFrame) -> _Lines:
    vec = seg[:, 2:] - seg[:, :2]
    length = np.hypot(vec[:, 0], vec[:, 1])
    normals = np.cross(_rays(seg[:, :2], frame), _rays(seg[:, 2:], frame))
    return _Lines(0.5 * (seg[:, :2] + seg[:, 2:]), vec / np.maximum(length, 1e-12)[:, None],
                  length, normals / np.linalg.norm(normals, axis=1, keepdims=True))


def _ransac(lines: _Lines, frame: PixelFrame, seed: int, what: str) -> np.ndarray:
    """The hypothesis ``V = n_i × n_j`` of pairs drawn by length that the most candidate
    length supports (residual below the inlier angle)."""
    rng = np.random.default_rng(seed)
    prob = lines.length / lines.length.sum()
    i = rng.choice(len(prob), size=_ITERATIONS, p=prob)
    j = rng.choice(len(prob), size=_ITERATIONS, p=prob)
    hyp = np.cross(lines.normals[i], lines.normals[j])
    norm = np.linalg.norm(hyp, axis=1)
    keep = (i != j) & (norm > 1e-9)
    if not keep.any():
        raise DegenerateError(f"the {len(prob)} {what} line segments lie on one line; "
                              "their vanishing point is undetermined")
    hyp = hyp[keep] / norm[keep, None]
    best_score, best = -1.0, None
    for chunk in range(0, len(hyp), 256):
        res = lines.residuals(hyp[chunk:chunk + 256], frame)
        score = ((res < _INLIER_ANGLE) * lines.length[None, :]).sum(axis=1)
        k = int(np.argmax(score))
        if score[k] > best_score:
            best_score, best = float(score[k]), hyp[chunk + k]
    return best


def _least_squares(direction: np.ndarray, lines: _Lines, frame: PixelFrame, what: str
                   ) -> np.ndarray:
    """Refine ``direction`` on its inliers until they no longer change: minimise
    ``Σ w (n · V)²``, ``|V| = 1``, ``w = length / sin²(arc from the midpoint's ray to V)``,
    which makes ``n · V`` an image angle to first order."""
    inl = lines.residuals(direction[None], frame)[0] < _INLIER_ANGLE
    for _ in range(10):
        if inl.sum() < 2:
            break
        rays = _rays(lines.mid[inl], frame)
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        sin2 = np.sum(np.cross(rays, direction) ** 2, axis=1)
        w = lines.length[inl] / np.maximum(sin2, 1e-6)
        normals = lines.normals[inl]
        evals, evecs = np.linalg.eigh((normals * w[:, None]).T @ normals)
        if evals[1] <= 1e-5 * evals[2]:
            raise DegenerateError(
                f"the {inl.sum()} {what} line segments supporting the vanishing point lie on "
                "nearly one line; their vanishing point is undetermined"
            )
        new = evecs[:, 0] if evecs[:, 0] @ direction >= 0 else -evecs[:, 0]
        new_inl = lines.residuals(new[None], frame)[0] < _INLIER_ANGLE
        converged = np.array_equal(new_inl, inl) and float(new @ direction) > 1 - 1e-15
        direction, inl = new, new_inl
        if converged:
            break
    return direction


def _vanishing_point(seg: np.ndarray, frame: PixelFrame, candidates: np.ndarray, axis: int,
                     what: str, min_support: float, max_spread: float, seed: int
                     ) -> VanishingPoint:
    """The vanishing point of the ``candidates``, with ``direction[axis] >= 0``."""
    idx = np.flatnonzero(candidates)
    if len(idx) < _MIN_SEGMENTS:
        raise DegenerateError(
            f"found {len(idx)} {what} line segments, expected at least {_MIN_SEGMENTS} to "
            "locate their vanishing point; give the angles instead"
        )
    lines = _lines(seg[idx], frame)
    direction = _least_squares(_ransac(lines, frame, seed, what), lines, frame, what)
    residuals = np.full(len(seg), np.nan)
    residuals[idx] = lines.residuals(direction[None], frame)[0]
    inliers = np.zeros(len(seg), dtype=bool)
    inliers[idx] = residuals[idx] < _INLIER_ANGLE
    if inliers.sum() < _MIN_SEGMENTS:
        raise DegenerateError(
            f"only {int(inliers.sum())} of {len(idx)} {what} line segments agree on a "
            f"vanishing point, expected at least {_MIN_SEGMENTS}; give the angles instead"
        )
    point = _pixel_point(direction, frame)
    point = point / np.linalg.norm(point)
    vp = VanishingPoint(direction=direction, point=point if point[2] >= 0 else -point,
                        candidates=candidates.copy(), inliers=inliers, residuals=residuals,
                        lengths=np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]))
    _check_consensus(vp, float(min_support), float(max_spread), what)
    return vp if direction[axis] >= 0 else dataclasses.replace(vp, direction=-direction)


def _check_consensus(vp: VanishingPoint, min_support: float, max_spread: float,
                     what: str) -> None:
    """Refuse a vanishing point that chance alignments could have produced: those carry a
    small share of the candidates' length, with residuals filling the inlier window (RMS
    near ``inlier angle/√3``) rather than at the segments' angle noise."""
    support, spread = vp.support, vp.spread
    if support >= min_support and spread <= max_spread * _INLIER_ANGLE:
        return
    raise DegenerateError(
        f"the {what} lines do not meet in one vanishing point: {vp.n_inliers} of "
        f"{vp.n_candidates} segments support it, {100 * support:.0f} % of their "
        f"length (expected at least {100 * min_support:.0f} %), with a spread of "
        f"{math.degrees(spread):.3f}° (expected at most "
        f"{math.degrees(max_spread * _INLIER_ANGLE):.3g}°); give the angles instead"
    )


def vertical_vanishing_point(segments, frame: PixelFrame, *, min_support: float = MIN_SUPPORT,
                             max_spread: float = MAX_SPREAD, seed: int = 0) -> VanishingPoint:
    """The vanishing point of the segments within 30° of the image's vertical, pointing up:
    RANSAC over length-weighted pairs (seeded), least squares on the inliers (residual below
    1°), and a consensus test: the inliers carry at least ``min_support`` of the candidates'
    length with an RMS residual at most ``max_spread`` · 1° (docs/verticals.md).
    """
    seg = _check_segments(segments)
    vec = seg[:, 2:] - seg[:, :2]
    from_vertical = np.arctan2(np.abs(vec[:, 0]), np.abs(vec[:, 1]))
    return _vanishing_point(seg, frame, from_vertical < math.radians(30), 2, "near-vertical",
                            min_support, max_spread, seed)


def horizontal_vanishing_point(segments, frame: PixelFrame, *, roll: float = 0.0,
                               exclude=None, seed: int = 0) -> VanishingPoint:
    """As :func:`vertical_vanishing_point`, for the segments within 40° of the horizon once
    the roll is removed (:func:`~rectify.camera.unroll_matrix`), less those in ``exclude``
    (e.g. the vertical one's inliers); ``direction[0] >= 0``."""
    seg = _check_segments(segments)
    vec = seg[:, 2:] - seg[:, :2]
    c, s = math.cos(number(roll, "roll")), math.sin(roll)
    dr, dt = vec[:, 0], -vec[:, 1]
    r0, t0 = c * dr + s * dt, -s * dr + c * dt
    candidates = np.arctan2(np.abs(t0), np.abs(r0)) < math.radians(40)
    if exclude is not None:
        candidates &= ~np.asarray(exclude, dtype=bool)
    return _vanishing_point(seg, frame, candidates, 0, "near-horizontal", MIN_SUPPORT,
                            MAX_SPREAD, seed)


def _vector2(value) -> tuple[float, float]:
    v = np.asarray(value, dtype=np.float64)
    if v.shape != (2,) or not np.all(np.isfinite(v)):
        raise InputError(f"principal point: expected finite (col, row), got {np.shape(value)} "
                         f"{v.tolist()}")
    return float(v[0]), float(v[1])


def _homogeneous(vp) -> np.ndarray:
    p = vp.point if isinstance(vp, VanishingPoint) else np.asarray(vp, dtype=np.float64)
    if p.shape != (3,) or not np.all(np.isfinite(p)) or not np.any(p):
        raise InputError(f"vanishing point: expected a non-zero homogeneous (col, row, w), "
                         f"got {p.tolist()}")
    return p / np.linalg.norm(p)


def _direction(vp, frame: PixelFrame) -> np.ndarray:
    """Camera-frame unit direction of a VanishingPoint or a homogeneous pixel point."""
    if isinstance(vp, VanishingPoint):
        return vp.direction
    r, t, w = frame.matrix @ _homogeneous(vp)
    v = np.array([r, frame.d * w, t])
    return v / np.linalg.norm(v)


def angles_from_vanishing_point(vp, frame: PixelFrame) -> tuple[float, float]:
    """``(tilt, roll)`` of the camera whose verticals meet at ``vp`` (a VanishingPoint or
    homogeneous ``(col, row, w)``).

    The world's vertical in the camera frame is the third column of C41 (*Camera Angles*),
    ``V = (-cos α sin β, sin α, cos α cos β)``; with ``V_w >= 0``::

        α = atan2(V_v, √(V_u² + V_w²))        β = atan2(-V_u, V_w)

    A vanishing point at infinity gives α = 0. Raises DegenerateError at the principal
    point or level with it (looking straight up or down, or a roll of 90°).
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
    """``(pan, elevation)``: ε = -γ from the vanishing point of the façade's horizontals.

    Undoing roll and elevation, ``h = X(α)ᵀ Y(β)ᵀ C41 x1 = Z(γ) x1 = (cos γ, -sin γ, 0)``,
    so with ``h_1 >= 0``, ``ε = atan2(h_2, h_1)``; ``asin(h_3)`` is how far the horizontals
    miss the horizontal plane of the given angles (0 for consistent estimates).
    """
    v = _direction(vp, frame)
    h = rotation.x(number(tilt, "tilt")).T @ rotation.y(number(roll, "roll")).T @ v
    if h[0] < 0:
        h = -h
    if math.hypot(h[0], h[1]) < 1e-9:
        raise DegenerateError("the horizontal vanishing point is the world's vertical")
    return float(math.atan2(h[1], h[0])), float(math.asin(float(np.clip(h[2], -1.0, 1.0))))


def focal_from_vanishing_points(v1, v2, principal_point) -> float:
    """The focal length in pixels that makes the directions of two vanishing points
    orthogonal (VanishingPoints or homogeneous ``(col, row, w)``), for the principal point
    ``c = (cx, cy)``.

    The rays ``(r, d, t)`` of the points (module conventions) are orthogonal when
    ``r1 r2 + d² + t1 t2 = 0`` (the paper's *Angle between two Vectors* at 90°), so
    ``d² = -(v1 - c) · (v2 - c)`` (B. Caprile and V. Torre, "Using vanishing points for
    camera calibration", IJCV 4, 1990). Raises DegenerateError when a point is at
    infinity or ``d² <= 0``.
    """
    c = np.asarray(_vector2(principal_point), dtype=np.float64)
    p1, p2 = (_homogeneous(v) for v in (v1, v2))
    if min(abs(p1[2]), abs(p2[2])) < 1e-12:
        raise DegenerateError("a vanishing point at infinity gives no focal length")
    d2 = -float((p1[:2] / p1[2] - c) @ (p2[:2] / p2[2] - c))
    if not d2 > 0.0:
        raise DegenerateError(
            f"the vanishing points are not of orthogonal directions for any focal length: "
            f"-(v1 - c)·(v2 - c) = {d2:.6g} px², expected a positive value")
    return math.sqrt(d2)


def convergence(vp: VanishingPoint, segments) -> float:
    """How much the supporting segments of ``vp`` converge: the length-weighted RMS angle
    between them and their mean image direction (the best vanishing point at infinity)
    over their :attr:`~VanishingPoint.spread` about ``vp``. Parallel lines give about 1;
    lines meeting near the image far more."""
    seg = _check_segments(segments)[vp.inliers]
    if not len(seg) or not vp.spread > 0.0:
        return math.inf if len(seg) else math.nan
    d = seg[:, 2:] - seg[:, :2]
    theta, w = np.arctan2(d[:, 1], d[:, 0]), np.hypot(d[:, 0], d[:, 1])
    # segments have no sense: average the doubled angles
    mean = 0.5 * math.atan2(np.sum(w * np.sin(2 * theta)), np.sum(w * np.cos(2 * theta)))
    off = (theta - mean + math.pi / 2) % math.pi - math.pi / 2
    return float(math.sqrt(np.sum(w * off**2) / np.sum(w)) / vp.spread)


@dataclass(frozen=True)
class Estimate:
    """Angles found by :func:`estimate_angles`, radians (``tilt`` and ``roll`` as given when
    only the pan was estimated); ``horizontal_elevation`` is 0 when the two estimates agree.
    ``focal_px``: the focal length the angles refer to, the frame's unless
    ``focal_estimated``; ``focal_note`` says why the frame's was kept when an estimate was
    asked for."""

    tilt: float
    roll: float
    vertical: VanishingPoint | None
    detected: int
    focal_px: float
    pan: float | None = None
    horizontal: VanishingPoint | None = None
    horizontal_elevation: float | None = None
    focal_estimated: bool = False
    focal_note: str | None = None


def estimate_angles(pixels: np.ndarray, frame: PixelFrame, *, pan: bool = False,
                    tilt: float | None = None, roll: float | None = None,
                    focal: bool = False, lens: Lens | None = None,
                    detect_size: int = DETECT_SIZE, seed: int = 0) -> Estimate:
    """Tilt and roll (and with ``pan`` the pan) of the camera that took ``pixels``; with
    ``tilt`` and ``roll`` given (both, and ``pan``), only the pan is estimated, from the
    segments that do not support the vertical vanishing point. With ``focal`` (not with
    given angles) the focal length too, from the vertical and the horizontal vanishing
    point (:func:`estimate_focal`), ``frame.focal_px`` where they give none. With the
    camera's ``lens`` (``frame`` its :func:`lens_frame`) the segments are undistorted."""
    h, w = np.asarray(pixels).shape[:2]
    if (w, h) != (frame.width, frame.height):
        raise InputError(f"the image is {w} x {h} px but the frame is {frame.width} x "
                         f"{frame.height}")
    known = tilt is not None or roll is not None
    if known and (tilt is None or roll is None or not pan):
        raise InputError("known angles: give both tilt and roll, and estimate the pan")
    if focal and (known or lens is not None):
        raise InputError("the focal length is estimated only with the angles, without a lens")
    if lens is not None and frame != lens_frame(lens)[0]:
        raise InputError(f"the frame {frame} is not the lens's {lens_frame(lens)[0]}")
    seg = detect_segments(pixels, detect_size=detect_size)
    if lens is not None:
        seg = undistort_segments(seg, lens)
    vertical, note = None, None
    if known:
        tilt, roll = below_right_angle(tilt, "tilt"), number(roll, "roll")
    else:
        vertical = vertical_vanishing_point(seg, frame, seed=seed)
        tilt, roll = angles_from_vanishing_point(vertical, frame)
    if focal:
        found, note = estimate_focal(seg, frame, vertical, roll, seed=seed)
        if found is not None:  # the vanishing point again, in the frame of its focal length
            frame = dataclasses.replace(frame, focal_px=found)
            vertical = vertical_vanishing_point(seg, frame, seed=seed)
            tilt, roll = angles_from_vanishing_point(vertical, frame)
    focal_args = {"focal_px": frame.focal_px, "focal_estimated": focal and note is None,
                  "focal_note": note}
    if not pan:
        return Estimate(tilt, roll, vertical, len(seg), **focal_args)
    horizontal = horizontal_vanishing_point(
        seg, frame, roll=roll, exclude=None if vertical is None else vertical.inliers,
        seed=seed)
    eps, elevation = pan_from_vanishing_point(horizontal, frame, tilt, roll)
    return Estimate(tilt, roll, vertical, len(seg), pan=eps, horizontal=horizontal,
                    horizontal_elevation=elevation, **focal_args)


def estimate_focal(segments, frame: PixelFrame, vertical: VanishingPoint, roll: float, *,
                   seed: int = 0) -> tuple[float | None, str | None]:
    """``(focal_px, None)`` from the ``vertical`` vanishing point (found in ``frame``, with
    its ``roll``) and the horizontal one of the other segments, or ``(None, why not)``.

    Only when the horizontal vanishing point passes the consensus test of the vertical one,
    both line families converge (:func:`convergence` at least ``MIN_CONVERGENCE``: a
    vanishing point near infinity, a façade parallel to the sensor or a level camera, gives
    no focal length), and the focal length is within ``FOCAL_RANGE`` image diagonals.
    """
    seg = _check_segments(segments)
    try:
        horizontal = horizontal_vanishing_point(seg, frame, roll=roll,
                                                exclude=vertical.inliers, seed=seed)
    except DegenerateError as exc:
        return None, f"no horizontal vanishing point: {str(exc).split('; give the')[0]}"
    for kind, vp in (("vertical", vertical), ("horizontal", horizontal)):
        value = convergence(vp, seg)
        if not value >= MIN_CONVERGENCE:
            return None, (f"the {kind} lines are nearly parallel (convergence {value:.2f}, "
                          f"expected at least {MIN_CONVERGENCE:g})")
    try:
        f = focal_from_vanishing_points(vertical, horizontal, frame.principal_point)
    except DegenerateError as exc:
        return None, str(exc)
    diagonal = math.hypot(frame.width, frame.height)
    lo, hi = FOCAL_RANGE
    if not lo * diagonal <= f <= hi * diagonal:
        return None, (f"the vanishing points give a focal length of {f:.6g} px, outside "
                      f"{lo:g} to {hi:g} image diagonals ({lo * diagonal:.0f} to "
                      f"{hi * diagonal:.0f} px)")
    return f, None
