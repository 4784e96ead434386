"""Tests of rectify.warp: output grids, the tiled warp, footprint edge, horizon, alpha,
backgrounds, memory, reduction."""

import tracemalloc

import cv2
import numpy as np
import pytest
from skimage.transform import ProjectiveTransform
from skimage.transform import warp as sk_warp

from rectify.errors import InputError, OutputError
from rectify.image.alpha import premultiply, unpremultiply
from rectify.sampler import INTERPOLATIONS, Source, translation
from rectify.warp import OutputGrid, local_scale, parse_background, reduction_factor, warp_array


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
    with pytest.raises(OutputError, match=r"50000 x 40000 pixels \(2000 MP\), more than "
                       r"the limit of 500 MP.*--max-pixels"):
        OutputGrid.from_resolution((0, 0, 50000, 40000), 1.0).check_size()
    with pytest.raises(OutputError, match=r"\(0.36 MP\), more than the limit of 0.1 MP"):
        OutputGrid.from_resolution((0, 0, 600, 600), 1.0).check_size(100_000)


# --- warp against OpenCV and scikit-image --------------------------------------------


H_GENERAL = np.array([[1.1, 0.05, 30.0], [0.02, 0.9, 50.0], [1e-5, 2e-5, 1.0]])


def footprint(H, shape, src_shape, valid_sign=1.0):
    """The output pixels whose centre maps into the source's pixel-edge rectangle on the
    valid side of the horizon, evaluated pixel by pixel (the rule, stated directly)."""
    jj, ii = np.meshgrid(np.arange(shape[1], dtype=float), np.arange(shape[0], dtype=float))
    u, v, w = (H[k, 0] * jj + H[k, 1] * ii + H[k, 2] for k in range(3))
    with np.errstate(divide="ignore", invalid="ignore"):
        col, row = u / w, v / w
    return ((w * valid_sign > 0) & (col >= -0.5) & (col <= src_shape[1] - 0.5)
            & (row >= -0.5) & (row <= src_shape[0] - 0.5))


def reference_warp(src, H, shape, interp=cv2.INTER_LINEAR, fill=0):
    """One whole-image OpenCV warp, edge pixels replicated, outside the footprint ``fill``."""
    ref = cv2.warpPerspective(src, H, shape[::-1], flags=interp | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_REPLICATE)
    ref[~footprint(H, shape, src.shape)] = fill
    return ref


@pytest.mark.parametrize("tile", [4096, 300, 61])
def test_warp_matches_opencv_in_tiles(tile):
    src = texture(700, 900)
    ref = reference_warp(src, H_GENERAL, (600, 800))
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


@pytest.mark.parametrize("text", ["none", "None", " alpha "])
def test_background_none_is_refused_not_transparent(text):
    """To a GDAL user "none" means no background given: refused, naming both choices."""
    with pytest.raises(InputError, match=r"'transparent'.*leave --background out"):
        parse_background(text)
    assert parse_background("Transparent") == "transparent"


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
    from rectify.jobs import WarpOptions, warp_file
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


# --- footprint edge -------------------------------------------------------------------


@pytest.mark.parametrize("interp", ["nearest", "linear", "cubic", "lanczos"])
def test_edge_keeps_the_source_value_up_to_the_pixel_edge(interp):
    """A 1x1 image magnified 4x covers 4 x 4 output pixels, all of its value: the edge is
    not faded into the background (half a source pixel of blend, wider after reduction)."""
    H = np.array([[0.25, 0, -0.625], [0, 0.25, -0.625], [0, 0, 1.0]])  # col = (j - 1)/4 - 3/8
    inside = np.zeros((6, 6), bool)
    inside[1:5, 1:5] = True
    grey = warp_array(np.full((1, 1), 128, np.uint8), H, (6, 6), interp=interp,
                      background=(7,))
    assert (grey[inside] == 128).all() and (grey[~inside] == 7).all()
    bgr = warp_array(np.full((1, 1, 3), (10, 20, 30), np.uint16), H, (6, 6), interp=interp)
    assert (bgr[inside] == (10, 20, 30)).all() and (bgr[~inside] == 0).all()
    rgba = warp_array(np.full((1, 1, 4), (10, 20, 30, 200), np.uint8), H, (6, 6),
                      interp=interp, background=(1, 2, 3))
    assert (rgba[inside] == (10, 20, 30, 200)).all()
    assert (rgba[~inside] == (3, 2, 1, 255)).all()
    alpha = warp_array(np.full((1, 1), 0.5, np.float32), H, (6, 6), interp=interp,
                       background="transparent")
    np.testing.assert_allclose(alpha[inside], np.broadcast_to((0.5, 0.5, 0.5, 1.0), (16, 4)),
                               rtol=1e-6)  # float32 kernel weights sum to 1 within rounding
    assert (alpha[~inside] == 0).all()


