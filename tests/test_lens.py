"""The lens model against OpenCV: distort vs projectPoints, undistort vs undistortPoints,
calibration files written by cv2.FileStorage, and the refusals."""

import json

import cv2
import numpy as np
import pytest

from rectify.errors import DegenerateError, FileFormatError, InputError
from rectify.lens import Lens, read_lens, write_lens

SIZE = dict(width=640, height=480)
CAMERA = dict(fx=510.0, fy=495.0, cx=322.3, cy=236.8, **SIZE)
MODELS = {
    "barrel": dict(k1=-0.3, k2=0.08),
    "pincushion": dict(k1=0.1, k2=-0.02, k3=0.01),
    "tangential": dict(k1=-0.2, k2=0.05, p1=1e-3, p2=-2e-3, k3=-0.01),
    "rational": dict(k1=-0.25, k2=0.05, p1=5e-4, p2=-5e-4, k3=0.01, k4=0.05, k5=0.01, k6=0.002),
}
CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)


def _pixels(n=500, seed=0, margin=0.0):
    """Random pixel points over the image, corners and edges included."""
    rng = np.random.default_rng(seed)
    w, h = SIZE["width"] - 1, SIZE["height"] - 1
    corners = [[0, 0], [w, 0], [0, h], [w, h], [w / 2, 0], [0, h / 2]]
    inner = rng.uniform([-margin, -margin], [w + margin, h + margin], size=(n, 2))
    return np.vstack([corners, inner]).astype(float)


@pytest.mark.parametrize("model", MODELS)
def test_distort_matches_project_points(model):
    lens = Lens(**CAMERA, **MODELS[model])
    ideal = _pixels(seed=1)
    xy = (ideal - (lens.cx, lens.cy)) / (lens.fx, lens.fy)
    rays = np.column_stack([xy, np.ones(len(xy))])
    expected = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), lens.camera_matrix,
                                 lens.distortion)[0][:, 0]
    assert np.abs(lens.distort(ideal) - expected).max() <= 1e-9


@pytest.mark.parametrize("model", MODELS)
def test_undistort_matches_opencv_iterated(model):
    lens = Lens(**CAMERA, **MODELS[model])
    seen = _pixels(seed=2)
    expected = cv2.undistortPoints(seen[:, None], lens.camera_matrix, lens.distortion,
                                   P=lens.camera_matrix, criteria=CRITERIA)[:, 0]
    assert np.abs(lens.undistort(seen) - expected).max() <= 1e-6


def test_undistort_round_trip_over_the_whole_image():
    lens = Lens(**{**CAMERA, "fx": 800.0, "fy": 780.0}, k1=-0.3)
    seen = _pixels(n=5000, seed=3)
    back = lens.distort(lens.undistort(seen))
    assert np.hypot(*(back - seen).T).max() <= 1e-8


def test_corners_beyond_the_reach_of_k1_alone_are_refused():
    # fx = 510, k1 = -0.3: r R(r) is at most 0.703 (at r = 1.054), the corner (639, 479) is
    # at distorted radius 0.79: no ideal point images there
    lens = Lens(**CAMERA, k1=-0.3)
    assert lens.valid_radius == pytest.approx(1 / np.sqrt(0.9), rel=1e-12)
    with pytest.raises(DegenerateError, match=r"point 0 at \[0.0, 0.0\] px undistorts to "
                                              "normalized radius .* where the lens model "
                                              r"folds back \(its valid radius is 1.05409\)"):
        lens.undistort(_pixels(n=0))


def test_undistort_names_a_point_that_does_not_converge():
    lens = Lens(**CAMERA, k1=-0.2)
    with pytest.raises(DegenerateError, match=r"point 1 at \[10.0, 20.0\] px does not "
                                              r"converge in 1 iterations \(residual .* px\)"):
        lens.undistort([[322.3, 236.8], [10.0, 20.0]], max_iter=1)


def test_opencv_default_iterations_are_too_few_for_strong_distortion():
    # opencv#6091: the default 5 steps leave whole pixels at the corners; ours do not
    lens = Lens(**CAMERA, k1=-0.3, k2=0.08)
    corner = np.array([[0.0, 0.0]])
    default = cv2.undistortPoints(corner[:, None], lens.camera_matrix, lens.distortion,
                                  P=lens.camera_matrix)[:, 0]
    assert np.abs(lens.distort(default) - corner).max() > 0.1
    assert np.abs(lens.distort(lens.undistort(corner)) - corner).max() <= 1e-8


