"""Generate the shipped samples: synthetic photographs whose true mapping is known exactly.

Run ``python samples/make_samples.py [--out DIR] [--jobs N]`` (default: the folder of this
script, one process). The output is deterministic: every random choice comes from a
``numpy.random.default_rng`` with a fixed seed, each sample has its own generators, and
every file is encoded with fixed settings, so the same numpy and OpenCV produce the same
bytes on every run, with any number of jobs.

Files
-----
``facade.jpg``, ``facade.csv``, ``facade_truth.json``
    A row of town houses photographed obliquely from the left front; eight control points
    on the middle façade (corners of window and door openings), object in metres.
``map_scan.jpg``, ``map.csv``, ``map.points``, ``map_truth.json``
    A map sheet in ETRS89 / UTM zone 32N (EPSG:25832) photographed on a copy stand with a
    little perspective and rotation; nine ground control points at grid intersections, one
    of them a blunder and disabled. ``map.csv`` and the QGIS Georeferencer file
    ``map.points`` hold the same points, names ``P1`` to ``P9`` in both (the ``.points``
    format has no names and numbers its rows so), and the same ``#CRS:`` WKT.
``text.png``, ``text.csv``, ``text_truth.json``
    scikit-image's ``data.text()`` with the four corners of scikit-image's gallery example
    "Using geometric transformations".
``facade_up.jpg``, ``facade_up_truth.json``
    A tall façade photographed from the street looking up (elevation α = 20°, roll
    β = 1.5°, focal length 1300 px, also in the JPEG's EXIF): converging verticals.

Conventions (those of the package)
----------------------------------
- Image coordinates ``(col, row)``: x right, y down, pixel centres at integers, origin at
  the centre of the top-left pixel.
- Object coordinates: x right or east, y up or north. World frame: X east, Y north, Z up.
- Homographies run object → image, ``[col, row, 1]ᵀ ∝ H [x, y, 1]ᵀ``, and are stored with
  ``H[2][2] = 1``.
- The camera is the paper's (:mod:`rectify.camera`): ``u = C41 (X - a)`` with
  ``C41 = Y(β) X(α) Z(γ)``, axes u right, v along the optical axis, w up; viewplane
  ``r = d u / v``, ``t = d w / v`` with ``d`` the focal length in pixels, and pixels
  ``col = cx + r``, ``row = cy - t`` (:class:`rectify.camera.PixelFrame`, principal point
  ``(cx, cy)`` at the image centre). Cameras aimed at a point are
  ``Camera.look_at(position, viewpoint, roll)`` with ``d`` replaced by the focal length.

How the truth is constructed
----------------------------
A scene is a set of textured planes. A plane with world origin ``o`` and unit axes
``e_x``, ``e_y`` carries plane coordinates ``(x, y)`` at the world point
``X = o + x e_x + y e_y``. Substituting into the camera gives its homography::

    H_raw = [[d, cx,  0],      [C e_x | C e_y | C (o - a)]
             [0, cy, -d],   @
             [0,  1,  0]]

whose third row yields the depth ``v`` of the plane point; ``H = H_raw / H_raw[2][2]``.
Every homography is checked against ``PixelFrame.to_pixels(Camera.project(X))`` on a grid
of plane points before it is used (to 1e-6 px).

Each plane's texture is drawn in plane coordinates with texel size ``s`` and texel
``(i, j)`` centred at ``(x0 + (j + ½) s, y1 - (i + ½) s)`` (the package's output-raster
convention, extent ``(x0, y0, x1, y1)``). Axis-aligned rectangles (all control-point
features, window and door openings, map grid lines) are drawn with their exact area
coverage per texel, masonry joints with the exact coverage of periodic bands; curves and
lettering with OpenCV's anti-aliased drawing. The texture is premultiplied RGBA and
low-pass filtered (Gaussian, σ = 0.6 texel) against aliasing where it is minified.

Rendering: the image is rendered ``k = 2`` times supersampled, the supersampled pixel
``(c', r')`` being ``(k c + (k - 1)/2, k r + (k - 1)/2)`` of the image pixel ``(c, r)``,
through ``cv2.warpPerspective`` with the inverse map ``(S H_raw G)⁻¹`` (``S`` the
supersampling, ``G`` texel → plane) and bilinear interpolation; pixels whose ray meets the
plane behind the camera are masked. Planes are composited back to front over a sky or
table background, then ``cv2.resize(..., INTER_AREA)`` averages each k × k block into one
pixel centred exactly on ``(c, r)``. Vignetting and a little sensor noise follow; JPEGs
are written at quality 88.

Control points: the true image position of each feature is ``H`` applied to its object
coordinates; the written position adds seeded Gaussian noise, σ = 0.3 px per coordinate,
and is rounded to 0.001 px. The truth files hold the noise-free positions, the noise and
the homography.

- ``facade``: façade coordinates (x right, y up, metres) on the world plane ``Y = 0``:
  ``(X, Y, Z) = (x, 0, y)``; the middle façade spans x 0–12 m, y 0–9 m. Camera at
  ``(-2, -15, 2.4)`` aimed at ``(6, 0, 4.5)``, roll 0, focal length 1500 px, 1600 × 1200.
- ``map_scan``: map coordinates (easting, northing, metres) on the world plane ``Z = 0``:
  ``(X, Y, Z) = (E, N, 0)``, the sheet modelled at ground scale (at 1:10 000 the camera
  4200 m above it stands 42 cm above the paper). Camera at
  ``(501470, 5400520, 4200)`` aimed at the sheet centre ``(501500, 5401000, 0)``, roll
  0.02 rad, focal length 1250 px, 1400 × 1000.
- ``text``: object ``x`` = output column, ``y`` = −output row of scikit-image's 300 × 50
  result, so that ``--extent -0.5,-49.5,299.5,0.5 --resolution 1`` puts the centre of
  output pixel ``(i, j)`` at ``(j, -i)``, the point scikit-image's ``warp`` samples for
  its output pixel ``(i, j)``.
- ``facade_up``: façade coordinates on ``Y = 0`` as for ``facade`` (x 0–10 m, y 0–18 m).
  ``Camera((5, -15, 1.6), alpha=20°, beta=1.5°, gamma=0, d=1300)``, 1200 × 1600 (portrait);
  EXIF FocalLength 26 mm with FocalPlaneXResolution 500 px/cm gives exactly 1300 px;
  FocalLengthIn35mmFilm is 28 (a SHORT, so rounded: 1294 px by the 43.27 mm diagonal).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import struct
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import cv2
import numpy as np
from skimage import data
from skimage.measure import find_contours

from rectify.camera import DIAGONAL_35MM, Camera, PixelFrame
from rectify.points import ControlPoints, write

FOLDER = Path(__file__).resolve().parent
SUPERSAMPLING = 2
JPEG_QUALITY = 88
NOISE_SIGMA_PX = 0.3
ROUND_PX = 3  # decimals of the written image coordinates
TEXTURE_BLUR_TEXELS = 0.6

SEED_FACADE = 101  # textures, clouds, sensor noise
SEED_MAP = 202
SEED_FACADE_UP = 303
SEED_FACADE_POINTS = 111  # control-point noise
SEED_MAP_POINTS = 222

ETRS89_UTM32N_WKT = (
    'PROJCRS["ETRS89 / UTM zone 32N",'
    'BASEGEOGCRS["ETRS89",'
    'DATUM["European Terrestrial Reference System 1989",'
    'ELLIPSOID["GRS 1980",6378137,298.257222101,LENGTHUNIT["metre",1]]],'
    'PRIMEM["Greenwich",0,ANGLEUNIT["degree",0.0174532925199433]],'
    'ID["EPSG",4258]],'
    'CONVERSION["UTM zone 32N",'
    'METHOD["Transverse Mercator",ID["EPSG",9807]],'
    'PARAMETER["Latitude of natural origin",0,'
    'ANGLEUNIT["degree",0.0174532925199433],ID["EPSG",8801]],'
    'PARAMETER["Longitude of natural origin",9,'
    'ANGLEUNIT["degree",0.0174532925199433],ID["EPSG",8802]],'
    'PARAMETER["Scale factor at natural origin",0.9996,SCALEUNIT["unity",1],ID["EPSG",8805]],'
    'PARAMETER["False easting",500000,LENGTHUNIT["metre",1],ID["EPSG",8806]],'
    'PARAMETER["False northing",0,LENGTHUNIT["metre",1],ID["EPSG",8807]]],'
    "CS[Cartesian,2],"
    'AXIS["easting (E)",east,ORDER[1],LENGTHUNIT["metre",1]],'
    'AXIS["northing (N)",north,ORDER[2],LENGTHUNIT["metre",1]],'
    'ID["EPSG",25832]]'
)
"""WKT2 (ISO 19162:2019) of ETRS89 / UTM zone 32N, EPSG:25832."""

Colour = tuple[float, float, float]


# --------------------------------------------------------------------------- geometry


def make_camera(position, viewpoint, roll: float, focal_px: float) -> Camera:
    """The paper's look-at camera with its viewplane at the focal length (in pixels)."""
    aimed = Camera.look_at(position, viewpoint, roll)
    return Camera(aimed.position, aimed.alpha, aimed.beta, aimed.gamma, focal_px)


