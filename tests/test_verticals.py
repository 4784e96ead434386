"""Converging verticals: façades rendered through the paper's camera at known tilt and roll,
corrected from the given angles and from the angles found in the image.

Accuracy is measured on the output as a viewer would judge it: the angle from vertical of
its near-vertical line segments (OpenCV's LSD run directly, not the module's detector).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image as PILImage
from PIL import TiffImagePlugin

from rectify import rotation
from rectify import verticals as vt
from rectify.camera import Camera, PixelFrame, TiltedViewplane, unroll_matrix
from rectify.errors import DegenerateError, HorizonError, InputError, OptionError, OutputError
from rectify.jobs import WarpOptions, correct_file
from rectify.lens import Lens

# --------------------------------------------------------------------------- the scene

TEX_RES = 0.02  # metres per texel
TEX_EXTENT = (-16.0, -3.0, 16.0, 34.0)  # x0, z0, x1, z1 on the façade plane, metres
FACADE_Y = 20.0  # the façade is the plane y = 20 m of the object frame (x right, z up)
WALL = (-9.0, 0.0, 9.0, 24.0)


@functools.lru_cache(maxsize=2)
def facade_texture(seed: int = 0) -> np.ndarray:
    """A façade in metres: a wall with windows, cornices and pilasters against sky and
    ground, with clutter: cables and branches at 35° or more from vertical, short
    scribbles of any direction, bushes. Texel (i, j) is at
    ``(x, z) = (x0 + (j + 0.5) res, z1 - (i + 0.5) res)``."""
    rng = np.random.default_rng(seed)
    x0, z0, x1, z1 = TEX_EXTENT
    w, h = round((x1 - x0) / TEX_RES), round((z1 - z0) / TEX_RES)

    def px(x, z):
        return round((x - x0) / TEX_RES), round((z1 - z) / TEX_RES)

    noise = cv2.resize(rng.random((h // 20 + 2, w // 20 + 2, 3)).astype(np.float32), (w, h),
                       interpolation=cv2.INTER_CUBIC)
    tex = np.empty((h, w, 3), np.float32)
    tex[:] = (235, 215, 190)  # sky (BGR)
    z_of_row = z1 - (np.arange(h) + 0.5) * TEX_RES
    tex[z_of_row < 0] = (90, 95, 100)  # ground
    tex += (noise - 0.5) * 20
    c0, r1 = px(WALL[0], WALL[1])
    c1, r0 = px(WALL[2], WALL[3])
    tex[r0:r1, c0:c1] = (150, 175, 200) + (noise[r0:r1, c0:c1] - 0.5) * 30
    tex = np.clip(tex, 0, 255).astype(np.uint8)
    aa = cv2.LINE_AA
    for zf in np.arange(3.0, 24.0, 3.3):
        cv2.rectangle(tex, px(-9, zf + 0.25), px(9, zf), (215, 225, 230), -1, aa)
    for xp in (-9.0, -0.3, 8.4):
        cv2.rectangle(tex, px(xp, 24), px(xp + 0.6, 0), (120, 140, 165), -1, aa)
    for zf in np.arange(3.6, 22.0, 3.3):
        for xw in np.arange(-7.8, 8.0, 2.6):
            if abs(xw + 0.35) < 0.6:
                continue
            cv2.rectangle(tex, px(xw, zf + 1.9), px(xw + 1.4, zf), (240, 240, 240), -1, aa)
            cv2.rectangle(tex, px(xw + 0.1, zf + 1.8), px(xw + 1.3, zf + 0.1), (60, 50, 40),
                          -1, aa)
            cv2.rectangle(tex, px(xw + 0.65, zf + 1.8), px(xw + 0.75, zf + 0.1),
                          (240, 240, 240), -1, aa)
    cv2.rectangle(tex, px(-1.2, 2.6), px(0.6, 0), (40, 60, 90), -1, aa)
    for _ in range(25):
        x, z = rng.uniform(-14, 14), rng.uniform(-2, 30)
        ang, length = math.radians(rng.uniform(35, 145)), rng.uniform(1.0, 6.0)
        colour = tuple(int(v) for v in rng.integers(20, 120, 3))
        cv2.line(tex, px(x, z), px(x + length * math.sin(ang), z + length * math.cos(ang)),
                 colour, int(rng.integers(2, 6)), aa)
    for _ in range(150):
        x, z = rng.uniform(-14, 14), rng.uniform(-2, 30)
        ang, length = rng.uniform(0, math.pi), rng.uniform(0.1, 0.35)
        colour = tuple(int(v) for v in rng.integers(0, 255, 3))
        cv2.line(tex, px(x, z), px(x + length * math.sin(ang), z + length * math.cos(ang)),
                 colour, 2, aa)
    for _ in range(12):
        centre = px(rng.uniform(-14, 14), rng.uniform(-2, 6))
        axes = (int(rng.uniform(20, 80)), int(rng.uniform(20, 80)))
        cv2.ellipse(tex, centre, axes, rng.uniform(0, 180), 0, 360, (40, 110, 60), -1, aa)
    return tex


def image_from_facade(cam: Camera, frame: PixelFrame) -> np.ndarray:
    """Homography façade ``(x, z)`` → pixels through the paper's camera (*Orthogonal
    Projection*): ``u = C (X - a)`` is linear in ``(x, z, 1)`` for ``X = (x, Y, z)``,
    ``[r, t, 1] ∝ [d u, d w, v]``, then the pixel frame."""
    C, a = cam.matrix, np.asarray(cam.position)
    M = np.column_stack([C[:, 0], C[:, 2], C @ (np.array([0.0, FACADE_Y, 0.0]) - a)])
    d = frame.d
    return frame.inverse_matrix @ np.array([[d, 0, 0], [0, 0, d], [0, 1, 0]]) @ M


def camera(focal_px: float, tilt_deg: float, roll_deg: float, gamma_deg: float = 0.0,
           height: float | None = None) -> Camera:
    """A camera 20 m in front of the façade, at eye level looking up, high looking down."""
    z = (1.6 if tilt_deg >= 0 else 22.0) if height is None else height
    return Camera((0.0, 0.0, z), math.radians(tilt_deg), math.radians(roll_deg),
                  math.radians(gamma_deg), focal_px)


def render(width: int, height: int, focal_px: float, tilt_deg: float, roll_deg: float,
           gamma_deg: float = 0.0, supersample: int = 2) -> np.ndarray:
    """The façade photographed by :func:`camera`, rendered at ``supersample`` times the
    size and box-averaged (pixel k of the result is centred on big pixel
    ``s·k + (s - 1)/2``, so the principal point and focal length scale exactly)."""
    s = supersample
    frame = PixelFrame(width * s, height * s, focal_px * s)
    cam = camera(frame.focal_px, tilt_deg, roll_deg, gamma_deg)
    x0, z0, x1, z1 = TEX_EXTENT
    facade_from_texel = np.array([[TEX_RES, 0, x0 + TEX_RES / 2],
                                  [0, -TEX_RES, z1 - TEX_RES / 2], [0, 0, 1]])
    big = cv2.warpPerspective(facade_texture(), image_from_facade(cam, frame) @ facade_from_texel,
                              (frame.width, frame.height), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_REPLICATE)
    return cv2.resize(big, (width, height), interpolation=cv2.INTER_AREA)


def vertical_deviations(img: np.ndarray, alpha: np.ndarray | None = None, *,
                        max_angle: float = 20.0, min_length: float = 40.0) -> np.ndarray:
    """Angles from vertical, degrees, of the LSD segments within ``max_angle`` of it and at
    least ``min_length`` px long, both ends inside the fully opaque part of ``alpha``
    eroded by 4 px (the border of the corrected image is not a line of the scene)."""
    grey = cv2.cvtColor(np.ascontiguousarray(img[..., :3]), cv2.COLOR_BGR2GRAY)
    seg = cv2.createLineSegmentDetector().detect(grey)[0].reshape(-1, 4).astype(np.float64)
    dx, dy = seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]
    angle = np.degrees(np.arctan2(np.abs(dx), np.abs(dy)))
    keep = (np.hypot(dx, dy) >= min_length) & (angle < max_angle)
    if alpha is not None:
        ok = cv2.erode((alpha == alpha.max()).astype(np.uint8), np.ones((9, 9), np.uint8))
        h, w = ok.shape
        for k in (0, 2):
            c = np.clip(np.rint(seg[:, k]).astype(int), 0, w - 1)
            r = np.clip(np.rint(seg[:, k + 1]).astype(int), 0, h - 1)
            keep &= ok[r, c] > 0
    return angle[keep]


def p90(values: np.ndarray) -> float:
    assert len(values) >= 15, f"only {len(values)} near-vertical segments to measure"
    return float(np.percentile(np.abs(values), 90))


def write(path, pixels):
    assert cv2.imwrite(str(path), pixels)
    return path


def read(path):
    return cv2.imread(str(path), cv2.IMREAD_UNCHANGED)


def files(folder):
    return sorted(p.name for p in folder.iterdir())


F = 700.0  # focal length of the 800 x 600 scenes, pixels (a 31 mm lens on 36 mm film)


def test_scene_is_the_paper_camera():
    """The rendering homography is the paper's projection: compare with Camera.project."""
    rng = np.random.default_rng(1)
    frame = PixelFrame(800, 600, F)
    for tilt, roll, gamma in ((20, 3, 0), (-15, -4, 8), (30, 1.5, -12)):
        cam = camera(F, tilt, roll, gamma)
        pts = np.column_stack([rng.uniform(-9, 9, 50), np.full(50, FACADE_Y),
                               rng.uniform(0, 24, 50)])
        expected = frame.to_pixels(cam.project(pts))
        h = np.column_stack([pts[:, 0], pts[:, 2], np.ones(50)]) @ image_from_facade(cam, frame).T
        np.testing.assert_allclose(h[:, :2] / h[:, 2:], expected, atol=1e-8)


