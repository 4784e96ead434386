"""The shipped samples: control points against their truth, the camera behind each truth,
the QGIS and CSV copies of the map points, the EXIF of the looking-up façade, the
scikit-image ``text()`` grid claim, and that ``samples/make_samples.py`` regenerates every
file: images within a few levels on a few samples, numbers to 1e-9 (other CPUs)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from compare import assert_images_close, assert_text_close
from PIL import Image
from skimage import data, transform

from rectify.camera import DIAGONAL_35MM, Camera, PixelFrame
from rectify.image.exif import read_exif
from rectify.points import read

SAMPLES = Path(__file__).resolve().parent.parent / "samples"
GENERATED = [
    "facade.jpg", "facade.csv", "facade_truth.json",
    "map_scan.jpg", "map.csv", "map.points", "map_truth.json",
    "text.png", "text.csv", "text_truth.json",
    "facade_up.jpg", "facade_up_truth.json",
]
SKIMAGE_SRC = np.array([[0, 0], [0, 50], [300, 50], [300, 0]], dtype=np.float64)
SKIMAGE_DST = np.array([[155, 15], [65, 40], [260, 130], [360, 95]], dtype=np.float64)


def truth(name: str) -> dict:
    return json.loads((SAMPLES / name).read_text(encoding="utf-8"))


def project(H, xy) -> np.ndarray:
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    p = np.column_stack([xy, np.ones(len(xy))]) @ np.asarray(H, dtype=np.float64).T
    return p[:, :2] / p[:, 2:3]


def grey_at(path: Path, colrow) -> np.ndarray:
    """Bilinear grey values of an image at (col, row) positions, pixel centres at integers."""
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE).astype(np.float32)
    pts = np.asarray(colrow, dtype=np.float32).reshape(-1, 1, 2)
    return cv2.remap(img, pts[..., 0], pts[..., 1], cv2.INTER_LINEAR).ravel()


def truth_points(doc: dict) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    pts = doc["points"]
    return ([p["name"] for p in pts], np.array([p["object"] for p in pts]),
            np.array([p["image_true"] for p in pts]), np.array([p["image_observed"] for p in pts]))


# --------------------------------------------------------------------------- control points


def test_facade_points_agree_with_the_truth():
    doc = truth("facade_truth.json")
    points = read(SAMPLES / "facade.csv")
    names, obj, true, observed = truth_points(doc)
    sigma = doc["noise_sigma_px"]
    assert points.names == tuple(names) and 6 <= points.n <= 8 and points.enabled.all()
    np.testing.assert_array_equal(points.object, obj)
    np.testing.assert_array_equal(points.image, observed)
    np.testing.assert_allclose(project(doc["homography_object_to_image"], obj), true,
                               rtol=0, atol=1e-9)
    error = points.image - true
    assert np.abs(error).max() <= 4 * sigma
    assert 0.5 * sigma < np.sqrt(np.mean(error**2)) < 1.5 * sigma  # the noise is there
    # well spread: the points' hull covers a good part of the façade
    x0, y0, x1, y1 = doc["facade_extent"]
    hull = cv2.contourArea(cv2.convexHull(obj.astype(np.float32)))
    assert hull > 0.5 * (x1 - x0) * (y1 - y0)


def test_map_points_agree_with_the_truth():
    doc = truth("map_truth.json")
    points = read(SAMPLES / "map.csv")
    names, obj, true, observed = truth_points(doc)
    sigma = doc["noise_sigma_px"]
    assert points.names == tuple(names) and 8 <= points.n <= 10
    np.testing.assert_array_equal(points.object, obj)
    np.testing.assert_array_equal(points.image, observed)
    np.testing.assert_allclose(project(doc["homography_object_to_image"], obj), true,
                               rtol=0, atol=1e-7)
    grid = doc["grid_spacing_m"]
    assert np.all(np.mod(obj - np.array(doc["map_face_extent"][:2]), grid) == 0)
    error = points.image - true
    on = points.enabled
    assert np.abs(error[on]).max() <= 4 * sigma
    blunder = points.names.index(doc["blunder"]["name"])
    assert list(np.flatnonzero(~on)) == [blunder]
    assert np.hypot(*error[blunder]) > 10 * sigma
    residual = error[blunder] - np.array(doc["blunder"]["offset_px"])
    assert np.abs(residual).max() <= 4 * sigma


def test_map_csv_and_qgis_points_hold_the_same_points_and_crs():
    csv_points = read(SAMPLES / "map.csv")
    qgis = read(SAMPLES / "map.points")
    for field in ("image", "object", "enabled"):
        np.testing.assert_array_equal(getattr(csv_points, field), getattr(qgis, field))
    assert csv_points.names == qgis.names
    assert qgis.qgis_rows == "negative"
    wkt = truth("map_truth.json")["crs"]
    assert csv_points.crs == qgis.crs == wkt
    assert wkt.startswith('PROJCRS["ETRS89 / UTM zone 32N",') and wkt.endswith('ID["EPSG",25832]]')
    depth = np.cumsum([{"[": 1, "]": -1}.get(ch, 0) for ch in wkt])
    assert depth.min() >= 0 and depth[-1] == 0
    for needle in ('ELLIPSOID["GRS 1980",6378137,298.257222101', 'ID["EPSG",4258]',
                   'PARAMETER["Longitude of natural origin",9,',
                   'PARAMETER["Scale factor at natural origin",0.9996,',
                   'PARAMETER["False easting",500000,'):
        assert needle in wkt


def test_text_points_are_the_skimage_example():
    doc = truth("text_truth.json")
    points = read(SAMPLES / "text.csv")
    np.testing.assert_array_equal(points.image, SKIMAGE_DST)
    np.testing.assert_array_equal(points.object, SKIMAGE_SRC * [1, -1])
    np.testing.assert_allclose(project(doc["homography_object_to_image"], points.object),
                               SKIMAGE_DST, rtol=0, atol=1e-9)
    png = cv2.imread(str(SAMPLES / "text.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(png, data.text())


# --------------------------------------------------------------------------- the truths


@pytest.mark.parametrize("name", ["facade_truth.json", "map_truth.json", "facade_up_truth.json"])
def test_truth_homography_is_the_seed_camera(name):
    doc = truth(name)
    cam, img, plane = doc["camera"], doc["image"], doc["plane_world"]
    camera = Camera(cam["position"], cam["alpha_rad"], cam["beta_rad"], cam["gamma_rad"],
                    cam["focal_px"])
    frame = PixelFrame(img["width"], img["height"], cam["focal_px"])
    assert frame.principal_point == tuple(cam["principal_point"])
    if "aimed_at" in cam:
        aimed = Camera.look_at(cam["position"], cam["aimed_at"], cam["beta_rad"])
        assert (aimed.alpha, aimed.gamma) == pytest.approx((camera.alpha, camera.gamma), abs=1e-15)
    x0, y0, x1, y1 = doc.get("facade_extent") or doc["map_face_extent"]
    gx, gy = np.meshgrid(np.linspace(x0, x1, 7), np.linspace(y0, y1, 5))
    xy = np.column_stack([gx.ravel(), gy.ravel()])
    world = (np.array(plane["origin"]) + xy[:, :1] * np.array(plane["x_axis"])
             + xy[:, 1:] * np.array(plane["y_axis"]))
    expected = frame.to_pixels(camera.project(world))
    got = project(doc["homography_object_to_image"], xy)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-6)
    # the whole object extent is in the picture
    assert expected.min(axis=0).min() > 0
    assert (expected.max(axis=0) < [img["width"] - 1, img["height"] - 1]).all()


def test_facade_up_truth_is_the_requested_camera():
    doc = truth("facade_up_truth.json")
    cam = doc["camera"]
    assert (cam["alpha_deg"], cam["beta_deg"], cam["gamma_deg"]) == (20.0, 1.5, 0.0)
    assert cam["alpha_rad"] == math.radians(20.0) and cam["beta_rad"] == math.radians(1.5)
    # converging verticals: the façade's vertical edges lean towards each other upwards
    bl, br, tr, tl = np.array(doc["facade_corners_image"])
    assert (br[0] - bl[0]) - (tr[0] - tl[0]) > 100


def test_images_show_the_features_where_the_truth_puts_them():
    """Glass and door leaves are dark, the wall beside them light: just inside each control
    point's corner against just outside it (0.2 m diagonally in the façade plane)."""
    doc = truth("facade_truth.json")
    names, obj, _, _ = truth_points(doc)
    inward = {"BL": (1, 1), "BR": (-1, 1), "TL": (1, -1), "TR": (-1, -1)}
    inside, outside = [], []
    for name, xy in zip(names, obj):
        d = np.array(inward[name.split("-")[1]], dtype=np.float64)
        inside.append(xy + 0.2 * d)
        # beside the door: its stone surround; beside a window: the wall off its corner
        outside.append(xy + (0.1 * np.array([-d[0], 0]) + [0, 0.3] if name.startswith("D-")
                             else -0.2 * d))
    H = doc["homography_object_to_image"]
    dark = grey_at(SAMPLES / "facade.jpg", project(H, inside))
    light = grey_at(SAMPLES / "facade.jpg", project(H, outside))
    assert (light - dark).min() > 40, (dark, light)

    up = truth("facade_up_truth.json")
    H = up["homography_object_to_image"]
    glass = [(xc - 0.3, base + 1.3) for xc in up["window_axes_x"]
             for base in (4.0, 6.7, 9.4, 12.1, 14.8)]
    wall = [(x + 1.05, y) for x, y in glass]
    dark = grey_at(SAMPLES / "facade_up.jpg", project(H, glass))
    light = grey_at(SAMPLES / "facade_up.jpg", project(H, wall))
    assert (light - dark).min() > 40, (dark, light)


