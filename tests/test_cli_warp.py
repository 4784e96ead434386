"""`rectify solve` and `rectify warp` end to end, on real files through OpenCV's codecs."""

from __future__ import annotations

import errno
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import PlaneScene, invoke, psnr, smooth_texture, write_csv
from typer.testing import CliRunner

from rectify import points as points_io
from rectify.errors import DegenerateError, InputError, OutputError
from rectify.files import temporary_name
from rectify.jobs import WarpOptions, rectify_file


@pytest.fixture
def runner() -> CliRunner:
    """The CLI runner with a console of fixed width: rich lays tables out to the terminal
    (``COLUMNS``), which these tests must not depend on."""
    return CliRunner(env={"COLUMNS": "200"})

# --- the main job ---------------------------------------------------------------------


def test_facade_rectified_matches_texture(tmp_path, runner, facade_scene):
    scene = facade_scene
    img = tmp_path / "facade.png"
    cv2.imwrite(str(img), scene.image)
    obj, im = scene.control_points(8)
    pts = write_csv(tmp_path / "facade.csv", obj, im)
    out = tmp_path / "out.png"
    r = invoke(runner, "warp", img, pts, "-o", out, "--resolution", "0.01",
               "--extent", "0,0,6,4")
    assert r.exit_code == 0, r.stderr
    got = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    assert got.shape == scene.texture.shape
    inner = (slice(10, -10), slice(10, -10))
    assert psnr(got[inner], scene.texture[inner]) > 30
    # a one-texel shift of the truth must be clearly worse (the test sees misregistration)
    shifted = np.roll(scene.texture, 1, axis=1)
    assert psnr(got[inner], shifted[inner]) < psnr(got[inner], scene.texture[inner]) - 3


def test_skimage_text_example(tmp_path, runner):
    """scikit-image's gallery example: the same four corners through ``skimage.transform
    .warp`` and through ``rectify warp``; the extent puts our pixel centres on skimage's
    integer output coordinates."""
    from skimage import data, transform

    text = data.text()
    src = np.array([[0, 0], [0, 50], [300, 50], [300, 0]], dtype=float)
    dst = np.array([[155, 15], [65, 40], [260, 130], [360, 95]], dtype=float)
    tform = transform.ProjectiveTransform.from_estimate(src, dst)
    ref = transform.warp(text, tform, output_shape=(50, 300), order=1, preserve_range=True)
    img = tmp_path / "text.png"
    cv2.imwrite(str(img), text)
    obj = np.column_stack([src[:, 0], -src[:, 1]])  # object y up
    pts = write_csv(tmp_path / "text.csv", obj, dst)
    out = tmp_path / "text_rect.png"
    r = invoke(runner, "warp", img, pts, "-o", out, "--extent", "-0.5,-49.5,299.5,0.5",
               "--resolution", "1")
    assert r.exit_code == 0, r.stderr
    got = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    assert got.shape == (50, 300)
    assert psnr(got, ref) >= 33


def test_default_grid_keeps_source_sampling(tmp_path, runner, good):
    img, pts, obj, _ = good
    report = tmp_path / "report.json"
    out = tmp_path / "out.png"
    r = invoke(runner, "warp", img, pts, "-o", out, "--report", report)
    assert r.exit_code == 0, r.stderr
    doc = json.loads(report.read_text())
    # ~87 image pixels per metre on this façade: about 1.15 cm per pixel
    assert 0.009 < doc["grid"]["resolution"] < 0.014
    lo, hi = obj.min(axis=0), obj.max(axis=0)
    assert doc["grid"]["extent"][0] == pytest.approx(lo[0])
    assert doc["grid"]["extent"][3] == pytest.approx(hi[1])
    assert doc["adjustment"]["rms"] < 1e-6
    assert doc["adjustment"]["model"] == "8-parameter"


def test_map_utm_world_file_and_prj(tmp_path, runner):
    """A map in UTM coordinates: the world file carries the centre of the upper-left pixel
    and the .prj the CRS of the points file."""
    tex = smooth_texture(300, 400, seed=5)
    origin = (500000.0, 5400000.0)
    res = 5.0  # 5 m texels: 2000 m x 1500 m
    H_map = np.array([[0.35, 0.02, 0.0], [0.01, -0.34, 0.0], [0.0, 0.0, 1.0]])
    shift = np.array([[1, 0, -origin[0]], [0, 1, -origin[1]], [0, 0, 1]], float)
    H = np.array([[1, 0, 40.0], [0, 1, 560.0], [0, 0, 1]]) @ H_map @ shift
    scene = PlaneScene(H, tex, res, (800, 620), origin=origin)
    obj, im = scene.control_points(9, seed=4)
    crs = 'PROJCS["ETRS89 / UTM zone 32N",GEOGCS["ETRS89"],UNIT["metre",1]]'
    cp = points_io.ControlPoints(image=im, object=obj, crs=crs)
    points_io.write(cp, tmp_path / "map.points")
    img = tmp_path / "map.jpg"
    cv2.imwrite(str(img), scene.image, [cv2.IMWRITE_JPEG_QUALITY, 95])
    out = tmp_path / "map_rect.tif"
    ext = ",".join(repr(v) for v in scene.extent)
    r = invoke(runner, "warp", img, tmp_path / "map.points", "-o", out, "--resolution", "5",
               "--extent", ext, "--world-file")
    assert r.exit_code == 0, r.stderr
    lines = (tmp_path / "map_rect.tfw").read_text().split()
    np.testing.assert_allclose([float(v) for v in lines],
                               [5.0, 0.0, 0.0, -5.0, origin[0] + 2.5, origin[1] + 1500 - 2.5])
    assert (tmp_path / "map_rect.prj").read_text().strip() == crs
    got = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    inner = (slice(8, -8), slice(8, -8))
    assert psnr(got[inner], tex[inner]) > 28


def test_qgis_points_give_the_same_output_as_csv(tmp_path, runner, facade_scene):
    img = tmp_path / "f.png"
    cv2.imwrite(str(img), facade_scene.image)
    obj, im = facade_scene.control_points(7)
    csv = write_csv(tmp_path / "f.csv", obj, im)
    points_io.write(points_io.read(csv), tmp_path / "f.points")
    outs = []
    for name, pts in (("a.png", csv), ("b.png", tmp_path / "f.points")):
        r = invoke(runner, "warp", img, pts, "-o", tmp_path / name, "--resolution", "0.02")
        assert r.exit_code == 0, r.stderr
        outs.append((tmp_path / name).read_bytes())
    assert outs[0] == outs[1]