def plane_homography(camera: Camera, frame: PixelFrame, origin, ex, ey,
                     near=(0.0, 0.0), span: float = 20.0) -> np.ndarray:
    """``H_raw``, plane ``(x, y)`` → pixels, third row the depth v (module docstring).

    Checked on a grid of plane points within ``span`` of ``near``."""
    if camera.d != frame.focal_px:
        raise ValueError("the camera's d must be the frame's focal length in pixels")
    C = camera.matrix
    o, ex, ey = (np.asarray(v, dtype=np.float64) for v in (origin, ex, ey))
    A = np.column_stack([C @ ex, C @ ey, C @ (o - np.asarray(camera.position))])
    cx, cy = frame.principal_point
    d = frame.focal_px
    raw = np.array([[d, cx, 0.0], [0.0, cy, -d], [0.0, 1.0, 0.0]]) @ A
    # Check against the paper's projection on a grid of plane points in front of the camera.
    grid = np.linspace(-span, span, 9)
    gx, gy = np.meshgrid(near[0] + grid, near[1] + grid)
    plane = np.column_stack([gx.ravel(), gy.ravel()])
    world = o + plane[:, :1] * ex + plane[:, 1:] * ey
    expected = frame.to_pixels(camera.project(world))
    front = np.isfinite(expected[:, 0])
    got = apply_homography(raw, plane)
    if not front.any() or np.abs(got[front] - expected[front]).max() > 1e-6:
        raise RuntimeError("plane homography disagrees with Camera.project")
    return raw


def normalized(H: np.ndarray) -> np.ndarray:
    return H / H[2, 2]


def apply_homography(H: np.ndarray, xy) -> np.ndarray:
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    p = np.column_stack([xy, np.ones(len(xy))]) @ H.T
    return p[:, :2] / p[:, 2:3]


# --------------------------------------------------------------------------- textures


def smooth_noise(rng: np.random.Generator, shape: tuple[int, int], feature: float) -> np.ndarray:
    """Band-limited noise of unit standard deviation with features of ``feature`` texels."""
    h, w = shape
    gh, gw = max(2, int(h / feature) + 3), max(2, int(w / feature) + 3)
    small = rng.standard_normal((gh, gw)).astype(np.float32)
    big = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    big /= max(float(big[::7, ::7].std()), 1e-6)
    return big


def _coverage(a: float, b: float, n: int) -> tuple[int, np.ndarray]:
    """Coverage of the texels ``0 .. n-1`` (texel j spans [j - ½, j + ½]) by [a, b]."""
    j0 = max(int(math.floor(a + 0.5)), 0)
    j1 = min(int(math.ceil(b + 0.5)), n)
    if j1 <= j0:
        return 0, np.zeros(0, dtype=np.float32)
    j = np.arange(j0, j1, dtype=np.float64)
    w = np.clip(np.minimum(b, j + 0.5) - np.maximum(a, j - 0.5), 0.0, 1.0)
    return j0, w.astype(np.float32)


def _band_integral(x: np.ndarray, period: float, width: float) -> np.ndarray:
    """∫₀ˣ of the indicator of the bands [k·period, k·period + width], k integer."""
    return np.floor(x / period) * width + np.clip(np.mod(x, period), 0.0, width)


def _blend(region: np.ndarray, cover: np.ndarray, colour: np.ndarray) -> None:
    """Premultiplied "over" of an opaque colour with coverage ``cover``, in place."""
    if region.size:
        region[:] = np.rint(region * (1.0 - cover) + colour * cover).astype(np.uint8)


def _paint(region: np.ndarray, wy: np.ndarray, wx: np.ndarray, colour: np.ndarray) -> None:
    """Paint an opaque RGB colour (one, or one per texel) with the separable coverage
    ``wy ⊗ wx``: fully covered texels take it, the rim is blended."""
    rows, cols = np.flatnonzero(wy == 1.0), np.flatnonzero(wx == 1.0)
    per_texel = colour.ndim == 3
    rgba = np.concatenate([colour, np.full(colour.shape[:-1] + (1,), 255.0, np.float32)], -1)
    if not (rows.size and cols.size):
        _blend(region, (wy[:, None] * wx[None, :])[..., None], rgba)
        return
    ra, rb, ca, cb = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    region[ra:rb, ca:cb] = np.rint(rgba[ra:rb, ca:cb] if per_texel else rgba).astype(np.uint8)
    for rs, cs in ((slice(0, ra), slice(None)), (slice(rb, None), slice(None)),
                   (slice(ra, rb), slice(0, ca)), (slice(ra, rb), slice(cb, None))):
        part = rgba[rs, cs] if per_texel else rgba
        _blend(region[rs, cs], (wy[rs, None] * wx[None, cs])[..., None], part)


class Canvas:
    """A premultiplied RGBA texture of a plane, drawn in plane coordinates.

    ``extent = (x0, y0, x1, y1)`` bounds the texel edges; texel ``(i, j)`` is centred at
    ``(x0 + (j + ½) res, y1 - (i + ½) res)``.
    """

    def __init__(self, extent: Sequence[float], res: float):
        self.extent = tuple(float(v) for v in extent)
        self.res = float(res)
        x0, y0, x1, y1 = self.extent
        self.width = int(round((x1 - x0) / res))
        self.height = int(round((y1 - y0) / res))
        self.rgba = np.zeros((self.height, self.width, 4), dtype=np.uint8)

    @property
    def object_from_texel(self) -> np.ndarray:
        x0, _, _, y1 = self.extent
        r = self.res
        return np.array([[r, 0.0, x0 + 0.5 * r], [0.0, -r, y1 - 0.5 * r], [0.0, 0.0, 1.0]])

    def texel(self, xy) -> np.ndarray:
        """Texel coordinates ``(col, row)`` of plane points, (N, 2)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        x0, _, _, y1 = self.extent
        return np.column_stack([(xy[:, 0] - x0) / self.res - 0.5, (y1 - xy[:, 1]) / self.res - 0.5])

    def _fixed(self, xy) -> np.ndarray:
        return np.round(self.texel(xy) * 16.0).astype(np.int32)  # shift = 4 bits

    def rect(self, x0, y0, x1, y1, rgb: Colour, opacity: float = 1.0,
             rgb_top: Colour | None = None, opacity_top: float | None = None) -> None:
        """Paint the rectangle ``[x0, x1] × [y0, y1]`` with its exact area coverage.

        Colour and opacity run linearly from the bottom edge (``rgb``, ``opacity``) to the
        top edge (``rgb_top``, ``opacity_top``) when those are given.
        """
        c0, c1 = self.texel([[x0, y1], [x1, y0]])
        j0, wx = _coverage(c0[0], c1[0], self.width)
        i0, wy = _coverage(c0[1], c1[1], self.height)
        if not wx.size or not wy.size:
            return
        region = self.rgba[i0 : i0 + wy.size, j0 : j0 + wx.size]
        if rgb_top is None and opacity_top is None and opacity == 1.0:
            _paint(region, wy, wx, np.array(rgb, np.float32))
            return
        rows = np.arange(i0, i0 + wy.size, dtype=np.float64)
        y = self.extent[3] - (rows + 0.5) * self.res
        f = np.clip((y - y0) / (y1 - y0), 0.0, 1.0)[:, None]  # 0 at the bottom, 1 at the top
        base = np.array([*rgb, 255.0])
        top = base if rgb_top is None else np.array([*rgb_top, 255.0])
        colour = (base * (1.0 - f) + top * f).astype(np.float32)[:, None, :]
        o_top = opacity if opacity_top is None else opacity_top
        alpha = (opacity * (1.0 - f) + o_top * f).astype(np.float32)
        _blend(region, (wy[:, None] * wx[None, :] * alpha)[..., None], colour)

    def shade(self, x0, y0, x1, y1, bottom: float, top: float) -> None:
        """Darken a rectangle of opaque surface by a fraction running from bottom to top."""
        self.rect(x0, y0, x1, y1, (0, 0, 0), bottom, opacity_top=top)

    def masonry(self, x0, y0, x1, y1, unit_w: float, course_h: float, joint: float,
                rgb: Colour, joint_rgb: Colour, rng: np.random.Generator,
                tone: float = 0.05, course_shade: float = 0.0) -> None:
        """Blocks in running bond with mortar joints of exact coverage and per-block tones;
        ``course_shade`` darkens each course towards its top (overlapping roof tiles)."""
        c0, c1 = self.texel([[x0, y1], [x1, y0]])
        j0, wx = _coverage(c0[0], c1[0], self.width)
        i0, wy = _coverage(c0[1], c1[1], self.height)
        if not wx.size or not wy.size:
            return
        r = self.res
        xs = (self.extent[0] + (np.arange(j0, j0 + wx.size) + 0.5) * r - x0).astype(np.float32)
        ys = self.extent[3] - (np.arange(i0, i0 + wy.size) + 0.5) * r - y0
        half = joint / 2
        # horizontal joints: bands centred on the course lines, coverage of each texel row
        hcov = (_band_integral(ys + r / 2 + half, course_h, joint)
                - _band_integral(ys - r / 2 + half, course_h, joint)) / r
        course = np.floor(ys / course_h).astype(np.int64)
        shift = np.where(course % 2 == 0, 0.0, unit_w / 2).astype(np.float32)[:, None]
        xx = xs[None, :] + shift
        vcov = (_band_integral(xx + r / 2 + half, unit_w, joint)
                - _band_integral(xx - r / 2 + half, unit_w, joint)) / r
        block = np.floor(xx / unit_w).astype(np.int64)
        n_courses = int(course.max() - course.min() + 1)
        n_blocks = int(block.max() - block.min() + 1)
        tones = 1.0 + tone * rng.standard_normal((n_courses, n_blocks))
        t = tones[course[:, None] - course.min(), block - block.min()].astype(np.float32)
        mortar = 1.0 - (1.0 - np.clip(hcov, 0, 1)[:, None]) * (1.0 - np.clip(vcov, 0, 1))
        mortar = mortar.astype(np.float32)
        if course_shade:
            t *= (1.0 - course_shade * (ys / course_h - np.floor(ys / course_h)))[:, None]
        t *= 1.0 - mortar
        colour = t[..., None] * np.array(rgb, np.float32)
        colour += mortar[..., None] * np.array(joint_rgb, np.float32)
        _paint(self.rgba[i0 : i0 + wy.size, j0 : j0 + wx.size], wy, wx, np.clip(colour, 0, 255))

    def polygon(self, xy, rgb: Colour) -> None:
        cv2.fillPoly(self.rgba, [self._fixed(xy)], (*rgb, 255), cv2.LINE_AA, 4)

    def polyline(self, xy, rgb: Colour, width: float, closed: bool = False) -> None:
        thickness = max(1, int(round(width / self.res)))
        cv2.polylines(self.rgba, [self._fixed(xy)], closed, (*rgb, 255), thickness,
                      cv2.LINE_AA, 4)

    def circle(self, x, y, radius: float, rgb: Colour) -> None:
        (cx, cy), = self._fixed([[x, y]])
        cv2.circle(self.rgba, (int(cx), int(cy)), int(round(radius / self.res * 16)),
                   (*rgb, 255), -1, cv2.LINE_AA, 4)

    def text(self, s: str, x, y, height: float, rgb: Colour, weight: float = 0.12,
             anchor: str = "centre", font: int = cv2.FONT_HERSHEY_DUPLEX,
             halo: Colour | None = None) -> None:
        """Letters ``height`` tall (capital height) anchored at ``(x, y)``: "centre",
        "left" or "right" of the text's vertical middle."""
        px = height / self.res
        thick = max(1, int(round(px * weight)))
        (_, h1), _ = cv2.getTextSize(s, font, 1.0, thick)
        scale = px / h1
        (tw, th), _ = cv2.getTextSize(s, font, scale, thick)
        (cx, cy), = self.texel([[x, y]])
        dx = {"centre": -tw / 2, "left": 0.0, "right": -tw}[anchor]
        org = (int(round(cx + dx)), int(round(cy + th / 2)))
        if halo is not None:
            cv2.putText(self.rgba, s, org, font, scale, (*halo, 255), thick * 3, cv2.LINE_AA)
        cv2.putText(self.rgba, s, org, font, scale, (*rgb, 255), thick, cv2.LINE_AA)

    def grain(self, rng: np.random.Generator, amplitude: float, features: Sequence[float]) -> None:
        """Multiply the colour by ``1 + amplitude · noise`` (noise summed over feature sizes,
        in plane units, weighted by ``amplitude`` for the first and half of it for the
        others), keeping the premultiplied colour within its alpha."""
        factor = np.ones((self.height, self.width), np.float32)
        for i, size in enumerate(features):
            weight = amplitude if i == 0 else amplitude / 2
            factor += weight * smooth_noise(rng, factor.shape, size / self.res)
        channels = cv2.split(self.rgba)
        alpha = channels[3]
        scaled = [cv2.min(cv2.multiply(ch, factor, dtype=cv2.CV_8U), alpha) for ch in channels[:3]]
        self.rgba = cv2.merge([*scaled, alpha])

    def finish(self) -> None:
        """Low-pass the texture against aliasing where the rendering minifies it."""
        cv2.GaussianBlur(self.rgba, (0, 0), TEXTURE_BLUR_TEXELS, dst=self.rgba)