# --------------------------------------------------------------------------- the homography


def vertical_lines(cam: Camera, frame: PixelFrame) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of the bottom and top of façade verticals (x = -8..8 m, z = 2 → 20 m)."""
    xs = np.linspace(-8, 8, 9)
    bottom = np.column_stack([xs, np.full(9, FACADE_Y), np.full(9, 2.0)])
    top = np.column_stack([xs, np.full(9, FACADE_Y), np.full(9, 20.0)])
    return frame.to_pixels(cam.project(bottom)), frame.to_pixels(cam.project(top))


def to_corrected(H: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    h = np.column_stack([pixels, np.ones(len(pixels))]) @ np.linalg.inv(H).T
    return h[:, :2] / h[:, 2:]


def test_homography_is_the_paper_chain():
    frame = PixelFrame(800, 600, F, principal_point=(410.5, 290.25))
    tilt, roll, pan, s, a = 0.3, -0.05, 0.12, 0.8, 0.9
    H = vt.correction_homography(frame, tilt, roll, pan, s, a)
    rng = np.random.default_rng(2)
    xy = rng.uniform(-300, 300, (20, 2))
    # by hand: aspect, tilted viewplane inverse (the paper's E formula), roll back, pixels
    fh = xy / [1.0, a]
    rt0 = TiltedViewplane(-s * tilt, s * pan, frame.d).inverse(fh)
    c, sn = math.cos(roll), math.sin(roll)
    rt = np.column_stack([c * rt0[:, 0] - sn * rt0[:, 1], sn * rt0[:, 0] + c * rt0[:, 1]])
    expected = frame.to_pixels(rt)
    h = np.column_stack([xy, np.ones(20)]) @ H.T
    np.testing.assert_allclose(h[:, :2] / h[:, 2:], expected, atol=1e-9)
    # the viewpoint (principal point) is the corrected plane's origin, weight 1
    np.testing.assert_allclose(H @ [0, 0, 1], [*frame.principal_point, 1.0], atol=1e-12)
    # the inverse of the roll step is the rolled camera's viewplane
    np.testing.assert_allclose(np.linalg.inv(unroll_matrix(roll)), unroll_matrix(roll).T)


@pytest.mark.parametrize(("tilt", "roll"), [(20.0, 3.0), (-15.0, -4.0), (35.0, -1.0)])
def test_full_strength_makes_verticals_vertical(tilt, roll):
    frame = PixelFrame(800, 600, F)
    cam = camera(F, tilt, roll)
    bottom, top = vertical_lines(cam, frame)
    before = bottom[:, 0] - top[:, 0]
    assert np.ptp(before) > 20  # they converge in the photograph
    H = vt.correction_homography(frame, math.radians(tilt), math.radians(roll))
    b, t = to_corrected(H, bottom), to_corrected(H, top)
    np.testing.assert_allclose(b[:, 0], t[:, 0], atol=1e-9)  # constant x: vertical
    assert np.all(t[:, 1] > b[:, 1])  # and up is up (y up on the corrected plane)


def test_strength_scales_the_tilt_and_keeps_removing_the_roll():
    """s = 0 only levels: verticals lean as a camera at elevation α leaves them, no
    roll; a partial strength converges as a camera at (1 - s)·α (X(δ) X(α) = X((1-s)α))."""
    frame = PixelFrame(800, 600, F)
    tilt, roll = math.radians(25), math.radians(4)
    bottom, top = vertical_lines(camera(F, 25, 4), frame)

    def lean(H):
        b, t = to_corrected(H, bottom), to_corrected(H, top)
        return np.arctan2(t[:, 0] - b[:, 0], t[:, 1] - b[:, 1])

    for s in (0.0, 0.4, 0.7):
        got = lean(vt.correction_homography(frame, tilt, roll, strength=s))
        # the same camera with elevation (1 - s)·α and no roll, photographed and fully
        # corrected only for its roll: its viewplane is the tilted plane's direction
        flat = camera(F, math.degrees((1 - s) * tilt), 0.0)
        b2, t2 = vertical_lines(flat, frame)
        expected = np.arctan2(t2[:, 0] - b2[:, 0], b2[:, 1] - t2[:, 1])
        np.testing.assert_allclose(got, expected, atol=1e-9)
    assert np.all(np.abs(lean(vt.correction_homography(frame, tilt, roll, strength=0.5)))
                  < np.abs(lean(vt.correction_homography(frame, tilt, roll, strength=0.0))) + 1e-12)
    # strength 0 and no roll: the identity between viewplane and corrected plane
    np.testing.assert_allclose(vt.correction_homography(frame, tilt, 0.0, strength=0.0),
                               frame.inverse_matrix, atol=1e-15)


def test_aspect_scales_the_vertical_output_axis():
    frame = PixelFrame(800, 600, F)
    H1 = vt.correction_homography(frame, 0.3, 0.02)
    Ha = vt.correction_homography(frame, 0.3, 0.02, aspect=0.8)
    np.testing.assert_allclose(Ha @ np.diag([1.0, 0.8, 1.0]), H1, atol=1e-12)
    g1, ga = vt.corrected_grid(H1, frame), vt.corrected_grid(Ha, frame)
    assert ga.width == g1.width
    assert ga.height == pytest.approx(0.8 * g1.height, abs=1)


def test_pan_is_minus_the_azimuth_and_gives_a_front_view():
    """A camera turned right of square-on (γ < 0) needs ε = -γ > 0; the façade's window
    grid is then a similarity of the façade."""
    frame = PixelFrame(800, 600, F)
    cam = camera(F, 18.0, 0.0, -14.0)
    xs, zs = np.meshgrid(np.arange(-6.0, 7.0, 3.0), np.arange(3.0, 19.0, 3.0))
    grid = np.column_stack([xs.ravel(), np.full(xs.size, FACADE_Y), zs.ravel()])
    px = frame.to_pixels(cam.project(grid))
    H = vt.correction_homography(frame, math.radians(18), 0.0, math.radians(14))
    fh = to_corrected(H, px)
    scale = (fh[1, 0] - fh[0, 0]) / 3.0
    np.testing.assert_allclose(fh, scale * (grid[:, [0, 2]] - grid[0, [0, 2]]) + fh[0],
                               atol=1e-8)
    # before, the horizontals converge to the right: the façade's right side is farther
    left, right = px[xs.ravel() == -6.0], px[xs.ravel() == 6.0]
    assert np.ptp(right[:, 1]) < 0.9 * np.ptp(left[:, 1])


# --------------------------------------------------------------------------- framing


def test_largest_rectangle_known_shapes():
    diamond = [(1, 0), (0, 1), (-1, 0), (0, -1)]
    np.testing.assert_allclose(vt.largest_rectangle(diamond), (-0.5, -0.5, 0.5, 0.5),
                               atol=1e-6)
    x0, y0, x1, y1 = vt.largest_rectangle([(0, 0), (4, 0), (0, 2)])  # clockwise or not
    assert (x1 - x0) * (y1 - y0) == pytest.approx(2.0, rel=1e-6)  # half the triangle
    with pytest.raises(DegenerateError, match="no area"):
        vt.largest_rectangle([(0, 0), (1, 0), (2, 0)])


def test_largest_rectangle_beats_random_inscribed_rectangles():
    quad = np.array([(-420.0, -310.0), (395.0, -290.0), (470.0, 330.0), (-380.0, 305.0)])
    x0, y0, x1, y1 = vt.largest_rectangle(quad)
    path = quad.astype(np.float32).reshape(-1, 1, 2)

    def inside(x, y):
        return cv2.pointPolygonTest(path, (float(x), float(y)), True) >= -1e-6

    assert all(inside(x, y) for x in (x0, x1) for y in (y0, y1))
    rng = np.random.default_rng(3)
    best = 0.0
    for _ in range(20000):
        xa, xb = np.sort(rng.uniform(-420, 470, 2))
        ya, yb = np.sort(rng.uniform(-310, 330, 2))
        if all(inside(x, y) for x in (xa, xb) for y in (ya, yb)):
            best = max(best, (xb - xa) * (yb - ya))
    assert (x1 - x0) * (y1 - y0) >= best


def test_crop_keeps_only_valid_pixels(tmp_path):
    img = write(tmp_path / "f.png", render(800, 600, F, 20, 3))
    opts = WarpOptions(background="transparent")
    full = correct_file(img, tmp_path / "full.png", tilt=math.radians(20),
                           roll=math.radians(3), focal_px=F, options=opts)
    crop = correct_file(img, tmp_path / "crop.png", tilt=math.radians(20),
                           roll=math.radians(3), focal_px=F, crop=True, options=opts)
    alpha_full = read(tmp_path / "full.png")[..., 3]
    alpha_crop = read(tmp_path / "crop.png")[..., 3]
    assert (alpha_full == 0).mean() > 0.05  # the default keeps the whole corrected image
    assert np.all(alpha_crop == 255)  # every cropped pixel samples the source
    # and the crop is (to a pixel) the largest opaque rectangle of the full output
    g, c = full.grid, crop.grid
    assert c.xmin >= g.xmin - 1e-9 and c.xmax <= g.xmax + 1e-9
    padded = np.pad(alpha_full, 3)  # outside the full output is invalid too
    j0, i0 = round(c.xmin - g.xmin) + 3, round(g.ymax - c.ymax) + 3
    assert np.all(padded[i0 + 1:i0 + c.height - 1, j0 + 1:j0 + c.width - 1] == 255)
    bigger = [padded[i0 - 2:i0 + c.height, j0:j0 + c.width],
              padded[i0:i0 + c.height + 2, j0:j0 + c.width],
              padded[i0:i0 + c.height, j0 - 2:j0 + c.width],
              padded[i0:i0 + c.height, j0:j0 + c.width + 2]]
    assert all(np.any(b < 255) for b in bigger)


# --------------------------------------------------------------------------- accuracy


@pytest.mark.parametrize(("tilt", "roll"), [(20.0, 3.0), (-15.0, -4.0)])
def test_manual_and_automatic_correction_accuracy(tmp_path, tilt, roll):
    img = write(tmp_path / "facade.png", render(800, 600, F, tilt, roll))
    before = p90(vertical_deviations(read(img)))
    assert before > 3.0  # the photograph's verticals converge by several degrees
    opts = WarpOptions(background="transparent")
    manual = correct_file(img, tmp_path / "manual.png", tilt=math.radians(tilt),
                             roll=math.radians(roll), focal_px=F, options=opts)
    out = read(manual.warp.output)
    assert p90(vertical_deviations(out, out[..., 3])) <= 0.25
    auto = correct_file(img, tmp_path / "auto.png", auto=True, focal_px=F, options=opts)
    assert auto.tilt_deg == pytest.approx(tilt, abs=0.5)
    assert auto.roll_deg == pytest.approx(roll, abs=0.5)
    assert auto.estimated == ("tilt", "roll")
    assert auto.segments >= 20 and auto.spread_deg < 0.5
    out = read(auto.warp.output)
    assert p90(vertical_deviations(out, out[..., 3])) <= 0.5


def test_signs_of_tilt_and_roll_are_not_swapped():
    """Looking up the vertical vanishing point is above the image, looking down below;
    a positive roll turns the scene counter-clockwise, so the upper vanishing point moves
    left of the centre. The estimates keep the signs."""
    frame = PixelFrame(800, 600, F)
    cases = {(20.0, 4.0): (-1, -1), (20.0, -4.0): (-1, 1), (-15.0, 3.0): (1, 1),
             (-15.0, -3.0): (1, -1)}
    for (tilt, roll), (row_side, col_side) in cases.items():
        est = vt.estimate_angles(render(800, 600, F, tilt, roll), frame)
        assert est.tilt == pytest.approx(math.radians(tilt), abs=math.radians(0.5))
        assert est.roll == pytest.approx(math.radians(roll), abs=math.radians(0.5))
        col, row, w = est.vertical.point
        assert np.sign(row / w - 299.5) == row_side
        # turning the scene counter-clockwise moves a point above the centre to the left
        # and a point below it to the right
        assert np.sign(col / w - 399.5) == col_side


def test_estimate_does_not_depend_on_image_size():
    """The same scene at 800 x 600 and 1600 x 1200, and the large one detected on copies
    reduced 2 and 4 times, give the same angles within 0.1° (darktable-org/darktable#5225)."""
    small = vt.estimate_angles(render(800, 600, F, 20, 3), PixelFrame(800, 600, F))
    large_img = render(1600, 1200, 2 * F, 20, 3, supersample=1)
    frame = PixelFrame(1600, 1200, 2 * F)
    for detect_size in (vt.DETECT_SIZE, 800, 400):
        large = vt.estimate_angles(large_img, frame, detect_size=detect_size)
        assert math.degrees(abs(large.tilt - small.tilt)) < 0.1
        assert math.degrees(abs(large.roll - small.roll)) < 0.1
        assert math.degrees(abs(large.tilt - math.radians(20))) < 0.1


def test_pan_estimate_from_horizontal_vanishing_point():
    frame = PixelFrame(800, 600, F)
    for gamma in (-15.0, 10.0):
        est = vt.estimate_angles(render(800, 600, F, 18, -2, gamma), frame, pan=True)
        assert math.degrees(est.pan) == pytest.approx(-gamma, abs=0.5)
        assert math.degrees(est.tilt) == pytest.approx(18, abs=0.5)
        assert abs(math.degrees(est.horizontal_elevation)) < 0.5
        assert not est.horizontal.inliers[est.vertical.inliers].any()


# --------------------------------------------------------------------------- unknown focal length

F_28MM = 28.0 * 1000.0 / math.hypot(36.0, 24.0)  # 28 mm-equivalent on 800 x 600 px: 647.2 px


@pytest.fixture(scope="module")
def turned(tmp_path_factory):
    """PNGs (no EXIF) of the façade 18° up, -2° roll, turned 15° (both vanishing points
    exist), and 20° up, 3° roll, square-on (the horizontals stay parallel)."""
    folder = tmp_path_factory.mktemp("focal")
    pixels = render(800, 600, F, 18, -2, -15)
    return {"turned": write(folder / "turned.png", pixels), "pixels": pixels,
            "square": write(folder / "square.png", render(800, 600, F, 20, 3))}


def test_focal_length_from_orthogonal_vanishing_points_inverts_c41():
    """The vanishing points of C41's first and third columns (a façade horizontal and the
    vertical) give back the focal length, about an off-centre principal point."""
    rng = np.random.default_rng(8)
    for f in (300.0, 700.0, 4000.0):
        frame = PixelFrame(800, 600, f, principal_point=(410.5, 290.25))
        for _ in range(10):
            C = rotation.camera_matrix(rng.uniform(0.1, 0.6) * rng.choice([-1, 1]),
                                       rng.uniform(-0.1, 0.1), rng.uniform(0.1, 0.6))
            v1, v2 = (frame.inverse_matrix @ [f * c[0], f * c[2], c[1]]
                      * rng.choice([-1, 1]) for c in (C[:, 2], C[:, 0]))
            got = vt.focal_from_vanishing_points(v1, v2, frame.principal_point)
            assert got == pytest.approx(f, rel=1e-10)
    # the principal point matters: about the image centre the same points give another f
    centre = vt.focal_from_vanishing_points(v1, v2, (399.5, 299.5))
    assert abs(centre - 4000.0) > 1.0
    with pytest.raises(DegenerateError, match="at infinity"):
        vt.focal_from_vanishing_points([1.0, 0.0, 0.0], v2, (399.5, 299.5))
    with pytest.raises(DegenerateError, match=r"not of orthogonal directions .* -\(v1 - c\)"):
        vt.focal_from_vanishing_points([399.5, -900, 1], [1000, -500, 1], (399.5, 299.5))


def facade_lines(cam: Camera, frame: PixelFrame, rng, noise=0.1) -> np.ndarray:
    """Exact images of 40 façade verticals and 40 horizontals with endpoint noise."""
    x, z = rng.uniform(-9, 9, (2, 40)), rng.uniform(0, 14, (2, 40))
    y = np.full(40, FACADE_Y)
    ends = [np.column_stack(e) for e in ((x[0], y, z[0]), (x[0], y, z[0] + 8),
                                         (x[1] - 6, y, z[1]), (x[1], y, z[1]))]
    px = [frame.to_pixels(cam.project(e)) for e in ends]
    seg = np.vstack([np.hstack(px[:2]), np.hstack(px[2:])])
    return seg + rng.normal(0, noise, seg.shape)


@pytest.mark.parametrize(("f", "tilt", "gamma", "note"), [
    (F, 20.0, -15.0, None), (F, -12.0, 25.0, None),
    (F, 0.0, -15.0, r"the vertical lines are nearly parallel \(convergence \d\.\d\d, "
                    r"expected at least 3\)"),
    (F, 20.0, 0.0, "the horizontal lines are nearly parallel"),
    (6000.0, 30.0, 30.0, r"the vanishing points give a focal length of 599\d\.\d+ px, outside 0.3 "
                         r"to 5 image diagonals \(300 to 5000 px\)"),
    (F, 20.0, None, r"no horizontal vanishing point: found 0 near-horizontal line segments, "
                    r"expected at least 8 to locate their vanishing point$"),
])
def test_focal_estimate_needs_both_families_to_converge(f, tilt, gamma, note):
    """From exact segments: the estimate where both vanishing points are near enough, and
    none when the camera is level (parallel verticals) or square-on (parallel horizontals),
    the focal length is implausible (7.2 diagonals) or there are no horizontals."""
    rng = np.random.default_rng(9)
    truth = PixelFrame(800, 600, f)
    seg = facade_lines(camera(f, tilt, 2.0, gamma or 0.0, height=8.0), truth, rng)
    if gamma is None:
        seg = seg[:40]
    frame = PixelFrame(800, 600, F_28MM)  # the assumption the estimate starts from
    vertical = vt.vertical_vanishing_point(seg, frame)
    _, roll = vt.angles_from_vanishing_point(vertical, frame)
    found, why = vt.estimate_focal(seg, frame, vertical, roll)
    if note is None:
        assert why is None and found == pytest.approx(f, rel=0.003)
        assert 3 < vt.convergence(vertical, seg) < math.inf
    else:
        assert found is None and re.fullmatch(note + ".*", why), why


def test_unknown_focal_length_found_from_the_vanishing_points(turned):
    """No EXIF, no --focal-px: the turned façade's two vanishing points give its focal
    length within 1 % (700.1 px measured), and with it the true tilt, roll and pan."""
    res = correct_file(turned["turned"], None, auto=True, pan="auto", dry_run=True)
    assert res.focal_source == "vanishing points" and res.focal_note is None
    assert res.focal_px == pytest.approx(F, rel=0.01)
    assert (res.tilt_deg, res.roll_deg, math.degrees(res.pan)) == pytest.approx(
        (18.0, -2.0, 15.0), abs=0.3)
    doc = res.to_dict()
    assert doc["focal_source"] == "vanishing points" and doc["focal_px"] == res.focal_px
    assert doc["focal_note"] is None
    # the angles refer to the focal length found: as if it had been given
    given = correct_file(turned["turned"], None, auto=True, pan="auto", dry_run=True,
                         focal_px=res.focal_px)
    assert (given.tilt, given.roll, given.pan) == pytest.approx((res.tilt, res.roll, res.pan),
                                                                abs=1e-9)


def test_square_on_facade_assumes_28mm_and_still_straightens(turned, tmp_path):
    """Square-on, the horizontals meet at infinity: a 28 mm-equivalent focal length is
    assumed, said so, and the verticals still come out vertical (the tilt found is the one
    that puts the vanishing point found at infinity, whatever the focal length)."""
    res = correct_file(turned["square"], tmp_path / "out.png", auto=True,
                       options=WarpOptions(background="transparent"))
    assert res.focal_source == "28 mm-equivalent (assumed)"
    assert res.focal_px == pytest.approx(F_28MM, rel=1e-12)
    assert res.focal_note.startswith("the horizontal lines are nearly parallel")
    assert res.to_dict()["focal_note"] == res.focal_note
    out = read(res.warp.output)
    assert p90(vertical_deviations(out, out[..., 3])) <= 0.5
    # given angles and no focal length: the same assumption
    manual = correct_file(turned["square"], None, tilt=math.radians(20), dry_run=True)
    assert (manual.focal_px, manual.focal_source) == (res.focal_px, res.focal_source)
    assert manual.focal_note is None


def test_exif_focal_length_wins_over_the_vanishing_points(turned, tmp_path):
    """7.5 mm at 100 px/mm is 750 px, not the 700 px the vanishing points would give."""
    jpeg = pillow_jpeg(tmp_path / "exif.jpg", turned["pixels"], focal=(15, 2),
                       plane_res=(100, 1), unit=4)
    res = correct_file(jpeg, None, auto=True, dry_run=True)
    assert (res.focal_px, res.focal_source) == (pytest.approx(750.0), "exif FocalLength")
    assert res.focal_note is None


# --------------------------------------------------------------------------- a known camera

#: A camera with barrel distortion, non-square pixels and an off-centre principal point.
LENS = Lens(fx=700.0, fy=707.0, cx=380.0, cy=320.0, width=800, height=600, k1=-0.22, k2=0.05,
            p1=0.001, p2=-0.0015)
_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)