def test_sixteen_bit_and_alpha(tmp_path, runner, facade_scene):
    img16 = tmp_path / "f16.png"
    cv2.imwrite(str(img16), facade_scene.image.astype(np.uint16) * 257)
    obj, im = facade_scene.control_points(6)
    pts = write_csv(tmp_path / "f.csv", obj, im)
    out = tmp_path / "o16.png"
    assert invoke(runner, "warp", img16, pts, "-o", out, "--resolution", "0.02").exit_code == 0
    got = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    assert got.dtype == np.uint16 and got.shape[2] == 3
    assert got.max() > 255
    out_a = tmp_path / "oa.png"
    r = invoke(runner, "warp", img16, pts, "-o", out_a, "--resolution", "0.1",
               "--extent", "-30,-30,36,34", "--background", "transparent")
    assert r.exit_code == 0, r.stderr
    got = cv2.imread(str(out_a), cv2.IMREAD_UNCHANGED)
    assert got.shape[2] == 4 and got.dtype == np.uint16
    assert got[0, 0, 3] == 0 and got[got.shape[0] // 2, got.shape[1] // 2, 3] == 65535


def save_turned_jpeg(path, upright, orientation: int | None = 6):
    """``upright`` stored turned 90° counter-clockwise as a JPEG, tagged with the EXIF
    ``orientation`` (6: shown after a 90° clockwise turn, upright again); None: untagged."""
    from PIL import Image

    stored = np.ascontiguousarray(np.rot90(upright, k=1))
    pil = Image.fromarray(cv2.cvtColor(stored, cv2.COLOR_BGR2RGB))
    if orientation is None:
        pil.save(path, quality=98)
        return
    exif = Image.Exif()
    exif[0x0112] = orientation
    pil.save(path, quality=98, exif=exif)


def test_exif_orientation_6(tmp_path, runner, facade_scene):
    """A JPEG stored rotated with EXIF orientation 6: the control points refer to the
    image as shown, so the result equals that of the upright file."""
    upright = facade_scene.image
    rotated = tmp_path / "rot.jpg"
    save_turned_jpeg(rotated, upright)
    plain = tmp_path / "plain.png"
    cv2.imwrite(str(plain), upright)
    obj, im = facade_scene.control_points(6)
    pts = write_csv(tmp_path / "f.csv", obj, im)
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    assert invoke(runner, "warp", plain, pts, "-o", a, "--resolution", "0.02").exit_code == 0
    assert invoke(runner, "warp", rotated, pts, "-o", b, "--resolution", "0.02").exit_code == 0
    ga, gb = cv2.imread(str(a)), cv2.imread(str(b))
    assert psnr(ga[5:-5, 5:-5], gb[5:-5, 5:-5]) > 30
    c = tmp_path / "c.png"
    r = invoke(runner, "warp", rotated, pts, "-o", c, "--resolution", "0.02", "--ignore-exif")
    assert r.exit_code == 0, r.stderr
    # in the stored pixel order the façade is not where the points say
    assert psnr(ga[5:-5, 5:-5], cv2.imread(str(c))[5:-5, 5:-5]) < 20


def test_qgis_points_refer_to_the_stored_pixels(tmp_path, runner, facade_scene):
    """QGIS reads images through GDAL, which does not apply the EXIF orientation: the
    pixel coordinates of a .points file are those of the stored image, whatever the tag."""
    upright = facade_scene.image
    tagged, plain = tmp_path / "tagged.jpg", tmp_path / "plain.jpg"
    save_turned_jpeg(tagged, upright)
    save_turned_jpeg(plain, upright, None)
    obj, im = facade_scene.control_points(6)
    w = upright.shape[1]
    stored_im = np.column_stack([im[:, 1], w - 1 - im[:, 0]])  # (col, row) in `stored`
    pts = tmp_path / "f.points"
    points_io.write(points_io.ControlPoints(image=stored_im, object=obj), pts)
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    assert invoke(runner, "warp", plain, pts, "-o", a, "--resolution", "0.02").exit_code == 0
    assert invoke(runner, "warp", tagged, pts, "-o", b, "--resolution", "0.02").exit_code == 0
    assert np.array_equal(cv2.imread(str(a)), cv2.imread(str(b)))
    truth = tmp_path / "truth.png"
    cv2.imwrite(str(truth), upright)
    csv = write_csv(tmp_path / "f.csv", obj, im)
    c = tmp_path / "c.png"
    assert invoke(runner, "warp", truth, csv, "-o", c, "--resolution", "0.02").exit_code == 0
    assert psnr(cv2.imread(str(b))[5:-5, 5:-5], cv2.imread(str(c))[5:-5, 5:-5]) > 30


def test_very_wide_output(tmp_path, runner, good):
    img, pts, *_ = good
    out = tmp_path / "wide.png"
    r = invoke(runner, "warp", img, pts, "-o", out, "--size", "40000",
               "--extent", "0,1.9,6,2.0")
    assert r.exit_code == 0, r.stderr
    got = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    assert got.shape[1] == 40000 and got.shape[0] == 667
    assert got[300, 39000].any() and got[300, 100].any()


def test_horizon_is_background(tmp_path, runner):
    """A ground plane photographed towards its horizon: output pixels beyond the horizon
    are background, never mirrored content."""
    tex = smooth_texture(200, 200, seed=9)
    # the horizon 1 + 0.1 y = 0 is the line y = -10
    H = np.array([[50.0, 0, 300.0], [0, -20.0, 200.0], [0, 0.1, 1.0]])
    scene = PlaneScene(H, tex, 0.05, (600, 400))
    obj, im = scene.control_points(6)
    img = tmp_path / "ground.png"
    cv2.imwrite(str(img), np.full((400, 600, 3), 180, np.uint8))
    pts = write_csv(tmp_path / "g.csv", obj, im)
    out = tmp_path / "g.png"
    r = invoke(runner, "warp", img, pts, "-o", out, "--extent", "0,-20,10,10",
               "--resolution", "0.1", "--background", "0,0,255")
    assert r.exit_code == 0, r.stderr
    got = cv2.imread(str(out))
    rows_beyond = got[-95:]  # y < -10.5
    assert (rows_beyond == [255, 0, 0]).all()
    assert (got[:50] == 180).all()


def test_overlay_is_written(tmp_path, runner, facade_scene):
    img = tmp_path / "f.png"
    cv2.imwrite(str(img), facade_scene.image)
    obj, im = facade_scene.control_points(6)
    im[2] += [3.0, -2.0]  # a visible residual
    pts = write_csv(tmp_path / "f.csv", obj, im)
    ov = tmp_path / "overlay.png"
    r = invoke(runner, "warp", img, pts, "-o", tmp_path / "o.png", "--overlay", ov)
    assert r.exit_code == 0, r.stderr
    pic = cv2.imread(str(ov))
    assert pic.shape == facade_scene.image.shape
    red = (pic[..., 2] > 200) & (pic[..., 1] < 60) & (pic[..., 0] < 60)
    assert red.sum() > 50  # residual arrows drawn


# --- solve -----------------------------------------------------------------------------


def test_solve_json_and_table(tmp_path, runner, facade_scene):
    obj, im = facade_scene.control_points(14)
    rng = np.random.default_rng(2)
    im = im + rng.normal(0, 0.5, im.shape)
    im[5] += [12.0, -9.0]  # a blunder
    pts = write_csv(tmp_path / "f.csv", obj, im, enabled=[1] * 13 + [0])
    r = invoke(runner, "solve", pts, "--json")
    assert r.exit_code == 0, r.stderr
    doc = json.loads(r.stdout)
    for key in ("model", "matrix", "params", "rms", "sigma0", "redundancy", "points"):
        assert key in doc
    assert doc["redundancy"] == 2 * 13 - 8
    assert doc["worst"]["name"] == "P6"
    assert [p["enabled"] for p in doc["points"]][-1] is False
    assert doc["worst"]["index"] == 5
    # with a disabled point before the worst, the index is still the file's
    pts = write_csv(tmp_path / "g.csv", obj, im, enabled=[0] + [1] * 13)
    doc = json.loads(invoke(runner, "solve", pts, "--json").stdout)
    assert doc["worst"]["name"] == "P6" and doc["worst"]["index"] == 5
    r = invoke(runner, "solve", pts)
    assert r.exit_code == 0
    assert "P6" in r.stdout and "blunder?" in r.stdout and "redundancy 18" in r.stdout
    assert "critical |std| 4.01" in r.stdout  # Student's t, 16 degrees of freedom, α 0.001
    r = invoke(runner, "solve", pts, "--json", "--robust", "snooping")
    doc = json.loads(r.stdout)
    assert doc["rejected"] == ["P6"]


def test_solve_shows_names_and_file_names_as_written(tmp_path, runner, facade_scene):
    """Point and file names are the user's text: brackets are not rich markup."""
    obj, im = facade_scene.control_points(6)
    names = ["[/b]", "[red]B", "C", "D", "E", "F"]
    pts = tmp_path / "[bold]pts.csv"
    pts.write_text("name,col,row,x,y\n" + "".join(
        f"{n},{c},{r},{x},{y}\n" for n, (c, r), (x, y) in zip(names, im.tolist(), obj.tolist())))
    r = invoke(runner, "solve", pts)
    assert r.exit_code == 0, r.stderr
    assert "[/b]" in r.stdout and "[red]B" in r.stdout and "[bold]pts.csv" in r.stdout


# --- bad input: one error line, exit 1, no output file ---------------------------------


def _bad(runner, tmp_path, args, match, code=1):
    before = set(tmp_path.iterdir())
    r = invoke(runner, *args)
    assert r.exit_code == code, (r.exit_code, r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert match in lines[0], lines[0]
    assert "Traceback" not in r.stderr
    assert set(tmp_path.iterdir()) == before, "an output file appeared"


def test_missing_image(tmp_path, runner, good):
    _, pts, _, _ = good
    _bad(runner, tmp_path, ["warp", tmp_path / "nope.jpg", pts, "-o", tmp_path / "o.png"],
         "nope.jpg")


def test_corrupt_image(tmp_path, runner, good):
    _, pts, _, _ = good
    bad = tmp_path / "bad.jpg"
    bad.write_bytes(b"\xff\xd8\xff\xe0 not really a jpeg" * 10)
    _bad(runner, tmp_path, ["warp", bad, pts, "-o", tmp_path / "o.png"], "bad.jpg")


def test_three_points(tmp_path, runner, good):
    img, _, obj, im = good
    pts = write_csv(tmp_path / "three.csv", obj[:3], im[:3])
    _bad(runner, tmp_path, ["warp", img, pts, "-o", tmp_path / "o.png"], "at least 4")


def test_collinear_points(tmp_path, runner, good):
    img, _, _, _ = good
    obj = np.array([[0, 0], [1, 1], [2, 2], [3, 3], [4, 4.0]])
    im = obj * 50 + 100
    pts = write_csv(tmp_path / "col.csv", obj, im)
    _bad(runner, tmp_path, ["warp", img, pts, "-o", tmp_path / "o.png"], "collinear")


def test_nan_in_points(tmp_path, runner, good):
    img, _, obj, im = good
    pts = tmp_path / "nan.csv"
    write_csv(pts, obj, im)
    text = pts.read_text().splitlines()
    text[3] = text[3].rsplit(",", 1)[0] + ",nan"
    pts.write_text("\n".join(text) + "\n")
    _bad(runner, tmp_path, ["warp", img, pts, "-o", tmp_path / "o.png"], "line 4")


def test_missing_column(tmp_path, runner, good):
    img, _, _, _ = good
    pts = tmp_path / "nocol.csv"
    pts.write_text("col,row,x\n1,2,3\n")
    _bad(runner, tmp_path, ["warp", img, pts, "-o", tmp_path / "o.png"], "'y'")


def test_huge_output(tmp_path, runner, good):
    img, pts, _, _ = good
    _bad(runner, tmp_path, ["warp", img, pts, "-o", tmp_path / "o.png", "--resolution",
                            "0.00001"], "MP")


def test_existing_output_is_kept(tmp_path, runner, good):
    img, pts, _, _ = good
    out = tmp_path / "o.png"
    out.write_bytes(b"keep me")
    _bad(runner, tmp_path, ["warp", img, pts, "-o", out, "--resolution", "0.05"], "--overwrite")
    assert out.read_text() == "keep me"
    r = invoke(runner, "warp", img, pts, "-o", out, "--resolution", "0.05", "--overwrite")
    assert r.exit_code == 0 and out.stat().st_size > len("keep me")


def test_output_may_not_be_input(tmp_path, runner, good):
    img, pts, _, _ = good
    _bad(runner, tmp_path, ["warp", img, pts, "-o", img, "--overwrite"], "input")


def test_transparent_jpeg_refused(tmp_path, runner, good):
    img, pts, _, _ = good
    _bad(runner, tmp_path, ["warp", img, pts, "-o", tmp_path / "o.jpg", "--background",
                            "transparent"], "alpha")


def test_3d_points_point_to_ortho(tmp_path, runner, good):
    img, _, _, _ = good
    pts = tmp_path / "p3.csv"
    pts.write_text("col,row,x,y,z\n" + "\n".join(
        f"{10 * i},{7 * i * i},{i},{i * i % 5},{i % 3}" for i in range(7)) + "\n")
    _bad(runner, tmp_path, ["warp", img, pts, "-o", tmp_path / "o.png"], "rectify ortho")


def test_usage_error_exit_2(tmp_path, runner, good):
    img, pts, _, _ = good
    _bad(runner, tmp_path, ["warp", img, pts, "-o", tmp_path / "o.png", "--size", "abc"],
         "Invalid value for --size: expected W or WxH", code=2)
    _bad(runner, tmp_path, ["warp", img, pts, "-o", tmp_path / "o.png", "--size", "10",
                            "--resolution", "1"], "not both", code=2)
    _bad(runner, tmp_path, ["warp", img, pts, "-o", tmp_path / "o.png", "--max-pixels", "nan"],
         "--max-pixels: expected a positive number of megapixels, got nan", code=2)
    _bad(runner, tmp_path, ["warp", img, pts], "Missing option '--output'", code=2)


def test_console_script_no_traceback(tmp_path, good):
    """Through the real entry point: one line, exit 1; --debug shows the traceback."""
    img, _, _, _ = good
    cmd = [sys.executable, "-m", "rectify", "solve", str(tmp_path / "missing.csv")]
    p = subprocess.run(cmd, capture_output=True, text=True)
    assert p.returncode == 1
    assert p.stderr.startswith("error: ") and len(p.stderr.strip().splitlines()) == 1
    p = subprocess.run(cmd[:3] + ["--debug"] + cmd[3:], capture_output=True, text=True)
    assert p.returncode == 1 and "Traceback" in p.stderr


def test_extent_image_is_the_source_footprint(tmp_path, runner, facade_scene, good):
    """``--extent image``: the box of the image border (pixel edges) mapped back to the
    object plane through the true homography."""
    img, pts, *_ = good
    report = tmp_path / "r.json"
    r = invoke(runner, "warp", img, pts, "-o", tmp_path / "o.png", "--extent", "image",
               "--resolution", "0.02", "--report", report)
    assert r.exit_code == 0, r.stderr
    h, w = facade_scene.image.shape[:2]
    t = np.linspace(0, 1, 200)
    border = np.concatenate([
        np.column_stack([-0.5 + t * w, np.full_like(t, -0.5)]),
        np.column_stack([-0.5 + t * w, np.full_like(t, h - 0.5)]),
        np.column_stack([np.full_like(t, -0.5), -0.5 + t * h]),
        np.column_stack([np.full_like(t, w - 0.5), -0.5 + t * h]),
    ])
    back = np.column_stack([border, np.ones(len(border))]) @ np.linalg.inv(facade_scene.H).T
    back = back[:, :2] / back[:, 2:]
    x0, y0, x1, y1 = json.loads(report.read_text())["grid"]["extent"]
    assert x0 == pytest.approx(back[:, 0].min(), abs=0.01)
    assert y1 == pytest.approx(back[:, 1].max(), abs=0.01)
    assert x1 == pytest.approx(back[:, 0].max(), abs=0.03)  # grown to whole pixels
    assert y0 == pytest.approx(back[:, 1].min(), abs=0.03)


def test_extent_image_clipped_at_the_horizon(tmp_path, runner):
    """A photograph showing the horizon: the footprint is unbounded and is clipped to four
    times the control points' box each way."""
    tex = smooth_texture(200, 200, seed=9)
    H = np.array([[50.0, 0, 300.0], [0, 10.0, 300.0], [0, 0.1, 1.0]])  # horizon: row 100
    scene = PlaneScene(H, tex, 0.05, (600, 400))
    obj, im = scene.control_points(6)
    img = tmp_path / "ground.png"
    cv2.imwrite(str(img), scene.image)
    pts = write_csv(tmp_path / "g.csv", obj, im)
    report = tmp_path / "r.json"
    r = invoke(runner, "warp", img, pts, "-o", tmp_path / "o.png", "--extent", "image",
               "--resolution", "0.2", "--report", report)
    assert r.exit_code == 0, r.stderr
    lo, hi = obj.min(axis=0), obj.max(axis=0)
    top = json.loads(report.read_text())["grid"]["extent"][3]
    assert top == pytest.approx(hi[1] + 4 * (hi[1] - lo[1]))


def test_corrupt_jpeg_data_is_one_error_line(tmp_path, good):
    """libjpeg prints its warnings itself (to file descriptor 2) and decodes grey filler;
    the command refuses the image with one line, as GDAL does."""
    _, pts, _, _ = good
    noise = np.random.default_rng(0).integers(0, 256, (800, 900, 3), dtype=np.uint8)
    ok, buf = cv2.imencode(".jpg", noise)
    data = bytearray(buf.tobytes())
    data[len(data) // 2: len(data) // 2 + 50] = b"\x00" * 50
    bad = tmp_path / "damaged.jpg"
    bad.write_bytes(bytes(data))
    out = tmp_path / "o.png"
    p = subprocess.run([sys.executable, "-m", "rectify", "warp", str(bad), str(pts), "-o",
                        str(out)], capture_output=True, text=True)
    assert p.returncode == 1
    assert p.stderr.splitlines() == [p.stderr.strip()]
    assert p.stderr.startswith("error: cannot decode") and "Corrupt JPEG data" in p.stderr
    assert not out.exists()


def test_solve_3d_points_recovers_the_camera(tmp_path, runner):
    """11 parameters from 3D points: `rectify solve` prints the camera (seed angles,
    position, focal length) recovered from the DLT."""
    from rectify.camera import Camera, PixelFrame

    cam = Camera.look_at((30.0, -40.0, 8.0), (5.0, 3.0, 4.0), roll=0.02)
    frame = PixelFrame(3000, 2000, 2400.0)
    rng = np.random.default_rng(12)
    obj = rng.uniform([0, 0, 0], [10, 6, 8], (10, 3))
    rt = cam.project(obj)
    im = frame.to_pixels(rt * frame.focal_px / cam.d)  # viewplane at distance d → pixels
    lines = ["name,col,row,x,y,z"] + [
        f"Q{i},{c!r},{r!r},{x!r},{y!r},{z!r}" for i, ((c, r), (x, y, z))
        in enumerate(zip(im.tolist(), obj.tolist()))]
    pts = tmp_path / "p3.csv"
    pts.write_text("\n".join(lines) + "\n")
    r = invoke(runner, "solve", pts, "--json")
    assert r.exit_code == 0, r.stderr
    got = json.loads(r.stdout)["camera"]
    np.testing.assert_allclose(got["position"], cam.position, atol=1e-6)
    assert got["alpha"] == pytest.approx(cam.alpha, abs=1e-9)
    assert got["beta"] == pytest.approx(cam.beta, abs=1e-9)
    assert got["gamma"] == pytest.approx(cam.gamma, abs=1e-9)
    assert got["focal_px"] == pytest.approx(2400.0, rel=1e-9)
    r = invoke(runner, "solve", pts)
    assert "camera at (30.0000, -40.0000, 8.0000)" in r.stdout


@pytest.mark.parametrize("which", ["report-is-image", "overlay-is-points", "report-is-output",
                                   "overlay-is-report"])
def test_outputs_may_not_be_inputs_or_each_other(tmp_path, runner, good, which):
    img, pts, _, _ = good
    out = tmp_path / "o.png"
    extra = {
        "report-is-image": ["--report", img],
        "overlay-is-points": ["--overlay", pts],
        "report-is-output": ["--report", out],
        "overlay-is-report": ["--report", tmp_path / "r.json", "--overlay", tmp_path / "r.json"],
    }[which]
    before = {p: p.read_bytes() for p in (img, pts)}
    match = "is an input of this command" if "is-image" in which or "points" in which \
        else "is given for two outputs"
    _bad(runner, tmp_path, ["warp", img, pts, "-o", out, "--overwrite", *extra], match)
    assert {p: p.read_bytes() for p in (img, pts)} == before


def test_existing_prj_stops_before_anything_is_written(tmp_path, runner):
    """A .prj that may not be replaced is found before the image and world file are
    written: all or nothing."""
    tex = smooth_texture(60, 80, seed=2)
    H = np.array([[2.0, 0, 10.0], [0, -2.0, 150.0], [0, 0, 1.0]])
    scene = PlaneScene(H, tex, 1.0, (200, 180))
    obj, im = scene.control_points(5)
    cp = points_io.ControlPoints(image=im, object=obj, crs='LOCAL_CS["site"]')
    points_io.write(cp, tmp_path / "m.points")
    img = tmp_path / "m.png"
    cv2.imwrite(str(img), scene.image)
    (tmp_path / "o.prj").write_text("old\n")
    _bad(runner, tmp_path, ["warp", img, tmp_path / "m.points", "-o", tmp_path / "o.png",
                            "--world-file"], "o.prj: exists already")


def _georeferenced_scene(tmp_path, crs):
    tex = smooth_texture(60, 80, seed=2)
    H = np.array([[2.0, 0, 10.0], [0, -2.0, 150.0], [0, 0, 1.0]])
    scene = PlaneScene(H, tex, 1.0, (200, 180))
    obj, im = scene.control_points(5)
    pts = tmp_path / ("m.points" if crs else "m.csv")
    points_io.write(points_io.ControlPoints(image=im, object=obj, crs=crs), pts)
    img = tmp_path / "m.png"
    cv2.imwrite(str(img), scene.image)
    return img, pts


def test_overwrite_removes_the_world_file_and_prj_it_does_not_write(tmp_path, runner):
    """Replacing a georeferenced output at another resolution without --world-file, or
    with points that have no CRS, must not leave the old world file or .prj beside it:
    a GIS would place the new image with the old values."""
    img, pts = _georeferenced_scene(tmp_path, 'LOCAL_CS["site"]')
    out = tmp_path / "o.png"
    r = invoke(runner, "warp", img, pts, "-o", out, "-r", "1", "--world-file")
    assert r.exit_code == 0, r.stderr
    assert (tmp_path / "o.pgw").is_file() and (tmp_path / "o.prj").is_file()
    r = invoke(runner, "warp", img, pts, "-o", out, "-r", "0.5", "--overwrite")
    assert r.exit_code == 0, r.stderr
    assert not (tmp_path / "o.pgw").exists() and not (tmp_path / "o.prj").exists()

    invoke(runner, "warp", img, pts, "-o", out, "-r", "1", "--world-file", "--overwrite")
    (tmp_path / "plain").mkdir()
    plain_img, plain_pts = _georeferenced_scene(tmp_path / "plain", None)
    r = invoke(runner, "warp", plain_img, plain_pts, "-o", out, "-r", "0.5", "--world-file",
               "--overwrite")
    assert r.exit_code == 0, r.stderr
    assert float((tmp_path / "o.pgw").read_text().split()[0]) == 0.5
    assert not (tmp_path / "o.prj").exists()  # the new points have no CRS


def test_a_stale_world_file_is_refused_without_overwrite(tmp_path, runner):
    """The output is gone but its world file is not: the new image would inherit it."""
    img, pts = _georeferenced_scene(tmp_path, None)
    (tmp_path / "o.pgw").write_text("9\n0\n0\n-9\n0\n0\n")
    _bad(runner, tmp_path, ["warp", img, pts, "-o", tmp_path / "o.png"],
         "o.pgw: exists already and would georeference the new")
    assert (tmp_path / "o.pgw").read_text().startswith("9")


def test_the_inputs_own_world_file_and_prj_are_left_alone(tmp_path, runner):
    """``-o m.tiff`` from ``m.tif``: the source's ``m.prj`` and ``m.tfw`` would be the
    output's too; refused, with or without --overwrite, and both kept."""
    img, pts = _georeferenced_scene(tmp_path, None)  # m.png
    source = tmp_path / "m.tif"
    cv2.imwrite(str(source), cv2.imread(str(img)))
    (tmp_path / "m.prj").write_text("PROJCS[\"source\"]\n")
    (tmp_path / "m.tfw").write_text("1\n0\n0\n-1\n0\n0\n")
    for extra in ([], ["--overwrite"], ["--world-file", "--overwrite"]):
        _bad(runner, tmp_path, ["warp", source, pts, "-o", tmp_path / "m.tiff", *extra],
             "belongs to the input")
    assert (tmp_path / "m.prj").read_text().startswith("PROJCS")
    assert (tmp_path / "m.tfw").is_file()


def test_an_extent_the_image_does_not_reach_is_refused(tmp_path, runner):
    """An --extent beside the footprint (a slip in the numbers or the units) would give a
    background-only image: refused with the footprint's bounds, nothing written; one
    that overlaps the footprint by a corner is warped."""
    img, pts = _georeferenced_scene(tmp_path, None)  # footprint x -5..95, y -15..75
    _bad(runner, tmp_path, ["warp", img, pts, "-o", tmp_path / "o.png", "--extent",
                            "500,500,600,560"],
         "--extent 500,500,600,560 lies outside the image's footprint on the object plane")
    r = invoke(runner, "warp", img, pts, "-o", tmp_path / "o.png", "--extent",
               "-40,-30,1,1", "-r", "1")
    assert r.exit_code == 0, r.stderr


def test_footprint_meets_finds_a_corner_overlap_either_way():
    from rectify.jobs import footprint_meets
    from rectify.projective import ProjectiveMapping

    # col = 2x, row = 100 − 2y: a 200 x 100 px image covers x −0.25..99.75, y 0.25..50.25
    m = ProjectiveMapping.from_matrix([[2.0, 0, 0], [0, -2.0, 100.0], [0, 0, 1.0]])
    size = (200, 100)
    assert footprint_meets(m, size, (10, 10, 20, 20))  # inside
    assert footprint_meets(m, size, (-50, -50, 200, 200))  # around it
    assert footprint_meets(m, size, (99, 49, 300, 300))  # the extent's corner is inside
    assert not footprint_meets(m, size, (101, 0, 120, 50))
    assert not footprint_meets(m, size, (0, 51, 50, 60))


def test_unexpected_exception_is_one_line(tmp_path, runner, good, monkeypatch):
    """A defect inside the library still gives one line (and the traceback with --debug)."""
    import rectify.jobs

    def broken(*args, **kwargs):
        raise ZeroDivisionError("division by zero")

    img, pts, _, _ = good
    monkeypatch.setattr(rectify.jobs, "rectify_file", broken)
    _bad(runner, tmp_path, ["warp", img, pts, "-o", tmp_path / "o.png"],
         "internal error: ZeroDivisionError: division by zero (run with --debug")


def test_numpy_warnings_do_not_break_the_one_line(tmp_path):
    pts = tmp_path / "huge.csv"
    pts.write_text("col,row,x,y\n" + "".join(
        f"{c},{r},{x}e300,{y}e300\n" for c, r, x, y in
        [(0, 0, 1, 1), (100, 0, 9, 1.5), (100, 100, 8, 7), (0, 100, 1.2, 9), (50, 50, 5, 5)]))
    p = subprocess.run([sys.executable, "-m", "rectify", "solve", str(pts)], capture_output=True,
                       text=True)
    assert p.returncode == 1
    assert p.stderr.startswith("error: ") and len(p.stderr.strip().splitlines()) == 1, p.stderr


@pytest.mark.parametrize("args, match", [
    (["-o", "{t}/o.gif"], "cannot write .gif"),
    (["-o", "{t}/o"], "o: "),
    (["-o", "{t}/o.png", "--quality", "50"], "quality"),
    (["-o", "{t}/o.png", "--overlay", "{t}/ov.bmp"], "ov.bmp: cannot write .bmp"),
    (["-o", "{t}/o.jpg", "--size", "70000", "--max-pixels", "5000"],
     "JPEG holds at most 65500 pixels on a side"),
])
def test_output_formats_are_refused_before_any_work(tmp_path, runner, good, args, match):
    img, pts, _, _ = good
    _bad(runner, tmp_path, ["warp", img, pts, *[a.format(t=tmp_path) for a in args]], match)


def test_float_image_to_png_is_refused_before_the_warp(tmp_path, runner, facade_scene):
    img = tmp_path / "f.tif"
    cv2.imwrite(str(img), facade_scene.image[..., 0].astype(np.float32) / 255)
    obj, im = facade_scene.control_points(6)
    pts = write_csv(tmp_path / "f.csv", obj, im)
    _bad(runner, tmp_path, ["warp", img, pts, "-o", tmp_path / "o.png", "--resolution",
                            "0.05"], "float")
    out = tmp_path / "o.tif"
    assert invoke(runner, "warp", img, pts, "-o", out, "--resolution", "0.05").exit_code == 0
    assert cv2.imread(str(out), cv2.IMREAD_UNCHANGED).dtype == np.float32


def test_reduced_decode_ends_at_the_full_image_edge(tmp_path):
    """A 101 px wide image decoded reduced by 4 is 26 px wide; its last reduced pixel
    reaches 3 full pixels beyond the image. Output pixels centred there are background."""
    from rectify.jobs import warp_file
    from rectify.warp import OutputGrid

    src = tmp_path / "w.png"
    cv2.imwrite(str(src), np.full((101, 101), 200, np.uint8))
    grid = OutputGrid.from_resolution((0, 0, 27, 27), 1.0)  # 27 x 27 output pixels
    # output pixel (j, i) centre → full pixel (4 j + 1.5, 4 i + 1.5): 4x coarser
    H = np.array([[4.0, 0, -0.5], [0, -4.0, 4 * 27 - 0.5], [0, 0, 1.0]])
    result = warp_file(src, H, grid, tmp_path / "o.png")
    assert result.reduction == 4
    out = cv2.imread(str(tmp_path / "o.png"), cv2.IMREAD_UNCHANGED)
    assert (out[:25, :25] == 200).all()
    assert (out[:, 25:] == 0).all() and (out[25:, :] == 0).all()  # full col/row 101.5 on


# --- nothing lost: outputs appear whole and together, or not at all ---------------------


def names(folder) -> list[str]:
    return sorted(p.name for p in Path(folder).iterdir())


def test_a_prj_shared_with_another_image_is_kept(tmp_path, runner, good):
    """``x.prj`` carries the base name alone: beside ``x.tif`` it is that image's and
    stays when ``-o x.png --overwrite`` writes no .prj; alone it is stale and goes."""
    img, pts, _, _ = good
    cv2.imwrite(str(tmp_path / "x.tif"), np.zeros((8, 8), np.uint8))
    (tmp_path / "x.prj").write_text('PROJCS["x.tif"]\n')
    (tmp_path / "x.wld").write_text("1\n0\n0\n-1\n0\n0\n")
    out = tmp_path / "x.png"
    r = invoke(runner, "warp", img, pts, "-o", out, "--overwrite")
    assert r.exit_code == 0, r.stderr
    assert names(tmp_path) == ["f.csv", "f.png", "x.png", "x.prj", "x.tif", "x.wld"]
    assert (tmp_path / "x.prj").read_text() == 'PROJCS["x.tif"]\n'
    # without x.tif they would georeference x.png: removed with --overwrite
    (tmp_path / "x.tif").unlink()
    r = invoke(runner, "warp", img, pts, "-o", out, "--overwrite")
    assert r.exit_code == 0, r.stderr
    assert names(tmp_path) == ["f.csv", "f.png", "x.png"]


def test_x_pngw_and_x_wld_are_stale_for_x_png(tmp_path, runner, good):
    """GDAL reads ``x.pngw`` and ``x.wld`` for ``x.png`` when there is no ``x.pgw``."""
    img, pts, _, _ = good
    for name in ("x.pngw", "x.wld"):
        (tmp_path / name).write_text("1\n0\n0\n-1\n0\n0\n")
        _bad(runner, tmp_path, ["warp", img, pts, "-o", tmp_path / "x.png"],
             f"{name}: exists already and would georeference the new")
        r = invoke(runner, "warp", img, pts, "-o", tmp_path / "x.png", "--overwrite")
        assert r.exit_code == 0, r.stderr
        assert names(tmp_path) == ["f.csv", "f.png", "x.png"]
        (tmp_path / "x.png").unlink()
    # written, x.pgw comes first: an x.wld beside is never read and is left alone
    (tmp_path / "x.wld").write_text("1\n0\n0\n-1\n0\n0\n")
    r = invoke(runner, "warp", img, pts, "-o", tmp_path / "x.png", "--overwrite",
               "--world-file")
    assert r.exit_code == 0, r.stderr
    assert names(tmp_path) == ["f.csv", "f.png", "x.pgw", "x.png", "x.wld"]


def _far_points(tmp_path, good, shift=5000.0):
    _, _, obj, im = good
    return write_csv(tmp_path / "far.csv", obj, im + [shift, 0.0])


@pytest.mark.parametrize("extra", [["--resolution", "0.05"], ["--size", "300"], []])
def test_a_grid_the_image_does_not_reach_is_refused(tmp_path, runner, good, extra):
    """All control points beside the image: the grid lies outside its footprint; refused
    before decoding, with the footprint, instead of an all-black image and exit 0."""
    img, _, _, _ = good
    far = _far_points(tmp_path, good)
    _bad(runner, tmp_path, ["warp", img, far, "-o", tmp_path / "o.png", *extra],
         "no output pixel falls inside the image: the output (x ")
    r = invoke(runner, "warp", img, far, "-o", tmp_path / "o.png", *extra)
    assert "lies outside the image's footprint (x " in r.stderr
    assert r.stderr.rstrip().endswith("and would be background only")
    with pytest.raises(DegenerateError, match="would be background only"):
        rectify_file(img, far, tmp_path / "o.png")
    assert names(tmp_path) == ["f.csv", "f.png", "far.csv"]


def test_a_thin_footprint_between_pixel_centres_is_refused(tmp_path, runner, good):
    """The footprint reaches the grid, but no pixel centre: still background only."""
    from rectify.jobs import warp_file
    from rectify.warp import OutputGrid

    img = good[0]
    H = np.diag([1.0, 1.0, 1.0])  # object (x, y) = image (col, row)
    # the image spans x -0.5..899.5; pixel centres at 899.7, 900.7, ...: none inside
    grid = OutputGrid(899.2, 10.0, 1.0, 5, 5)
    with pytest.raises(DegenerateError, match="would be background only"):
        warp_file(img, H, grid, tmp_path / "o.png")
    assert names(tmp_path) == ["f.csv", "f.png"]
    warp_file(img, H, OutputGrid(898.6, 10.0, 1.0, 5, 5), tmp_path / "o.png")


def _peak_rss_kb(args) -> tuple[int, str]:
    """Run the CLI in a fresh process: its peak RSS, exit code and stderr.

    The peak is the process's own ``VmHWM``: ``ru_maxrss`` keeps the high-water mark of
    the parent it was forked from across ``exec`` (Linux), here the whole test session's.
    """
    code = ("import sys\nfrom rectify.cli.app import main\n"
            "try:\n    main(sys.argv[1:])\nexcept SystemExit as e:\n    status = e.code\n"
            "try:\n    hwm = [ln.split()[1] for ln in open('/proc/self/status')\n"
            "           if ln.startswith('VmHWM:')][0]\n"
            "except OSError:  # no /proc: the maximum as getrusage has it (bytes on macOS)\n"
            "    import resource\n"
            "    hwm = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // (\n"
            "        1024 if sys.platform == 'darwin' else 1)\n"
            "print(hwm, status)\n")
    p = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True,
                       text=True, timeout=120)
    rss, status = p.stdout.split()
    return int(rss), int(status), p.stderr


def test_a_huge_source_is_refused_before_decoding(tmp_path, good, huge_png):
    """A 30000 x 30000 16-bit PNG of a few MB would decode to 1.8 GB (and OpenCV peaks
    far above): refused from its header, naming the limit, quickly and in little memory."""
    _, pts, _, _ = good
    out = tmp_path / "o.png"
    t0 = time.perf_counter()
    rss, status, err = _peak_rss_kb(["warp", huge_png, pts, "-o", out])
    assert time.perf_counter() - t0 < 30
    assert status == 1 and err.splitlines() == [
        f"error: {huge_png}: the image is 30000 x 30000 pixels by its header (900 MP), more "
        "than the limit of 500 MP on pixels decoded; raise --max-pixels to read it"]
    assert rss < 400_000, f"peak RSS {rss} kB: the image was decoded"
    rss, status, err = _peak_rss_kb(["warp", huge_png, pts, "-o", out, "--max-pixels", "100",
                                     "--overlay", tmp_path / "ov.png"])
    assert status == 1 and "limit of 100 MP" in err and rss < 400_000
    assert names(tmp_path) == ["f.csv", "f.png"]


def test_the_overlay_reads_within_the_limit(tmp_path, runner, good):
    img, pts, _, _ = good  # 900 x 800 = 0.72 MP
    _bad(runner, tmp_path, ["warp", img, pts, "-o", tmp_path / "o.png", "--max-pixels",
                            "0.5", "--size", "100"],
         "the image is 900 x 800 pixels by its header (0.72 MP), more than the limit of "
         "0.5 MP on pixels decoded; raise --max-pixels to read it")


def _old(path, seconds=3600):
    t = time.time() - seconds
    os.utime(path, (t, t))
    return path


def test_leftovers_of_killed_runs_are_removed_but_not_a_live_writers(tmp_path, runner, good):
    """A run writing into a folder removes the temporary files that killed runs left
    there (ours by name shape, older than this run), never one a live process is writing
    (it holds a lock on it), nor a user's file."""
    img, pts, _, _ = good
    out = tmp_path / "o.png"
    killed = [temporary_name(out), temporary_name(tmp_path / "other.tif"),
              temporary_name(tmp_path / "o.json")]
    for p in killed:
        p.write_bytes(b"partial")
        _old(p)
    user = tmp_path / ".rectify-tmp.notes.txt"
    user.write_text("mine")
    _old(user)
    writer = subprocess.Popen(
        [sys.executable, "-c",
         "import sys\nfrom rectify.files import atomic_output\n"
         "with atomic_output(sys.argv[1]) as tmp:\n"
         "    tmp.write_bytes(b'partial')\n    print(tmp, flush=True)\n    sys.stdin.read()",
         str(out)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        live = Path(writer.stdout.readline().strip())
        _old(live)  # old, but locked
        r = invoke(runner, "warp", img, pts, "-o", out)
        assert r.exit_code == 0, r.stderr
        assert names(tmp_path) == sorted([".rectify-tmp.notes.txt", live.name, "f.csv",
                                          "f.png", "o.png"])
    finally:
        writer.stdin.close()
        writer.wait(30)
        writer.stdout.close()
    # o.png appeared while it wrote: it refuses to replace it, and removes its own file
    assert writer.returncode == 1 and not live.exists()
    assert names(tmp_path) == sorted([".rectify-tmp.notes.txt", "f.csv", "f.png", "o.png"])


def test_a_killed_run_leaves_a_temporary_file_the_next_run_removes(tmp_path, runner, good):
    """SIGTERM and SIGHUP (no handler here) and SIGKILL end a run while it writes; its
    temporary file stays, and the next run into the folder removes it."""
    img, pts, _, _ = good
    out = tmp_path / "o.png"
    for sig in (signal.SIGKILL, signal.SIGTERM, signal.SIGHUP):
        writer = subprocess.Popen(
            [sys.executable, "-c",
             "import sys, time\nfrom rectify.files import atomic_output\n"
             "with atomic_output(sys.argv[1]) as tmp:\n"
             "    tmp.write_bytes(b'partial')\n    print(tmp, flush=True)\n    time.sleep(60)",
             str(out)], stdout=subprocess.PIPE, text=True)
        leftover = Path(writer.stdout.readline().strip())
        writer.send_signal(sig)
        writer.wait(30)
        writer.stdout.close()
        _old(leftover)  # from a run before this one
    assert len(names(tmp_path)) == 5
    r = invoke(runner, "warp", img, pts, "-o", out)
    assert r.exit_code == 0, r.stderr
    assert names(tmp_path) == ["f.csv", "f.png", "o.png"]


@pytest.mark.parametrize("where", ["report", "overlay", "rename"])
def test_an_interrupted_write_leaves_no_output_of_the_set(tmp_path, runner, good, where,
                                                          monkeypatch):
    """Ctrl-C (or a full disk) while the report or overlay is made, or while the files are
    renamed into place: neither the image nor anything else of the set is left, so the
    rerun is not refused as "exists already"."""
    import rectify.files
    import rectify.jobs
    import rectify.overlay

    img, pts, _, _ = good
    args = ["warp", img, pts, "-o", tmp_path / "o.png", "--report", tmp_path / "r.json",
            "--overlay", tmp_path / "ov.png", "--world-file"]

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    if where == "report":
        monkeypatch.setattr(rectify.jobs, "report_text", interrupt)
    elif where == "overlay":
        monkeypatch.setattr(rectify.overlay, "overlay_pixels", interrupt)
    else:  # the image is renamed last: the report, overlay and world file are undone
        replace, link = os.replace, os.link

        def full(move):  # a new file is linked into place, a replaced one renamed
            def fails_for_the_image(src, dst, **kwargs):
                if str(dst).endswith("o.png"):
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(src))
                move(src, dst, **kwargs)
            return fails_for_the_image

        monkeypatch.setattr(rectify.files.os, "replace", full(replace))
        monkeypatch.setattr(rectify.files.os, "link", full(link))
    r = invoke(runner, *args)
    assert r.exit_code == (1 if where == "rename" else 130), r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    if where == "rename":
        assert r.stderr.strip() == f"error: {tmp_path / 'o.png'}: cannot write: No space " \
                                   "left on device"
    assert names(tmp_path) == ["f.csv", "f.png"]
    monkeypatch.undo()
    r = invoke(runner, *args)
    assert r.exit_code == 0, r.stderr
    assert names(tmp_path) == ["f.csv", "f.png", "o.pgw", "o.png", "ov.png", "r.json"]


def _limited(limit_bytes):
    def preexec():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))
    return preexec


@pytest.mark.parametrize("name", ["o.png", "o.tif", "o.jpg"])
def test_a_write_the_file_system_refuses_says_why(tmp_path, good, name):
    """A real OS write failure (files limited to 20 kB: EFBIG, as ENOSPC on a full disk)
    is reported with its reason, for the image, not as "OpenCV could not write"."""
    img, pts, _, _ = good
    out = tmp_path / name
    p = subprocess.run([sys.executable, "-m", "rectify", "warp", img, pts, "-o", out],
                       capture_output=True, text=True, preexec_fn=_limited(20_000),
                       timeout=120)
    assert p.returncode == 1
    assert p.stderr.splitlines() == [f"error: {out}: cannot write: File too large"]
    assert names(tmp_path) == ["f.csv", "f.png"]
    # the report, small, is written; the image is not: neither is left
    p = subprocess.run([sys.executable, "-m", "rectify", "warp", img, pts, "-o", out,
                        "--report", tmp_path / "r.json"], capture_output=True, text=True,
                       preexec_fn=_limited(20_000), timeout=120)
    assert p.stderr.splitlines() == [f"error: {out}: cannot write: File too large"]
    assert names(tmp_path) == ["f.csv", "f.png"]


def _without_write_permission():
    """Run as a user the folder's permissions apply to: root drops its capability to
    override them (setpriv), anyone else is subject to them anyway."""
    if os.geteuid() != 0:
        return []
    setpriv = shutil.which("setpriv")
    assert setpriv, "root needs setpriv (util-linux) to test permissions"
    caps = "-dac_override,-dac_read_search"
    return [setpriv, f"--inh-caps={caps}", f"--bounding-set={caps}"]


@pytest.mark.parametrize("mode", [0o555, 0o644, 0o444])
def test_an_unwritable_folder_names_the_output_image(tmp_path, good, mode):
    """No --world-file: the message is about the image, never ``x.pgw``."""
    img, pts, _, _ = good
    ro = tmp_path / "rodir"
    ro.mkdir()
    ro.chmod(mode)
    try:
        p = subprocess.run([*_without_write_permission(), sys.executable, "-m", "rectify",
                            "warp", img, pts, "-o", ro / "x.png"], capture_output=True,
                           text=True, timeout=120)
    finally:
        ro.chmod(0o755)
    assert p.returncode == 1
    assert p.stderr.splitlines() == [
        f"error: {ro / 'x.png'}: cannot write in folder {ro} (permission denied)"]
    assert names(ro) == []


@pytest.mark.parametrize("length", [300, 240])
def test_a_name_too_long_names_the_output_image(tmp_path, runner, good, length):
    """Too long for the folder, or for the temporary name (22 bytes more): refused up
    front, about the image itself, never its world file."""
    img, pts, _, _ = good
    out = tmp_path / ("a" * (length - 4) + ".png")
    limit = os.pathconf(tmp_path, "PC_NAME_MAX") - 22
    _bad(runner, tmp_path, ["warp", img, pts, "-o", out],
         f"{out}: file name too long ({length} bytes; at most {limit} in {tmp_path}, as its "
         "temporary file adds 22)")
    with pytest.raises(OutputError, match="file name too long"):
        rectify_file(img, pts, out, options=WarpOptions(world_file=True))
    r = invoke(runner, "warp", img, pts, "-o", tmp_path / ("a" * (limit - 4) + ".png"))
    assert r.exit_code == 0, r.stderr


def test_errors_named_in_library_and_cli_alike(tmp_path, good):
    """The library raises what the command line prints."""
    img, pts, _, _ = good
    with pytest.raises(InputError, match="0.5 MP on pixels decoded"):
        rectify_file(img, pts, tmp_path / "o.png", size=(100, None),
                     options=WarpOptions(max_pixels=500_000))
    assert names(tmp_path) == ["f.csv", "f.png"]