def test_undistort_refuses_a_point_far_outside_naming_it():
    lens = Lens(**CAMERA, k1=-0.5)
    far = 3 * np.hypot(640, 480)
    points = np.array([[320.0, 240.0], [322.3 + far, 236.8]])
    # Newton finds the folded solution on the far side of the centre; it is refused
    with pytest.raises(DegenerateError, match=r"point 1 at \[2(.*)\] px undistorts to "
                                              r"normalized radius 2.4.*, where the lens "
                                              r"model folds back \(its valid radius is "
                                              r"0.816497\)"):
        lens.undistort(points)


def test_undistort_refuses_a_point_between_fold_and_its_image():
    # k1 = -0.5: r R(r) peaks at r = sqrt(2/3); a distorted radius just below the peak
    # has a solution inside, one just above has none
    lens = Lens(**CAMERA, k1=-0.5)
    assert lens.valid_radius == pytest.approx(np.sqrt(2 / 3), rel=1e-12)
    peak = np.sqrt(2 / 3) * (1 - 0.5 * 2 / 3)
    inside = [[lens.cx + 0.999 * peak * lens.fx, lens.cy]]
    assert np.hypot(*(lens.distort(lens.undistort(inside)) - inside).T) <= 1e-8
    with pytest.raises(DegenerateError, match="point 0 at"):
        lens.undistort([[lens.cx + 1.001 * peak * lens.fx, lens.cy]])


def test_scaled_to_keeps_pixel_centres_at_integers_and_the_axes_apart():
    lens = Lens(fx=500.0, fy=520.0, cx=330.5, cy=230.5, width=640, height=480, k1=-0.2)
    half = lens.scaled_to(320, 240)
    assert (half.fx, half.fy) == (250.0, 260.0)
    # (c + 0.5) s - 0.5: a corner convention (c s) would give 165.25 and 115.25
    assert (half.cx, half.cy) == (165.0, 115.0)
    assert (half.k1, half.width, half.height) == (-0.2, 320, 240)
    # the top-left 2×2 block's centre (0.5, 0.5) is the small pixel (0, 0), the image
    # centre (319.5, 239.5) is (159.5, 119.5): the same ray, the same distorted point
    ideal = np.array([[0.5, 0.5], [319.5, 239.5], [638.5, 478.5], [100.5, 300.5]])
    small = np.array([[0.0, 0.0], [159.5, 119.5], [319.0, 239.0], [50.0, 150.0]])
    assert np.abs(half.distort(small) - (lens.distort(ideal) + 0.5) / 2 + 0.5).max() <= 1e-12


def test_scaled_to_accepts_rounded_sides_and_refuses_another_aspect():
    lens = Lens(fx=3000.0, fy=3000.0, cx=2999.5, cy=1999.5, width=6000, height=4000)
    assert lens.scaled_to(1024, 683).width == 1024  # 682.67 rounded
    with pytest.raises(InputError, match="image size 640×640 has another aspect than the "
                                         "calibrated 6000×4000"):
        lens.scaled_to(640, 640)


def _write_opencv(path, lens, key="distortion_coefficients", column=True):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", lens.width)
    fs.write("image_height", lens.height)
    fs.write("camera_matrix", lens.camera_matrix)
    d = lens.distortion
    fs.write(key, d.reshape(-1, 1) if column else d.reshape(1, -1))
    fs.release()


@pytest.mark.parametrize("suffix", [".yml", ".xml"])
@pytest.mark.parametrize("key", ["distortion_coefficients", "dist_coeffs"])
@pytest.mark.parametrize("model", ["tangential", "rational"])
def test_opencv_files_read_back(tmp_path, suffix, key, model):
    lens = Lens(**CAMERA, **MODELS[model])
    path = tmp_path / f"camera{suffix}"
    _write_opencv(path, lens, key, column=key == "dist_coeffs")
    assert read_lens(path) == lens


def test_an_opencv_4_yaml_file_reads(tmp_path):
    path = tmp_path / "camera.yml"
    path.write_text("%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n"
                    "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
                    "   data: [ 5.1e+02, 0., 3.223e+02, 0., 4.95e+02, 2.368e+02, 0., 0., 1. ]\n"
                    "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 4\n"
                    "   dt: d\n   data: [ -0.3, 0.08, 0., 0. ]\n")
    assert read_lens(path) == Lens(**CAMERA, k1=-0.3, k2=0.08)


def test_node_names_are_compared_without_case(tmp_path):
    # OpenCV's camera_calibration tutorial sample has written Camera_Matrix, image_Width
    lens = Lens(**CAMERA, k1=-0.1)
    fs = cv2.FileStorage(str(tmp_path / "tutorial.xml"), cv2.FILE_STORAGE_WRITE)
    for key, value in [("image_Width", 640), ("image_Height", 480),
                       ("Camera_Matrix", lens.camera_matrix),
                       ("Distortion_Coefficients", lens.distortion.reshape(-1, 1))]:
        fs.write(key, value)
    fs.release()
    assert read_lens(tmp_path / "tutorial.xml") == lens