def render_through(lens: Lens, tilt_deg: float, roll_deg: float, supersample: int = 2,
                   step: int = 4) -> np.ndarray:
    """The façade photographed by :func:`camera` through ``lens``, independently of
    rectify's lens code: each pixel of the distorted image (at ``supersample`` times the
    size) is undistorted by ``cv2.undistortPoints`` to the normalized ``(x, y)``, whose ray
    is ``C41ᵀ (x, 1, -y)``, met with the façade. The texel maps are computed every
    ``step`` big pixels, at ``step (k - 1) + (step - 1)/2``, which ``cv2.resize`` by ``step``
    interpolates to big pixel ``j + step``."""
    s = supersample
    W, H = lens.width * s, lens.height * s
    K = np.array([[lens.fx * s, 0, (lens.cx + 0.5) * s - 0.5],
                  [0, lens.fy * s, (lens.cy + 0.5) * s - 0.5], [0, 0, 1]])
    nx, ny = W // step + 2, H // step + 2
    at = [step * (np.arange(n) - 1) + (step - 1) / 2 for n in (nx, ny)]
    pts = np.stack(np.meshgrid(*at), axis=-1).reshape(-1, 1, 2)
    xy = cv2.undistortPoints(pts, K, lens.distortion, None, None, None, _CRITERIA)[:, 0]
    cam = camera(F, tilt_deg, roll_deg)
    ray = np.column_stack([xy[:, 0], np.ones(len(xy)), -xy[:, 1]]) @ cam.matrix
    a = np.asarray(cam.position)
    t = (FACADE_Y - a[1]) / ray[:, 1]
    x0, _, _, z1 = TEX_EXTENT
    texel = ((a[0] + t * ray[:, 0] - x0) / TEX_RES - 0.5,
             (z1 - a[2] - t * ray[:, 2]) / TEX_RES - 0.5)
    maps = [cv2.resize(m.reshape(ny, nx), (nx * step, ny * step), interpolation=cv2.INTER_LINEAR)
            [step:step + H, step:step + W].astype(np.float32) for m in texel]
    big = cv2.remap(facade_texture(), *maps, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return cv2.resize(big, (lens.width, lens.height), interpolation=cv2.INTER_AREA)


@pytest.fixture(scope="module")
def through_lens(tmp_path_factory):
    """The façade 20° up, 3° roll through :data:`LENS`, as a PNG."""
    return write(tmp_path_factory.mktemp("lens") / "lens.png", render_through(LENS, 20, 3))


def test_renderer_through_a_pinhole_is_the_scene():
    pinhole = Lens(fx=F, fy=F, cx=399.5, cy=299.5, width=800, height=600)
    diff = np.abs(render_through(pinhole, 20, 3, supersample=1).astype(float)
                  - render(800, 600, F, 20, 3, supersample=1).astype(float))
    assert diff.mean() < 0.05 and np.percentile(diff, 99.9) <= 1


def test_segments_are_undistorted_into_the_lens_frame():
    """Ends go to ``(cx + fx x, cy + fx y)`` with ``(x, y)`` OpenCV's normalized ideal point:
    square pixels at fx, rows scaled by fx/fy (a swap of fx and fy, or of the axes, fails)."""
    rng = np.random.default_rng(10)
    seg = rng.uniform([0, 0, 0, 0], [799, 599, 799, 599], (50, 4))
    got = vt.undistort_segments(seg, LENS).reshape(-1, 2)
    xy = cv2.undistortPoints(seg.reshape(-1, 1, 2), LENS.camera_matrix, LENS.distortion, None,
                             None, None, _CRITERIA)[:, 0]
    np.testing.assert_allclose(got, LENS.fx * xy + (LENS.cx, LENS.cy), atol=1e-6)
    frame, ideal_from_frame = vt.lens_frame(LENS)
    assert (frame.focal_px, frame.principal_point) == (700.0, (380.0, 320.0))
    ideal = np.column_stack([got, np.ones(len(got))]) @ ideal_from_frame.T
    np.testing.assert_allclose(ideal[:, :2], LENS.undistort(seg.reshape(-1, 2)), atol=1e-9)


def test_known_camera_corrects_about_its_principal_point(through_lens):
    """Through the lens the curved edges break into short segments that, undistorted, meet
    in one vanishing point (spread 0.15° measured) and give the true angles; taken as a
    pinhole at the same focal length they do not agree (spread 0.51°: refused)."""
    res = correct_file(through_lens, None, auto=True, dry_run=True, camera=LENS)
    assert (res.focal_px, res.focal_source) == (700.0, "camera")
    assert (res.tilt_deg, res.roll_deg) == pytest.approx((20.0, 3.0), abs=0.1)
    assert math.degrees(res.vertical.spread) < 0.25
    centre = res.homography @ [0.0, 0.0, 1.0]  # the corrected origin is the principal point
    np.testing.assert_allclose(centre[:2] / centre[2], (380.0, 320.0), atol=1e-9)
    with pytest.raises(DegenerateError, match=NO_CONSENSUS):
        correct_file(through_lens, None, auto=True, dry_run=True, focal_px=LENS.fx)
    # the grid holds the undistorted outline (OpenCV's), the crop lies inside it
    edge = np.linspace(-0.5, 799.5, 200)
    outline = np.vstack([np.column_stack([edge, np.full(200, y)]) for y in (-0.5, 599.5)]
                        + [np.column_stack([np.full(200, x), edge * 0.75]) for x in (-0.5, 799.5)])
    ideal = cv2.undistortPoints(outline[:, None], LENS.camera_matrix, LENS.distortion, None,
                                None, LENS.camera_matrix, _CRITERIA)[:, 0]
    plane = to_corrected(res.homography, ideal)
    x0, y0, x1, y1 = res.grid.extent
    assert np.all((plane >= [x0 - 1e-6, y0 - 1e-6]) & (plane <= [x1 + 1e-6, y1 + 1e-6]))
    crop = correct_file(through_lens, None, tilt=res.tilt, roll=res.roll, dry_run=True,
                        camera=LENS, crop=True).grid

    def sampled(scale):  # where the crop's border pixel centres, scaled about its centre, sample
        cols, rows = np.arange(crop.width), np.arange(crop.height)
        border = np.vstack([np.column_stack([cols, np.full(len(cols), r)])
                            for r in (0, crop.height - 1)]
                           + [np.column_stack([np.full(len(rows), c), rows])
                              for c in (0, crop.width - 1)])
        centre = np.array([crop.width - 1, crop.height - 1]) / 2
        grid = (border - centre) * scale + centre
        xy = grid * [1, -1] + [crop.xmin + 0.5, crop.ymax - 0.5]
        h = np.column_stack([xy, np.ones(len(xy))]) @ res.homography.T
        return LENS.distort(h[:, :2] / h[:, 2:])

    def inside(p):
        return np.all((p >= -1e-6) & (p <= [799 + 1e-6, 599 + 1e-6]), axis=1)

    assert inside(sampled(1.0)).all() and not inside(sampled(1.02)).all()
    assert crop.width * crop.height > 0.5 * 800 * 600


def test_known_camera_refusals(through_lens, tmp_path):
    """A camera gives the focal length (no second one), and must have the image's aspect
    (a calibration at another size is scaled to it)."""
    with pytest.raises(OptionError, match=r"^focal_px, camera: the camera gives the focal "):
        correct_file(through_lens, None, tilt=0.3, focal_px=F, camera=LENS, dry_run=True)
    half = LENS.scaled_to(400, 300)
    a = correct_file(through_lens, None, tilt=0.3, camera=half, dry_run=True)
    b = correct_file(through_lens, None, tilt=0.3, camera=LENS, dry_run=True)
    np.testing.assert_allclose(a.homography, b.homography, rtol=1e-9, atol=1e-9)
    square = dataclasses.replace(LENS, width=400, height=400)
    with pytest.raises(InputError, match=r"lens.png: image size 800×600 has another aspect "
                                         r"than the calibrated 400×400"):
        correct_file(through_lens, tmp_path / "out.png", tilt=0.3, camera=square)
    assert files(tmp_path) == []


def test_known_camera_warp_resamples_through_the_lens(through_lens, tmp_path):
    """The warp goes output → ideal image → lens → source: the cropped output is opaque
    throughout and its verticals straight (p90 0.15° measured; the same angles warped as a
    pinhole leave 2.5°)."""
    res = correct_file(through_lens, tmp_path / "out.png", auto=True, camera=LENS, crop=True,
                       options=WarpOptions(background="transparent"))
    out = read(res.warp.output)
    assert out.shape[:2] == (res.grid.height, res.grid.width)
    assert np.all(out[..., 3] == 255)
    assert p90(vertical_deviations(out, out[..., 3])) <= 0.25


# --------------------------------------------------------------------------- vanishing points


def synthetic_segments(cam: Camera, frame: PixelFrame, rng, n=40, outliers=15, noise=0.2):
    """Exact images of façade verticals with endpoint noise, plus random outliers."""
    x = rng.uniform(-9, 9, n)
    z0 = rng.uniform(0, 12, n)
    z1 = z0 + rng.uniform(2, 10, n)
    a = frame.to_pixels(cam.project(np.column_stack([x, np.full(n, FACADE_Y), z0])))
    b = frame.to_pixels(cam.project(np.column_stack([x, np.full(n, FACADE_Y), z1])))
    seg = np.hstack([a, b]) + rng.normal(0, noise, (n, 4))
    start = rng.uniform([0, 0], [800, 600], (outliers, 2))
    ang = rng.uniform(-0.4, 0.4, outliers)
    length = rng.uniform(30, 200, outliers)
    end = start + np.column_stack([np.sin(ang), np.cos(ang)]) * length[:, None]
    return np.vstack([seg, np.hstack([start, end])])


@pytest.mark.parametrize(("tilt", "roll"), [(0.0, 2.0), (0.0, 0.0), (12.0, -1.0), (-25.0, 5.0)])
def test_vanishing_point_from_exact_segments(tilt, roll):
    """Homogeneous coordinates: parallel verticals (tilt 0) give a vanishing point at
    infinity, not a failure; RANSAC rejects the outliers; the result is seeded."""
    rng = np.random.default_rng(4)
    frame = PixelFrame(800, 600, F)
    seg = synthetic_segments(camera(F, tilt, roll, height=8.0 if tilt >= 0 else 20.0), frame,
                             rng)
    vp = vt.vertical_vanishing_point(seg, frame)
    est = vt.angles_from_vanishing_point(vp, frame)
    np.testing.assert_allclose(np.degrees(est), (tilt, roll), atol=0.05)
    assert vp.inliers[:40].mean() > 0.9 and vp.inliers[40:].mean() < 0.3
    if tilt == 0.0:
        assert abs(vp.point[2]) < 1e-4
    again = vt.vertical_vanishing_point(seg, frame)
    np.testing.assert_array_equal(again.direction, vp.direction)


def test_angles_from_vanishing_point_inverts_c41():
    rng = np.random.default_rng(5)
    frame = PixelFrame(800, 600, F, principal_point=(390.0, 310.0))
    for _ in range(50):
        alpha, beta = rng.uniform(-1.4, 1.4), rng.uniform(-1.0, 1.0)
        up = rotation.camera_matrix(alpha, beta, rng.uniform(-3, 3)) @ [0.0, 0.0, 1.0]
        # as a homogeneous pixel point, either sign, finite or at infinity
        rt = np.array([frame.d * up[0], frame.d * up[2], up[1]]) * rng.choice([-1, 1])
        point = frame.inverse_matrix @ rt
        got = vt.angles_from_vanishing_point(point, frame)
        np.testing.assert_allclose(got, (alpha, beta), atol=1e-12)


def test_pan_from_vanishing_point_inverts_c41():
    rng = np.random.default_rng(6)
    frame = PixelFrame(800, 600, F)
    for _ in range(50):
        alpha, beta, gamma = rng.uniform(-1, 1), rng.uniform(-0.5, 0.5), rng.uniform(-1.4, 1.4)
        h = rotation.camera_matrix(alpha, beta, gamma) @ [1.0, 0.0, 0.0]
        point = frame.inverse_matrix @ (np.array([frame.d * h[0], frame.d * h[2], h[1]]))
        pan, elevation = vt.pan_from_vanishing_point(point, frame, alpha, beta)
        assert pan == pytest.approx(-gamma, abs=1e-12)
        assert elevation == pytest.approx(0.0, abs=1e-12)


def test_too_few_lines_is_degenerate():
    frame = PixelFrame(800, 600, F)
    rng = np.random.default_rng(7)
    blank = np.repeat(np.where(np.arange(600) % 80 < 40, 90, 160).astype(np.uint8)[:, None],
                      800, axis=1)  # horizontal stripes: lines, but none near vertical
    blank = cv2.add(blank, rng.integers(0, 6, blank.shape, dtype=np.uint8))
    with pytest.raises(DegenerateError, match=r"found \d+ near-vertical line segments, "
                                              r"expected at least 8"):
        vt.estimate_angles(blank, frame)
    # one building edge in pieces: exactly collinear, and with 0.01 px of noise
    rows = np.column_stack([50.0 + 60 * np.arange(9), 100.0 + 60 * np.arange(9)])
    one_edge = np.column_stack([400 + 0.02 * rows[:, 0], rows[:, 0],
                                400 + 0.02 * rows[:, 1], rows[:, 1]])
    with pytest.raises(DegenerateError, match="the 9 near-vertical line segments lie on one "
                                              "line; their vanishing point is undetermined"):
        vt.vertical_vanishing_point(one_edge, frame)
    noisy = one_edge + rng.normal(0, 0.01, one_edge.shape)
    with pytest.raises(DegenerateError, match="lie on nearly one line"):
        vt.vertical_vanishing_point(noisy, frame)


def strokes(pixels: np.ndarray, seed: int, n: int, max_deg: float, length=(80, 500),
            background: int | None = None) -> np.ndarray:
    """``n`` dark strokes 3 px wide at random places, each within ``max_deg`` of vertical,
    drawn on a copy of ``pixels`` (or on a plain ``background`` of its shape): line
    segments that share no vanishing point."""
    rng = np.random.default_rng(seed)
    img = pixels.copy() if background is None else np.full_like(pixels, background)
    h, w = img.shape[:2]
    for _ in range(n):
        x, y = rng.uniform(0, w), rng.uniform(0, h)
        ang, half = math.radians(rng.uniform(-max_deg, max_deg)), rng.uniform(*length) / 2
        dx, dy = half * math.sin(ang), half * math.cos(ang)
        colour = tuple(int(v) for v in rng.integers(0, 120, 3))
        cv2.line(img, (round(x - dx), round(y - dy)), (round(x + dx), round(y + dy)), colour,
                 3, cv2.LINE_AA)
    return img


#: 1600 x 1200 px at 1500 px focal length, 80 strokes within 10° of vertical: the
#: reported case. Before the consensus test RANSAC found tilts of -8° to +14° on them.
RANDOM_SIZE, RANDOM_F = (1200, 1600, 3), 1500.0
NO_CONSENSUS = (r"the near-vertical lines do not meet in one vanishing point: \d+ of \d+ "
                r"segments support it, \d+ % of their length \(expected at least 35 %\), "
                r"with a spread of \d\.\d{3}° \(expected at most 0\.4°\); give the angles "
                r"instead")


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_segments_without_a_common_vanishing_point_are_refused(seed):
    """Chance alignments carry a small share of the near-vertical length (18 to 24 % on
    these seeds), far from the 96 % and more of the rendered façades."""
    blank = np.zeros(RANDOM_SIZE, np.uint8)
    img = strokes(blank, seed, 80, 10.0, background=200)
    frame = PixelFrame(1600, 1200, RANDOM_F)
    seg = vt.detect_segments(img)
    with pytest.raises(DegenerateError, match=NO_CONSENSUS) as caught:
        vt.vertical_vanishing_point(seg, frame)
    found = re.search(r"(\d+) of (\d+) segments support it, (\d+) % of their length",
                      str(caught.value))
    supporting, candidates, share = (int(v) for v in found.groups())
    assert 20 <= supporting <= 45 and 150 <= candidates <= 220 and share <= 25
    # what was refused is what the thresholds let through when lowered
    vp = vt.vertical_vanishing_point(seg, frame, min_support=0.0, max_spread=1.0)
    assert (vp.n_inliers, vp.n_candidates) == (supporting, candidates)
    assert round(100 * vp.support) == share and vp.support < vt.MIN_SUPPORT


def test_nearly_parallel_segments_without_consensus_fail_on_their_spread():
    """Strokes within 2° of vertical agree by chance with over half of their length, but
    their residuals fill the 1° window (RMS 0.55°, uniform would be 0.58°); the façade's
    stay near the segments' angle noise (RMS 0.17°)."""
    frame = PixelFrame(1600, 1200, RANDOM_F)
    seg = vt.detect_segments(strokes(np.zeros(RANDOM_SIZE, np.uint8), 0, 80, 2.0,
                                     background=200))
    loose = vt.vertical_vanishing_point(seg, frame, min_support=0.0, max_spread=1.0)
    assert loose.support > 0.6 and math.degrees(loose.spread) > 0.5
    with pytest.raises(DegenerateError, match=NO_CONSENSUS):
        vt.vertical_vanishing_point(seg, frame)
    facade = vt.estimate_angles(render(800, 600, F, 20, 3), PixelFrame(800, 600, F))
    assert facade.vertical.support > 0.95 and math.degrees(facade.vertical.spread) < 0.2
    assert math.degrees(facade.tilt) == pytest.approx(20.0, abs=0.1)


@pytest.mark.parametrize(("clutter", "support", "accepted"),
                         [(40, 0.59, True), (80, 0.42, True), (120, 0.32, False)])
def test_threshold_between_cluttered_facades(clutter, support, accepted):
    """Where the support threshold lies: the façade (20° up, 3° roll) under 40, 80 and 120
    random strokes within 10° of vertical. Its own ~200 verticals still give the tilt to
    0.5°, but at 120 strokes they carry under a third of the near-vertical length, as
    little as chance alignments can: refused. About 100 strokes sit on the threshold
    (a support of 0.345 to 0.375 over three seeds); the spread stays below 0.41°."""
    frame = PixelFrame(800, 600, F)
    img = strokes(render(800, 600, F, 20, 3), 0, clutter, 10.0, length=(40, 250))
    seg = vt.detect_segments(img)
    vp = vt.vertical_vanishing_point(seg, frame, min_support=0.0, max_spread=1.0)
    assert vp.support == pytest.approx(support, abs=0.02)
    assert math.degrees(vp.spread) < 0.35
    assert math.degrees(vt.angles_from_vanishing_point(vp, frame)[0]) == pytest.approx(
        20.0, abs=0.5)
    if accepted:
        found = vt.estimate_angles(img, frame)
        assert found.vertical.support == vp.support
        assert math.degrees(found.tilt) == pytest.approx(20.0, abs=0.5)
    else:
        with pytest.raises(DegenerateError, match=NO_CONSENSUS):
            vt.vertical_vanishing_point(seg, frame)


def test_segments_are_refined_at_full_resolution():
    """Segments found on a copy reduced 4 times sit on the full-resolution edges."""
    # an edge from (300.3, 100) to (340.7, 700): dark left, bright right, drawn 8 times
    # larger (big pixel 8 c + 3.5 is full-resolution c) and box-averaged
    big = np.full((800 * 8, 1200 * 8), 40, np.uint8)
    pts = np.array([[300.3, 100.0], [340.7, 700.0], [1300, 700], [1300, 100]]) * 8 + 3.5
    cv2.fillPoly(big, [np.rint(pts * 16).astype(np.int32)], 220, shift=4)
    img = cv2.resize(big, (1200, 800), interpolation=cv2.INTER_AREA)
    seg = vt.detect_segments(img, detect_size=300)
    dx, dy = seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]
    k = int(np.argmax(np.hypot(dx, dy) * (np.abs(dx) < np.abs(dy))))
    # distance of the ends from the true edge line
    a, b = np.array([300.3, 100.0]), np.array([340.7, 700.0])
    n = np.array([b[1] - a[1], a[0] - b[0]]) / np.hypot(*(b - a))
    for end in (seg[k, :2], seg[k, 2:]):
        assert abs((end - a) @ n) < 0.15
    unrefined = vt.detect_segments(img, detect_size=300, refine=False)
    k2 = int(np.argmax(np.hypot(unrefined[:, 2] - unrefined[:, 0],
                                unrefined[:, 3] - unrefined[:, 1])))
    assert max(abs((unrefined[k2, :2] - a) @ n), abs((unrefined[k2, 2:] - a) @ n)) > 0.3