# --------------------------------------------------------------------------- rendering


def supersampling_matrix(k: int) -> np.ndarray:
    """Image pixel → supersampled pixel: ``c' = k c + (k - 1)/2`` (centres stay centres)."""
    return np.array([[k, 0.0, (k - 1) / 2], [0.0, k, (k - 1) / 2], [0.0, 0.0, 1.0]])


def render(size: tuple[int, int], background: np.ndarray,
           layers: Sequence[tuple[Canvas, np.ndarray]], k: int = SUPERSAMPLING) -> np.ndarray:
    """Composite planes (back to front) over a supersampled float32 RGB background, then
    average each k × k block; float32 RGB."""
    w, h = size
    W, H = k * w, k * h
    S = supersampling_matrix(k)
    out = list(cv2.split(background.astype(np.float32)))
    for canvas, raw in layers:
        M = S @ raw @ canvas.object_from_texel  # texel -> supersampled pixel
        th, tw = canvas.height, canvas.width
        corners = np.array([[-0.5, -0.5, 1], [tw - 0.5, -0.5, 1], [tw - 0.5, th - 0.5, 1],
                            [-0.5, th - 0.5, 1]]) @ M.T
        in_front = bool((corners[:, 2] > 0).all())
        if in_front:  # the texture's image is the quadrilateral of its corners
            xy = corners[:, :2] / corners[:, 2:]
            x0, y0 = np.clip(np.floor(xy.min(axis=0)).astype(int) - 2, 0, [W, H])
            x1, y1 = np.clip(np.ceil(xy.max(axis=0)).astype(int) + 3, 0, [W, H])
        else:
            x0, y0, x1, y1 = 0, 0, W, H
        if x1 <= x0 or y1 <= y0:
            continue
        shift = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
        inverse = np.linalg.inv(shift @ M)
        warped = cv2.warpPerspective(
            canvas.rgba, inverse, (int(x1 - x0), int(y1 - y0)),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0, 0),
        )
        if not in_front:
            # The third homogeneous coordinate is 1/v: positive where the plane is in front.
            m = inverse[2]
            cols = np.arange(x1 - x0, dtype=np.float64)[None, :]
            rows = np.arange(y1 - y0, dtype=np.float64)[:, None]
            warped[(m[0] * cols + m[1] * rows + m[2]) <= 0] = 0
        channels = cv2.split(warped)
        keep = cv2.subtract(255, channels[3])  # 255 (1 - alpha)
        for i in range(3):
            region = out[i][y0:y1, x0:x1]
            kept = cv2.multiply(region, keep, scale=1 / 255, dtype=cv2.CV_32F)
            region[:] = cv2.add(kept, channels[i], dtype=cv2.CV_32F)
    return cv2.resize(cv2.merge(out), (w, h), interpolation=cv2.INTER_AREA)


def ray_elevation(camera: Camera, frame: PixelFrame) -> np.ndarray:
    """Elevation angle (radians) of the ray through each pixel."""
    cx, cy = frame.principal_point
    c = np.arange(frame.width, dtype=np.float32)[None, :] - cx
    t = cy - np.arange(frame.height, dtype=np.float32)[:, None]
    C = camera.matrix.astype(np.float32)
    # world direction = Cᵀ (r, d, t), r = col - cx, t = cy - row
    dirs = [C[0, i] * c + C[1, i] * frame.focal_px + C[2, i] * t for i in range(3)]
    return np.arctan2(dirs[2], np.hypot(dirs[0], dirs[1]))


