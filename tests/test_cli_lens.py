"""Photographs through a distorted camera, rendered here point by point (cv2.undistortPoints
inverts the lens): rectified with the true --camera, their straight edges come out straight
and the façade as close to the truth as from a pinhole rendering; --estimate-distortion
finds k1; bad calibration files are one error line and no output."""

import json

import cv2
import numpy as np
import pytest
from conftest import invoke

W, H = 1200, 900
RES = 0.0125  # 960 x 720 output over the 12 m x 9 m façade
FACADE = np.array([[0, 0], [12, 0], [12, 9], [0, 9]], float)
IDEAL = np.array([[110, 810], [1090, 840], [1035, 90], [165, 60]], float)
HOMOGRAPHY = cv2.getPerspectiveTransform(FACADE.astype(np.float32),
                                         IDEAL.astype(np.float32)).astype(float)
WINDOWS = [(1.0 + 2.8 * c, 2.6 + 2.8 * c, 0.9 + 2.7 * r, 2.7 + 2.7 * r)
           for c in range(4) for r in range(3)]
EDGE = 0.08  # m: the width of a window's smooth edge
K = np.array([[1050.0, 0, 604.3], [0, 1043.0, 447.2], [0, 0, 1]])
LENSES = {"barrel": [-0.3, 0.09, 8e-4, -6e-4, 0.0], "pincushion": [0.1, 0.0, 0.0, 0.0, 0.0]}
CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)


def _step(t):
    """0 → 1 across [-EDGE/2, EDGE/2], smooth and symmetric: edges at exact positions."""
    s = np.clip(t / EDGE + 0.5, 0.0, 1.0)
    return s * s * (3 - 2 * s)


def texture(x, y):
    sx = {e: _step(x - e) for w in WINDOWS for e in w[:2]}  # each edge once
    sy = {e: _step(y - e) for w in WINDOWS for e in w[2:]}
    t = np.zeros_like(x)
    for x0, x1, y0, y1 in WINDOWS:
        t += (sx[x0] - sx[x1]) * (sy[y0] - sy[y1])
    return 210.0 - 160.0 * t


def render(dist):
    jj, ii = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    pix = np.stack([jj.ravel(), ii.ravel()], 1)
    if dist is not None:
        pix = cv2.undistortPoints(pix[:, None], K, np.array(dist), P=K, criteria=CRITERIA)[:, 0]
    p = np.column_stack([pix, np.ones(len(pix))]) @ np.linalg.inv(HOMOGRAPHY).T
    xy = (p[:, :2] / p[:, 2:]).astype(np.float32)  # 1e-6 m: 1e-4 output pixels, 3x faster
    return np.round(texture(xy[:, 0], xy[:, 1])).astype(np.uint8).reshape(H, W)


def observed(obj, dist):
    p = np.column_stack([obj, np.ones(len(obj))]) @ HOMOGRAPHY.T
    rays = np.column_stack([p[:, :2] / p[:, 2:], np.ones(len(p))]) @ np.linalg.inv(K).T
    if dist is None:
        return (rays @ K.T)[:, :2]
    return cv2.projectPoints(rays, np.zeros(3), np.zeros(3), K, np.array(dist))[0][:, 0]


def write_points(path, obj, img):
    path.write_text("col,row,x,y\n" + "".join(
        f"{float(c)!r},{float(r)!r},{float(x)!r},{float(y)!r}\n"
        for (c, r), (x, y) in zip(img, obj)))


def write_camera(path, dist, camera=K, size=(W, H)):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", size[0])
    fs.write("image_height", size[1])
    fs.write("camera_matrix", camera)
    fs.write("distortion_coefficients", np.array(dist, float).reshape(-1, 1))
    fs.release()


CORNERS = np.array([[x, y] for x0, x1, y0, y1 in WINDOWS for x, y in ((x0, y0), (x1, y1))])


@pytest.fixture(scope="module")
def shots(tmp_path_factory):
    folder = tmp_path_factory.mktemp("lens")
    for name, dist in (("pinhole", None), *LENSES.items()):
        cv2.imwrite(str(folder / f"{name}.png"), render(dist))
        write_points(folder / f"{name}.csv", CORNERS, observed(CORNERS, dist))
        if dist is not None:
            write_camera(folder / f"{name}.yml", dist)
    return folder