# --------------------------------------------------------------------------- files


def pillow_jpeg(path, pixels, *, focal=None, plane_res=None, unit=None, f35=None):
    exif = PILImage.Exif()
    sub = exif.get_ifd(0x8769)
    if focal is not None:
        sub[0x920A] = TiffImagePlugin.IFDRational(*focal)
    if plane_res is not None:
        sub[0xA20E] = TiffImagePlugin.IFDRational(*plane_res)
        sub[0xA20F] = TiffImagePlugin.IFDRational(*plane_res)
    if unit is not None:
        sub[0xA210] = unit
    if f35 is not None:
        sub[0xA405] = f35
    PILImage.fromarray(cv2.cvtColor(pixels, cv2.COLOR_BGR2RGB)).save(
        path, exif=exif, quality=95)
    return path


def test_focal_length_from_exif(tmp_path):
    pixels = render(800, 600, F, 20, 3)
    # 7 mm at 100 px/mm (resolution unit 4: mm) = 700 px
    direct = pillow_jpeg(tmp_path / "direct.jpg", pixels, focal=(7, 1), plane_res=(100, 1),
                         unit=4)
    res = correct_file(direct, tmp_path / "direct_out.png", auto=True)
    assert res.focal_source == "exif FocalLength"
    assert res.focal_px == pytest.approx(700.0)
    assert res.tilt_deg == pytest.approx(20.0, abs=0.5)
    # 35 mm equivalent over the 43.27 mm diagonal: 700 px ↔ 700 · 43.27 / 1000 mm
    f35 = 30
    equiv = pillow_jpeg(tmp_path / "f35.jpg", pixels, f35=f35)
    res = correct_file(equiv, None, tilt=0.2, dry_run=True)
    assert res.focal_source == "exif FocalLengthIn35mmFilm"
    assert res.focal_px == pytest.approx(f35 * 1000.0 / math.hypot(36, 24))
    # given values win over the EXIF
    res = correct_file(direct, None, tilt=0.2, focal_mm=10.0, sensor_width_mm=20.0,
                          dry_run=True)
    assert (res.focal_px, res.focal_source) == (400.0, "focal_mm")


