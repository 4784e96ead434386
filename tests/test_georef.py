"""Tests of rectify.georef: GeoTransform against independent formulas, world files, .prj."""

import math

import numpy as np
import pytest

from rectify.errors import DegenerateError, FileFormatError, InputError, OutputError
from rectify.georef import (
    GeoTransform,
    read_world_file,
    world_file_path,
    write_prj,
    write_world_file,
)

# every coefficient distinct, rotated and sheared, unequal pixel sizes
ASYMMETRIC = GeoTransform(0.25 + 1e-13, -0.02, 1000.125 / 3, 0.1 + 0.2, -0.5000000000001,
                          2000.375 / 7)


def folder_is(tmp_path, names):
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(names)


# --- GeoTransform ---------------------------------------------------------------------


def test_grid_convention_centre_vs_corner_and_x_vs_y():
    # upper-left corner (100, 200), pixels 2 wide and 5 high: pixel (col, row) has its
    # centre at (xmin + (col + 0.5)·res_x, ymax - (row + 0.5)·res_y) (DESIGN.md)
    xmin, ymax, res_x, res_y = 100.0, 200.0, 2.0, 5.0
    t = GeoTransform.from_grid(xmin, ymax, res_x, res_y)
    col, row = 3.0, 7.0
    assert t(col, row) == (xmin + (col + 0.5) * res_x, ymax - (row + 0.5) * res_y)
    assert t.to_world_file() == (2.0, 0.0, 0.0, -5.0, 101.0, 197.5)
    assert t.to_gdal() == (100.0, 2.0, 0.0, 200.0, 0.0, -5.0)
    assert t(-0.5, -0.5) == (xmin, ymax)  # the upper-left corner of the upper-left pixel
    assert t.is_north_up
    assert GeoTransform.from_grid(1.0, 2.0, 3.0) == GeoTransform.from_grid(1.0, 2.0, 3.0, 3.0)


def test_gdal_half_pixel_shift_of_a_rotated_transform():
    t = ASYMMETRIC
    c0, a, b, f0, d, e = t.to_gdal()
    assert (a, b, d, e) == (t.a, t.b, t.d, t.e)
    assert c0 == pytest.approx(t.c - (t.a + t.b) / 2, abs=1e-12)
    assert f0 == pytest.approx(t.f - (t.d + t.e) / 2, abs=1e-12)
    # GDAL maps the corner coordinates (col + 0.5, row + 0.5) to the same point
    col, row = 4.0, -3.0
    u, v = col + 0.5, row + 0.5
    assert t(col, row) == pytest.approx((c0 + a * u + b * v, f0 + d * u + e * v), abs=1e-9)
    back = GeoTransform.from_gdal(t.to_gdal())
    assert np.allclose(back.matrix, t.matrix, rtol=0, atol=1e-12)


def test_world_file_round_trip_is_exact():
    six = ASYMMETRIC.to_world_file()
    assert six == (ASYMMETRIC.a, ASYMMETRIC.d, ASYMMETRIC.b, ASYMMETRIC.e, ASYMMETRIC.c,
                   ASYMMETRIC.f)
    assert GeoTransform.from_world_file(six) == ASYMMETRIC


def test_call_matches_the_matrix_on_arrays():
    g = np.random.default_rng(20261217)
    cols, rows = g.uniform(-50, 50, (2, 3, 4))
    xs, ys = ASYMMETRIC(cols, rows)
    expected = ASYMMETRIC.matrix @ np.stack([cols.ravel(), rows.ravel(), np.ones(12)])
    assert xs.shape == (3, 4) and xs.dtype == np.float64
    np.testing.assert_allclose(np.stack([xs.ravel(), ys.ravel()]), expected[:2], atol=1e-9)


def test_composition_applies_the_right_operand_first():
    t1 = GeoTransform.translation(10.0, -4.0)
    t2 = GeoTransform.scale(2.0, 3.0)
    assert (t1 @ t2)(1.0, 1.0) == (12.0, -1.0)  # scale, then translate
    assert (t2 @ t1)(1.0, 1.0) == (22.0, -9.0)  # translate, then scale
    p = (1.5, -2.25)
    np.testing.assert_allclose((ASYMMETRIC @ t1)(*p), ASYMMETRIC(*t1(*p)), atol=1e-12)
    np.testing.assert_allclose((ASYMMETRIC @ t1).matrix, ASYMMETRIC.matrix @ t1.matrix)
    assert GeoTransform.identity() @ ASYMMETRIC == ASYMMETRIC


def test_inverse():
    inv = ~ASYMMETRIC
    np.testing.assert_allclose(inv.matrix, np.linalg.inv(ASYMMETRIC.matrix), atol=1e-9)
    np.testing.assert_allclose((inv @ ASYMMETRIC).matrix, np.eye(3), atol=1e-12)
    np.testing.assert_allclose((~inv).matrix, ASYMMETRIC.matrix, atol=1e-9)
    assert inv(*ASYMMETRIC(3.0, 4.0)) == pytest.approx((3.0, 4.0), abs=1e-9)