def truth():
    jj, ii = np.meshgrid(np.arange(12 / RES), np.arange(9 / RES))
    return texture((jj + 0.5) * RES, 9 - (ii + 0.5) * RES)


def psnr(a, b):
    return 10 * np.log10(255.0**2 / np.mean((a.astype(float) - b) ** 2))


def straightness(img):
    """p90 deviation (px) from straight of the window edges LSD finds: along each edge its
    sub-pixel position (gradient centroid) row by row, a line fitted per edge, residuals
    averaged over 16-pixel runs (the deviation, not the pixel noise)."""
    g = img.astype(float)
    lines = {}
    for x1, y1, x2, y2 in cv2.createLineSegmentDetector().detect(img)[0].reshape(-1, 4):
        if np.hypot(x2 - x1, y2 - y1) < 40:
            continue
        vertical = abs(x2 - x1) < abs(y2 - y1)
        across = (x1 + x2) / 2 if vertical else (y1 + y2) / 2
        a = g if vertical else g.T
        c = int(round(across))
        for k in range(int(min(y1, y2) if vertical else min(x1, x2)) + 8,
                       int(max(y1, y2) if vertical else max(x1, x2)) - 8):
            prof = np.abs(np.diff(a[k, c - 6:c + 7]))
            at = c - 5.5 + (prof * np.arange(12)).sum() / prof.sum()
            lines.setdefault((vertical, round(across / 4)), []).append((k, at))
    dev = []
    for p in lines.values():
        p = np.array(sorted(p))
        if len(p) >= 64:
            r = p[:, 1] - np.polyval(np.polyfit(p[:, 0], p[:, 1], 1), p[:, 0])
            dev.append(np.abs(r[: len(r) // 16 * 16].reshape(-1, 16).mean(axis=1)))
    assert len(dev) >= 10, f"only {len(dev)} edges found"
    return float(np.percentile(np.concatenate(dev), 90))


def rectified(runner, shots, tmp_path, name, *extra):
    out = tmp_path / f"{name}{len(extra)}.png"
    r = invoke(runner, "warp", str(shots / f"{name}.png"), str(shots / f"{name}.csv"), "-o",
               str(out), "--extent", "0,0,12,9", "-r", str(RES), *extra)
    assert r.exit_code == 0, r.stderr
    return cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)


#: Pixels of this output per pixel of a 24 MP one (6000 x 4000) over the same façade.
TO_24MP = np.sqrt(24e6 / (12 / RES * 9 / RES))


#: How far below the pinhole rendering's PSNR the corrected one may be: barrel distortion
#: samples the façade's outer parts at down to 0.73 of the pinhole's density (the loss is
#: the photograph's: 0.38 dB with lanczos, 1.1 dB with linear measured), pincushion above it.
PSNR_MARGIN = {"barrel": 1.2, "pincushion": 0.3}


@pytest.mark.parametrize("lens", LENSES)
def test_the_true_camera_makes_curved_edges_straight(runner, shots, tmp_path, lens):
    pinhole = rectified(runner, shots, tmp_path, "pinhole")
    plain = rectified(runner, shots, tmp_path, lens)
    fixed = rectified(runner, shots, tmp_path, lens, "--camera", str(shots / f"{lens}.yml"))
    bent, straight = straightness(plain) * TO_24MP, straightness(fixed) * TO_24MP
    assert bent > 1.0, f"the uncorrected edges deviate by only {bent:.3f} px at 24 MP"
    assert straight <= 0.1, f"p90 deviation {straight:.3f} px at 24 MP (uncorrected {bent:.2f})"
    t = truth()
    assert psnr(fixed, t) >= psnr(pinhole, t) - PSNR_MARGIN[lens], (psnr(fixed, t),
                                                                   psnr(pinhole, t))
    # resampling once beats undistorting first (cv2.undistort), then warping the pinhole
    # image: 4.5 dB (barrel) and 5.2 dB (pincushion) measured
    photo = cv2.imread(str(shots / f"{lens}.png"), cv2.IMREAD_GRAYSCALE)
    cv2.imwrite(str(tmp_path / "undistorted.png"), cv2.undistort(photo, K, np.array(LENSES[lens])))
    out = tmp_path / "two_steps.png"
    r = invoke(runner, "warp", str(tmp_path / "undistorted.png"), str(shots / "pinhole.csv"),
               "-o", str(out), "--extent", "0,0,12,9", "-r", str(RES))
    assert r.exit_code == 0, r.stderr
    two_steps = psnr(cv2.imread(str(out), cv2.IMREAD_GRAYSCALE), t)
    assert psnr(fixed, t) >= two_steps + 3.0, (psnr(fixed, t), two_steps)


def test_estimated_k1_is_found_and_the_residuals_fall_to_the_noise(runner, shots, tmp_path):
    # 24 window corners with 0.3 px of noise, k1 alone in the truth
    rng = np.random.default_rng(3)
    dist = [-0.2, 0.0, 0.0, 0.0, 0.0]
    seen = observed(CORNERS, dist) + rng.normal(0, 0.3, size=CORNERS.shape)
    points = tmp_path / "k1.csv"
    write_points(points, CORNERS, seen)
    image = tmp_path / "k1.png"
    cv2.imwrite(str(image), np.zeros((H, W), np.uint8))
    r = invoke(runner, "solve", str(points), "--image", str(image), "--json",
               "--estimate-distortion", "k1")
    assert r.exit_code == 0, r.stderr
    doc = json.loads(r.stdout)
    # without --camera, about the image centre with r = 1 at half the diagonal: the true
    # k1 r² is the same displacement, k1 (d/fx)(d/fy) in that normalisation (the principal
    # point is 4.8 px and 2.8 px from the centre: within the tolerance)
    k1 = doc["distortion"]["terms"]["k1"]["value"]
    half = np.hypot(W, H) / 2
    expected = dist[0] * (half / K[0, 0]) * (half / K[1, 1])
    assert abs(k1 - expected) <= 0.05 * abs(expected), (k1, expected)
    assert doc["sigma0"] == pytest.approx(0.3, rel=0.15)
    assert "with k1" in doc["model"]


@pytest.mark.parametrize("how, message", [
    ("missing", "no distortion_coefficients or dist_coeffs node"),
    ("zeros", "camera_matrix: expected fx, fy > 0, got a matrix of zeros"),
    ("aspect", "has another aspect than the calibrated 1200×600"),
    ("divergent", "undistort: point"),
])
def test_bad_calibrations_are_one_error_line_and_no_output(runner, shots, tmp_path, how,
                                                           message):
    cam = tmp_path / "cam.yml"
    if how == "missing":
        fs = cv2.FileStorage(str(cam), cv2.FILE_STORAGE_WRITE)
        fs.write("image_width", W)
        fs.write("image_height", H)
        fs.write("camera_matrix", K)
        fs.release()
    elif how == "zeros":
        write_camera(cam, LENSES["barrel"], camera=np.zeros((3, 3)))
    elif how == "aspect":
        write_camera(cam, LENSES["barrel"], size=(W, 600))
    else:  # k1 = -0.6 folds back inside the frame: corner points cannot be undistorted
        write_camera(cam, [-0.6, 0, 0, 0, 0], camera=np.diag([500.0, 500.0, 1.0])
                     + [[0, 0, 599.5], [0, 0, 449.5], [0, 0, 0]])
    out = tmp_path / "out.png"
    r = invoke(runner, "warp", str(shots / "barrel.png"), str(shots / "barrel.csv"), "-o",
               str(out), "--camera", str(cam))
    lines = r.stderr.strip().splitlines()
    assert r.exit_code == 1 and len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert message in lines[0], lines[0]
    assert not out.exists() and "Traceback" not in r.stderr


BUILDING_CAMERA = {"image_size": [960, 720], "distortion": [0, 0, 0, 0, 0],
                   "camera_matrix": [[912.0, 0, 479.5], [0, 912.0, 359.5], [0, 0, 1]]}


def test_a_known_camera_gives_a_space_resection(runner, tmp_path):
    # samples/ortho_building.jpg: a pinhole at (21, -11, 1.7) m, f = 912 px (make_ortho_samples)
    cam = tmp_path / "building.json"
    cam.write_text(json.dumps(BUILDING_CAMERA))
    pts, image = "samples/ortho_building.csv", "samples/ortho_building.jpg"
    r = invoke(runner, "solve", pts, "--image", image, "--camera", str(cam), "--json")
    assert r.exit_code == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["model"].startswith("space resection") and doc["n_params"] == 6
    assert doc["redundancy"] == 2 * doc["n_points"] - 6
    assert np.allclose(doc["camera"]["position"], [21.0, -11.0, 1.7], atol=0.05)
    outs = [tmp_path / "dlt.png", tmp_path / "resection.png"]
    for out, extra in zip(outs, ([], ["--camera", str(cam)])):
        r = invoke(runner, "ortho", image, pts, "-o", str(out), "--plane", "y=0",
                   "--resolution", "0.04", *extra)
        assert r.exit_code == 0, r.stderr
    a, b = (cv2.imread(str(p)).astype(float) for p in outs)
    assert a.shape == b.shape and np.abs(a - b).mean() < 3.0


def test_camera_auto_finds_the_lensfun_profile(runner, tmp_path):
    from test_profiles import CANON, jpeg_with_exif

    image = jpeg_with_exif(tmp_path / "canon.jpg", 900, 600, **CANON, focal=30.0)
    points = tmp_path / "p.csv"
    write_points(points, FACADE, [[100, 500], [800, 520], [780, 80], [120, 90]])
    r = invoke(runner, "warp", str(image), str(points), "-o", str(tmp_path / "out.png"),
               "--size", "120", "--camera", "auto", "--report", str(tmp_path / "r.json"))
    assert r.exit_code == 0, r.stderr
    lens = json.loads((tmp_path / "r.json").read_text())["adjustment"]["lens"]
    assert lens["image_size"] == [900, 600] and lens["distortion"][0] != 0
    plain = jpeg_with_exif(tmp_path / "zork.jpg", 900, 600, make="Canon",
                           model="Canon EOS 5D Mark II", lens_model="Zork 13mm f/9", focal=30.0)
    r = invoke(runner, "warp", str(plain), str(points), "-o", str(tmp_path / "z.png"),
               "--camera", "auto")
    assert r.exit_code == 1 and "Zork 13mm f/9" in r.stderr and not (tmp_path / "z.png").exists()


def test_batch_with_a_camera(runner, shots, tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    (src / "a.png").write_bytes((shots / "barrel.png").read_bytes())
    (src / "a.csv").write_text((shots / "barrel.csv").read_text())
    out = tmp_path / "out"
    r = invoke(runner, "batch", str(src), "-o", str(out), "--camera",
               str(shots / "barrel.yml"), "--extent", "0,0,12,9", "-r", str(RES), "-j", "1")
    assert r.exit_code == 0, r.stderr
    assert straightness(cv2.imread(str(out / "a.png"), cv2.IMREAD_GRAYSCALE)) * TO_24MP <= 0.1


def test_warp_estimates_k1_and_straightens(runner, shots, tmp_path):
    # the pincushion shot has k1 alone: estimated from its 24 noise-free window corners
    # about the principal point of a camera file without distortion (about the image
    # centre instead, 4.8 px and 2.8 px off, the edges keep 0.13 px at 24 MP)
    cam = tmp_path / "pinhole.yml"
    write_camera(cam, [0, 0, 0, 0, 0])
    report = tmp_path / "r.json"
    fixed = rectified(runner, shots, tmp_path, "pincushion", "--camera", str(cam),
                      "--estimate-distortion", "k1", "--report", str(report))
    assert straightness(fixed) * TO_24MP <= 0.1
    k1 = json.loads(report.read_text())["adjustment"]["distortion"]["terms"]["k1"]["value"]
    assert k1 == pytest.approx(LENSES["pincushion"][0], rel=0.05)


def test_a_camera_calibrated_in_landscape_for_a_portrait_photograph(runner, shots, tmp_path):
    # stored as the sensor saw it (turned a quarter), shown upright by EXIF orientation 6;
    # the calibration is of the stored frame, the points of the image as shown
    from PIL import Image as PILImage

    from rectify.image.exif import orientation_matrix
    from rectify.lens import read_lens

    shown = cv2.imread(str(shots / "barrel.png"), cv2.IMREAD_GRAYSCALE)
    stored = np.ascontiguousarray(np.rot90(shown, 1))  # orientation 6 turns it back
    exif = PILImage.Exif()
    exif[0x0112] = 6
    photo = tmp_path / "portrait.png"
    PILImage.fromarray(stored).save(photo, exif=exif)
    to_shown = orientation_matrix(6, stored.shape[1], stored.shape[0])
    lens = read_lens(shots / "barrel.yml").transformed(np.linalg.inv(to_shown),
                                                       stored.shape[1], stored.shape[0])
    cam = tmp_path / "landscape.json"
    cam.write_text(json.dumps(lens.to_dict()))
    out = tmp_path / "out.png"
    r = invoke(runner, "warp", str(photo), str(shots / "barrel.csv"), "-o", str(out),
               "--extent", "0,0,12,9", "-r", str(RES), "--camera", str(cam))
    assert r.exit_code == 0, r.stderr
    assert straightness(cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)) * TO_24MP <= 0.1


@pytest.mark.parametrize("args, flags", [
    (["--estimate-distortion", "k3"], ["--estimate-distortion"]),
    (["--estimate-distortion", "k1", "--robust", "ransac"], ["--robust", "--estimate-distortion"]),
])
def test_lens_option_usage_errors(runner, shots, tmp_path, args, flags):
    r = invoke(runner, "warp", str(shots / "barrel.png"), str(shots / "barrel.csv"), "-o",
               str(tmp_path / "o.png"), *args)
    assert r.exit_code == 2 and all(f in r.stderr for f in flags), r.stderr
    assert not (tmp_path / "o.png").exists()


def test_solve_needs_the_image_for_a_camera(runner, shots):
    r = invoke(runner, "solve", str(shots / "barrel.csv"), "--camera", str(shots / "barrel.yml"))
    assert r.exit_code == 2 and "--image" in r.stderr, r.stderr


def test_verticals_takes_the_camera(runner, shots, tmp_path):
    # the façade shot through the barrel lens, square-on: the focal length is the camera's
    r = invoke(runner, "verticals", str(shots / "barrel.png"), "--auto", "--dry-run",
               "--camera", str(shots / "barrel.yml"))
    assert r.exit_code == 0, r.stderr
    assert "focal length 1050.0 px (camera)" in r.stdout + r.stderr


def test_batch_spec_reads_the_camera_once_and_checks_the_estimate(shots):
    from rectify.batch import BatchSpec
    from rectify.errors import FileFormatError, OptionError

    spec = BatchSpec(camera=shots / "barrel.yml", estimate_distortion="K1")
    assert spec.lens.k1 == LENSES["barrel"][0] and spec.estimate_distortion == "k1"
    assert (BatchSpec(camera=shots / "barrel.yml").digest()
            != BatchSpec(camera=shots / "pincushion.yml").digest())
    assert BatchSpec().digest() == BatchSpec(camera=None).digest()
    with pytest.raises(OptionError, match="robust"):
        BatchSpec(estimate_distortion="k1", robust="ransac")
    with pytest.raises(OptionError, match="do not apply to verticals"):
        BatchSpec(verticals="auto", estimate_distortion="k1")
    with pytest.raises(FileFormatError, match="barrel.png"):
        BatchSpec(camera=shots / "barrel.png")


def test_a_space_resection_needs_only_four_points(runner, tmp_path):
    cam = tmp_path / "building.json"
    cam.write_text(json.dumps(BUILDING_CAMERA))
    rows = open("samples/ortho_building.csv").read().splitlines()
    pts = tmp_path / "five.csv"
    pts.write_text("\n".join(rows[:6]) + "\n")  # S1..S5: five points on the south façade
    r = invoke(runner, "solve", str(pts), "--image", "samples/ortho_building.jpg", "--camera",
               str(cam), "--json")
    assert r.exit_code == 0, r.stderr
    assert json.loads(r.stdout)["redundancy"] == 4
    out = tmp_path / "south.png"
    r = invoke(runner, "ortho", "samples/ortho_building.jpg", str(pts), "-o", str(out),
               "--plane", "y=0", "--resolution", "0.05", "--camera", str(cam))
    assert r.exit_code == 0 and out.exists(), r.stderr
    pts.write_text("\n".join(rows[:4]) + "\n")
    r = invoke(runner, "solve", str(pts), "--image", "samples/ortho_building.jpg", "--camera",
               str(cam))
    assert r.exit_code == 1 and "the space resection (a known camera) needs at least 4" in r.stderr


def test_a_lens_that_folds_back_inside_the_whole_border_is_refused(runner, tmp_path):
    # valid radius 0.745 at fx = 300: no point of a 640 x 480 frame's border undistorts
    image = tmp_path / "grey.png"
    cv2.imwrite(str(image), np.full((480, 640), 128, np.uint8))
    points = tmp_path / "p.csv"
    write_points(points, FACADE, [[300, 220], [340, 222], [338, 258], [302, 256]])
    cam = tmp_path / "strong.yml"
    write_camera(cam, [-0.6, 0, 0, 0, 0], camera=np.array([[300.0, 0, 319.5],
                                                           [0, 300.0, 239.5], [0, 0, 1]]),
                 size=(640, 480))
    out = tmp_path / "out.png"
    r = invoke(runner, "warp", str(image), str(points), "-o", str(out), "--camera", str(cam))
    lines = r.stderr.strip().splitlines()
    assert r.exit_code == 1 and len(lines) == 1 and "valid radius (0.7454" in lines[0], r.stderr
    assert not out.exists()


def test_an_orthophoto_over_a_dem_with_a_known_camera(runner, tmp_path):
    # samples/ortho_hill.jpg (800 x 600): a pinhole with f = 0.9 x its width at the centre
    # (make_ortho_samples); the calibration is given at half that size, and scaled
    cam = tmp_path / "hill.json"
    cam.write_text(json.dumps({"image_size": [400, 300], "distortion": [0, 0, 0, 0, 0],
                               "camera_matrix": [[360.0, 0, 199.5], [0, 360.0, 149.5],
                                                 [0, 0, 1]]}))
    outs = [tmp_path / "dlt.png", tmp_path / "resection.png"]
    for out, extra in zip(outs, ([], ["--camera", str(cam)])):
        r = invoke(runner, "ortho", "samples/ortho_hill.jpg", "samples/ortho_hill.csv", "--dem",
                   "samples/ortho_hill_dem.tif", "-o", str(out), "--resolution", "1", *extra)
        assert r.exit_code == 0, r.stderr
    a, b = (cv2.imread(str(p)).astype(float) for p in outs)
    both = (a.sum(axis=2) > 0) & (b.sum(axis=2) > 0)
    assert both.mean() > 0.3 and np.abs(a - b)[both].mean() < 4.0


def test_snooping_finds_a_blunder_while_k1_is_estimated(runner, shots, tmp_path):
    rng = np.random.default_rng(5)
    dist = [-0.2, 0.0, 0.0, 0.0, 0.0]
    seen = observed(CORNERS, dist) + rng.normal(0, 0.3, size=CORNERS.shape)
    seen[7] += (4.0, -3.0)  # a 5 px blunder at the eighth window corner
    points = tmp_path / "blunder.csv"
    write_points(points, CORNERS, seen)
    image = tmp_path / "k1.png"
    cv2.imwrite(str(image), np.zeros((H, W), np.uint8))
    args = ["solve", str(points), "--image", str(image), "--json", "--estimate-distortion", "k1"]
    plain = json.loads(invoke(runner, *args).stdout)
    r = invoke(runner, *args, "--robust", "snooping")
    assert r.exit_code == 0, r.stderr
    doc = json.loads(r.stdout)
    name = doc["points"][7]["name"]
    assert doc["rejected"] == [name] and doc["robust"] == "snooping"
    assert doc["points"][7]["rejected"] and np.hypot(*doc["points"][7]["residual"]) > 4
    assert doc["sigma0"] == pytest.approx(0.3, rel=0.2) and plain["sigma0"] > 0.6
    assert doc["n_points"] == 23


def test_snooping_a_space_resection(runner, tmp_path):
    cam = tmp_path / "building.json"
    cam.write_text(json.dumps(BUILDING_CAMERA))
    rows = open("samples/ortho_building.csv").read().splitlines()
    name, col, row, *rest = rows[3].split(",")
    rows[3] = ",".join([name, str(float(col) + 6.0), row, *rest])  # a 6 px blunder
    pts = tmp_path / "blunder.csv"
    pts.write_text("\n".join(rows) + "\n")
    r = invoke(runner, "solve", str(pts), "--image", "samples/ortho_building.jpg", "--camera",
               str(cam), "--json", "--robust", "snooping")
    assert r.exit_code == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["rejected"] == [name] and doc["model"].startswith("space resection")
    r = invoke(runner, "solve", str(pts), "--image", "samples/ortho_building.jpg", "--camera",
               str(cam), "--robust", "ransac")
    assert r.exit_code == 2 and "snooping" in r.stderr
