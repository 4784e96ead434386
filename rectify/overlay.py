"""The check picture: the source image with control points, residuals and output outline.

Conventions: image ``(col, row)``, pixel centres at integers, y down (OpenCV drawing uses
the same frame, here with 4 fractional bits). Residuals are ``observed - fitted`` in image
pixels, drawn from the fitted position to the observed one, exaggerated by a factor
written on the picture.
"""

from __future__ import annotations

import math
import os

import cv2
import numpy as np

from rectify.image.codecs import DEFAULT_MAX_PIXELS, image_size, read_image
from rectify.lens import Lens
from rectify.points import ControlPoints
from rectify.projective import ProjectiveMapping
from rectify.warp import OutputGrid, rectangle_ring

__all__ = ["overlay_pixels", "residual_exaggeration"]

_SHIFT = 4  # sub-pixel bits for cv2 drawing
_MAX_SIDE = 3000  # the picture is reduced to at most this many pixels on its long side

ENABLED = (40, 200, 40)  # BGR
DISABLED = (160, 160, 160)
RESIDUAL = (0, 0, 255)
OUTLINE = (255, 160, 0)


def residual_exaggeration(residuals: np.ndarray, diagonal: float) -> float:
    """A round factor (1, 2, 5 × 10^k) drawing the largest residual at ~5 % of ``diagonal``."""
    biggest = float(np.max(np.hypot(residuals[:, 0], residuals[:, 1]))) if len(residuals) else 0
    if biggest <= 0:
        return 1.0
    raw = 0.05 * diagonal / biggest
    k = 10 ** math.floor(math.log10(raw))
    return float(next((m * k for m in (5, 2, 1) if m * k <= raw), k))


def _pt(p: np.ndarray, s: float) -> tuple[int, int]:
    # pixel centre c in the full image is at (c + 0.5) / s - 0.5 in the reduced one
    q = (np.asarray(p, dtype=np.float64) + 0.5) / s - 0.5
    return int(round(q[0] * (1 << _SHIFT))), int(round(q[1] * (1 << _SHIFT)))


def overlay_pixels(image_path: str | os.PathLike, pts: ControlPoints, mapping: ProjectiveMapping,
                   grid: OutputGrid, *, ignore_exif: bool = False, valid_sign: float = 1.0,
                   max_pixels: int | None = DEFAULT_MAX_PIXELS, lens: Lens | None = None
                   ) -> tuple[np.ndarray, float]:
    """The check picture and the exaggeration used: the source as 8-bit BGR, reduced to at
    most 3000 pixels on its long side (by 8 at most), with the control points, their
    residuals and the outline of ``grid``; with a ``lens``, ``mapping`` maps onto ideal
    pixels and the lens distorts them."""
    probe = image_size(image_path, ignore_exif=ignore_exif)
    factor = 1
    while max(probe) / factor > _MAX_SIDE and factor < 8:
        factor *= 2
    img = read_image(image_path, ignore_exif=ignore_exif, reduce=factor, max_pixels=max_pixels)
    canvas = _to_bgr8(img.pixels)
    s = float(img.scale)
    thick = max(1, round(max(canvas.shape[:2]) / 800))
    _draw_outline(canvas, mapping.matrix, grid, valid_sign, s, thick, lens)
    fitted = mapping(pts.object)
    fitted = fitted if lens is None else lens.distort_within(fitted)
    scale = _draw_points(canvas, pts, fitted, mapping.rms, s, thick,
                         math.hypot(*img.pixels.shape[:2]) * s)
    return canvas, scale


def _draw_outline(canvas: np.ndarray, H: np.ndarray, grid: OutputGrid, valid_sign: float,
                  s: float, thick: int, lens: Lens | None) -> None:
    """The grid's outline, its edges sampled so that a cut at the horizon stays visible."""
    hom = rectangle_ring(*grid.extent, 200) @ H[:, :2].T + H[:, 2]
    ok = hom[:, 2] * valid_sign > 0
    img_ring = hom[:, :2] / np.where(ok, hom[:, 2], 1.0)[:, None]
    img_ring = img_ring if lens is None else lens.distort_within(img_ring)
    ok &= np.all(np.isfinite(img_ring), axis=1)
    poly = [_pt(p, s) for p, good in zip(img_ring, ok) if good and np.all(np.abs(p) < 1e7)]
    if len(poly) > 1:
        cv2.polylines(canvas, [np.array(poly, dtype=np.int32)], True, OUTLINE, thick,
                      cv2.LINE_AA, _SHIFT)


def _draw_points(canvas: np.ndarray, pts: ControlPoints, fitted: np.ndarray, rms: float,
                 s: float, thick: int, diagonal: float) -> float:
    """The points, their names and residuals, and the legend; returns the exaggeration."""
    residuals = pts.image - fitted
    finite = np.all(np.isfinite(residuals), axis=1)
    scale = residual_exaggeration(residuals[pts.enabled & finite], diagonal)
    radius = max(3, 2 * thick + 2) << _SHIFT
    font = 0.4 + max(canvas.shape[:2]) / 2500
    for name, obs, fit, on, good in zip(pts.names, pts.image, fitted, pts.enabled, finite):
        colour = ENABLED if on else DISABLED
        cv2.circle(canvas, _pt(obs, s), radius, colour, thick, cv2.LINE_AA, _SHIFT)
        if good:
            tip = fit + scale * (obs - fit)
            cv2.arrowedLine(canvas, _pt(fit, s), _pt(tip, s), RESIDUAL, thick, cv2.LINE_AA,
                            _SHIFT, 0.2)
        label = (np.asarray(obs) + 0.5) / s - 0.5 + radius / (1 << _SHIFT) + 2
        cv2.putText(canvas, name, (int(label[0]), int(label[1])), cv2.FONT_HERSHEY_SIMPLEX,
                    font, colour, thick, cv2.LINE_AA)
    text = f"residuals x{scale:g}   rms {rms:.3g} px"
    for colour, width in (((0, 0, 0), thick + 2), ((255, 255, 255), thick)):
        cv2.putText(canvas, text, (10, int(30 * font + 10)), cv2.FONT_HERSHEY_SIMPLEX, font,
                    colour, width, cv2.LINE_AA)
    return scale


def _to_bgr8(pixels: np.ndarray) -> np.ndarray:
    p = pixels
    if p.dtype == np.uint16:
        p = (p >> 8).astype(np.uint8)
    elif p.dtype != np.uint8:
        finite = p[np.isfinite(p)]
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        p = np.clip((p - lo) / max(hi - lo, 1e-12) * 255, 0, 255).astype(np.uint8)
    if p.ndim == 2:
        return cv2.cvtColor(p, cv2.COLOR_GRAY2BGR)
    if p.shape[2] == 4:
        return cv2.cvtColor(p, cv2.COLOR_BGRA2BGR)
    return np.ascontiguousarray(p)