def sky(camera: Camera, frame: PixelFrame, rng: np.random.Generator, k: int) -> np.ndarray:
    """A sky, blue with the ray elevation and with soft clouds, supersampled by ``k``."""
    f = np.clip(ray_elevation(camera, frame) / math.radians(45.0), 0.0, 1.0)[..., None]
    horizon = np.array([206, 222, 236], np.float32)
    zenith = np.array([92, 146, 212], np.float32)
    out = horizon * (1 - f) + zenith * f
    small = (frame.height // 8, frame.width // 8)
    clouds = smooth_noise(rng, small, 18) + 0.5 * smooth_noise(rng, small, 6)
    clouds = np.clip((clouds - 0.6) / 1.4, 0.0, 1.0) ** 1.5
    clouds = cv2.resize(clouds, (frame.width, frame.height), interpolation=cv2.INTER_CUBIC)
    clouds = np.clip(clouds, 0.0, 1.0)[..., None] * 0.8
    out = out * (1 - clouds) + np.array([246, 247, 250], np.float32) * clouds
    return cv2.resize(out, (k * frame.width, k * frame.height), interpolation=cv2.INTER_LINEAR)


def finish_photo(img: np.ndarray, rng: np.random.Generator, vignette: float = 0.22,
                 noise: float = 1.2) -> np.ndarray:
    """Vignetting, sensor noise, 8 bits."""
    h, w = img.shape[:2]
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    rr = ((x - (w - 1) / 2) ** 2 + (y - (h - 1) / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
    img = img * (1.0 - vignette * rr)[..., None]
    img = img + noise * rng.standard_normal(img.shape).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def encode_jpeg(rgb: np.ndarray, exif: bytes | None = None) -> bytes:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY, cv2.IMWRITE_JPEG_OPTIMIZE, 1])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    data = buf.tobytes()
    if exif is not None:
        data = data[:2] + exif + data[2:]  # APP1 right after SOI
    return data


# --------------------------------------------------------------------------- EXIF


_ASCII, _SHORT, _LONG, _RATIONAL, _UNDEFINED = 2, 3, 4, 5, 7


def _tiff_ifd(entries: list[tuple[int, int, int, bytes]], offset: int) -> bytes:
    """One little-endian IFD at ``offset`` in the TIFF structure, with its value area."""
    data_offset = offset + 2 + 12 * len(entries) + 4
    table, data = [struct.pack("<H", len(entries))], b""
    for tag, typ, count, payload in sorted(entries):
        if len(payload) <= 4:
            value = payload.ljust(4, b"\0")
        else:
            value = struct.pack("<I", data_offset + len(data))
            data += payload + b"\0" * (len(payload) % 2)
        table.append(struct.pack("<HHI", tag, typ, count) + value)
    return b"".join(table) + struct.pack("<I", 0) + data


def exif_app1(width: int, height: int, focal_mm: int, focal_plane_px_per_cm: int,
              focal_35mm: int) -> bytes:
    """A JPEG APP1 Exif segment: IFD0 (Make, Model, Orientation 1, resolution, Exif
    pointer) and an Exif IFD with FocalLength (0x920A), PixelX/YDimension, FocalPlaneX/Y
    Resolution (0xA20E/F) in pixels per centimetre (0xA210 = 3) and FocalLengthIn35mmFilm
    (0xA405)."""
    def ascii_(s: str) -> tuple[int, int, bytes]:
        b = s.encode("ascii") + b"\0"
        return _ASCII, len(b), b

    def short(v: int) -> tuple[int, int, bytes]:
        return _SHORT, 1, struct.pack("<H", v)

    def long_(v: int) -> tuple[int, int, bytes]:
        return _LONG, 1, struct.pack("<I", v)

    def rational(n: int, d: int = 1) -> tuple[int, int, bytes]:
        return _RATIONAL, 1, struct.pack("<II", n, d)

    def ifd0(exif_offset: int) -> list:
        return [
            (0x010F, *ascii_("rectify")),
            (0x0110, *ascii_("make_samples.py")),
            (0x0112, *short(1)),
            (0x011A, *rational(72)),
            (0x011B, *rational(72)),
            (0x0128, *short(2)),
            (0x8769, *long_(exif_offset)),
        ]

    sub = [
        (0x9000, _UNDEFINED, 4, b"0232"),
        (0x920A, *rational(focal_mm)),
        (0xA001, *short(1)),
        (0xA002, *long_(width)),
        (0xA003, *long_(height)),
        (0xA20E, *rational(focal_plane_px_per_cm)),
        (0xA20F, *rational(focal_plane_px_per_cm)),
        (0xA210, *short(3)),
        (0xA405, *short(focal_35mm)),
    ]
    first = _tiff_ifd(ifd0(0), 8)
    exif_offset = 8 + len(first)
    tiff = b"II*\0" + struct.pack("<I", 8) + _tiff_ifd(ifd0(exif_offset), 8)
    tiff += _tiff_ifd(sub, exif_offset)
    payload = b"Exif\0\0" + tiff
    return b"\xff\xe1" + struct.pack(">H", len(payload) + 2) + payload


# --------------------------------------------------------------------------- control points


def observe(H: np.ndarray, obj, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """True image positions of object points and noisy, rounded observations of them."""
    true = apply_homography(H, obj)
    noisy = true + rng.normal(0.0, NOISE_SIGMA_PX, true.shape)
    return true, np.round(noisy, ROUND_PX)


def point_records(names, descriptions, obj, true, observed, enabled=None) -> list[dict]:
    enabled = [True] * len(names) if enabled is None else enabled
    return [
        {
            "name": n,
            "description": d,
            "object": [float(v) for v in o],
            "image_true": [float(v) for v in t],
            "image_observed": [float(v) for v in m],
            "enabled": bool(e),
        }
        for n, d, o, t, m, e in zip(names, descriptions, obj, true, observed, enabled)
    ]


def camera_record(camera: Camera, frame: PixelFrame, viewpoint=None) -> dict:
    record = {
        "position": list(camera.position),
        "alpha_rad": camera.alpha,
        "beta_rad": camera.beta,
        "gamma_rad": camera.gamma,
        "alpha_deg": round(math.degrees(camera.alpha), 12),
        "beta_deg": round(math.degrees(camera.beta), 12),
        "gamma_deg": round(math.degrees(camera.gamma), 12),
        "focal_px": frame.focal_px,
        "principal_point": list(frame.principal_point),
        "matrix_C41": camera.matrix.tolist(),
    }
    if viewpoint is not None:
        record["aimed_at"] = [float(v) for v in viewpoint]
    return record


_NUMBER_LIST = re.compile(r"\[\s*(-?[0-9][0-9.eE+-]*(?:,\s*-?[0-9][0-9.eE+-]*)*)\s*\]")


def write_json(path: Path, doc: dict) -> None:
    """Indented JSON with each innermost list of numbers on one line."""
    text = json.dumps(doc, indent=2, ensure_ascii=False)
    text = _NUMBER_LIST.sub(lambda m: "[" + re.sub(r",\s*", ", ", m.group(1)) + "]", text)
    path.write_text(text + "\n", encoding="utf-8")


# --------------------------------------------------------------------------- street scenes

PLASTER = (226, 204, 160)
STONE = (204, 196, 180)
STONE_DARK = (150, 145, 138)
TRIM = (238, 234, 222)
FRAME = (245, 244, 239)
REVEAL = (72, 64, 58)
JOINT = (150, 142, 130)
GLASS_LOW = (58, 70, 84)
GLASS_HIGH = (128, 146, 164)


def window(c: Canvas, x0, y0, x1, y1, frame_rgb: Colour = FRAME, bars: bool = True,
           sill: bool = True, transom: float = 0.68) -> None:
    """A window opening ``[x0, x1] × [y0, y1]``: dark reveal at the opening's edge, frame,
    glass with a sky reflection, glazing bars, a stone sill and its shadow."""
    c.rect(x0, y0, x1, y1, REVEAL)
    c.rect(x0 + 0.03, y0 + 0.02, x1 - 0.03, y1 - 0.05, frame_rgb)
    f = 0.09
    c.rect(x0 + f, y0 + f, x1 - f, y1 - f, GLASS_LOW, rgb_top=GLASS_HIGH)
    c.shade(x0 + f, y1 - f - 0.12, x1 - f, y1 - f, 0.0, 0.45)
    c.shade(x0 + f, y0 + f, x0 + f + 0.06, y1 - f, 0.3, 0.3)
    if bars:
        xm = (x0 + x1) / 2
        c.rect(xm - 0.03, y0 + f, xm + 0.03, y1 - f, frame_rgb)
        yt = y0 + transom * (y1 - y0)
        c.rect(x0 + f, yt - 0.03, x1 - f, yt + 0.03, frame_rgb)
    if sill:
        c.rect(x0 - 0.08, y0 - 0.12, x1 + 0.08, y0, TRIM)
        c.rect(x0 - 0.08, y0 - 0.12, x1 + 0.08, y0 - 0.105, (170, 165, 152))
        c.shade(x0 - 0.08, y0 - 0.32, x1 + 0.08, y0 - 0.12, 0.0, 0.22)
        c.shade(x0 + 0.1, y0 - 1.0, x1 - 0.1, y0 - 0.32, 0.0, 0.06)  # weathering streak


def shutter(c: Canvas, x0, y0, x1, y1, rgb: Colour) -> None:
    c.rect(x0, y0, x1, y1, tuple(v * 0.7 for v in rgb))
    c.rect(x0 + 0.04, y0 + 0.04, x1 - 0.04, y1 - 0.04, rgb)
    y = y0 + 0.08
    while y < y1 - 0.08:
        c.rect(x0 + 0.04, y, x1 - 0.04, y + 0.012, tuple(v * 0.6 for v in rgb))
        y += 0.06


def drainpipe(c: Canvas, x0, x1, y0, y1) -> None:
    w = x1 - x0
    c.rect(x0, y0, x1, y1, (118, 122, 126))
    c.rect(x0 + 0.25 * w, y0, x0 + 0.55 * w, y1, (176, 180, 184))
    c.rect(x1 - 0.15 * w, y0, x1, y1, (84, 86, 90))
    y = y0 + 1.2
    while y < y1 - 0.3:
        c.rect(x0 - 0.02, y, x1 + 0.02, y + 0.05, (70, 72, 76))
        y += 1.6
    c.rect(x0 - 0.03, y0, x1 + 0.06, y0 + 0.2, (100, 104, 108))


def roof(c: Canvas, rgb: Colour, rng: np.random.Generator, tile_w=0.25, row_h=0.32) -> None:
    """Tiles in rows on a roof plane whose y runs up the slope from the eaves at 0."""
    x0, y0, x1, y1 = c.extent
    dark = tuple(v * 0.45 for v in rgb)
    c.masonry(x0, y0, x1, y1, tile_w, row_h, 0.025, rgb, dark, rng, 0.07, course_shade=0.22)
    c.rect(x0, y0, x1, y0 + 0.15, (92, 94, 98))
    c.rect(x0, y0 + 0.1, x1, y0 + 0.15, (150, 154, 158))


def street(extent, rng: np.random.Generator, res: float = 0.01) -> Canvas:
    """Ground plane (x east, y north, Z = 0): pavement up to the façades at y = 0, kerb,
    asphalt road with a dashed centre line, kerb and pavement on the far side."""
    c = Canvas(extent, res)
    x0, y0, x1, _ = c.extent
    c.rect(x0, y0, x1, 0.0, (92, 92, 96))
    c.masonry(x0, -2.4, x1, 0.0, 0.6, 0.6, 0.012, (172, 170, 164), (118, 116, 112), rng, 0.05)
    c.rect(x0, -2.62, x1, -2.4, (206, 204, 198))
    c.rect(x0, -2.62, x1, -2.58, (150, 148, 144))
    x = x0 + 1.0
    while x < x1:
        c.rect(x, -6.56, x + 3.0, -6.44, (228, 228, 222))
        x += 6.0
    c.rect(x0, -10.62, x1, -10.4, (206, 204, 198))
    c.masonry(x0, y0, x1, -10.62, 0.6, 0.6, 0.012, (168, 166, 160), (116, 114, 110), rng, 0.05)
    c.circle(x0 + 0.37 * (x1 - x0), -5.0, 0.32, (70, 70, 72))
    c.circle(x0 + 0.37 * (x1 - x0), -5.0, 0.28, (104, 104, 106))
    c.grain(rng, 0.05, (0.05, 0.4, 3.0))
    c.finish()
    return c


def _quoins(c: Canvas, x_edge: float, inward: float, y0: float, y1: float) -> None:
    y, k = y0, 0
    while y < y1 - 0.05:
        length = 0.55 if k % 2 == 0 else 0.35
        xa, xb = sorted((x_edge, x_edge + inward * length))
        top = min(y + 0.4, y1)
        c.rect(xa, y, xb, top, STONE)
        c.rect(xa, y, xb, y + 0.02, JOINT)
        y, k = top, k + 1


FACADE_AXES = (1.8, 4.2, 6.0, 7.8, 10.2)
FACADE_WINDOW_W = 1.2
FACADE_FLOORS = {"ground": (1.0, 2.6), "first": (4.1, 5.8), "second": (6.6, 8.0)}
FACADE_DOOR = (5.3, 0.15, 6.7, 2.65)
FACADE_POINTS = [
    ("D-BL", "door opening, bottom-left corner (on the step)", (5.3, 0.15)),
    ("D-BR", "door opening, bottom-right corner (on the step)", (6.7, 0.15)),
    ("G1-BL", "ground-floor window, axis 1, bottom-left corner of the opening", (1.2, 1.0)),
    ("G5-BR", "ground-floor window, axis 5, bottom-right corner of the opening", (10.8, 1.0)),
    ("1F1-TL", "first-floor window, axis 1, top-left corner of the opening", (1.2, 5.8)),
    ("1F5-BR", "first-floor window, axis 5, bottom-right corner of the opening", (10.8, 4.1)),
    ("2F1-TL", "second-floor window, axis 1, top-left corner of the opening", (1.2, 8.0)),
    ("2F5-TR", "second-floor window, axis 5, top-right corner of the opening", (10.8, 8.0)),
]


def facade_plane(rng: np.random.Generator) -> Canvas:
    """The façade plane: the middle house (x 0–12 m, y 0–9 m) between two neighbours."""
    c = Canvas((-3.0, 0.0, 22.0, 11.0), 0.005)
    # left neighbour: blue-grey plaster, 10.4 m
    c.rect(-3.0, 0.0, 0.0, 10.4, (186, 194, 198))
    c.rect(-3.0, 0.0, 0.0, 0.5, (128, 130, 132))
    c.rect(-2.7, 0.5, -0.5, 2.9, REVEAL)
    c.rect(-2.65, 0.55, -0.55, 2.85, (40, 44, 48), rgb_top=(100, 110, 120))
    for y0, y1 in ((3.8, 5.4), (6.6, 8.2)):
        window(c, -2.2, y0, -1.1, y1, frame_rgb=(232, 232, 230))
    c.rect(-3.0, 9.9, 0.0, 10.4, (214, 218, 220))
    c.shade(-3.0, 9.7, 0.0, 9.9, 0.0, 0.3)
    # right neighbour: pink plaster, 7.8 m
    c.rect(12.0, 0.0, 22.0, 7.8, (212, 176, 160))
    c.rect(12.0, 0.0, 22.0, 0.45, (140, 126, 118))
    c.rect(13.0, 0.0, 14.1, 2.3, REVEAL)
    c.rect(13.05, 0.0, 14.05, 2.25, (92, 62, 44))
    c.rect(15.0, 0.0, 17.8, 2.4, REVEAL)
    c.rect(15.05, 0.0, 17.75, 2.35, (150, 152, 150))
    y = 0.1
    while y < 2.3:
        c.rect(15.05, y, 17.75, y + 0.02, (110, 112, 112))
        y += 0.12
    for xa in (18.8, 20.5):
        window(c, xa, 0.9, xa + 1.1, 2.4)
    for xc in (13.5, 16.4, 19.3):
        for y0, y1 in ((3.3, 4.8), (5.6, 7.0)):
            window(c, xc - 0.55, y0, xc + 0.55, y1)
    c.rect(12.0, 7.45, 22.0, 7.8, (232, 220, 210))
    c.shade(12.0, 7.3, 22.0, 7.45, 0.0, 0.3)

    # the middle house
    c.rect(0.0, 0.0, 12.0, 9.0, PLASTER)
    c.masonry(0.0, 0.55, 12.0, 3.4, 0.9, 2.85 / 7, 0.02, STONE, JOINT, rng, 0.04)
    c.masonry(0.0, 0.0, 12.0, 0.55, 1.2, 0.55, 0.02, STONE_DARK, (110, 106, 100), rng, 0.05)
    _quoins(c, 0.0, 1.0, 3.62, 8.3)
    _quoins(c, 12.0, -1.0, 3.62, 8.3)
    c.shade(0.0, 3.2, 12.0, 3.4, 0.0, 0.25)
    c.rect(0.0, 3.4, 12.0, 3.62, TRIM)
    c.rect(0.0, 3.4, 12.0, 3.42, (176, 170, 158))
    half = FACADE_WINDOW_W / 2
    y0, y1 = FACADE_FLOORS["ground"]
    for xc in FACADE_AXES:
        if xc != 6.0:  # the door's axis
            window(c, xc - half, y0, xc + half, y1)
    y0, y1 = FACADE_FLOORS["first"]
    for xc in FACADE_AXES:
        c.rect(xc - half - 0.14, y0, xc + half + 0.14, y1 + 0.14, TRIM)
        c.rect(xc - half - 0.22, y1 + 0.14, xc + half + 0.22, y1 + 0.3, TRIM)
        c.rect(xc - half - 0.22, y1 + 0.14, xc + half + 0.22, y1 + 0.16, (176, 170, 158))
        c.shade(xc - half - 0.14, y1 - 0.1 + 0.14, xc + half + 0.14, y1 + 0.14, 0.0, 0.25)
        window(c, xc - half, y0, xc + half, y1)
    y0, y1 = FACADE_FLOORS["second"]
    for xc in FACADE_AXES:
        if xc in (4.2, 6.0, 7.8):
            shutter(c, xc - half - 0.62, y0, xc - half - 0.03, y1, (64, 108, 78))
            shutter(c, xc + half + 0.03, y0, xc + half + 0.62, y1, (64, 108, 78))
        window(c, xc - half, y0, xc + half, y1)
    # door with stone surround, transom light and step
    x0, yb, x1, yt = FACADE_DOOR
    c.rect(x0 - 0.18, yb, x1 + 0.18, 3.28, TRIM)
    c.rect(5.9, 3.1, 6.1, 3.35, (226, 222, 208))
    c.rect(x0, 2.72, x1, 3.1, REVEAL)
    c.rect(x0 + 0.05, 2.76, x1 - 0.05, 3.06, GLASS_LOW, rgb_top=GLASS_HIGH)
    c.rect(5.97, 2.76, 6.03, 3.06, (92, 58, 36))
    c.rect(x0, yb, x1, yt, REVEAL)
    c.rect(x0 + 0.04, yb, x1 - 0.04, yt - 0.04, (112, 66, 38))
    for px0, px1 in ((x0 + 0.14, 5.94), (6.06, x1 - 0.14)):
        for py0, py1 in ((0.35, 1.2), (1.4, 2.5)):
            c.rect(px0, py0, px1, py1, (86, 50, 28))
            c.rect(px0 + 0.03, py0 + 0.03, px1 - 0.03, py1 - 0.03, (122, 74, 44))
    c.rect(5.97, yb, 6.03, yt - 0.04, (70, 40, 22))
    c.rect(6.1, 1.2, 6.14, 1.36, (200, 170, 90))
    c.rect(x0 - 0.2, 0.0, x1 + 0.2, yb, (168, 166, 162))
    c.rect(x0 - 0.2, yb - 0.02, x1 + 0.2, yb, (120, 118, 114))
    # cornice
    c.rect(0.0, 8.3, 12.0, 8.45, TRIM)
    c.rect(0.0, 8.45, 12.0, 8.6, (170, 164, 150))
    x = 0.05
    while x < 11.95:
        c.rect(x, 8.45, x + 0.08, 8.6, TRIM)
        x += 0.18
    c.rect(0.0, 8.6, 12.0, 8.86, (244, 240, 230))
    c.rect(0.0, 8.6, 12.0, 8.62, (150, 146, 136))
    c.rect(0.0, 8.86, 12.0, 9.0, (222, 218, 206))
    c.shade(0.0, 8.15, 12.0, 8.3, 0.0, 0.3)
    # clutter: shop sign, house number, drainpipe
    c.rect(0.85, 2.78, 4.95, 3.3, (196, 168, 92))
    c.rect(0.9, 2.82, 4.9, 3.26, (36, 66, 52))
    c.text("CAFE LINDE", 2.9, 3.04, 0.26, (222, 194, 112), weight=0.14)
    c.rect(7.0, 2.0, 7.32, 2.26, (236, 236, 236))
    c.rect(7.015, 2.015, 7.305, 2.245, (34, 62, 140))
    c.text("12", 7.16, 2.13, 0.13, (240, 240, 240), weight=0.14)
    drainpipe(c, 11.76, 11.88, 0.0, 8.6)
    c.grain(rng, 0.045, (0.02, 0.25, 2.0))
    c.finish()
    return c


def _roof_canvas(x0: float, x1: float, length: float, rgb: Colour,
                 rng: np.random.Generator) -> Canvas:
    c = Canvas((x0, 0.0, x1, length), 0.01)
    roof(c, rgb, rng)
    c.grain(rng, 0.06, (0.05, 1.0))
    c.finish()
    return c


def make_facade(out: Path) -> list[Path]:
    rng = np.random.default_rng(SEED_FACADE)
    size = (1600, 1200)
    viewpoint = (6.0, 0.0, 4.5)
    camera = make_camera((-2.0, -15.0, 2.4), viewpoint, 0.0, 1500.0)
    frame = PixelFrame(*size, 1500.0)
    k = SUPERSAMPLING
    ex, ez = (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)
    H_facade = plane_homography(camera, frame, (0.0, 0.0, 0.0), ex, ez)
    H_ground = plane_homography(camera, frame, (0.0, 0.0, 0.0), ex, (0.0, 1.0, 0.0))
    slope = math.radians(40.0)
    up_slope = (0.0, math.cos(slope), math.sin(slope))
    layers = [(street((-4.0, -12.0, 24.0, 0.0), rng), H_ground)]
    for x0, x1, height, rgb in ((12.0, 22.0, 7.8, (172, 92, 66)),
                                (0.0, 12.0, 9.0, (158, 76, 56)),
                                (-3.0, 0.0, 10.4, (110, 108, 112))):
        canvas = _roof_canvas(x0, x1, 4.5, rgb, rng)
        layers.append((canvas, plane_homography(camera, frame, (0.0, 0.0, height), ex, up_slope)))
    plane = facade_plane(rng)
    layers.append((plane, H_facade))
    image = render(size, sky(camera, frame, rng, k), layers)
    image = finish_photo(image, rng)
    (out / "facade.jpg").write_bytes(encode_jpeg(image))

    H = normalized(H_facade)
    names = [p[0] for p in FACADE_POINTS]
    obj = np.array([p[2] for p in FACADE_POINTS])
    true, observed = observe(H, obj, np.random.default_rng(SEED_FACADE_POINTS))
    write(ControlPoints(image=observed, object=obj, names=names), out / "facade.csv",
          overwrite=True)
    write_json(out / "facade_truth.json", {
        "image": {"file": "facade.jpg", "width": size[0], "height": size[1]},
        "object": "façade plane, x right, y up, metres; world (X, Y, Z) = (x, 0, y)",
        "plane_world": {"origin": [0.0, 0.0, 0.0], "x_axis": list(ex), "y_axis": list(ez)},
        "camera": camera_record(camera, frame, viewpoint),
        "homography_object_to_image": H.tolist(),
        "facade_extent": [0.0, 0.0, 12.0, 9.0],
        "texture": {"extent": list(plane.extent), "texel_m": plane.res,
                    "supersampling": k},
        "noise_sigma_px": NOISE_SIGMA_PX,
        "noise_seed": SEED_FACADE_POINTS,
        "rounding_decimals": ROUND_PX,
        "suggested_warp": {"extent": [-0.5, -0.5, 12.5, 9.5], "resolution": 0.01},
        "points": point_records(names, [p[1] for p in FACADE_POINTS], obj, true, observed),
    })
    return [out / n for n in ("facade.jpg", "facade.csv", "facade_truth.json")]


UP_AXES = (1.85, 5.0, 8.15)
UP_WINDOW_W = 1.3
UP_FLOOR_BASES = tuple(4.0 + 2.7 * i for i in range(5))


def tall_facade_plane(rng: np.random.Generator) -> Canvas:
    """A 10 m × 18 m façade (x 0–10, y 0–18) of six storeys between a lower plastered
    neighbour on the left and a taller brick one on the right."""
    c = Canvas((-5.0, 0.0, 15.5, 21.5), 0.006)
    # left neighbour, 15.1 m
    c.rect(-5.0, 0.0, 0.0, 15.1, (208, 198, 168))
    c.rect(-5.0, 0.0, 0.0, 0.6, (130, 126, 118))
    for base in (0.0, 3.0, 6.0, 9.0, 12.0):
        for xc in (-3.6, -1.4):
            window(c, xc - 0.6, base + 1.0, xc + 0.6, base + 2.5)
    c.rect(-5.0, 14.7, 0.0, 15.1, (228, 222, 204))
    c.shade(-5.0, 14.5, 0.0, 14.7, 0.0, 0.3)
    # right neighbour, brick, 19.2 m
    c.masonry(10.0, 0.0, 15.5, 19.2, 0.25, 0.075, 0.012, (152, 74, 54), (196, 188, 174), rng,
              0.08)
    c.rect(10.0, 0.0, 15.5, 0.7, (96, 92, 88))
    c.rect(11.0, 0.0, 12.2, 2.6, REVEAL)
    c.rect(11.05, 0.0, 12.15, 2.55, (60, 66, 72))
    for base in (3.2 * i for i in range(1, 6)):
        for xc in (12.0, 14.2):
            window(c, xc - 0.6, base + 0.9, xc + 0.6, base + 2.5)
            c.rect(xc - 0.7, base + 2.5, xc + 0.7, base + 2.7, (176, 170, 160))
    c.rect(10.0, 18.8, 15.5, 19.2, (190, 184, 172))
    # the middle house
    c.rect(0.0, 0.0, 10.0, 18.0, (232, 222, 200))
    c.rect(0.0, 0.0, 10.0, 4.0, (122, 116, 110))
    c.masonry(0.0, 0.0, 10.0, 4.0, 1.25, 0.5, 0.015, (122, 116, 110), (90, 86, 82), rng, 0.04)
    for xa, xb in ((0.6, 3.1), (6.9, 9.4)):
        c.rect(xa, 0.4, xb, 3.0, (52, 52, 54))
        c.rect(xa + 0.06, 0.46, xb - 0.06, 2.94, (34, 42, 52), rgb_top=(104, 122, 140))
        c.rect((xa + xb) / 2 - 0.03, 0.46, (xa + xb) / 2 + 0.03, 2.94, (52, 52, 54))
        c.shade(xa + 0.06, 2.64, xb - 0.06, 2.94, 0.0, 0.4)
    c.rect(4.3, 0.0, 5.7, 3.0, (52, 52, 54))
    c.rect(4.36, 0.0, 5.64, 2.94, (30, 36, 44), rgb_top=(88, 104, 120))
    c.rect(4.36, 1.1, 5.64, 1.16, (52, 52, 54))
    c.rect(0.3, 3.2, 9.7, 3.85, (24, 88, 62))
    c.text("APOTHEKE", 5.0, 3.52, 0.38, (242, 242, 236), weight=0.15)
    for base in UP_FLOOR_BASES:
        c.rect(0.0, base - 0.12, 10.0, base + 0.04, (240, 234, 218))
        c.shade(0.0, base - 0.3, 10.0, base - 0.12, 0.0, 0.25)
    for xa, xb in ((0.0, 0.5), (3.3, 3.7), (6.3, 6.7), (9.5, 10.0)):
        c.rect(xa, 4.0, xb, 17.3, (244, 238, 226))
        c.rect(xb - 0.05, 4.0, xb, 17.3, (190, 182, 166))
        c.rect(xa - 0.06, 17.05, xb + 0.06, 17.3, (236, 230, 216))
    for i, base in enumerate(UP_FLOOR_BASES):
        for xc in UP_AXES:
            half = UP_WINDOW_W / 2
            balcony = xc == 5.0 and i in (1, 3)
            y0 = base + (0.1 if balcony else 0.9)
            y1 = base + 2.5
            c.rect(xc - half - 0.1, y1, xc + half + 0.1, y1 + 0.18, (242, 238, 228))
            window(c, xc - half, y0, xc + half, y1, sill=not balcony, transom=0.75)
            if balcony:
                c.rect(xc - 1.0, base, xc + 1.0, base + 0.16, (196, 192, 186))
                c.shade(xc - 1.0, base - 0.25, xc + 1.0, base, 0.0, 0.3)
                x = xc - 0.97
                while x < xc + 0.98:
                    c.rect(x, base + 0.16, x + 0.025, base + 1.05, (48, 50, 54))
                    x += 0.11
                c.rect(xc - 1.0, base + 1.0, xc + 1.0, base + 1.06, (40, 42, 46))
            elif i == 0:
                for k in range(14):
                    px = xc - half + 0.08 + k * (UP_WINDOW_W - 0.16) / 13
                    colour = (196, 40, 48) if k % 3 else (60, 120, 52)
                    c.circle(px, base + 0.97 + 0.04 * rng.standard_normal(), 0.07, colour)
                c.rect(xc - half, base + 0.72, xc + half, base + 0.92, (110, 72, 46))
    c.rect(8.85, 13.0, 9.4, 13.5, (214, 214, 210))
    y = 13.05
    while y < 13.45:
        c.rect(8.9, y, 9.35, y + 0.02, (150, 150, 148))
        y += 0.05
    c.rect(0.0, 17.3, 10.0, 17.45, (236, 230, 216))
    c.rect(0.0, 17.45, 10.0, 17.75, (246, 242, 232))
    c.rect(0.0, 17.45, 10.0, 17.47, (170, 164, 150))
    c.rect(0.0, 17.75, 10.0, 18.0, (226, 220, 206))
    c.shade(0.0, 17.1, 10.0, 17.3, 0.0, 0.3)
    drainpipe(c, 9.62, 9.74, 0.0, 17.5)
    c.grain(rng, 0.04, (0.02, 0.3, 3.0))
    c.finish()
    return c


def make_facade_up(out: Path) -> list[Path]:
    rng = np.random.default_rng(SEED_FACADE_UP)
    size = (1200, 1600)
    # FocalLength 26 mm at 500 px/cm (50 px/mm) on the focal plane: 1300 px.
    focal_mm, px_per_cm = 26, 500
    focal = focal_mm * px_per_cm / 10.0
    alpha, beta = math.radians(20.0), math.radians(1.5)
    camera = Camera((5.0, -15.0, 1.6), alpha, beta, 0.0, focal)
    frame = PixelFrame(*size, focal)
    k = SUPERSAMPLING
    ex, ez = (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)
    H_facade = plane_homography(camera, frame, (0.0, 0.0, 0.0), ex, ez)
    H_ground = plane_homography(camera, frame, (0.0, 0.0, 0.0), ex, (0.0, 1.0, 0.0))
    plane = tall_facade_plane(rng)
    layers = [(street((-6.0, -10.0, 17.0, 0.0), rng), H_ground), (plane, H_facade)]
    image = finish_photo(render(size, sky(camera, frame, rng, k), layers), rng)
    # The 35 mm equivalent scales the focal length to the 43.27 mm diagonal of 36 × 24 mm.
    diagonal_mm = math.hypot(*size) / (px_per_cm / 10.0)
    focal_35 = round(focal_mm * DIAGONAL_35MM / diagonal_mm)
    exif = exif_app1(size[0], size[1], focal_mm, px_per_cm, focal_35)
    (out / "facade_up.jpg").write_bytes(encode_jpeg(image, exif))
    H = normalized(H_facade)
    corners = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 18.0], [0.0, 18.0]])
    write_json(out / "facade_up_truth.json", {
        "image": {"file": "facade_up.jpg", "width": size[0], "height": size[1]},
        "object": "façade plane, x right, y up, metres; world (X, Y, Z) = (x, 0, y)",
        "plane_world": {"origin": [0.0, 0.0, 0.0], "x_axis": list(ex), "y_axis": list(ez)},
        "camera": camera_record(camera, frame),
        "exif": {"FocalLength_mm": focal_mm, "FocalPlaneXResolution_px_per_cm": px_per_cm,
                 "FocalPlaneResolutionUnit": 3, "FocalLengthIn35mmFilm": focal_35,
                 "PixelXDimension": size[0], "PixelYDimension": size[1]},
        "correction": {
            "tilt_deg": 20.0, "roll_deg": 1.5, "focal_px": focal,
            "tilted_viewplane": "unroll by beta, then delta = -alpha, epsilon = 0",
        },
        "homography_object_to_image": H.tolist(),
        "facade_extent": [0.0, 0.0, 10.0, 18.0],
        "facade_corners_image": apply_homography(H, corners).tolist(),
        "texture": {"extent": list(plane.extent), "texel_m": plane.res, "supersampling": k},
        "window_axes_x": list(UP_AXES),
        "vertical_edges_x": [0.0, 0.5, 3.3, 3.7, 6.3, 6.7, 9.5, 10.0],
    })
    return [out / n for n in ("facade_up.jpg", "facade_up_truth.json")]