def test_singular_transform_has_no_inverse():
    t = GeoTransform.from_world_file((1.0, 2.0, 0.5, 1.0, 10.0, 20.0))  # A·E - B·D = 0
    assert t.determinant == 0.0
    with pytest.raises(DegenerateError, match="not invertible"):
        _ = ~t


def test_fields_are_finite_floats_and_frozen():
    t = GeoTransform(1, 0, 0, 0, -1, 0)
    assert all(type(v) is float for v in (t.a, t.b, t.c, t.d, t.e, t.f))
    with pytest.raises(InputError, match="c must be a finite number, got nan"):
        GeoTransform(1, 0, math.nan, 0, -1, 0)
    with pytest.raises(InputError, match="f must be a finite number, got 'north'"):
        GeoTransform(1, 0, 0, 0, -1, "north")
    with pytest.raises(AttributeError):
        t.a = 2.0
    assert not GeoTransform(1, 0, 0, 0, 1, 0).is_north_up  # y up: not a north-up raster


# --- world files ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("image", "world"),
    [("a.png", "a.pgw"), ("a.jpg", "a.jgw"), ("a.jpeg", "a.jgw"), ("a.tif", "a.tfw"),
     ("a.tiff", "a.tfw"), ("a.webp", "a.wpw"), ("a.bmp", "a.bpw"), ("A.TIF", "A.TFW"),
     ("dir.d/scan", "dir.d/scan.wld")],
)
def test_world_file_path(image, world):
    assert world_file_path(image).as_posix() == world


def test_world_file_round_trip_with_a_rotated_grid(tmp_path):
    image = tmp_path / "map.tif"
    written = write_world_file(image, ASYMMETRIC)
    assert written == tmp_path / "map.tfw"
    lines = written.read_text().splitlines()
    assert [float(v) for v in lines] == list(ASYMMETRIC.to_world_file())  # A, D, B, E, C, F
    assert read_world_file(image) == ASYMMETRIC
    assert read_world_file(written) == ASYMMETRIC
    with pytest.raises(OutputError, match="exists already"):
        write_world_file(image, ASYMMETRIC)
    reversed_six = ASYMMETRIC.to_world_file()[::-1]
    write_world_file(image, reversed_six, overwrite=True)
    assert read_world_file(image).to_world_file() == reversed_six


@pytest.mark.parametrize("name", ["map.tifw", "map.wld"])
def test_world_file_found_under_other_names(tmp_path, name):
    (tmp_path / name).write_text("2\n0\n0\n-2\n101\n199\n\n")
    assert read_world_file(tmp_path / "map.tif") == GeoTransform.from_grid(100, 200, 2)


def test_world_file_errors(tmp_path):
    with pytest.raises(InputError, match=r"no world file beside it \(looked for map\.tfw, "
                                         r"map\.tifw, map\.wld\)"):
        read_world_file(tmp_path / "map.tif")
    with pytest.raises(InputError, match=r"gone\.pgw: no such file"):
        read_world_file(tmp_path / "gone.pgw")
    (tmp_path / "five.tfw").write_text("1\n0\n0\n-1\n5\n")
    with pytest.raises(FileFormatError, match=r"five\.tfw: expected 6 lines .* got 5"):
        read_world_file(tmp_path / "five.tfw")
    (tmp_path / "word.tfw").write_text("1\n0\nzero\n-1\n5\n6\n")
    with pytest.raises(FileFormatError, match=r"word\.tfw, line 3: expected a number, got 'zero'"):
        read_world_file(tmp_path / "word.tfw")
    (tmp_path / "nan.tfw").write_text("1\n0\n0\n-1\nnan\n6\n")
    with pytest.raises(FileFormatError, match=r"nan\.tfw, line 5"):
        read_world_file(tmp_path / "nan.tfw")
    with pytest.raises(InputError, match="expected 6 numbers"):
        write_world_file(tmp_path / "x.png", (1, 0, 0, -1, 0))
    with pytest.raises(InputError, match="C must be finite"):
        write_world_file(tmp_path / "x.png", (1, 0, 0, -1, math.inf, 0))
    with pytest.raises(DegenerateError, match="A·E - B·D is 0"):
        write_world_file(tmp_path / "x.png", (1, 2, 0.5, 1, 0, 0))
    assert not (tmp_path / "x.pgw").exists()


def test_write_prj(tmp_path):
    wkt = 'GEOGCS["WGS 84",DATUM["WGS_1984",SPHEROID["WGS 84",6378137,298.257223563]]]'
    path = write_prj(tmp_path / "map.png", f"  {wkt}\n")
    assert path == tmp_path / "map.prj" and path.read_text() == wkt + "\n"
    with pytest.raises(OutputError, match="exists already"):
        write_prj(tmp_path / "map.png", wkt)
    with pytest.raises(InputError, match="expected WKT text"):
        write_prj(tmp_path / "other.png", "  ")
    folder_is(tmp_path, ["map.prj"])
