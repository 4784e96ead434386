"""``rectify calibrate`` on chessboards rendered through a known distorted camera.

Each view is rendered per supersample (4 x 4 a pixel): the distorted sample is undistorted
by OpenCV (``cv2.undistortPoints`` iterated to 1e-12, an implementation independent of
rectify's, on pixels two apart and linear in between: within 0.002 px, checked), the ray
is cut with the board plane, and the sample takes the colour of the square it hits; the
box average of the samples antialiases the edges so that corners are found to a small
fraction of a pixel.
"""

from __future__ import annotations

import json
import math
import re

import cv2
import numpy as np
import pytest
from conftest import invoke

from rectify.errors import InputError
from rectify.jobs.calibrate import (
    PARAMETERS,
    Calibration,
    calibrate_files,
    find_board,
    frame_fold,
)
from rectify.lens import Lens, read_lens

WIDTH, HEIGHT = 800, 600
# fx != fy and cx, cy off-centre, so that a swap of the axes cannot pass
K_TRUE = np.array([[700.0, 0.0, 412.3], [0.0, 704.2, 291.6], [0.0, 0.0, 1.0]])
D_TRUE = np.array([-0.2, 0.05, 0.0008, -0.0005, 0.0])  # k1 k2 p1 p2 k3
BOARD = (9, 6)  # inner corners: 10 x 7 squares
SQUARE = 25.0  # mm
SUPERSAMPLE = 4
N_VIEWS = 10
BLACK, WHITE, BACKGROUND = 30, 225, 110


#: Pixels between the points OpenCV undistorts; the smooth map is linear in between.
RAY_STEP = 2


def _ray_grid() -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates ``(u, v)`` of the coarse grid that OpenCV undistorts: one step
    beyond the frame on each side, offset so that a linear resize by ``RAY_STEP·s`` puts
    sample ``m`` of the fine grid (after cropping ``RAY_STEP·s``) at ``(m + 0.5)/s − 0.5``."""
    start = -RAY_STEP / 2 - 0.5
    return (start + RAY_STEP * np.arange(WIDTH // RAY_STEP + 2),
            start + RAY_STEP * np.arange(HEIGHT // RAY_STEP + 2))


def undistorted(pixels: np.ndarray) -> np.ndarray:
    """OpenCV's normalized ideal coordinates of distorted pixels (…, 2), to 1e-12."""
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    flat = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
    return cv2.undistortPoints(flat, K_TRUE, D_TRUE, None, None, None,
                               criteria).reshape(np.shape(pixels))


def _rays() -> np.ndarray:
    """Undistorted normalized coordinates (H·s, W·s, 2) of every supersample: the centres
    ``(m + 0.5)/s − 0.5`` of each pixel's ``s × s`` sub-pixels (checked against OpenCV in
    :func:`test_the_rendering_rays_are_opencvs`)."""
    u, v = _ray_grid()
    coarse = undistorted(np.stack(np.meshgrid(u, v), axis=-1)).astype(np.float32)
    scale = RAY_STEP * SUPERSAMPLE  # resize's float path interpolates exactly linearly
    fine = cv2.resize(coarse, (len(u) * scale, len(v) * scale), interpolation=cv2.INTER_LINEAR)
    return np.ascontiguousarray(fine[scale:scale + HEIGHT * SUPERSAMPLE,
                                     scale:scale + WIDTH * SUPERSAMPLE])


def _board_texture() -> np.ndarray:
    """One texel a square: texel ``(l, k)`` is square ``(k − 2, l − 2)``, the 10 x 7
    squares framed by one square of white margin."""
    cols, rows = BOARD
    texture = np.full((rows + 3, cols + 3), WHITE, np.uint8)
    l, k = np.mgrid[0:rows + 3, 0:cols + 3]
    texture[(k >= 1) & (k <= cols + 1) & (l >= 1) & (l <= rows + 1) & ((k + l) % 2 == 0)] = BLACK
    return texture


def render(rays: np.ndarray, rvec, tvec) -> np.ndarray:
    """The board seen from the pose ``(rvec, tvec)`` (board → camera, OpenCV's): inner
    corner ``(j, i)`` at ``(j, i, 0) · SQUARE`` on the board, grey beyond its margin."""
    camera_from_board = cv2.Rodrigues(np.asarray(rvec, dtype=float))[0]
    # the board plane z = 0 maps to the normalized image plane by [r1 r2 t]
    image_from_board = np.column_stack([camera_from_board[:, :2], tvec])
    # texel coordinates, less 0.5: nearest-texel lookup then takes floor(square) + 2
    texel_from_board = np.array([[1 / SQUARE, 0, 1.5], [0, 1 / SQUARE, 1.5], [0, 0, 1]])
    texel = cv2.perspectiveTransform(rays.reshape(-1, 1, 2),
                                     texel_from_board @ np.linalg.inv(image_from_board))
    fine = cv2.remap(_board_texture(), texel.reshape(rays.shape), None, cv2.INTER_NEAREST,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=BACKGROUND)
    return cv2.resize(fine, (WIDTH, HEIGHT), interpolation=cv2.INTER_AREA)