# --------------------------------------------------------------------------- map

MAP_FACE = (500000.0, 5400000.0, 503000.0, 5402000.0)
MAP_SHEET = (499650.0, 5399650.0, 503350.0, 5402350.0)
MAP_GRID = 500.0
MAP_POINTS = [
    (500000.0, 5400000.0), (501500.0, 5400000.0), (503000.0, 5400000.0),
    (500500.0, 5401000.0), (502000.0, 5401500.0), (502500.0, 5401000.0),
    (500000.0, 5402000.0), (501000.0, 5402000.0), (503000.0, 5402000.0),
]
MAP_BLUNDER = {"name": "P5", "offset_px": [4.0, -3.0]}
INK = (28, 28, 30)
PAPER = (244, 240, 226)


def chaikin(xy, iterations: int = 4) -> np.ndarray:
    """Corner-cutting smoothing of an open polyline (end points kept)."""
    p = np.asarray(xy, dtype=np.float64)
    for _ in range(iterations):
        q = 0.75 * p[:-1] + 0.25 * p[1:]
        r = 0.25 * p[:-1] + 0.75 * p[1:]
        p = np.vstack([p[:1], np.column_stack([q, r]).reshape(-1, 2), p[-1:]])
    return p


def blob(rng: np.random.Generator, centre, radius: float, n: int = 40) -> np.ndarray:
    angles = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    wobble = np.convolve(np.tile(rng.standard_normal(n), 3), np.ones(7) / 7, "same")[n : 2 * n]
    r = radius * (1.0 + 0.5 * wobble)
    return np.column_stack([centre[0] + r * np.cos(angles), centre[1] + r * np.sin(angles)])