def test_json_file_reads_back(tmp_path):
    lens = Lens(**CAMERA, **MODELS["rational"])
    path = tmp_path / "camera.json"
    path.write_text(json.dumps({"image_size": [640, 480],
                                "camera_matrix": lens.camera_matrix.tolist(),
                                "distortion": lens.distortion.tolist()}))
    assert read_lens(path) == lens


@pytest.mark.parametrize("suffix", [".yml", ".xml"])
def test_write_lens_reads_back(tmp_path, suffix):
    lens = Lens(**CAMERA, **MODELS["tangential"])
    write_lens(tmp_path / f"out{suffix}", lens)
    assert read_lens(tmp_path / f"out{suffix}") == lens
    assert [p.name for p in tmp_path.iterdir()] == [f"out{suffix}"]


def _bad_file(tmp_path, matrix=None, dist=None, drop=None):
    fs = cv2.FileStorage(str(tmp_path / "bad.yml"), cv2.FILE_STORAGE_WRITE)
    values = {"image_width": 640, "image_height": 480,
              "camera_matrix": Lens(**CAMERA).camera_matrix if matrix is None else matrix,
              "distortion_coefficients": np.zeros((5, 1)) if dist is None else dist}
    for key, value in values.items():
        if key != drop:
            fs.write(key, value)
    fs.release()
    return tmp_path / "bad.yml"


@pytest.mark.parametrize("how, message", [
    (dict(drop="camera_matrix"), "bad.yml: no camera_matrix node"),
    (dict(drop="distortion_coefficients"), "bad.yml: no distortion_coefficients or "
                                           "dist_coeffs node"),
    (dict(drop="image_height"), "bad.yml: no image_height node"),
    (dict(matrix=np.zeros((3, 3))), "bad.yml: camera_matrix: expected fx, fy > 0, got a "
                                    "matrix of zeros"),
    (dict(dist=np.zeros((12, 1))), "bad.yml: distortion: 12 coefficients (thin-prism or "
                                   "tilted-sensor model) are not supported"),
    (dict(dist=np.zeros((6, 1))), "bad.yml: distortion: expected 4, 5 or 8 coefficients, "
                                  "got 6"),
    (dict(dist=np.array([[np.nan, 0, 0, 0, 0]])), "bad.yml: k1: expected a finite number"),
    (dict(matrix=np.array([[500.0, 1, 320], [0, 500, 240], [0, 0, 1]])),
     "bad.yml: camera_matrix: skew 1 at [0][1], expected 0"),
])
def test_bad_calibration_files_name_the_file_and_node(tmp_path, how, message):
    with pytest.raises(FileFormatError) as info:
        read_lens(_bad_file(tmp_path, **how))
    assert message in str(info.value)


def test_unreadable_calibration_files(tmp_path):
    with pytest.raises(InputError, match="nothing.yml: no such calibration file"):
        read_lens(tmp_path / "nothing.yml")
    with pytest.raises(InputError, match="is a folder, expected a regular calibration file"):
        read_lens(tmp_path)
    (tmp_path / "broken.yml").write_text("%YAML:1.0\n---\na: [1, 2\n")
    with pytest.raises(FileFormatError, match="broken.yml: not an OpenCV YAML or XML file, "
                                              "line 3: Missing , between the elements"):
        read_lens(tmp_path / "broken.yml")
    (tmp_path / "broken.xml").write_text('<?xml version="1.0"?>\n<opencv_storage><a>1</b>')
    with pytest.raises(FileFormatError, match="broken.xml: not an OpenCV YAML or XML file, "
                                              "line 2: Mismatched closing tag"):
        read_lens(tmp_path / "broken.xml")
    (tmp_path / "header.yml").write_text("%YAML:1.0\n")
    with pytest.raises(FileFormatError, match="header.yml: expected OpenCV YAML or XML nodes"):
        read_lens(tmp_path / "header.yml")
    (tmp_path / "empty.yml").write_text(" \n")
    with pytest.raises(FileFormatError, match="empty.yml: is empty, expected a calibration"):
        read_lens(tmp_path / "empty.yml")
    (tmp_path / "broken.json").write_text('{"image_size": [640, 480],')
    with pytest.raises(FileFormatError, match="broken.json, line 1: not JSON"):
        read_lens(tmp_path / "broken.json")


