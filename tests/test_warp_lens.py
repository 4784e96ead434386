"""The warp through a lens: one remap of output pixel → ideal image → distorted image,
against maps built here point by point with Lens.distort (itself checked against
cv2.projectPoints), and the pixels that must show the background."""

import cv2
import numpy as np
import pytest

from rectify.lens import Lens
from rectify.warp import reduction_factor, warp_array

W, H = 800, 600
LENS = Lens(fx=700, fy=690, cx=410.3, cy=290.7, width=W, height=H, k1=-0.25, k2=0.06,
            p1=1e-3, p2=-5e-4)


@pytest.fixture(scope="module")
def src():
    rng = np.random.default_rng(0)
    small = (rng.random((60, 80, 3)) * 255).astype(np.uint8)
    return cv2.resize(small, (W, H), interpolation=cv2.INTER_CUBIC)


def reference(src, M, shape, lens, sign=1.0):
    """Per output pixel: M, the valid side, the valid radius, distort, remap, hard edge."""
    jj, ii = np.meshgrid(np.arange(shape[1]), np.arange(shape[0]))
    p = np.stack([jj.ravel(), ii.ravel(), np.ones(jj.size)], 1) @ M.T
    with np.errstate(divide="ignore", invalid="ignore"):
        q = p[:, :2] / p[:, 2:]
    front = p[:, 2] * sign > 0
    xy = (q - (lens.cx, lens.cy)) / (lens.fx, lens.fy)
    ok = front & (np.hypot(*xy.T) < lens.valid_radius)
    d = np.full_like(q, -1e4)
    d[ok] = lens.distort(q[ok])
    mx, my = (d[:, k].reshape(shape).astype(np.float32) for k in (0, 1))
    m1, m2 = cv2.convertMaps(mx, my, cv2.CV_16SC2)
    ref = cv2.remap(src, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    inside = (ok.reshape(shape) & (mx >= -0.5) & (mx <= W - 0.5) & (my >= -0.5)
              & (my <= H - 0.5))
    ref[~inside] = 0
    return ref, inside


def close(out, ref):
    diff = np.abs(out.astype(int) - ref.astype(int))
    return f"{(diff > 1).sum()} pixels differ by more than 1, at most {diff.max()}"


@pytest.mark.parametrize("tile", [128, 1024])
def test_the_lens_warp_is_one_remap_through_the_distortion(src, tile):
    M = np.array([[1.8, 0.1, 30.0], [0.04, 1.9, 10.0], [4e-5, 2e-5, 1.0]])
    out = warp_array(src, M, (350, 450), lens=LENS, tile=tile)
    ref, inside = reference(src, M, (350, 450), LENS)
    assert 0.5 < inside.mean() < 0.99  # the image's curved edge crosses the output
    assert close(out, ref).startswith("0 pixels"), close(out, ref)


def test_without_distortion_it_is_the_homography_warp(src):
    M = np.array([[1.8, 0.1, 30.0], [0.04, 1.9, 10.0], [4e-5, 2e-5, 1.0]])
    pinhole = Lens(fx=700, fy=690, cx=410.3, cy=290.7, width=W, height=H)
    a = warp_array(src, M, (350, 450), lens=pinhole)
    b = warp_array(src, M, (350, 450))
    assert close(a, b).startswith("0 pixels"), close(a, b)


def test_beyond_the_horizon_and_the_valid_radius_is_background(src):
    # k1 = -0.3 alone folds back at r = 1.054; the horizon crosses the output's lower part
    lens = Lens(fx=400, fy=400, cx=399.5, cy=299.5, width=W, height=H, k1=-0.3)
    M = np.array([[3.2, 0.0, -300.0], [0.0, 3.2, -250.0], [0.0, -0.003, 1.0]])
    out = warp_array(src, M, (450, 450), lens=lens, tile=150)
    ref, inside = reference(src, M, (450, 450), lens)
    z = 1.0 - np.arange(450) * 0.003
    assert (z <= 0).any() and not inside[z <= 0].any()
    assert close(out, ref).startswith("0 pixels"), close(out, ref)
    # the folded-back ring would map inside the image: it must not show
    jj, ii = np.meshgrid(np.arange(450), np.arange(450))
    p = np.stack([jj.ravel(), ii.ravel(), np.ones(jj.size)], 1) @ M.T
    with np.errstate(divide="ignore", invalid="ignore"):
        q = p[:, :2] / p[:, 2:]
    r = np.hypot(*((q - (lens.cx, lens.cy)) / 400).T).reshape(450, 450)
    folded = (r > lens.valid_radius) & (r < 1.4) & (z[:, None] > 0)
    assert folded.sum() > 500 and not out[folded].any()


def test_a_transparent_background_through_a_lens(src):
    M = np.array([[1.8, 0.1, 30.0], [0.04, 1.9, 10.0], [4e-5, 2e-5, 1.0]])
    out = warp_array(src, M, (350, 450), lens=LENS, background="transparent", tile=200)
    _, inside = reference(src, M, (350, 450), LENS)
    assert out.shape == (350, 450, 4)
    assert (out[..., 3][inside] == 255).all() and (out[..., 3][~inside] == 0).all()


def test_the_reduction_counts_the_lens_scale():
    # a 4x coarser output: 4 without a lens; barrel distortion compresses the corner
    # (1 - 3 k1 r² = 0.54 radially at r = 1.24): 2.2 source pixels per output pixel there
    M = np.diag([4.0, 4.0, 1.0])
    lens = Lens(fx=400, fy=400, cx=399.5, cy=299.5, width=W, height=H, k1=-0.1)
    assert reduction_factor(M, (150, 200)) == 4
    assert reduction_factor(M, (150, 200), lens=lens) == 2