def test_map_grid_intersections_are_dark_crosses():
    doc = truth("map_truth.json")
    _, obj, true, _ = truth_points(doc)
    H = doc["homography_object_to_image"]
    path = SAMPLES / "map_scan.jpg"
    at = grey_at(path, true)
    beside = np.mean([grey_at(path, project(H, obj + d))
                      for d in ((25, 25), (25, -25), (-25, 25), (-25, -25))], axis=0)
    assert (beside - at).min() > 15, (at, beside)


# --------------------------------------------------------------------------- EXIF


def test_facade_up_exif_focal_length_reads_back():
    doc = truth("facade_up_truth.json")
    path = SAMPLES / "facade_up.jpg"
    with Image.open(path) as im:
        assert im.size == (doc["image"]["width"], doc["image"]["height"])
        exif = im.getexif()
        sub = exif.get_ifd(0x8769)
    assert exif[0x0112] == 1
    assert float(sub[0x920A]) == doc["exif"]["FocalLength_mm"] == 26
    assert float(sub[0xA20E]) == float(sub[0xA20F]) == 500 and sub[0xA210] == 3
    assert (sub[0xA002], sub[0xA003]) == (1200, 1600)
    assert sub[0xA405] == doc["exif"]["FocalLengthIn35mmFilm"] == 28
    focal_px = doc["camera"]["focal_px"]
    assert float(sub[0x920A]) * float(sub[0xA20E]) / 10 == focal_px  # mm · px/cm / (mm/cm)
    f35 = sub[0xA405] / DIAGONAL_35MM * math.hypot(1200, 1600)
    assert abs(f35 / focal_px - 1) < 0.01
    assert read_exif(path).focal_length_px(1200, 1600) == pytest.approx(focal_px, rel=1e-12)