@pytest.mark.parametrize("fields, message", [
    (dict(fx=0.0), "fx: expected a positive number, got 0"),
    (dict(cy=float("inf")), "cy: expected a finite number, got inf"),
    (dict(width=640.5), "width: expected a whole number of pixels, got 640.5"),
    (dict(height=0), "height: expected a positive number of pixels, got 0"),
])
def test_lens_refuses_bad_values(fields, message):
    with pytest.raises(InputError, match=message):
        Lens(**{**CAMERA, **fields})


def test_points_must_be_n_by_2():
    with pytest.raises(InputError, match=r"expected \(N, 2\) image points, got \(4, 3\)"):
        Lens(**CAMERA).distort(np.zeros((4, 3)))


def test_points_must_be_finite():
    with pytest.raises(InputError, match=r"image points: expected finite numbers, got point "
                                         r"1: \[nan, 2.0\]"):
        Lens(**CAMERA).undistort([[1.0, 2.0], [np.nan, 2.0]])


@pytest.mark.parametrize("data, message", [
    ({"image_size": [640, 480], "camera_matrix": np.eye(3).tolist()},
     "bad.json: no 'distortion' entry"),
    ({"image_size": [640], "camera_matrix": np.eye(3).tolist(), "distortion": [0] * 5},
     r"bad.json: image size: expected two whole numbers, got \[640.0\]"),
    ({"image_size": [640, 480], "camera_matrix": [[1, 0, "x"], [0, 1, 0], [0, 0, 1]],
      "distortion": [0] * 5}, "bad.json: image_size, camera_matrix and distortion must be"),
    ({"image_size": [640, 480], "camera_matrix": np.eye(3).tolist(), "distortion": [0] * 14},
     "bad.json: distortion: 14 coefficients .* are not supported"),
])
def test_bad_json_files(tmp_path, data, message):
    (tmp_path / "bad.json").write_text(json.dumps(data))
    with pytest.raises(FileFormatError, match=message):
        read_lens(tmp_path / "bad.json")


def test_a_malformed_file_prints_nothing(tmp_path, capfd):
    (tmp_path / "broken.yml").write_text("%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n  [")
    with pytest.raises(FileFormatError, match="broken.yml: not an OpenCV YAML or XML file"):
        read_lens(tmp_path / "broken.yml")
    assert capfd.readouterr() == ("", "")


@pytest.mark.parametrize("orientation", range(1, 9))
def test_a_lens_turned_with_the_exif_orientation_distorts_the_shown_image(orientation):
    # distorting in the displayed frame = displaying the stored frame's distortion; fx ≠ fy,
    # p1 ≠ p2 and an off-centre principal point make every swap or sign error visible
    from rectify.image.exif import orientation_matrix

    lens = Lens(**CAMERA, k1=-0.2, k2=0.05, p1=2e-3, p2=-5e-4)
    O = orientation_matrix(orientation, 640, 480)
    size = (480, 640) if orientation >= 5 else (640, 480)
    shown = lens.transformed(O, *size)
    ideal = _pixels(n=200, seed=5)

    def apply(points):
        return points @ O[:2, :2].T + O[:2, 2]

    np.testing.assert_allclose(shown.distort(apply(ideal)), apply(lens.distort(ideal)),
                               atol=1e-9)
    assert (shown.width, shown.height) == size


def test_a_lens_reduced_with_its_image_keeps_the_pixel_centre_convention():
    lens = Lens(**CAMERA, k1=-0.2, p1=1e-3)
    A = np.array([[0.25, 0, -0.375], [0, 0.25, -0.375], [0, 0, 1]])  # (c + 0.5) / 4 - 0.5
    small = lens.transformed(A, 160, 120)
    ideal = _pixels(n=100, seed=6)
    np.testing.assert_allclose(small.distort(ideal * 0.25 - 0.375),
                               lens.distort(ideal) * 0.25 - 0.375, atol=1e-9)
    with pytest.raises(InputError, match="axis-aligned"):
        lens.transformed([[1, 0.1, 0], [0, 1, 0], [0, 0, 1]], 640, 480)


def test_the_jacobian_is_that_of_distort():
    lens = Lens(**CAMERA, **MODELS["rational"])
    ideal = _pixels(n=50, seed=7)
    h = 1e-4
    numeric = np.stack([(lens.distort(ideal + d) - lens.distort(ideal - d)) / (2 * h)
                        for d in (np.array([h, 0.0]), np.array([0.0, h]))], axis=2)
    np.testing.assert_allclose(lens.jacobian(ideal), numeric, atol=1e-7)


def test_to_dict_is_the_json_calibration_form(tmp_path):
    lens = Lens(**CAMERA, **MODELS["rational"])
    path = tmp_path / "lens.json"
    path.write_text(json.dumps(lens.to_dict()))
    assert read_lens(path) == lens