def test_errors_leave_no_output(tmp_path):
    img = write(tmp_path / "f.png", render(800, 600, F, 20, 3))
    out = tmp_path / "out.png"
    cases = [
        (dict(tilt=math.radians(90), focal_px=F), InputError, r"tilt: .*\|tilt\| < 90°, got 90°"),
        (dict(tilt=math.radians(-95), focal_px=F), InputError, r"\|tilt\| < 90°, got -95°"),
        (dict(tilt=math.radians(60), focal_px=300.0), HorizonError,
         r"horizon crosses the image 173 px from its centre, so the corrected image would fold"),
        (dict(tilt=math.radians(-4.06), roll=math.radians(19.53), pan=math.radians(55.72),
              focal_px=F), HorizonError, "horizon falls inside the output"),
        (dict(tilt=math.radians(40), pan=math.radians(40), focal_px=F), OutputError,
         r"the corrected image would be \d+ x \d+ px .* more than the limit of 500 MP"),
        (dict(auto=True, tilt=0.1, focal_px=F), InputError, "not both"),
        (dict(auto=True, roll=0.1, focal_px=F), InputError, "--auto estimates the roll"),
        (dict(focal_px=F), InputError, r"give the camera's tilt \(--tilt DEG\)"),
        (dict(tilt=0.1, focal_px=F, strength=1.5), InputError, r"strength: .* 0..1, got 1.5"),
        (dict(tilt=0.1, focal_px=F, aspect=0.0), InputError, "aspect: expected a positive"),
        (dict(tilt=0.1, focal_px=F, pan="left"), InputError, "pan: expected an angle or 'auto'"),
        (dict(tilt=0.1, focal_mm=24.0), InputError, "needs the sensor width"),
    ]
    for kwargs, error, message in cases:
        with pytest.raises(error, match=message):
            correct_file(img, out, **kwargs)
        assert files(tmp_path) == ["f.png"], kwargs
    blank = write(tmp_path / "blank.png", np.full((600, 800, 3), 128, np.uint8))
    with pytest.raises(DegenerateError, match="near-vertical line segments"):
        correct_file(blank, out, auto=True, focal_px=F, report=tmp_path / "r.json")
    assert files(tmp_path) == ["blank.png", "f.png"]