def map_sheet(rng: np.random.Generator) -> Canvas:
    """The map sheet, drawn in map coordinates (E, N) at 1 m per texel."""
    c = Canvas(MAP_SHEET, 1.0)
    E0, N0, E1, N1 = MAP_FACE
    c.rect(*MAP_SHEET, PAPER)
    # woods
    for centre, radius in (((500450, 5400350), 260), ((502700, 5401550), 300),
                           ((501050, 5401750), 220), ((502850, 5400400), 180)):
        outline = blob(rng, centre, radius)
        c.polygon(outline, (204, 226, 184))
        contour = c.texel(outline).astype(np.float32)
        for _ in range(int(radius**2 / 1500)):
            p = np.asarray(centre) + rng.uniform(-radius * 1.3, radius * 1.3, 2)
            (tc, tr), = c.texel([p])
            if cv2.pointPolygonTest(contour, (float(tc), float(tr)), True) > 15:
                c.circle(p[0], p[1], 6.0, (150, 190, 130))
    # contour lines from a smooth terrain, 10 m interval, every fifth one bolder
    terrain = 380.0 + 14.0 * smooth_noise(rng, (54, 74), 14.0)
    for level in np.arange(300.0, 470.0, 10.0):
        index = int(round(level)) % 50 == 0
        for line in find_contours(terrain, level):
            xy = np.column_stack([MAP_SHEET[0] + line[:, 1] * 50.0,
                                  MAP_SHEET[3] - line[:, 0] * 50.0])
            c.polyline(xy, (198, 152, 112), 2.4 if index else 1.4)
    # lake and river
    lake_centre = np.array([502350.0, 5401750.0])
    lake = blob(rng, lake_centre, 140)
    c.polygon(lake, (112, 156, 200))
    c.polygon(lake_centre + (lake - lake_centre) * 0.9, (170, 204, 232))
    river = chaikin([(499650, 5401880), (500250, 5401620), (500700, 5401180), (501150, 5400820),
                     (501900, 5400620), (502550, 5400260), (503350, 5399980)])
    c.polyline(river, (112, 156, 200), 34.0)
    c.polyline(river, (170, 204, 232), 28.0)
    # railway
    rail = chaikin([(499650, 5401150), (500900, 5401420), (502100, 5401900), (503350, 5402120)])
    c.polyline(rail, INK, 7.0)
    c.polyline(rail, (250, 250, 250), 3.0)
    # roads: casing, then fill
    main = chaikin([(499650, 5400330), (500800, 5400600), (501450, 5401040), (502300, 5401250),
                    (503350, 5401720)])
    minor = [
        chaikin([(501450, 5401040), (501380, 5401600), (501300, 5402350)]),
        chaikin([(501450, 5401040), (501700, 5400500), (501900, 5399650)]),
        chaikin([(502300, 5401250), (502700, 5400600), (503350, 5400180)]),
        chaikin([(499650, 5401300), (500200, 5401250), (500450, 5401450), (500600, 5402350)]),
    ]
    roads = np.zeros((54, 74), np.uint8)  # 50 m cells, for keeping buildings off the roads
    for line, casing, _ in [(m, 14.0, 9.0) for m in minor] + [(main, 22.0, 15.0)]:
        c.polyline(line, (80, 76, 72), casing)
        cells = np.column_stack([(line[:, 0] - MAP_SHEET[0]) / 50.0,
                                 (MAP_SHEET[3] - line[:, 1]) / 50.0])
        cv2.polylines(roads, [np.round(cells * 16).astype(np.int32)], False, 1, 1, cv2.LINE_8, 4)
    for line, casing, fill in [(m, 14.0, 9.0) for m in minor] + [(main, 22.0, 15.0)]:
        c.polyline(line, (252, 252, 250) if casing < 20 else (248, 204, 96), fill)
    # buildings in four settlements, off roads and away from the control points
    places = [("Altdorf", (501520, 5401120), 230, 60), ("Neumuehle", (500420, 5401380), 130, 22),
              ("Kirchberg", (502420, 5400800), 190, 40), ("Hof Linden", (500950, 5400420), 70, 8)]
    gcps = np.array(MAP_POINTS)
    for _, centre, spread, count in places:
        placed = 0
        while placed < count:
            p = np.asarray(centre) + rng.normal(0.0, spread / 2, 2)
            cell = ((p[1] - MAP_SHEET[1]) // 50, (p[0] - MAP_SHEET[0]) // 50)
            row = int(roads.shape[0] - 1 - cell[0])
            if not (0 <= row < roads.shape[0] and 0 <= int(cell[1]) < roads.shape[1]):
                continue
            if roads[row, int(cell[1])] or np.hypot(*(gcps - p).T).min() < 60:
                continue
            w, h = rng.uniform(14, 34), rng.uniform(10, 20)
            a = rng.choice([0.0, 0.45, 1.1]) + rng.normal(0, 0.05)
            R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
            box = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2 @ R.T + p
            c.polygon(box, (96, 70, 64))
            placed += 1
    c.rect(501780, 5401230, 501800, 5401290, (96, 70, 64))  # church tower
    c.circle(501790, 5401260, 14.0, (96, 70, 64))
    # the map face ends at the neatline: paper in the margins
    for xa, ya, xb, yb in ((MAP_SHEET[0], MAP_SHEET[1], MAP_SHEET[2], N0),
                           (MAP_SHEET[0], N1, MAP_SHEET[2], MAP_SHEET[3]),
                           (MAP_SHEET[0], N0, E0, N1), (E1, N0, MAP_SHEET[2], N1)):
        c.rect(xa, ya, xb, yb, PAPER)
    # grid, neatline and labels
    line_w = 2.4
    for e in np.arange(E0, E1 + 1, MAP_GRID):
        c.rect(e - line_w / 2, N0, e + line_w / 2, N1, (36, 52, 96))
        c.rect(e - 1.5, N0 - 45, e + 1.5, N0, INK)
        c.rect(e - 1.5, N1, e + 1.5, N1 + 45, INK)
        label = f"{int(e)}"
        c.text(label, e, N0 - 85, 34.0, INK, anchor="centre")
        c.text(label, e, N1 + 85, 34.0, INK, anchor="centre")
    for n in np.arange(N0, N1 + 1, MAP_GRID):
        c.rect(E0, n - line_w / 2, E1, n + line_w / 2, (36, 52, 96))
        c.rect(E0 - 45, n - 1.5, E0, n + 1.5, INK)
        c.rect(E1, n - 1.5, E1 + 45, n + 1.5, INK)
        label = f"{int(n)}"
        c.text(label, E0 - 60, n, 34.0, INK, anchor="right")
        c.text(label, E1 + 60, n, 34.0, INK, anchor="left")
    c.rect(E0 - line_w / 2, N0 - line_w / 2, E1 + line_w / 2, N0 + line_w / 2, INK)
    c.rect(E0 - line_w / 2, N1 - line_w / 2, E1 + line_w / 2, N1 + line_w / 2, INK)
    c.rect(E0 - line_w / 2, N0 - line_w / 2, E0 + line_w / 2, N1 + line_w / 2, INK)
    c.rect(E1 - line_w / 2, N0 - line_w / 2, E1 + line_w / 2, N1 + line_w / 2, INK)
    fx0, fy0, fx1, fy1 = E0 - 290, N0 - 150, E1 + 290, N1 + 150
    for xa, ya, xb, yb in ((fx0, fy0, fx1, fy0 + 6), (fx0, fy1 - 6, fx1, fy1),
                           (fx0, fy0, fx0 + 6, fy1), (fx1 - 6, fy0, fx1, fy1)):
        c.rect(xa, ya, xb, yb, INK)
    for name, centre, spread, _ in places:
        c.text(name, centre[0] + spread * 0.1, centre[1] + spread * 1.05 + 30, 44.0, INK,
               halo=PAPER, weight=0.1)
    c.text("Muehlbach", 500930, 5400950, 40.0, (40, 90, 150), font=cv2.FONT_HERSHEY_TRIPLEX,
           halo=PAPER, weight=0.08)
    c.text("B 27", 502800, 5401420, 30.0, INK, halo=(248, 204, 96), weight=0.12)
    c.text("MUSTERTAL  1 : 10 000", (E0 + E1) / 2, N1 + 250, 60.0, INK, weight=0.12)
    c.text("ETRS89 / UTM zone 32N   -   grid 500 m", E0 + 250, N0 - 240, 32.0, INK,
           anchor="left")
    for i in range(5):
        rgb = INK if i % 2 == 0 else PAPER
        c.rect(E1 - 1000 + i * 200, N0 - 258, E1 - 800 + i * 200, N0 - 238, rgb)
    c.rect(E1 - 1000, N0 - 258, E1, N0 - 256, INK)
    c.rect(E1 - 1000, N0 - 240, E1, N0 - 238, INK)
    c.text("0", E1 - 1000, N0 - 210, 24.0, INK)
    c.text("1 km", E1, N0 - 210, 24.0, INK)
    c.grain(rng, 0.015, (2.0, 40.0, 400.0))
    c.finish()
    return c


def make_map(out: Path) -> list[Path]:
    rng = np.random.default_rng(SEED_MAP)
    size = (1400, 1000)
    centre = (501500.0, 5401000.0, 0.0)
    camera = make_camera((501470.0, 5400520.0, 4200.0), centre, 0.02, 1250.0)
    frame = PixelFrame(*size, 1250.0)
    k = SUPERSAMPLING
    raw = plane_homography(camera, frame, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0),
                           near=centre[:2], span=2000.0)
    sheet = map_sheet(rng)
    # the table: dark cloth, the sheet's soft shadow on it, lamp light from the upper left
    w, h = size
    table = np.array([62, 66, 60], np.float32) * (
        1.0 + 0.08 * smooth_noise(rng, (k * h, k * w), 3.0)[..., None])
    inverse = np.linalg.inv(supersampling_matrix(k) @ raw @ sheet.object_from_texel)
    cover = cv2.warpPerspective(np.full(sheet.rgba.shape[:2], 255, np.uint8), inverse,
                                (k * w, k * h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    shadow = cv2.GaussianBlur(np.roll(cover, (10, 8), axis=(0, 1)).astype(np.float32) / 255.0,
                              (0, 0), 9.0)
    table *= (1.0 - 0.55 * shadow)[..., None]
    image = render(size, table, [(sheet, raw)])
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    light = 1.04 - 0.1 * ((x / w) * 0.6 + (y / h) * 0.4)
    image = finish_photo(image * light[..., None], rng, vignette=0.12, noise=1.0)
    (out / "map_scan.jpg").write_bytes(encode_jpeg(image))

    H = normalized(raw)
    obj = np.array(MAP_POINTS)
    true, observed = observe(H, obj, np.random.default_rng(SEED_MAP_POINTS))
    names = [f"P{i + 1}" for i in range(len(obj))]
    blunder = names.index(MAP_BLUNDER["name"])
    observed[blunder] += MAP_BLUNDER["offset_px"]
    enabled = np.array([i != blunder for i in range(len(obj))])
    points = ControlPoints(image=observed, object=obj, names=names, enabled=enabled,
                           crs=ETRS89_UTM32N_WKT)
    write(points, out / "map.csv", overwrite=True)
    write(points, out / "map.points", overwrite=True)
    descriptions = [f"grid intersection E {int(e)}, N {int(n)}" for e, n in obj]
    descriptions[blunder] += "; digitised off by offset_px (a blunder), disabled"
    write_json(out / "map_truth.json", {
        "image": {"file": "map_scan.jpg", "width": size[0], "height": size[1]},
        "object": "map coordinates E, N in metres, ETRS89 / UTM zone 32N (EPSG:25832); "
                  "world (X, Y, Z) = (E, N, 0)",
        "crs": ETRS89_UTM32N_WKT,
        "plane_world": {"origin": [0.0, 0.0, 0.0], "x_axis": [1.0, 0.0, 0.0],
                        "y_axis": [0.0, 1.0, 0.0]},
        "camera": camera_record(camera, frame, centre),
        "homography_object_to_image": H.tolist(),
        "map_face_extent": list(MAP_FACE),
        "sheet_extent": list(MAP_SHEET),
        "grid_spacing_m": MAP_GRID,
        "texture": {"extent": list(sheet.extent), "texel_m": sheet.res, "supersampling": k},
        "noise_sigma_px": NOISE_SIGMA_PX,
        "noise_seed": SEED_MAP_POINTS,
        "rounding_decimals": ROUND_PX,
        "blunder": MAP_BLUNDER,
        "suggested_warp": {"extent": list(MAP_SHEET), "resolution": 2.5},
        "points": point_records(names, descriptions, obj, true, observed, enabled),
    })
    return [out / n for n in ("map_scan.jpg", "map.csv", "map.points", "map_truth.json")]


# --------------------------------------------------------------------------- text


SKIMAGE_SRC = [[0, 0], [0, 50], [300, 50], [300, 0]]
SKIMAGE_DST = [[155, 15], [65, 40], [260, 130], [360, 95]]


def exact_homography(obj, img) -> np.ndarray:
    """The homography through four point pairs, object → image, ``H[2][2] = 1``."""
    A, b = [], []
    for (x, y), (u, v) in zip(obj, img):
        A.append([x, y, 1, 0, 0, 0, -u * x, -u * y])
        A.append([0, 0, 0, x, y, 1, -v * x, -v * y])
        b += [u, v]
    h = np.linalg.solve(np.array(A, np.float64), np.array(b, np.float64))
    return np.append(h, 1.0).reshape(3, 3)


def make_text(out: Path) -> list[Path]:
    text = data.text()
    ok, buf = cv2.imencode(".png", text, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if not ok:
        raise RuntimeError("PNG encoding failed")
    (out / "text.png").write_bytes(buf.tobytes())
    src = np.array(SKIMAGE_SRC, np.float64)
    obj = np.column_stack([src[:, 0], -src[:, 1]]) + 0.0  # + 0.0 turns -0.0 into 0.0
    img = np.array(SKIMAGE_DST, np.float64)
    names = ["TL", "BL", "BR", "TR"]
    write(ControlPoints(image=img, object=obj, names=names), out / "text.csv", overwrite=True)
    write_json(out / "text_truth.json", {
        "image": {"file": "text.png", "width": int(text.shape[1]),
                  "height": int(text.shape[0]), "source": "skimage.data.text()"},
        "reference": "scikit-image gallery, 'Using geometric transformations': "
                     "tform = ProjectiveTransform.from_estimate(src, dst); "
                     "warp(text, tform, output_shape=(50, 300))",
        "skimage_src": SKIMAGE_SRC,
        "skimage_dst": SKIMAGE_DST,
        "object": "x = output column of the skimage result, y = -output row",
        "homography_object_to_image": exact_homography(obj, img).tolist(),
        "grid": {
            "extent": [-0.5, -49.5, 299.5, 0.5],
            "resolution": 1.0,
            "shape": [50, 300],
            "pixel_centre": "output pixel (row i, col j) is centred at (x, y) = (j, -i), "
                            "the object point of skimage's output (i, j), which warp "
                            "samples at tform(j, i)",
        },
        "names": names,
    })
    return [out / n for n in ("text.png", "text.csv", "text_truth.json")]


# --------------------------------------------------------------------------- main

MAKERS: dict[str, Callable[[Path], list[Path]]] = {
    "facade": make_facade,
    "facade_up": make_facade_up,
    "map": make_map,
    "text": make_text,
}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=FOLDER,
                        help="output folder (default: the folder of this script)")
    parser.add_argument("--only", choices=sorted(MAKERS), action="append",
                        help="generate only these samples (repeatable)")
    parser.add_argument("--jobs", type=int, default=1,
                        help="samples generated in parallel processes (default 1); the "
                             "output does not depend on it")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error("--jobs must be at least 1")
    args.out.mkdir(parents=True, exist_ok=True)
    names = args.only or list(MAKERS)
    if args.jobs == 1:
        results = [MAKERS[name](args.out) for name in names]
    else:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            results = list(pool.map(_make, names, [args.out] * len(names)))
    for paths in results:
        for path in paths:
            print(f"{path}  {path.stat().st_size} bytes")
    return 0


def _make(name: str, out: Path) -> list[Path]:
    return MAKERS[name](out)


if __name__ == "__main__":
    raise SystemExit(main())