@pytest.mark.parametrize("shift, first_inside", [(-0.51, 1), (-0.49, 0), (-0.5, 0)])
def test_pixel_just_outside_the_edge_is_background(shift, first_inside):
    """Output column j samples source column j + shift; the left pixel edge is at -0.5
    (included), the right one at W - 0.5 = 9.5; rows alike."""
    src = np.full((10, 10), 200, np.uint8)
    for H, axis in ((np.array([[1.0, 0, shift], [0, 1, 0], [0, 0, 1]]), 1),
                    (np.array([[1.0, 0, 0], [0, 1, shift], [0, 0, 1]]), 0)):
        out = warp_array(src, H, (12, 12), background=(9,))
        line = out[5] if axis == 1 else out[:, 5]
        assert (line[:first_inside] == 9).all() and line[first_inside] == 200
        last = int(np.floor(9.5 - shift))  # the last j with j + shift <= 9.5
        assert line[last] == 200 and (line[last + 1:] == 9).all()
    # on the right: j = 9 samples 9.51, outside
    out = warp_array(src, np.array([[1.0, 0, 0.51], [0, 1, 0], [0, 0, 1]]), (10, 10))
    assert out[5, 8] == 200 and out[5, 9] == 0


H_ROTATED = np.array([[np.cos(0.6), -np.sin(0.6), 150.0], [np.sin(0.6), np.cos(0.6), -60.0],
                      [0, 0, 1.0]])
H_HORIZON = np.array([[-1.0, 0.5, 100.0], [-1.0, 0.1, 120.0], [-0.01, 0, 1.0]])


@pytest.mark.parametrize("H", [H_GENERAL, H_ROTATED, H_HORIZON,
                               np.array([[0.7, 0.3, -40], [-0.2, 0.8, 60], [2e-3, -1e-3, 1]])],
                         ids=["perspective", "rotated", "horizon", "steep"])
@pytest.mark.parametrize("tile", [4096, 97, 64])
def test_footprint_is_the_per_pixel_rule(H, tile):
    """The footprint cut tile by tile and row by row (half-planes in the output) is the
    rule evaluated at every pixel centre; inside it a uniform source stays exact."""
    src = np.full((230, 170, 3), 200, np.uint8)
    for interp in ("nearest", "linear", "cubic", "lanczos"):
        out = warp_array(src, H, (300, 400), interp=interp, background=(7, 7, 7), tile=tile)
        inside = footprint(H, (300, 400), src.shape)
        assert 0.05 < inside.mean() < 0.95
        assert (out[inside] == 200).all() and (out[~inside] == 7).all()


def _similarity(scale, angle, tx, ty):
    c, s = scale * np.cos(angle), scale * np.sin(angle)
    return np.array([[c, -s, tx], [s, c, ty], [0, 0, 1.0]])


H_HORIZON_OFF_HALF = H_HORIZON + translation(3e-3, 7e-3) - np.eye(3)


@pytest.mark.parametrize("H", [_similarity(0.27, 0.3, 20, -15), _similarity(2.6, -0.5, -40, 90),
                               H_ROTATED, H_GENERAL, H_HORIZON_OFF_HALF],
                         ids=["magnified", "reduced", "rotated", "perspective", "horizon"])
@pytest.mark.parametrize("interp", ["nearest", "linear", "cubic", "lanczos"])
def test_edges_match_a_whole_image_warp(H, interp):
    """Along the footprint's edge the values are those of one whole-image warp with
    replicated edge pixels: the band next to the edge is sampled like the interior.
    (The horizon case is shifted off exact half-pixel positions, where nearest-neighbour
    rounding may go either way.)"""
    src = texture(230, 170)
    shape = (300, 400)
    ref = reference_warp(src, H, shape, INTERPOLATIONS[interp])
    for tile in (4096, 77):
        out = warp_array(src, H, shape, interp=interp, tile=tile)
        diff = np.abs(out.astype(int) - ref)
        assert diff.max() <= 1 and (diff == 0).mean() > 0.999


