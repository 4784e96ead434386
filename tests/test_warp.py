"""Tests of rectify.warp: output grids, the tiled warp, horizon, alpha, reduction."""

import cv2
import numpy as np
import pytest
from skimage.transform import ProjectiveTransform
from skimage.transform import warp as sk_warp

from rectify.errors import InputError, OutputError
from rectify.warp import (
    OutputGrid,
    local_scale,
    parse_background,
    reduction_factor,
    warp_array,
)


def texture(h, w, channels=3, seed=0, dtype=np.uint8):
    """A smooth random texture (so interpolation differences stay small)."""
    rng = np.random.default_rng(seed)
    small = rng.random((h // 8 + 2, w // 8 + 2, channels)).astype(np.float32)
    big = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC).reshape(h, w, channels)
    big = np.clip(big, 0, 1)
    if dtype == np.float32:
        out = big
    else:
        out = (big * np.iinfo(dtype).max).astype(dtype)
    return out[..., 0] if channels == 1 else out


# --- grid ----------------------------------------------------------------------------


def test_grid_pixel_centres_and_world_file_asymmetric():
    grid = OutputGrid.from_resolution((10.0, 20.0, 14.0, 23.0), 0.5)
    assert (grid.width, grid.height) == (8, 6)
    # pixel (row 0, col 0) centre: (xmin + res/2, ymax - res/2); col 1 moves east, row 1 south
    centre = grid.object_from_grid @ [0, 0, 1]
    np.testing.assert_allclose(centre, [10.25, 22.75, 1])
    np.testing.assert_allclose(grid.object_from_grid @ [1, 0, 1], [10.75, 22.75, 1])
    np.testing.assert_allclose(grid.object_from_grid @ [0, 1, 1], [10.25, 22.25, 1])
    assert grid.world_file == (0.5, 0.0, 0.0, -0.5, 10.25, 22.75)
    assert grid.extent == (10.0, 20.0, 14.0, 23.0)


def test_grid_rounds_up_and_keeps_upper_left():
    grid = OutputGrid.from_resolution((0.0, 0.0, 10.0, 5.0), 3.0)
    assert (grid.width, grid.height) == (4, 2)
    assert grid.xmin == 0.0 and grid.ymax == 5.0
    assert grid.xmax == 12.0 and grid.ymin == -1.0


def test_grid_from_size():
    g = OutputGrid.from_size((0.0, 0.0, 100.0, 50.0), 200)
    assert (g.width, g.height, g.res) == (200, 100, 0.5)
    g = OutputGrid.from_size((0.0, 0.0, 100.0, 50.0), 100, 100)
    assert (g.width, g.height, g.res) == (100, 100, 1.0)
    assert g.extent == (0.0, -25.0, 100.0, 75.0)  # grown about the centre


def test_grid_errors():
    with pytest.raises(InputError, match="XMIN < XMAX"):
        OutputGrid.from_resolution((1, 0, 0, 1), 0.1)
    with pytest.raises(InputError, match="positive"):
        OutputGrid.from_resolution((0, 0, 1, 1), -1)
    with pytest.raises(OutputError, match=r"50000 x 40000 pixels \(2000.0 MP\).*--max-pixels"):
        OutputGrid.from_resolution((0, 0, 50000, 40000), 1.0).check_size()


# --- warp against OpenCV and scikit-image --------------------------------------------


H_GENERAL = np.array([[1.1, 0.05, 30.0], [0.02, 0.9, 50.0], [1e-5, 2e-5, 1.0]])


@pytest.mark.parametrize("tile", [4096, 300, 61])
def test_warp_matches_opencv_in_tiles(tile):
    src = texture(700, 900)
    ref = cv2.warpPerspective(src, H_GENERAL, (800, 600),
                              flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    out = warp_array(src, H_GENERAL, (600, 800), tile=tile)
    assert out.shape == ref.shape and out.dtype == np.uint8
    assert np.abs(out.astype(int) - ref).max() <= 1


def test_warp_matches_scikit_image():
    """scikit-image's ``warp`` with the same inverse map is an independent reference
    (same pixel-centre convention, its own bilinear interpolation)."""
    src = texture(400, 500, channels=1, dtype=np.float32)
    out = warp_array(src, H_GENERAL, (300, 400))
    ref = sk_warp(src, ProjectiveTransform(H_GENERAL), output_shape=(300, 400), order=1,
                  mode="constant", cval=0.0, preserve_range=True)
    inner = (slice(2, -2), slice(2, -2))
    assert np.abs(out[inner] - ref[inner]).max() < 2e-3


def test_warp_convention_is_col_row_and_centres():
    """An asymmetric pure translation: output (j, i) samples source (j + 3, i + 7)."""
    src = np.zeros((50, 60), np.uint8)
    src[20, 10] = 255  # row 20, col 10
    H = np.array([[1.0, 0, 3.0], [0, 1.0, 7.0], [0, 0, 1.0]])
    out = warp_array(src, H, (50, 60), interp="nearest")
    assert np.argwhere(out == 255).tolist() == [[13, 7]]


@pytest.mark.parametrize("dtype, channels", [(np.uint16, 1), (np.float32, 3), (np.uint8, 4)])
def test_warp_keeps_dtype_and_channels(dtype, channels):
    src = texture(100, 120, channels=channels, dtype=dtype)
    out = warp_array(src, H_GENERAL * [[1, 1, 0.1], [1, 1, 0.1], [1, 1, 1]], (80, 90))
    assert out.dtype == dtype
    assert out.shape == ((80, 90) if channels == 1 else (80, 90, channels))


def test_horizon_is_background_not_mirror():
    """Beyond the horizon ``w <= 0`` OpenCV would sample mirrored content; we do not."""
    src = np.full((400, 400), 200, np.uint8)
    # w = 1 - j / 100: the horizon is the output column j = 100; on both sides the
    # source position (100 + (0.5 i) / w, 100 + (0.1 i + 20) / w) lies inside the image
    H = np.array([[-1.0, 0.5, 100.0], [-1.0, 0.1, 120.0], [-0.01, 0, 1.0]])
    raw = cv2.warpPerspective(src, H, (200, 100), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP)
    assert (raw[:, 150:] == 200).mean() > 0.9  # OpenCV alone shows mirrored pixels there
    for tile in (4096, 64):
        out = warp_array(src, H, (100, 200), interp="nearest", background=(7, 7, 7), tile=tile)
        assert (out[:, 100:] == 7).all()
        assert (out[:, :60] == 200).all()


def test_transparent_background_adds_alpha():
    src = texture(100, 100)
    H = np.array([[1.0, 0, -50.0], [0, 1.0, -50.0], [0, 0, 1.0]])
    out = warp_array(src, H, (100, 100), background="transparent")
    assert out.shape == (100, 100, 4)
    assert (out[:40, :, 3] == 0).all() and (out[60:, 60:, 3] == 255).all()
    np.testing.assert_array_equal(out[60:, 60:, :3], src[10:50, 10:50])


def test_rgba_is_warped_premultiplied():
    """A transparent red pixel next to opaque blue must not tint the blue."""
    src = np.zeros((20, 20, 4), np.uint8)
    src[:, :10] = (0, 0, 255, 0)  # BGRA: red, fully transparent
    src[:, 10:] = (255, 0, 0, 255)  # opaque blue
    H = np.array([[0.5, 0, 0.25], [0, 1.0, 0], [0, 0, 1.0]])  # 2x magnification in x
    out = warp_array(src, H, (20, 40))
    edge = out[5, 18:22]
    assert (edge[:, 2] == 0).all()  # no red anywhere near the seam
    assert edge[-1, 3] == 255 and 0 < edge[1, 3] < 255


def test_colour_background_order():
    src = np.zeros((10, 10, 3), np.uint8)
    H = np.array([[1.0, 0, 100.0], [0, 1.0, 0], [0, 0, 1.0]])
    out = warp_array(src, H, (5, 5), background=parse_background("10,20,30"))
    assert out[0, 0].tolist() == [30, 20, 10]  # stored BGR


def test_parse_background_errors():
    with pytest.raises(InputError, match="transparent"):
        parse_background("blue")
    with pytest.raises(InputError, match="outside 0..255"):
        warp_array(np.zeros((4, 4, 3), np.uint8), np.eye(3), (4, 4),
                   background=parse_background("300,0,0"))


def test_wide_output_beyond_shrt_max():
    """A 40000 px wide output, warped in tiles (``cv2.remap`` asserts sizes below
    SHRT_MAX, opencv/opencv#26860; the tiles keep every OpenCV call below it)."""
    src = texture(64, 2000)
    H = np.array([[0.05, 0, 0.0], [0, 1.0, 0], [0, 0, 1.0]])  # output col j → source 0.05 j
    out = warp_array(src, H, (64, 40000), interp="nearest")
    assert out.shape == (64, 40000, 3)
    j = np.array([0, 20, 12345, 39989])
    np.testing.assert_array_equal(out[10, j], src[10, np.round(0.05 * j).astype(int)])


# --- reduction ------------------------------------------------------------------------


def test_local_scale_and_reduction_factor():
    H = np.diag([4.0, 4.0, 1.0])
    np.testing.assert_allclose(local_scale(H, np.array([[0.0, 0], [10, 5]])), [4.0, 4.0])
    assert reduction_factor(H, (100, 100)) == 4
    assert reduction_factor(np.diag([12.5, 12.5, 1.0]), (100, 100)) == 8
    assert reduction_factor(np.diag([2.0, 2.0, 1.0]), (100, 100)) == 2
    assert reduction_factor(np.diag([1.9, 1.9, 1.0]), (100, 100)) == 1
    # anisotropic: 8x coarser along x but only 3x along y → reduce by 2
    assert reduction_factor(np.diag([8.0, 3.0, 1.0]), (100, 100)) == 2
    # a perspective grid is reduced only by what its finest part allows
    Hp = np.array([[6.0, 0, 0], [0, 6.0, 0], [0.05, 0, 1.0]])  # 6x at j=0, ~1x at j=99
    assert reduction_factor(Hp, (100, 100)) == 1


def test_antialiasing_on_a_coarse_output(tmp_path):
    """White noise rectified 4x coarser: the pre-reduction averages 4 x 4 source pixels
    (standard deviation / 4); without it bilinear sampling averages at most 2 x 2 (/ 2)."""
    from rectify.pipeline import WarpOptions, warp_file
    from rectify.warp import OutputGrid

    img = np.random.default_rng(7).integers(0, 256, (1000, 2000), dtype=np.uint8)
    sigma = img.std()
    src = tmp_path / "noise.png"
    cv2.imwrite(str(src), img)
    grid = OutputGrid.from_resolution((0, 0, 2000, 1000), 4.0)
    # object (x, y) = (col + 0.5, 1000 - row - 0.5): pixel edges at integers
    H = np.array([[1.0, 0, -0.5], [0, -1.0, 999.5], [0, 0, 1.0]])
    smooth = warp_file(src, H, grid, tmp_path / "a.png")
    assert smooth.reduction == 4
    warp_file(src, H, grid, tmp_path / "b.png", WarpOptions(antialias=False))
    a = cv2.imread(str(tmp_path / "a.png"), cv2.IMREAD_UNCHANGED).astype(float)
    b = cv2.imread(str(tmp_path / "b.png"), cv2.IMREAD_UNCHANGED).astype(float)
    assert a[2:-2, 2:-2].std() < 0.3 * sigma
    assert b[2:-2, 2:-2].std() > 0.45 * sigma


def test_source_footprint_beyond_shrt_max_is_split():
    """A 40000 px wide source sampled every 40th column by nearest neighbour: the tile's
    footprint exceeds OpenCV's 16-bit limit, so the tile is split until each part fits."""
    src = texture(16, 40000, channels=1)
    H = np.array([[40.0, 0, 0.0], [0, 1.0, 0], [0, 0, 1.0]])
    out = warp_array(src, H, (16, 1000), interp="nearest")
    np.testing.assert_array_equal(out, src[:, ::40])