def test_existing_output_is_not_overwritten(tmp_path):
    img = write(tmp_path / "f.png", render(800, 600, F, 20, 3))
    out = write(tmp_path / "out.png", np.zeros((5, 5), np.uint8))
    with pytest.raises(OutputError, match="exists already"):
        correct_file(img, out, tilt=0.3, focal_px=F)
    assert read(out).shape == (5, 5)
    correct_file(img, out, tilt=0.3, focal_px=F, options=WarpOptions(overwrite=True))
    assert read(out).shape[:2] != (5, 5)


def test_dry_run_writes_nothing_but_a_requested_report(tmp_path):
    img = write(tmp_path / "f.png", render(800, 600, F, 20, 3))
    res = correct_file(img, tmp_path / "out.png", auto=True, focal_px=F, dry_run=True)
    assert files(tmp_path) == ["f.png"]
    assert res.warp is None and res.tilt_deg == pytest.approx(20, abs=0.5)
    res = correct_file(img, None, auto=True, focal_px=F, dry_run=True,
                          report=tmp_path / "r.json")
    assert files(tmp_path) == ["f.png", "r.json"]
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["dry_run"] is True and doc["output"] is None
    assert doc["tilt"]["deg"] == pytest.approx(res.tilt_deg)
    assert doc["tilt"]["rad"] == pytest.approx(res.tilt)
    assert doc["tilt"]["estimated"] and not doc["pan"]["estimated"]
    assert doc["vertical_vanishing_point"]["supporting"] == res.segments
    assert doc["vertical_vanishing_point"]["spread_deg"] == pytest.approx(res.spread_deg)
    assert doc["grid"]["width"] == res.grid.width
    assert doc["focal_source"] == "focal_px"