def test_valid_sign_selects_the_side_of_the_horizon():
    src = np.full((400, 400), 200, np.uint8)
    for sign in (1.0, -1.0):
        out = warp_array(src, H_HORIZON, (100, 200), valid_sign=sign, background=(7,))
        inside = footprint(H_HORIZON, (100, 200), src.shape, valid_sign=sign)
        assert inside.any() and (out[inside] == 200).all() and (out[~inside] == 7).all()


def test_source_bounds_replace_the_pixel_edges():
    src = np.full((10, 10), 200, np.uint8)
    out = warp_array(src, np.eye(3), (10, 10), source_bounds=(-0.5, -0.5, 5.5, 9.5))
    assert (out[:, :6] == 200).all() and (out[:, 6:] == 0).all()
    with pytest.raises(InputError, match="source bounds"):
        warp_array(src, np.eye(3), (10, 10), source_bounds=(3, 0, 1, 5))
    with pytest.raises(InputError, match="tile"):
        warp_array(src, np.eye(3), (10, 10), tile=0)


# --- alpha and backgrounds -----------------------------------------------------------


def bgra_texture(h, w, dtype=np.uint8):
    """Colour texture with an alpha plane from 0 (some pixels fully transparent) to full."""
    colour = texture(h, w, 3, seed=1, dtype=dtype)
    alpha = texture(h, w, 1, seed=2, dtype=np.float32)
    full = 1.0 if dtype == np.float32 else np.iinfo(dtype).max
    alpha = (np.clip(alpha * 1.6 - 0.3, 0, 1) * full).astype(dtype)
    return np.dstack([colour, alpha])


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
@pytest.mark.parametrize("tile", [4096, 61])
def test_bgra_matches_a_whole_image_premultiplied_warp(dtype, tile):
    """Premultiplied tile by tile into an output of the source's dtype: the same pixels as
    premultiplying the whole source, warping it at once, and dividing the whole output."""
    src = bgra_texture(300, 350, dtype)
    shape = (260, 330)
    pre = premultiply(src)
    ref = cv2.warpPerspective(pre, H_GENERAL, shape[::-1],
                              flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_REPLICATE)
    ref = unpremultiply(ref, dtype=dtype)
    inside = footprint(H_GENERAL, shape, src.shape)
    ref[~inside] = 0
    out = warp_array(src, H_GENERAL, shape, tile=tile)
    assert out.dtype == dtype and out.shape == shape + (4,)
    assert (src[..., 3] == 0).any() and 0.1 < inside.mean() < 0.99
    step = 1.0 if dtype != np.float32 else 1e-5
    assert np.abs(out.astype(np.float64) - ref).max() <= step
    assert (out[~inside] == 0).all()


def test_rgba_colour_background_is_opaque_outside_only():
    """A colour background on a BGRA source fills the outside with that colour at full
    alpha; transparent source pixels inside the footprint stay transparent."""
    src = np.zeros((10, 10, 4), np.uint8)
    src[:, :5] = (0, 0, 255, 0)  # transparent red
    src[:, 5:] = (200, 100, 50, 255)  # opaque
    H = np.array([[1.0, 0, 0], [0, 1.0, -5.0], [0, 0, 1.0]])  # output rows 0..4 outside
    out = warp_array(src, H, (15, 10), interp="nearest", background=(255, 255, 255))
    assert (out[:5] == (255, 255, 255, 255)).all()
    assert (out[5:, :5, 3] == 0).all() and (out[5:, 5:] == (200, 100, 50, 255)).all()
    assert (warp_array(src, H, (15, 10), interp="nearest")[:5] == 0).all()
    src16 = src.astype(np.uint16) * 257
    out16 = warp_array(src16, H, (15, 10), interp="nearest", background=(1000, 2, 3))
    assert out16[0, 0].tolist() == [3, 2, 1000, 65535]


@pytest.mark.parametrize("channels", [1, 3, 4])
def test_background_range_is_checked_for_every_channel_count(channels):
    H = np.array([[1.0, 0, 100.0], [0, 1.0, 0], [0, 0, 1.0]])
    src8 = np.zeros((4, 4, channels), np.uint8)
    for bad in ((1000,), (-1,), (0, 0, 256)):
        with pytest.raises(InputError, match=r"outside 0\.\.255 for uint8"):
            warp_array(src8, H, (4, 4), background=bad)
    with pytest.raises(InputError, match=r"70000 is outside 0\.\.65535 for uint16"):
        warp_array(src8.astype(np.uint16), H, (4, 4), background=(70000,))
    with pytest.raises(InputError, match=r"-0\.5 is outside 0\.\.inf for float32"):
        warp_array(src8.astype(np.float32), H, (4, 4), background=(-0.5,))
    out = warp_array(src8.astype(np.uint16), H, (4, 4), background=(1000,))
    assert (out[..., :3] == 1000).all()