# --------------------------------------------------------------------------- text grid


def test_text_grid_samples_what_skimage_warp_samples():
    doc = truth("text_truth.json")
    points = read(SAMPLES / "text.csv")
    reference = transform.ProjectiveTransform.from_estimate(SKIMAGE_SRC, SKIMAGE_DST)
    fitted = transform.ProjectiveTransform.from_estimate(points.object, points.image)
    assert reference and fitted
    grid = doc["grid"]
    xmin, ymin, xmax, ymax = grid["extent"]
    res = grid["resolution"]
    rows, cols = grid["shape"]
    assert (round((xmax - xmin) / res), round((ymax - ymin) / res)) == (cols, rows)

    def centres(colrow: np.ndarray) -> np.ndarray:
        """Object point of output pixel centres (col j, row i), as DESIGN.md defines them."""
        return np.column_stack([xmin + (colrow[:, 0] + 0.5) * res,
                                ymax - (colrow[:, 1] + 0.5) * res])

    i, j = np.mgrid[0:rows, 0:cols]
    ji = np.column_stack([j.ravel(), i.ravel()]).astype(np.float64)
    np.testing.assert_allclose(fitted(centres(ji)), reference(ji), rtol=0, atol=1e-9)
    text = data.text()
    ours = transform.warp(text, lambda cr: fitted(centres(cr)), output_shape=(rows, cols))
    theirs = transform.warp(text, reference, output_shape=(rows, cols))
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-9)
    assert theirs.std() > 0.05  # the warped text is not blank


# --------------------------------------------------------------------------- generator


def test_samples_folder_stays_small():
    assert sum(p.stat().st_size for p in SAMPLES.iterdir() if p.is_file()) < 2_000_000


def test_make_samples_reproduces_the_committed_files(tmp_path):
    script = SAMPLES / "make_samples.py"
    subprocess.run([sys.executable, str(script), "--out", str(tmp_path), "--jobs", "2"], check=True,
                   capture_output=True, timeout=300)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(GENERATED)
    for name in GENERATED:  # other CPUs take other SIMD paths: decode, compare closely
        if name.endswith((".jpg", ".png")):
            assert_images_close(tmp_path / name, SAMPLES / name)
        else:
            assert_text_close(tmp_path / name, SAMPLES / name)