def test_dtype_and_alpha_are_kept(tmp_path):
    pixels = render(400, 300, F / 2, 20, 3).astype(np.uint16) * 257
    rgba = np.dstack([pixels, np.full(pixels.shape[:2], 65535, np.uint16)])
    img = write(tmp_path / "f16.png", rgba)
    res = correct_file(img, tmp_path / "o16.png", tilt=math.radians(20),
                          roll=math.radians(3), focal_px=F / 2)
    out = read(res.warp.output)
    assert out.dtype == np.uint16 and out.shape == (res.grid.height, res.grid.width, 4)
    assert out[..., 3].max() == 65535 and out[..., 3].min() == 0


# --------------------------------------------------------------------------- the sample

SAMPLES = Path(__file__).resolve().parent.parent / "samples"


def test_sample_facade_looking_up(tmp_path):
    """``samples/facade_up.jpg`` (focal length from its EXIF) against its truth."""
    truth = json.loads((SAMPLES / "facade_up_truth.json").read_text(encoding="utf-8"))
    cam = truth["camera"]
    image = SAMPLES / "facade_up.jpg"
    assert p90(vertical_deviations(read(image))) > 3.0
    opts = WarpOptions(background="transparent")
    manual = correct_file(image, tmp_path / "manual.png", tilt=cam["alpha_rad"],
                             roll=cam["beta_rad"], options=opts)
    assert manual.focal_source == "exif FocalLength"
    assert manual.focal_px == pytest.approx(cam["focal_px"])
    out = read(manual.warp.output)
    assert p90(vertical_deviations(out, out[..., 3])) <= 0.25
    auto = correct_file(image, tmp_path / "auto.png", auto=True, options=opts)
    assert auto.tilt_deg == pytest.approx(cam["alpha_deg"], abs=0.5)
    assert auto.roll_deg == pytest.approx(cam["beta_deg"], abs=0.5)
    out = read(auto.warp.output)
    assert p90(vertical_deviations(out, out[..., 3])) <= 0.5


def test_segments_without_length_are_refused():
    frame = PixelFrame(400, 300, 500.0)
    segs = np.array([[10.0, 10, 12, 200], [100.0, 100, 100, 100]])
    with pytest.raises(InputError, match=r"segment 1 has no length: \[100.0, 100.0, 100.0"):
        vt.vertical_vanishing_point(segs, frame)


def test_detected_segments_are_in_pixel_centre_coordinates():
    """A step edge between columns 199 and 200 lies at col 199.5, at every reduction."""
    img = np.zeros((400, 400), np.uint8)
    img[:, 200:] = 200
    for detect_size in (400, 200, 100):
        seg = vt.detect_segments(img, detect_size=detect_size, refine=False, min_length=0.1)
        longest = seg[np.argmax(np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]))]
        assert abs(longest[0] - 199.5) < 0.04 and abs(longest[2] - 199.5) < 0.04