def board_poses(n: int, seed: int = 7) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` seeded poses: the board tilted 20–40° about a random axis, 230–330 mm away,
    covering at least 35 % of the frame with its margin inside the frame."""
    rng = np.random.default_rng(seed)
    cols, rows = BOARD
    outline = np.array([[-2, -2, 0], [cols + 1, -2, 0], [cols + 1, rows + 1, 0],
                        [-2, rows + 1, 0]], dtype=float) * SQUARE
    centre = np.array([(cols - 1) / 2, (rows - 1) / 2, 0.0]) * SQUARE
    poses = []
    while len(poses) < n:
        azimuth = rng.uniform(0, 2 * np.pi)
        tilt = np.array([np.cos(azimuth), np.sin(azimuth), 0.0]) * np.radians(
            rng.uniform(20, 40))
        camera_from_board = cv2.Rodrigues(tilt)[0] @ cv2.Rodrigues(
            np.array([0.0, 0.0, rng.uniform(-0.5, 0.5)]))[0]
        distance = rng.uniform(230, 330)
        shift = np.array([*rng.uniform(-0.2, 0.2, 2) * distance, distance])
        tvec = shift - camera_from_board @ centre
        rvec = cv2.Rodrigues(camera_from_board)[0].ravel()
        seen = cv2.projectPoints(outline, rvec, tvec, K_TRUE, D_TRUE)[0].reshape(-1, 2)
        inside = (seen.min() >= 5 and (seen[:, 0] <= WIDTH - 6).all()
                  and (seen[:, 1] <= HEIGHT - 6).all())
        if inside and cv2.contourArea(seen.astype(np.float32)) >= 0.35 * WIDTH * HEIGHT:
            poses.append((rvec, tvec))
    return poses


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """The views as PNG files ``v0.png`` …, their poses, a plain grey ``grey.png``, and
    the rays they were rendered with."""
    folder = tmp_path_factory.mktemp("calibrate")
    rays = _rays()
    poses = board_poses(N_VIEWS)
    views = []
    for k, (rvec, tvec) in enumerate(poses):
        views.append(folder / f"v{k}.png")
        cv2.imwrite(str(views[-1]), render(rays, rvec, tvec))
    grey = folder / "grey.png"
    cv2.imwrite(str(grey), np.full((HEIGHT, WIDTH), BACKGROUND, np.uint8))
    return {"folder": folder, "views": views, "poses": poses, "grey": grey, "rays": rays}


@pytest.fixture(scope="module")
def calibrated(scene):
    """``rectify calibrate`` over the views and the grey image: result and its file."""
    from typer.testing import CliRunner

    out = scene["folder"] / "camera.yml"
    result = invoke(CliRunner(), "calibrate", *scene["views"][:5], scene["grey"],
                    *scene["views"][5:], "--board", "9x6", "--square", SQUARE, "-o", out)
    return result, out


def true_corners(rvec, tvec) -> np.ndarray:
    cols, rows = BOARD
    j, i = np.meshgrid(np.arange(cols), np.arange(rows))
    board = np.column_stack([j.ravel(), i.ravel(), np.zeros(cols * rows)]) * SQUARE
    return cv2.projectPoints(board, rvec, tvec, K_TRUE, D_TRUE)[0].reshape(-1, 2)


def corner_error(found: np.ndarray, truth: np.ndarray) -> float:
    """Largest distance (px) between corresponding corners, in whichever of OpenCV's two
    orders (from either end of the board) the corners were found."""
    return min(float(np.hypot(*(f - truth).T).max()) for f in (found, found[::-1]))


# -- the calibration recovers the camera ---------------------------------------------------

def test_calibrate_recovers_the_camera_it_was_rendered_through(calibrated):
    result, out = calibrated
    assert result.exit_code == 0, result.stderr
    lens = read_lens(out)
    fx, fy = K_TRUE[0, 0], K_TRUE[1, 1]
    assert lens.fx == pytest.approx(fx, rel=0.005) and lens.fy == pytest.approx(fy, rel=0.005)
    # fy − fx is 4.2 px: x and y swapped anywhere would show here
    assert lens.fy - lens.fx == pytest.approx(fy - fx, abs=1.0)
    assert lens.k1 == pytest.approx(D_TRUE[0], rel=0.05)
    assert (lens.cx, lens.cy) == pytest.approx((K_TRUE[0, 2], K_TRUE[1, 2]), abs=1.0)
    assert (lens.width, lens.height) == (WIDTH, HEIGHT)


def test_the_file_reads_back_with_opencv_and_rectify(calibrated):
    result, out = calibrated
    assert result.exit_code == 0, result.stderr
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)
    try:
        k = fs.getNode("camera_matrix").mat()
        d = fs.getNode("distortion_coefficients").mat()
        size = (int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real()))
    finally:
        fs.release()
    lens = read_lens(out)
    assert size == (WIDTH, HEIGHT) and d.size == 5
    assert np.array_equal(k, lens.camera_matrix)
    assert np.array_equal(d.ravel(), lens.distortion)
    printed = dict(re.findall(r"(\w+) (\S+) ± \S+", result.stdout))
    assert list(printed) == list(PARAMETERS)
    assert all(printed[n] == f"{getattr(lens, n):.3f}" for n in ("fx", "fy", "cx", "cy"))
    assert all(printed[n] == f"{getattr(lens, n):.6g}" for n in ("k1", "k2", "p1", "p2", "k3"))


def test_each_view_is_reported_and_the_grey_one_named(calibrated, scene):
    result, out = calibrated
    assert result.exit_code == 0, result.stderr
    lines = result.stdout.splitlines()
    rows = {row[0]: row[1:] for row in (line.rsplit(None, 3) for line in lines[1:N_VIEWS + 1])}
    assert sorted(rows) == sorted(str(v) for v in scene["views"])
    assert all(0 < float(r[0]) < 0.2 for r in rows.values())  # RMS px
    assert f"{N_VIEWS} views with a board, RMS 0." in lines[N_VIEWS + 1]
    assert result.stderr.splitlines() == [f"no board found in: {scene['grey']}",
                                          f"wrote {out}"]


@pytest.fixture(scope="module")
def from_library(scene):
    """:func:`calibrate_files` over the views, written as JSON: result and file."""
    out = scene["folder"] / "camera.json"
    return calibrate_files(scene["views"], board=(9, 6), square=SQUARE, output=out), out


def test_distances_and_tilts_are_the_rendered_poses(from_library, scene):
    """In the unit of ``square``: the board's centre from the projection centre, and its
    tilt, as rendered."""
    got, out = from_library
    assert isinstance(got, Calibration) and got.output == out and got.without_board == ()
    assert got.fold is None
    centre = np.array([(BOARD[0] - 1) / 2, (BOARD[1] - 1) / 2, 0.0]) * SQUARE
    for view, (rvec, tvec) in zip(got.views, scene["poses"]):
        camera_from_board = cv2.Rodrigues(rvec)[0]
        distance = np.linalg.norm(camera_from_board @ centre + tvec)
        assert view.distance == pytest.approx(distance, rel=0.002)
        assert math.degrees(view.tilt) == pytest.approx(
            math.degrees(math.acos(camera_from_board[2, 2])), abs=0.2)
    rms = np.sqrt(np.mean([v.rms ** 2 for v in got.views]))  # same corners in every view
    assert got.rms == pytest.approx(rms, rel=1e-4)


def test_the_json_file_reads_back(from_library):
    got, out = from_library
    doc = json.loads(out.read_text())
    assert doc["image_size"] == [WIDTH, HEIGHT] and len(doc["distortion"]) == 5
    assert read_lens(out) == got.lens


def test_the_standard_deviations_bracket_the_truth(from_library, scene):
    """The truth within 4 σ of fx, fy, cx, cy and k1 (errors of 0.04, 0.004, 0.17, 0.13 px
    and 5e-5 against σ of 0.13, 0.13, 0.2, 0.13 px and 0.002 when written): a distortion
    coefficient's σ given to a focal length would fail. Three copies of one view leave
    the lens far less determined than three views from different sides."""
    got, _ = from_library
    truth = {"fx": K_TRUE[0, 0], "fy": K_TRUE[1, 1], "cx": K_TRUE[0, 2], "cy": K_TRUE[1, 2],
             "k1": D_TRUE[0]}
    sigma = dict(zip(PARAMETERS, got.sigma))
    for name, value in truth.items():
        assert 0 < sigma[name] and abs(getattr(got.lens, name) - value) < 4 * sigma[name], name
    folder = scene["folder"]
    copies = [folder / f"copy{k}.png" for k in range(3)]
    for copy in copies:
        copy.write_bytes(scene["views"][0].read_bytes())
    one_side = calibrate_files(copies, board=BOARD).sigma[0]
    three_sides = calibrate_files(scene["views"][:3], board=BOARD).sigma[0]
    assert one_side > 10 * three_sides


def test_the_rendering_rays_are_opencvs(scene):
    """The interpolated rays of :func:`_rays` are OpenCV's undistortion of the supersample
    centres, and the supersamples are where :func:`render` assumes them (a half-pixel or
    sub-pixel shift, or x and y swapped, would show)."""
    rays = scene["rays"]
    rng = np.random.default_rng(5)
    rows = rng.integers(0, rays.shape[0], 5000)
    cols = rng.integers(0, rays.shape[1], 5000)
    centres = np.column_stack([cols, rows]) / SUPERSAMPLE + (0.5 / SUPERSAMPLE - 0.5)
    error = (rays[rows, cols] - undistorted(centres)) * (K_TRUE[0, 0], K_TRUE[1, 1])
    assert np.hypot(*error.T).max() < 0.002  # px


def test_corners_are_found_at_the_rendered_positions(scene):
    grey = cv2.imread(str(scene["views"][0]), cv2.IMREAD_GRAYSCALE)
    truth = true_corners(*scene["poses"][0])
    assert corner_error(find_board(grey, BOARD), truth) < 0.25
    # a view longer than DETECT_SIZE is searched reduced; the corners are full-resolution
    double = cv2.resize(grey, (2 * WIDTH, 2 * HEIGHT), interpolation=cv2.INTER_CUBIC)
    assert corner_error(find_board(double, BOARD), (truth + 0.5) * 2 - 0.5) < 1.0
    assert find_board(cv2.imread(str(scene["grey"]), cv2.IMREAD_GRAYSCALE), BOARD) is None


def test_views_are_their_stored_pixels_in_any_format(scene, tmp_path, runner):
    """JPEGs tagged with EXIF orientation 6 are calibrated as stored (shown turned, they
    would be 600 x 800 and refused); 16-bit colour and BGRA views are found too."""
    from PIL import Image

    views = list(scene["views"][:6])
    exif = Image.Exif()
    exif[0x0112] = 6
    for k in (0, 3):  # the first view and another: both sizes are the stored ones
        pil = Image.fromarray(cv2.imread(str(views[k]), cv2.IMREAD_GRAYSCALE))
        views[k] = tmp_path / f"turned{k}.jpg"
        pil.save(views[k], quality=98, exif=exif)
    grey = cv2.imread(str(views[1]), cv2.IMREAD_GRAYSCALE)
    views[1] = tmp_path / "deep.png"
    cv2.imwrite(str(views[1]), cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR).astype(np.uint16) * 257)
    grey = cv2.imread(str(views[2]), cv2.IMREAD_GRAYSCALE)
    views[2] = tmp_path / "alpha.png"
    cv2.imwrite(str(views[2]), cv2.cvtColor(grey, cv2.COLOR_GRAY2BGRA))
    out = tmp_path / "camera.xml"
    r = invoke(runner, "calibrate", *views, "--board", "9x6", "-o", out)
    assert r.exit_code == 0, r.stderr
    assert "no board" not in r.stderr and str(views[0]) in r.stdout
    assert out.read_text().startswith("<?xml")
    lens = read_lens(out)
    assert (lens.width, lens.height) == (WIDTH, HEIGHT)
    assert lens.fx == pytest.approx(K_TRUE[0, 0], rel=0.005)


def test_a_lens_that_folds_back_inside_the_frame_is_found():
    """The principal point (600, 150) of an 800 x 600 frame: the bottom-left corner is the
    farthest (normalized radius 1.07, the top-left 0.88); with k1 = −0.157 the model's
    distorted radius peaks at 0.97, so only pixels near (0, 599) cannot be undistorted."""
    lens = Lens(fx=700, fy=704, cx=600, cy=150, width=800, height=600, k1=-0.157)
    assert frame_fold(lens) == (0.0, 599.0)
    assert frame_fold(Lens(700, 704, 412.3, 291.6, 800, 600, k1=-0.2, k2=0.05)) is None


def test_help_says_the_views_are_the_stored_pixels(runner):
    r = invoke(runner, "calibrate", "--help")
    assert r.exit_code == 0
    assert "EXIF orientation not applied" in " ".join(r.stdout.split())


# -- refusals -----------------------------------------------------------------------------

def one_error_line(result, code: int = 1) -> str:
    assert result.exit_code == code, result.stdout + result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert result.stdout == ""
    return lines[0]


def grey_views(folder, n: int) -> list:
    paths = [folder / f"blank{k}.png" for k in range(n)]
    for k, path in enumerate(paths):
        cv2.imwrite(str(path), np.full((HEIGHT, WIDTH), 60 + 40 * k, np.uint8))
    return paths


def test_no_board_anywhere_is_one_error_and_no_file(tmp_path, runner):
    out = tmp_path / "camera.yml"
    blanks = grey_views(tmp_path, 3)
    line = one_error_line(invoke(runner, "calibrate", *blanks, "--board", "9x6", "-o", out))
    assert "found in 0 of 3 views, at least 3 needed" in line
    assert f"none in: {blanks[0]}, {blanks[1]}, {blanks[2]}" in line
    assert sorted(tmp_path.iterdir()) == sorted(blanks)


def test_too_few_boards_names_the_views_without(scene, tmp_path, runner):
    out = tmp_path / "camera.yml"
    views = [scene["views"][0], scene["grey"], scene["views"][1]]
    line = one_error_line(invoke(runner, "calibrate", *views, "--board", "9x6", "-o", out))
    assert line.endswith(f"found in 2 of 3 views, at least 3 needed; none in: {scene['grey']}")
    assert not out.exists()


def test_an_existing_output_is_refused_before_any_work(scene, tmp_path, runner):
    out = tmp_path / "camera.yml"
    out.write_text("mine\n")
    blanks = grey_views(tmp_path, 3)  # were they read, the error would be about boards
    line = one_error_line(invoke(runner, "calibrate", *blanks, "--board", "9x6", "-o", out))
    assert line == f"error: {out}: exists already (use --overwrite to replace it)"
    assert out.read_text() == "mine\n"
    r = invoke(runner, "calibrate", *scene["views"][:4], "--board", "9x6", "-o", out,
               "--overwrite")
    assert r.exit_code == 0, r.stderr
    assert read_lens(out).fx == pytest.approx(K_TRUE[0, 0], rel=0.01)


def test_an_output_that_is_no_calibration_format_is_refused_first(tmp_path, runner):
    out = tmp_path / "camera.png"
    line = one_error_line(invoke(runner, "calibrate", *grey_views(tmp_path, 3), "--board",
                                 "9x6", "-o", out))
    assert line == (f"error: {out}: cannot write .png as a calibration file: expected one of "
                    ".yml, .yaml, .xml, .json")
    assert not out.exists()


@pytest.mark.parametrize(("option", "value", "says"), [
    ("--board", "9", "expected COLSxROWS inner corners, e.g. 9x6, got '9'"),
    ("--board", "9x6x2", "got '9x6x2'"),
    ("--board", "2x6", "expected at least 3x3 inner corners, got 2x6"),
    ("--square", "0", "expected a positive number, got 0"),
    ("--square", "nan", "expected a finite number, got nan"),
])
def test_bad_board_or_square_is_a_usage_error_naming_the_flag(tmp_path, runner, option,
                                                              value, says):
    out = tmp_path / "camera.yml"
    args = {"--board": "9x6", "--square": "25", option: value}
    views = grey_views(tmp_path, 3)
    r = invoke(runner, "calibrate", *views, *[a for kv in args.items() for a in kv], "-o", out)
    line = one_error_line(r, code=2)
    assert line.startswith(f"error: Invalid value for {option}: ") and says in line
    assert not out.exists()


def test_views_of_another_size_are_refused_naming_the_first(scene, tmp_path, runner):
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((480, 640), np.uint8))
    views = [*scene["views"][:2], small, scene["grey"]]
    line = one_error_line(invoke(runner, "calibrate", *views, "--board", "9x6",
                                 "-o", tmp_path / "c.yml"))
    assert line.startswith(f"error: {small}: is 640 x 480 px, the first view "
                           f"{scene['views'][0]} 800 x 600 px")


def test_an_unreadable_view_is_named(scene, tmp_path, runner):
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not an image")
    line = one_error_line(invoke(runner, "calibrate", *scene["views"][:3], bad, "--board",
                                 "9x6", "-o", tmp_path / "c.yml"))
    assert str(bad) in line
    assert not (tmp_path / "c.yml").exists()


def test_the_library_refuses_repeated_views_and_too_few(scene):
    with pytest.raises(InputError, match="is given twice"):
        calibrate_files([scene["views"][0], scene["views"][1], scene["views"][0]], board="9x6")
    with pytest.raises(InputError, match="expected at least 3 photographs of the board, got 2"):
        calibrate_files(scene["views"][:2], board=(9, 6))