def test_source_prepares_crops_and_checks_the_background():
    """A crop as sampled: premultiplied float32 for BGRA, an added alpha plane for
    "transparent"; the checked background as border and fill."""
    bgra = bgra_texture(20, 30)
    source = Source.of(bgra, (10, 20, 30))
    work = source.crop((0, 0, 30, 20))
    assert source.premultiplied and work.dtype == np.float32
    np.testing.assert_array_equal(work, premultiply(bgra))
    assert source.border == (30, 20, 10, 255.0) and source.fill.tolist() == [30, 20, 10, 255]
    grey = texture(20, 30, 1)
    source = Source.of(grey, "transparent")
    work = source.crop((5, 2, 30, 20))
    assert not source.premultiplied and work.shape == (18, 25, 4) and (work[..., 3] == 255).all()
    assert (work[..., 0] == grey[2:, 5:]).all() and source.fill.tolist() == [0, 0, 0, 0]
    source = Source.of(grey, (10, 20, 30))
    assert source.crop((0, 0, 30, 20)) is not None and not source.prepared
    assert source.fill == round(0.299 * 10 + 0.587 * 20 + 0.114 * 30)
    with pytest.raises(InputError, match="outside"):
        Source.of(grey, (300,))


# --- memory ---------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["bgra", "transparent"])
def test_peak_memory_is_the_output_and_a_few_tiles(kind):
    """With alpha, the work arrays are one tile's: no float32 output, no premultiplied or
    alpha-extended copy of the whole source. tracemalloc sees numpy's (and OpenCV's
    returned) arrays; the source exists before tracing starts."""
    src = bgra_texture(1500, 1600) if kind == "bgra" else texture(1500, 1600)
    H = np.array([[1.05, 0.02, -30.0], [0.01, 1.02, -20.0], [2e-5, 1e-5, 1.0]])
    tile = 256
    background = None if kind == "bgra" else "transparent"
    tracemalloc.start()
    try:
        out = warp_array(src, H, (1500, 1600), tile=tile, background=background)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert out.dtype == np.uint8 and out.shape == (1500, 1600, 4)
    few_tiles = 6 * tile * tile * 4 * 4  # six float32 BGRA tiles
    assert out.nbytes < peak < out.nbytes + few_tiles


def test_absurd_grid_sizes_are_refused_with_a_message():
    with pytest.raises(OutputError, match=r"the output would be 1e\+300 x 1e\+300 pixels"):
        OutputGrid.from_resolution((0, 0, 1, 1), 1e-300)
    with pytest.raises(OutputError, match="inf x inf pixels"):
        OutputGrid.from_resolution((-1e300, -1e300, 1e300, 1e300), 1e-10)


def test_sees_source_agrees_with_the_warp():
    """``sees_source`` says exactly whether ``warp_array`` shows any source pixel, for
    random homographies, footprints inside, beside and across the grid (seeded)."""
    from rectify.warp import sees_source

    rng = np.random.default_rng(12)
    src = np.full((40, 50), 200, np.uint8)
    seen = 0
    for _ in range(200):
        H = np.eye(3) + rng.normal(0, [[0.3, 0.3, 40], [0.3, 0.3, 40], [0.002, 0.002, 0.1]])
        shape = tuple(int(v) for v in rng.integers(1, 60, 2))
        out = warp_array(src, H, shape, interp="nearest", background="transparent")
        expected = bool(np.any(out[..., 3] > 0))
        assert sees_source(H, shape, bounds=(-0.5, -0.5, 49.5, 39.5)) == expected
        seen += expected
    assert 20 < seen < 180  # both answers were tried


@pytest.mark.parametrize("text", ["-1", "-0", "10,-0.5,3"])
def test_a_negative_background_is_refused_by_the_library(text):
    """No pixel type holds a negative value; the rule lives in parse_background, which
    WarpOptions runs when it is made (before any file is read)."""
    from rectify.errors import OptionError
    from rectify.jobs import WarpOptions

    with pytest.raises(InputError, match="expected values of 0 or more"):
        parse_background(text)
    with pytest.raises(OptionError) as info:
        WarpOptions(background=text)
    assert info.value.names == ("background",)
    assert parse_background("0,0.5,255") == (0.0, 0.5, 255.0)
