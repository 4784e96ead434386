"""Tests of rectify.points: the ControlPoints value object and the CSV, JSON and QGIS formats."""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import json
import math
import os
import re
import threading
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rectify import files, points
from rectify.errors import FileFormatError, InputError, OutputError
from rectify.points import SUFFIXES, ControlPoints, read, write

DATA = Path(__file__).parent / "data"


def _file(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _where(path: Path, line: int, column: str | None = None) -> str:
    """The regex of an error location: ``"pts.csv, line 4, column 'x'"``."""
    text = f"{path.name}, line {line}" + (f", column '{column}'" if column else "")
    return re.escape(text)


def _sample(dim: int = 2) -> ControlPoints:
    obj = [[10.0, 20.0], [30.5, -4.25], [-7.0, 1e-3], [1e6, 2e6]]
    if dim == 3:
        obj = [[*xy, z] for xy, z in zip(obj, (0.0, 1.5, -2.0, 3.0))]
    return ControlPoints(
        image=[[0.0, 0.0], [639.25, 12.5], [100.125, 479.0], [0.1, 0.2]],
        object=obj,
        names=("NW corner", "B, 2", 'say "three"', "#4"),
        enabled=[True, False, True, True],
        crs='GEOGCRS["WGS 84",DATUM["World Geodetic System 1984"]]',
    )


# ----------------------------------------------------------------- the value object


def test_defaults_name_and_enable_every_point():
    pts = ControlPoints(image=[[1, 2], [3, 4]], object=[[5, 6], [7, 8]])
    assert pts.names == ("P1", "P2")
    assert pts.enabled.tolist() == [True, True]
    assert pts.image.dtype == np.float64 and pts.object.dtype == np.float64
    assert (pts.n, pts.dim) == (2, 2)
    assert (pts.crs, pts.source, pts.qgis_rows) == (None, None, None)


def test_arrays_are_read_only_copies():
    image = np.array([[1.0, 2.0], [3.0, 4.0]])
    pts = ControlPoints(image=image, object=[[0, 0, 0], [1, 1, 1]], enabled=[1, 0])
    image[0, 0] = 99.0
    assert pts.image[0, 0] == 1.0
    assert pts.dim == 3
    assert pts.enabled.dtype == bool and pts.enabled.tolist() == [True, False]
    for array in (pts.image, pts.object, pts.enabled):
        with pytest.raises(ValueError, match="read-only"):
            array[0] = 0
    with pytest.raises(dataclasses.FrozenInstanceError):
        pts.crs = "EPSG:4326"


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (
            {"image": [[1, 2, 3]], "object": [[1, 2]]},
            r"expected \(N, 2\) image points, got \(1, 3\)",
        ),
        ({"image": [[1, 2]], "object": [[1]]}, r"expected \(N, 2\) or \(N, 3\) object points"),
        ({"image": [[1, 2]], "object": [[1, 2], [3, 4]]}, "expected 1 object points .* got 2"),
        ({"image": [[1, np.nan]], "object": [[1, 2]]}, r"finite image coordinates.*point 0"),
        ({"image": [[1, 2]], "object": [[np.inf, 2]]}, "finite object coordinates"),
        ({"image": [["a", 2]], "object": [[1, 2]]}, "expected numbers as image points"),
        ({"image": [[1, 2]], "object": [[1, 2]], "names": ("A", "B")}, "expected 1 names, got 2"),
        ({"image": [[1, 2]], "object": [[1, 2]], "names": "A"}, "sequence of names"),
        ({"image": [[1, 2]], "object": [[1, 2]], "names": (" A",)}, "surrounding whitespace"),
        ({"image": [[1, 2]], "object": [[1, 2]], "names": ("",)}, "non-empty name"),
        ({"image": [[1, 2]], "object": [[1, 2]], "names": ("a\nb",)}, "printable"),
        ({"image": [[1, 2]], "object": [[1, 2]], "names": (3,)}, "str names"),
        ({"image": [[1, 2]], "object": [[1, 2]], "enabled": [2]}, "0/1 enabled flags"),
        ({"image": [[1, 2]], "object": [[1, 2]], "enabled": [1, 1]}, r"\(1,\) enabled flags"),
        ({"image": [[1, 2]], "object": [[1, 2]], "qgis_rows": "up"}, "qgis_rows"),
        ({"image": [[1, 2]], "object": [[1, 2]], "crs": 4326}, "CRS as a str"),
    ],
)
def test_constructor_rejects_bad_input(kwargs, message):
    with pytest.raises(InputError, match=message):
        ControlPoints(**kwargs)


def test_constructor_rejects_duplicate_names():
    with pytest.raises(InputError, match="duplicate name 'A' at points 0 and 2"):
        ControlPoints(image=np.zeros((3, 2)), object=np.eye(3, 2), names=("A", "B", "A"))


def test_crs_whitespace_is_dropped_and_empty_means_none():
    assert ControlPoints(image=[[0, 0]], object=[[0, 0]], crs="  EPSG:25832 \n").crs == (
        "EPSG:25832"
    )
    assert ControlPoints(image=[[0, 0]], object=[[0, 0]], crs="  ").crs is None


def test_equality_compares_every_field():
    a = _sample()
    assert a == dataclasses.replace(a)
    assert a != dataclasses.replace(a, enabled=[True] * 4)
    assert a != dataclasses.replace(a, image=a.image + [[0.0, 1e-9]] * 4)
    assert a != dataclasses.replace(a, crs=None)
    assert a != dataclasses.replace(a, source=Path("x.csv"))
    assert a != _sample(dim=3)
    with pytest.raises(TypeError):
        hash(a)


def test_used_keeps_enabled_points_in_order():
    pts = dataclasses.replace(_sample(), source=Path("a.csv"), qgis_rows="negative")
    used = pts.used()
    assert used.names == ("NW corner", 'say "three"', "#4")
    np.testing.assert_array_equal(used.image, pts.image[[0, 2, 3]])
    np.testing.assert_array_equal(used.object, pts.object[[0, 2, 3]])
    assert used.enabled.tolist() == [True, True, True]
    assert (used.crs, used.source, used.qgis_rows) == (pts.crs, pts.source, pts.qgis_rows)
    empty = dataclasses.replace(pts, enabled=[False] * 4).used()
    assert empty.n == 0 and empty.dim == 2


def test_require_names_the_file_the_count_and_the_mapping(tmp_path):
    pts = dataclasses.replace(_sample(), source=tmp_path / "points.csv")
    assert pts.require(3) is pts
    with pytest.raises(
        InputError,
        match=r"points\.csv: 3 enabled control points, the 8-parameter mapping needs at least 4$",
    ):
        pts.require(4)
    with pytest.raises(
        InputError, match="^control points: 3 enabled .* 11-parameter mapping .* 6$"
    ):
        _sample(dim=3).require(6)
    one = ControlPoints(image=[[0, 0]], object=[[0, 0]])
    with pytest.raises(InputError, match="1 enabled control point, a homography needs at least 4"):
        one.require(4, purpose="a homography")


def test_repr_is_short():
    text = repr(_sample())
    assert text.startswith("ControlPoints(n=4, dim=2, enabled=3, names=('NW corner'")
    assert "…" in text and len(text) < 250


# ------------------------------------------------------------ the QGIS convention


def test_qgis_corner_origin_and_negative_rows(tmp_path):
    # sourceX 10.5 is the centre of column 10; sourceY -20.5 the centre of row 20.
    path = _file(
        tmp_path,
        "a.points",
        "mapX,mapY,sourceX,sourceY,enable,dX,dY,residual\n"
        "100,200,10.5,-20.5,1,0,0,0\n"
        "300,400,3.25,-7.75,1,0,0,0\n",
    )
    pts = read(path)
    np.testing.assert_array_equal(pts.image, [[10.0, 20.0], [2.75, 7.25]])
    np.testing.assert_array_equal(pts.object, [[100.0, 200.0], [300.0, 400.0]])
    assert pts.qgis_rows == "negative"


def test_qgis_positive_rows_are_recognised_by_sign(tmp_path):
    path = _file(tmp_path, "a.points", "mapX,mapY,sourceX,sourceY,enable\n100,200,10.5,20.5,1\n")
    pts = read(path)
    np.testing.assert_array_equal(pts.image, [[10.0, 20.0]])
    assert pts.qgis_rows == "positive"


def test_qgis_rows_on_the_top_edge_fit_either_convention(tmp_path):
    # No enable column (QGIS reads such files with every point enabled); an empty #CRS: line.
    path = _file(tmp_path, "a.points", "#CRS: \nmapX,mapY,sourceX,sourceY\n1,2,0.5,0\n3,4,5.5,-0\n")
    pts = read(path)
    np.testing.assert_array_equal(pts.image, [[0.0, -0.5], [5.0, -0.5]])
    assert pts.qgis_rows == "negative"
    assert pts.enabled.tolist() == [True, True] and pts.crs is None


def test_qgis_mixed_signs_name_the_lines(tmp_path):
    path = _file(
        tmp_path,
        "mixed.points",
        "mapX,mapY,sourceX,sourceY,enable\n1,2,3,-4,1\n5,6,7,8,1\n9,10,11,-12,1\n",
    )
    with pytest.raises(
        FileFormatError,
        match=r"mixed\.points: column 'sourceY' has both signs \(negative on lines 2, 4, "
        r"positive on line 3\)",
    ):
        read(path)


def test_qgis_writing_uses_corner_origin_and_negative_rows(tmp_path):
    pts = ControlPoints(
        image=[[10.0, 20.0], [0.0, 0.0]],
        object=[[100.0, 200.0], [1.5, 2.5]],
        enabled=[True, False],
        crs='GEOGCRS["WGS 84",CS[ellipsoidal,2]]',
    )
    path = write(pts, tmp_path / "out.points")
    assert path.read_text().splitlines() == [
        '#CRS: GEOGCRS["WGS 84",CS[ellipsoidal,2]]',
        "mapX,mapY,sourceX,sourceY,enable,dX,dY,residual",
        "100.0,200.0,10.5,-20.5,1,0,0,0",
        "1.5,2.5,0.5,-0.5,0,0,0,0",
    ]


def test_qgis_residuals_are_written_with_y_up(tmp_path):
    pts = ControlPoints(image=[[10.0, 20.0], [30.0, 40.0]], object=[[0, 0], [1, 1]])
    residuals = np.array([[0.25, -0.5], [-3.0, 4.0]])  # observed - fitted, (col, row)
    path = write(pts, tmp_path / "r.points", residuals=residuals)
    rows = [line.split(",") for line in path.read_text().splitlines()[1:]]
    assert [r[5:] for r in rows] == [
        ["0.25", "0.5", repr(math.hypot(0.25, 0.5))],
        ["-3.0", "-4.0", "5.0"],
    ]
    assert read(path) == dataclasses.replace(pts, source=path, qgis_rows="negative")


def test_qgis_residuals_must_match_the_points(tmp_path):
    pts = ControlPoints(image=[[1, 2], [3, 4]], object=[[0, 0], [1, 1]])
    with pytest.raises(InputError, match=r"expected \(2, 2\) residuals, got \(1, 2\)"):
        write(pts, tmp_path / "r.points", residuals=[[0, 0]])
    with pytest.raises(InputError, match="finite residuals"):
        write(pts, tmp_path / "r.points", residuals=[[0, 0], [np.nan, 0]])
    with pytest.raises(InputError, match=r"\.points files only, not \.csv"):
        write(pts, tmp_path / "r.csv", residuals=[[0, 0], [0, 0]])
    assert list(tmp_path.iterdir()) == []


def test_qgis_refuses_what_it_cannot_hold(tmp_path):
    with pytest.raises(InputError, match="hold 2D object points, got 3D"):
        write(_sample(dim=3), tmp_path / "a.points")
    above = ControlPoints(image=[[5, 3], [5, -0.75]], object=[[0, 0], [1, 1]], names=("A", "B"))
    with pytest.raises(InputError, match=r"point 'B' has row -0\.75, above the image's top edge"):
        write(above, tmp_path / "a.points")
    assert list(tmp_path.iterdir()) == []


def test_qgis3_file_with_long_wkt_and_a_disabled_row():
    pts = read(DATA / "map_qgis3.points")
    assert pts.crs.startswith('PROJCRS["ETRS89 / UTM zone 32N",BASEGEOGCRS["ETRS89"')
    assert pts.crs.endswith('BBOX[38.76,6,84.33,12]],ID["EPSG",25832]]')
    assert pts.crs.count(",") == 80 and "6°E" in pts.crs
    assert pts.names == ("P1", "P2", "P3", "P4", "P5", "P6")
    assert pts.enabled.tolist() == [True, True, True, True, True, False]
    assert pts.qgis_rows == "negative"
    np.testing.assert_array_equal(pts.image[0], [412.2734375, 385.7890625])
    np.testing.assert_array_equal(pts.object[0], [493250.0, 5427750.0])
    assert pts.image[5].tolist() == [1879.8, 3497.4]  # exact: 1880.3 - 0.5, 3497.9 - 0.5
    assert pts.used().n == 5
    assert pts.source == DATA / "map_qgis3.points"


def test_qgis2_file_without_crs_and_pixel_columns():
    pts = read(DATA / "town_plan_qgis2.points")
    assert pts.crs is None and pts.qgis_rows == "negative"
    np.testing.assert_array_equal(
        pts.image,
        [
            [100.75, 98.25],
            [3998.0, 111.5],
            [3987.25, 4012.75],
            [88.0, 3999.0],
            [2042.625, 2055.375],
        ],
    )
    np.testing.assert_array_equal(pts.object[1], [3514000.0, 5402000.0])
    assert pts.enabled.all()


def test_same_points_from_every_format():
    # map.csv and map.json hold the points of map_qgis3.points in pixel-centre coordinates.
    base = [read(DATA / name) for name in ("map.csv", "map.json", "map_qgis3.points")]
    a, b, c = (dataclasses.replace(p, source=None, qgis_rows=None) for p in base)
    assert a == b == c
    assert a.crs is not None and a.n == 6


def test_points_header_whitespace_case_and_crlf(tmp_path):
    path = tmp_path / "w.points"
    path.write_bytes(
        b"#CRS:   EPSG:3857  \r\n MAPX , mapy ,SourceX, sourceY , Enable \r\n"
        b" 1.5 , 2.5 , 4.5 , -6.5 , 0 \r\n\r\n"
    )
    pts = read(path)
    assert pts.crs == "EPSG:3857"
    np.testing.assert_array_equal(pts.image, [[4.0, 6.0]])
    np.testing.assert_array_equal(pts.object, [[1.5, 2.5]])
    assert pts.enabled.tolist() == [False]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("mapX,mapY,sourceX\n1,2,3\n", r", line 1: missing column\(s\) 'sourceY' \(found 'mapX'"),
        ("mapX,mapY,sourceX,sourceY\n1,2,3,-4\n1,2,x3,-4\n", ", line 3, column 'sourceX': .* 'x3'"),
        ("mapX,mapY,sourceX,sourceY\n1,2,3,nan\n", ", line 2, column 'sourceY': expected a finite"),
        ("mapX,mapY,sourceX,sourceY,enable\n1,2,3,-4,2\n", ", line 2, column 'enable': expected 1"),
        ("mapX,mapY,sourceX,sourceY,enable\n1,2,3,-4\n", ", line 2: expected 5 fields .* got 4"),
        (
            "#CRS: EPSG:4326\nmapX,mapY,sourceX,sourceY\n",
            ": no control points, only the header on line 2",
        ),
    ],
)
def test_points_errors(tmp_path, text, message):
    path = _file(tmp_path, "bad.points", text)
    with pytest.raises(FileFormatError, match="^" + re.escape(str(path)) + message):
        read(path)


# --------------------------------------------------------------------------- CSV


def test_csv_headers_any_case_whitespace_and_comments(tmp_path):
    path = _file(
        tmp_path,
        "pts.csv",
        "# surveyed 2024-05-02\n"
        "\n"
        " NAME , Col,ROW ,  x,Y , z , Enabled, note\n"
        "A, 1, 2, 3, 4, 5, yes, first  # a trailing comment\n"
        '"B #2", 6, 7, 8, 9, 10, FALSE, "inside quotes # is text"\n'
        "   # an indented comment\n"
        ", 11, 12, 13, 14, 15, 1, no name: auto\n",
    )
    pts = read(path)
    assert pts.names == ("A", "B #2", "P3")
    np.testing.assert_array_equal(pts.image, [[1, 2], [6, 7], [11, 12]])
    np.testing.assert_array_equal(pts.object, [[3, 4, 5], [8, 9, 10], [13, 14, 15]])
    assert pts.enabled.tolist() == [True, False, True]
    assert pts.crs is None and pts.qgis_rows is None and pts.source == path


def test_csv_columns_in_any_order_without_optional_ones(tmp_path):
    path = _file(tmp_path, "p.csv", "y,x,row,col\n1,2,3,4\n")
    pts = read(path)
    np.testing.assert_array_equal(pts.image, [[4.0, 3.0]])
    np.testing.assert_array_equal(pts.object, [[2.0, 1.0]])
    assert pts.names == ("P1",) and pts.enabled.tolist() == [True]


def test_csv_takes_qgis_spelling_enable(tmp_path):
    """A CSV exported with QGIS's column name ``enable`` keeps its disabled points."""
    p = tmp_path / "p.csv"
    p.write_text("col,row,x,y,enable\n0,0,0,0,1\n10,0,1,0,0\n10,10,1,1,1\n0,10,0,1,yes\n")
    assert read(p).enabled.tolist() == [True, False, True, True]
    p.write_text("col,row,x,y,enable,Enabled\n0,0,0,0,1,1\n")
    with pytest.raises(FileFormatError, match="appears twice"):
        read(p)


def test_csv_byte_order_mark(tmp_path):
    path = tmp_path / "excel.csv"
    path.write_bytes(b"\xef\xbb\xbfcol,row,x,y\r\n1,2,3,4\r\n")
    np.testing.assert_array_equal(read(path).image, [[1.0, 2.0]])


def test_csv_error_names_file_line_and_column(tmp_path):
    path = _file(tmp_path, "points.csv", "# header next\ncol,row,x,y\n1,2,3,4\n5,6,abc,8\n")
    with pytest.raises(
        FileFormatError, match=_where(path, 4, "x") + ": expected a number, got 'abc'$"
    ):
        read(path)


@pytest.mark.parametrize(
    ("text", "line", "column", "message"),
    [
        (
            "col,row,east,north\n1,2,3,4\n",
            1,
            None,
            r"missing column\(s\) 'x', 'y' \(found 'col', 'row', 'east', 'north'\); expected col, "
            "row, x, y and optionally z, name, enabled",
        ),
        ("col,row,x,y\n1,2,3,inf\n", 2, "y", "expected a finite number, got 'inf'"),
        ("col,row,x,Y\n1,2,3,NaN\n", 2, "Y", "expected a finite number, got 'NaN'"),
        ("col,row,x,y\n1,2,,4\n", 2, "x", "expected a number, got ''"),
        (
            "col,row,x,y,z\n1,2,3,4,5\n1,2,3,4\n",
            3,
            None,
            "expected 5 fields as in the header on line 1, got 4",
        ),
        ("col,row,x,y\n1,2,3,4,x\n", 2, None, "expected 4 fields .* got 5$"),
        (
            "name,col,row,x,y\nA,1,2,3,4\nB,1,2,3,4\n# c\nA,5,6,7,8\n",
            5,
            "name",
            "duplicate name 'A' .first on line 2.",
        ),
        ("name,col,row,x,y\nP2,1,2,3,4\n,5,6,7,8\n", 3, "name", "duplicate name 'P2'"),
        ("col,row,x,y,enabled\n1,2,3,4,maybe\n", 2, "enabled", "expected 1 or 0 .* got 'maybe'"),
        (
            "col,row,x,X,y\n1,2,3,4,5\n",
            1,
            None,
            r"column 'x' appears twice \(as 'x' in column 3 and 'X' in column 4\), expected each "
            "column once$",
        ),
    ],
)
def test_csv_errors(tmp_path, text, line, column, message):
    path = _file(tmp_path, "bad.csv", text)
    with pytest.raises(FileFormatError, match=_where(path, line, column) + ": " + message):
        read(path)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "empty file, expected a header row"),
        ("# nothing but\n  # comments\n\n", "empty file"),
        ("col,row,x,y\n# no rows\n", "no control points, only the header on line 1"),
    ],
)
def test_csv_empty(tmp_path, text, message):
    path = _file(tmp_path, "empty.csv", text)
    with pytest.raises(FileFormatError, match=re.escape(f"{path}: {message}")):
        read(path)


_CSV_EXPECTED = (
    "expected ','-separated columns col,row,x,y[,z][,name][,enabled] with '.' as the decimal "
    "point, or ';'-separated ones with ',' as the decimal point"
)
_POINTS_EXPECTED = (
    "expected ','-separated columns mapX,mapY,sourceX,sourceY[,enable][,dX][,dY][,residual] "
    "with '.' as the decimal point, as QGIS writes them"
)
_NO_HEADER = (
    "holds numbers, not column names; expected a header row first, naming the columns "
    "col,row,x,y[,z][,name][,enabled]"
)


def test_csv_semicolons_make_commas_decimal_points(tmp_path):
    """A spreadsheet's CSV in a decimal-comma locale: ';' between columns, ',' in numbers."""
    path = _file(
        tmp_path,
        "excel.csv",
        "#CRS: EPSG:25832\n"
        "Name; Col; Row; X; Y; Z; Enabled\n"
        '"A; 1, north";12,5;30,25;-1,5;2;1e3;1\n'
        "B;0;,5;3,;4,0E-3;5;0  # a comment\n",
    )
    pts = read(path)
    assert pts.names == ("A; 1, north", "B") and pts.crs == "EPSG:25832"
    np.testing.assert_array_equal(pts.image, [[12.5, 30.25], [0.0, 0.5]])
    np.testing.assert_array_equal(pts.object, [[-1.5, 2.0, 1000.0], [3.0, 0.004, 5.0]])
    assert pts.enabled.tolist() == [True, False]
    # with '.' as the decimal point, as some programs write ';'-separated files
    path = _file(tmp_path, "dots.csv", "col;row;x;y\n12.5;30.25;1.5;2\n")
    np.testing.assert_array_equal(read(path).image, [[12.5, 30.25]])


@pytest.mark.parametrize(
    ("name", "text", "message"),
    [
        (
            "tabs.csv",
            "col\trow\tx\ty\n12.5\t30.25\t1.5\t2.0\n",
            r", line 1: the header 'col\trow\tx\ty' is separated by tabs, "
            + _CSV_EXPECTED
            + " (a spreadsheet's tab-separated export?)",
        ),
        (
            "spaces.csv",
            "# header next\ncol row x y\n12.5 30.25 1.5 2.0\n",
            ", line 2: the header 'col row x y' is separated by spaces, " + _CSV_EXPECTED,
        ),
        (
            "pipes.csv",
            "col|row|x|y\n1|2|3|4\n",
            ", line 1: the header 'col|row|x|y' is separated by '|', " + _CSV_EXPECTED,
        ),
        (
            "both.csv",
            "col;row;x;y,z\n1;2;3;4,5\n",
            ", line 1: the header 'col;row;x;y,z' holds both ';' and ',', "
            + _CSV_EXPECTED
            + " (a ';'-separated file has no ',' in its header)",
        ),
        (
            "headless.csv",
            "12.5,30.25,1.5,2.0\n1,2,3,4\n",
            ", line 1: the first row '12.5,30.25,1.5,2.0' " + _NO_HEADER,
        ),
        (
            "headless_semicolons.csv",
            "#CRS: EPSG:3857\n12,5;30,25;1,5;2,0\n",
            ", line 2: the first row '12,5;30,25;1,5;2,0' " + _NO_HEADER,
        ),
        ("headless_tabs.csv", "-1\t.5\t1e3\t2\n", r", line 1: the first row '-1\t.5\t1e3\t2' "
         + _NO_HEADER),
        (
            "missing.csv",
            "Col;Row;East;North\n1;2;3;4\n",
            ", line 1: missing column(s) 'x', 'y' (found 'Col', 'Row', 'East', 'North'); "
            "expected col, row, x, y and optionally z, name, enabled",
        ),
        (
            "duplicate.csv",
            "col;row;x;y;ENABLED;enable\n1;2;3;4;1;1\n",
            ", line 1: column 'enabled' appears twice (as 'ENABLED' in column 5 and 'enable' in "
            "column 6), expected each column once",
        ),
        (
            "decimal_commas.csv",
            "col,row,x,y\n1,2,3,4\n12,5,30,25,1,5,2,0\n",
            ", line 3: 8 fields where the header on line 1 has 4 ('12,5,30,25,1,5,2,0'); "
            "numbers with decimal commas? expected '.' as the decimal point (or a "
            "';'-separated file, header included)",
        ),
        (
            "some_decimal_commas.csv",
            "name,col,row,x,y\nA,12,30,25,1,5,2\n",
            ", line 2: 7 fields where the header on line 1 has 5 ('A,12,30,25,1,5,2'); "
            "numbers with decimal commas? expected '.' as the decimal point (or a "
            "';'-separated file, header included)",
        ),
        (
            "quoted_decimal_comma.csv",
            'col,row,x,y\n"12,5",30,1,2\n',
            ", line 2, column 'col': expected a number with '.' as the decimal point, got '12,5'",
        ),
        (
            "row_semicolons.csv",
            "col,row,x,y\n12.5;30.25;1.5;2.0\n",
            ", line 2: separated by ';' unlike the header on line 1, expected 4 ','-separated "
            "fields as in the header",
        ),
        (
            "row_commas.csv",
            "col;row;x;y\n1;2;3;4\n12.5,30.25,1.5,2.0\n",
            ", line 3: separated by ',' unlike the header on line 1, expected 4 ';'-separated "
            "fields as in the header",
        ),
        (
            "row_spaces.csv",
            "col,row,x,y\n12.5 30.25  1.5 2.0\n",
            ", line 2: separated by spaces unlike the header on line 1, expected 4 ','-separated "
            "fields as in the header",
        ),
        (
            "thousands.csv",
            "col;row;x;y\n1.234,5;30;1;2\n",
            ", line 2, column 'col': expected a number with at most one decimal mark, got "
            "'1.234,5' (thousands separators are not read)",
        ),
        (
            "both_marks.csv",
            "col;row;x;y\n12,5;30;1;2\n1;2;3.5;4\n",
            ", line 3, column 'x': '.' as the decimal point in '3.5', but line 2, column 'col' has "
            "',' ('12,5'); expected one decimal point throughout a ';'-separated file",
        ),
        (
            "semicolon_word.csv",
            "col;row;x;y\n12,5;abc;1;2\n",
            ", line 2, column 'row': expected a number, got 'abc'",
        ),
        (
            "semicolon_nan.csv",
            "col;row;x;y\n12,5;-Inf;1;2\n",
            ", line 2, column 'row': expected a finite number, got '-Inf'",
        ),
        ("underscore.csv", "col,row,x,y\n1_0,2,3,4\n", ", line 2, column 'col': expected a "
         "number, got '1_0'"),
        ("digits.csv", "col,row,x,y\n\u0661,2,3,4\n", ", line 2, column 'col': expected a "
         "number, got '\u0661'"),
        (
            "semicolons.points",
            "mapX;mapY;sourceX;sourceY\n1,5;2;3;-4\n",
            ", line 1: the header 'mapX;mapY;sourceX;sourceY' is separated by ';', "
            + _POINTS_EXPECTED
            + " (a spreadsheet's decimal-comma export?)",
        ),
        (
            "decimal_commas.points",
            "mapX,mapY,sourceX,sourceY,enable\n1,5,2,3,-4,1\n",
            ", line 2: 6 fields where the header on line 1 has 5 ('1,5,2,3,-4,1'); "
            "numbers with decimal commas? expected '.' as the decimal point (as QGIS writes it)",
        ),
        (
            "headless.points",
            "1.5,2,3,-4\n",
            ", line 1: the first row '1.5,2,3,-4' holds numbers, not column names; expected a "
            "header row first, naming the columns "
            "mapX,mapY,sourceX,sourceY[,enable][,dX][,dY][,residual]",
        ),
    ],
)
def test_files_in_other_dialects_are_told_apart(tmp_path, name, text, message):
    path = _file(tmp_path, name, text)
    with pytest.raises(FileFormatError, match="^" + re.escape(str(path) + message) + "$"):
        read(path)


def test_csv_carries_the_crs_on_its_first_line(tmp_path):
    path = _file(
        tmp_path, "c.csv", '#CRS: GEOGCRS["WGS 84",CS[ellipsoidal,2]]\ncol,row,x,y\n1,2,3,4\n'
    )
    assert read(path).crs == 'GEOGCRS["WGS 84",CS[ellipsoidal,2]]'
    moved = _file(tmp_path, "d.csv", "col,row,x,y\n#CRS: EPSG:4326\n1,2,3,4\n")
    assert read(moved).crs is None


def test_csv_writes_a_plain_header_and_quotes_only_awkward_names(tmp_path):
    path = write(_sample(), tmp_path / "s.csv")
    lines = path.read_text(encoding="utf-8").splitlines()
    assert lines[:3] == [
        '#CRS: GEOGCRS["WGS 84",DATUM["World Geodetic System 1984"]]',
        "name,col,row,x,y,enabled",
        "NW corner,0.0,0.0,10.0,20.0,1",
    ]
    assert lines[3].startswith('"B, 2",639.25,12.5,')
    assert lines[4].startswith('"say ""three""",') and lines[5].startswith('"#4",')


def test_multi_line_crs_is_refused_by_line_formats(tmp_path):
    pts = dataclasses.replace(_sample(), crs='PROJCS["x",\n  GEOGCS["y"]]')
    for suffix in (".csv", ".points"):
        with pytest.raises(InputError, match=f"line breaks, a \\{suffix} file holds it on one"):
            write(pts, tmp_path / f"m{suffix}")
    assert read(write(pts, tmp_path / "m.json")).crs == pts.crs


# -------------------------------------------------------------------------- JSON


def test_json_optional_keys(tmp_path):
    doc = {
        "points": [
            {"image": [1, 2], "object": [3, 4, 5]},
            {
                "name": "Q",
                "image": [6, 7],
                "object": [8, 9, 10],
                "enabled": False,
                "note": "ignored",
            },
        ]
    }
    pts = read(_file(tmp_path, "p.json", json.dumps(doc)))
    assert pts.names == ("P1", "Q") and pts.enabled.tolist() == [True, False]
    np.testing.assert_array_equal(pts.object, [[3, 4, 5], [8, 9, 10]])
    assert pts.crs is None and pts.dim == 3


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('{"points": [\n  {"image": [1, 2],, }]}', ", line 2, column 20: invalid JSON: Expecting"),
        ("[1, 2]", ': expected a JSON object with a "points" list, got a list'),
        ('{"points": {}}', ", key 'points': expected a list, got an object"),
        ('{"points": []}', ", key 'points': no control points, the list is empty"),
        ('{"crs": 4326, "points": []}', ", key 'crs': expected a string or null, got a number"),
        ('{"points": [3]}', r", points\[0\]: expected an object, got a number"),
        ('{"points": [{"name": 1}]}', r", points\[0\], key 'name': expected a string, got a"),
        ('{"points": [{"name": " A"}]}', r", points\[0\], key 'name': expected a printable name"),
        (
            '{"points": [{"name": "A", "object": [1, 2]}]}',
            r", points\[0\] \('A'\): missing key 'image', expected \[col, row\]",
        ),
        (
            '{"points": [{"image": [1], "object": [1, 2]}]}',
            r", points\[0\] \('P1'\), key 'image': expected \[col, row\], got \[1\]",
        ),
        (
            '{"points": [{"image": [1, "2"], "object": [1, 2]}]}',
            r", points\[0\] \('P1'\), key 'image': expected numbers, got \[1, \"2\"\]",
        ),
        (
            '{"points": [{"image": [1, true], "object": [1, 2]}]}',
            r", points\[0\] \('P1'\), key 'image': expected numbers, got \[1, true\]",
        ),
        (
            '{"points": [{"image": [1, 2], "object": [NaN, 2]}]}',
            r", points\[0\] \('P1'\), key 'object': expected finite numbers, got \[NaN, 2\]",
        ),
        (
            '{"points": [{"image": [1, 2], "object": [1e999, 2]}]}',
            r", points\[0\] \('P1'\), key 'object': expected finite numbers",
        ),
        (
            '{"points": [{"image": [1, 2], "object": [1]}]}',
            r", points\[0\] \('P1'\), key 'object': expected \[x, y\] or \[x, y, z\], got",
        ),
        (
            '{"points": [{"image": [1, 2], "object": [1, 2]},'
            ' {"image": [1, 2], "object": [1, 2, 3]}]}',
            r", points\[1\] \('P2'\), key 'object': expected 2 coordinates like points\[0\]",
        ),
        (
            '{"points": [{"image": [1, 2], "object": [1, 2], "enabled": 1}]}',
            r", points\[0\] \('P1'\), key 'enabled': expected true or false, got a number",
        ),
        (
            '{"points": [{"name": "A", "image": [1, 2], "object": [1, 2]},'
            ' {"name": "A", "image": [1, 2], "object": [1, 2]}]}',
            r", points\[1\] \('A'\), key 'name': duplicate name 'A' \(first at points\[0\]\)",
        ),
    ],
)
def test_json_errors(tmp_path, text, message):
    path = _file(tmp_path, "bad.json", text)
    with pytest.raises(FileFormatError, match="^" + re.escape(str(path)) + message):
        read(path)


# ------------------------------------------------------------------ read and write


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_round_trip(tmp_path, suffix):
    pts = _sample()
    if suffix == ".points":
        pts = dataclasses.replace(pts, names=None)
    path = write(pts, tmp_path / f"s{suffix}")
    back = read(path)
    assert back == dataclasses.replace(
        pts, source=path, qgis_rows="negative" if suffix == ".points" else None
    )


@pytest.mark.parametrize("suffix", (".csv", ".json"))
def test_round_trip_3d(tmp_path, suffix):
    pts = _sample(dim=3)
    back = read(write(pts, tmp_path / f"s{suffix}"))
    assert dataclasses.replace(back, source=None) == pts


def test_points_file_round_trip_is_exact_where_the_half_pixel_shift_rounds(tmp_path):
    # In float arithmetic (0.1 + 0.5) - 0.5 != 0.1 and (1e-20 + 0.5) - 0.5 == 0.
    image = [[0.1, 1e-20], [5e-324, 0.30000000000000004], [1e300, 4503599627370495.5]]
    pts = ControlPoints(image=image, object=np.ones((3, 2)))
    back = read(write(pts, tmp_path / "e.points"))
    assert back.image.tolist() == image


def test_unknown_extension(tmp_path):
    with pytest.raises(
        InputError,
        match=r"p\.txt: control-point file with extension '\.txt', expected one of "
        r"\.csv, \.json, \.points",
    ):
        read(_file(tmp_path, "p.txt", "col,row,x,y\n1,2,3,4\n"))
    with pytest.raises(InputError, match="with no extension"):
        read(tmp_path / "points")
    with pytest.raises(OutputError, match=r"extension '\.gcp'"):
        write(_sample(), tmp_path / "p.gcp")


def test_extension_is_case_insensitive(tmp_path):
    path = write(_sample(), tmp_path / "UPPER.JSON")
    assert read(path).names == _sample().names


def test_unreadable_files(tmp_path):
    with pytest.raises(InputError, match=r"missing\.csv: no such control-point file$"):
        read(tmp_path / "missing.csv")
    latin1 = tmp_path / "latin1.csv"
    latin1.write_bytes("name,col,row,x,y\r\nMünster,1,2,3,4\n".encode("latin-1"))
    with pytest.raises(
        FileFormatError,
        match=r"latin1\.csv, line 2: not UTF-8 text \(invalid start byte at byte 19\), "
        r"expected UTF-8 \(a Latin-1 or Windows-1252 export\? save the file as UTF-8\)$",
    ):
        read(latin1)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (
            b"\xef\xbb\xbfname,col,row,x,y\nA\xff,1,2,3,4\n",
            r", line 2: not UTF-8 text \(invalid start byte at byte 21\)",
        ),
        (
            "col,row,x,y\n1,2,3,4\n".encode("utf-16"),
            ", line 1: starts with a UTF-16 byte-order mark, expected UTF-8 text",
        ),
        (
            "col,row,x,y\n1,2,3,4\n".encode("utf-16-le"),
            r", line 1: a NUL byte at byte 1, expected UTF-8 text \(UTF-16 text\?",
        ),
        (b"col,row,x,y\r1,2,3,4\r5,6\x00,7,8\r", ", line 3: a NUL byte at byte 23"),
    ],
)
def test_text_that_is_not_utf8_names_the_line(tmp_path, data, message):
    path = tmp_path / "enc.csv"
    path.write_bytes(data)
    with pytest.raises(FileFormatError, match="^" + re.escape(str(path)) + message):
        read(path)


def test_a_second_byte_order_mark_is_dropped(tmp_path):
    path = tmp_path / "twice.csv"
    path.write_bytes(b"\xef\xbb\xbf\xef\xbb\xbfcol,row,x,y\n1,2,3,4\n")
    np.testing.assert_array_equal(read(path).image, [[1.0, 2.0]])


def _read_soon(path: Path):
    """``read(path)``, failing the test if it blocks (on a FIFO) instead of returning."""
    outcome: dict[str, object] = {}

    def target():
        try:
            outcome["points"] = read(path)
        except BaseException as e:  # handed to the test's thread
            outcome["error"] = e

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(10)
    if thread.is_alive():
        with contextlib.suppress(OSError):  # a writer ends the blocked open and read
            os.close(os.open(path, os.O_WRONLY | os.O_NONBLOCK))
        thread.join(10)
        pytest.fail(f"read({path.name}) blocked")
    if "error" in outcome:
        raise outcome["error"]
    return outcome["points"]


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_only_regular_files_are_read(tmp_path, suffix):
    device = tmp_path / f"zero{suffix}"
    device.symlink_to("/dev/zero")  # would be read for ever
    with pytest.raises(
        InputError, match=re.escape(f"{device}: is a device, expected a regular control-point file")
    ):
        read(device)
    fifo = tmp_path / f"pipe{suffix}"
    os.mkfifo(fifo)  # would block the read until a writer came
    with pytest.raises(InputError, match=re.escape(f"{fifo}: is a FIFO, expected a regular")):
        _read_soon(fifo)
    folder = tmp_path / f"folder{suffix}"
    folder.mkdir()
    with pytest.raises(InputError, match=re.escape(f"{folder}: is a folder, expected a regular")):
        read(folder)


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_files_over_the_size_limit_are_refused_before_reading(tmp_path, monkeypatch, suffix):
    path = write(_sample(), tmp_path / f"big{suffix}")
    monkeypatch.setattr(files, "MAX_TEXT_BYTES", path.stat().st_size - 1)
    with pytest.raises(
        InputError, match=re.escape(str(path)) + r": \d+ bytes, larger than a control-point "
        r"file may be \(.* MiB\)$"
    ):
        read(path)
    monkeypatch.setattr(files, "MAX_TEXT_BYTES", path.stat().st_size)
    assert read(path).n == _sample().n


def test_a_file_that_grows_after_the_check_is_read_no_further_than_the_limit(
    tmp_path, monkeypatch
):
    path = write(_sample(), tmp_path / "growing.csv")
    limit = path.stat().st_size + 5
    checked = []
    real_check = files.check_regular_file

    def check_then_grow(p, what, *, max_bytes):
        size = real_check(p, what, max_bytes=max_bytes)
        checked.append((Path(p), what, max_bytes))
        with open(p, "a") as f:  # another program appends after the size was checked
            f.write("0,0,0,0,1\n" * 10)
        return size

    monkeypatch.setattr(files, "MAX_TEXT_BYTES", limit)
    monkeypatch.setattr(files, "check_regular_file", check_then_grow)
    with pytest.raises(
        InputError, match=re.escape(f"{path}: more than {limit / 2**20:g} MiB, larger than a "
                                    "control-point file may be")
    ):
        read(path)
    assert checked == [(path, "control-point file", limit)]


def test_a_fifo_put_in_place_after_the_check_is_refused_without_blocking(tmp_path, monkeypatch):
    path = write(_sample(), tmp_path / "swapped.points")
    real_check = files.check_regular_file

    def check_then_swap(p, what, *, max_bytes):
        size = real_check(p, what, max_bytes=max_bytes)
        os.unlink(p)
        os.mkfifo(p)
        return size

    monkeypatch.setattr(files, "check_regular_file", check_then_swap)
    with pytest.raises(
        InputError, match=re.escape(f"{path}: is no longer a regular file, expected a regular "
                                    "control-point file")
    ):
        _read_soon(path)


def test_write_does_not_replace_without_overwrite(tmp_path):
    path = _file(tmp_path, "keep.csv", "old\n")
    with pytest.raises(OutputError, match="exists already"):
        write(_sample(), path)
    assert path.read_text() == "old\n"
    write(_sample(), path, overwrite=True)
    assert read(path).names == _sample().names


def test_write_refuses_an_empty_set(tmp_path):
    with pytest.raises(InputError, match="no control points to write"):
        write(ControlPoints(image=np.empty((0, 2)), object=np.empty((0, 2))), tmp_path / "e.csv")
    with pytest.raises(InputError, match="expected ControlPoints, got list"):
        write([[0, 0]], tmp_path / "e.csv")


# ------------------------------------------------------------- property round trips

_finite = st.floats(allow_nan=False, allow_infinity=False)
_name = st.text(min_size=1, max_size=8).filter(lambda s: s == s.strip() and s.isprintable())
_crs = st.none() | _name.map(lambda s: f'PROJCRS["{s}",CS[Cartesian,2]]')


@st.composite
def _point_sets(draw, dims=(2, 3), names=True, min_row=None):
    n = draw(st.integers(1, 6))
    dim = draw(st.sampled_from(dims))
    rows = _finite if min_row is None else st.floats(min_value=min_row, allow_infinity=False)
    image = [[draw(_finite), draw(rows)] for _ in range(n)]
    obj = [[draw(_finite) for _ in range(dim)] for _ in range(n)]
    return ControlPoints(
        image=image,
        object=obj,
        names=draw(st.lists(_name, min_size=n, max_size=n, unique=True)) if names else None,
        enabled=draw(st.lists(st.booleans(), min_size=n, max_size=n)),
        crs=draw(_crs),
    )


@settings(max_examples=60, deadline=None)
@given(pts=_point_sets(), suffix=st.sampled_from((".csv", ".json")))
def test_round_trip_property(tmp_path_factory, pts, suffix):
    path = tmp_path_factory.getbasetemp() / f"prop{suffix}"
    back = read(write(pts, path, overwrite=True))
    assert back == dataclasses.replace(pts, source=path)
    assert back.image.tobytes() == pts.image.tobytes()  # bit for bit, signed zeros too
    assert back.object.tobytes() == pts.object.tobytes()


@settings(max_examples=60, deadline=None)
@given(pts=_point_sets(dims=(2,), names=False, min_row=-0.5))
def test_points_round_trip_property(tmp_path_factory, pts):
    path = tmp_path_factory.getbasetemp() / "prop.points"
    back = read(write(pts, path, overwrite=True))
    assert back == dataclasses.replace(pts, source=path, qgis_rows="negative")


def test_json_nested_too_deeply(tmp_path):
    path = tmp_path / "deep.json"
    path.write_text("[" * 100000 + "]" * 100000)
    with pytest.raises(FileFormatError, match=r"deep\.json: invalid JSON: nested too deeply"):
        read(path)


# ------------------------------------------------------------------------ garbled input

_CELLS = (
    "0", "1", "-2.5", "+.5", "5.", "1e3", "-1E-3", "12,5", "1.234,5", "1.5.3", "", " ", '"q"',
    '"', "abc", "nan", "NaN", "inf", "-Infinity", "1e999", "-1e999", "1e-999", "1" * 400,
    "1_0", "\u0661", "0x10", "#", "1 2", "yes", "no", "true", "maybe", "P1", "\ufeff1",
    "\u00e9", "\x7f", "\t", "\\", "'", "9" * 20 + "." + "9" * 20,
)
_HEADER_CELLS = (
    "col", "row", "x", "y", "z", "name", "enabled", "enable", "Col", " ROW ", "X", "mapX",
    "mapY", "sourceX", "sourceY", "pixelX", "pixelY", "dX", "dY", "residual", "east", "",
    "note", '"x"', "x;y", "\ufeffcol",
)
_SEPARATORS = (",", ";", "\t", "|", " ", ", ", ";;")
_JUNK_BYTES = (
    b"\xff", b"\xfe\xff", b"\xc3", b"\xed\xa0\x80", b"\x00", b"\xef\xbb\xbf", b"\r", b"\n",
    b"\r\n", b'"', b"#", b",", b";", b"\t", b"\x1a", b"\xe2\x80\xa8",
)
_JSON_VALUES = (
    None, True, False, 0, 1, -1.5, 1e308, "1", "", "P1", [], {}, [1], [1, 2], [1, 2, 3],
    [1, 2, 3, 4], [True, False], ["1", "2"], [None, None], [[1, 2]], {"image": [1, 2]},
)


def _templates() -> dict[str, list[bytes]]:
    """Well-formed files of every format, for garbling."""
    sample = _sample()
    plain = dataclasses.replace(sample, names=None, crs="EPSG:3857")
    out = {
        ".csv": [
            b"col,row,x,y\n0,0,0,0\n10,0,1,0\n10,10,1,1\n0,10,0,1\n",
            b"#CRS: EPSG:4326\nname;col;row;x;y;z;enabled\nA;1,5;2;3;4;5;1\nB;0;0;0;0;0;0\n",
        ],
        ".json": [b'{"points": [{"image": [1, 2], "object": [3, 4]}]}'],
        ".points": [b"mapX,mapY,sourceX,sourceY,enable,dX,dY,residual\n1,2,3.5,-4.5,1,0,0,0\n"],
    }
    for suffix, text in (
        (".csv", points._csv_text(sample, Path("s.csv"))),
        (".json", points._json_text(sample)),
        (".points", points._points_text(plain, Path("s.points"), None)),
    ):
        out[suffix].append(text.encode())
    return out


def _garble(rng: np.random.Generator, data: bytes) -> bytes:
    """``data`` with one to four random cuts, insertions, replacements or line shuffles."""
    for _ in range(rng.integers(1, 5)):
        i = int(rng.integers(0, len(data) + 1))
        kind = rng.integers(0, 6)
        if kind == 0:
            data = data[:i]  # truncated
        elif kind == 1:
            data = data[:i] + data[i + int(rng.integers(1, 20)) :]
        elif kind == 2:
            data = data[:i] + _JUNK_BYTES[rng.integers(len(_JUNK_BYTES))] + data[i:]
        elif kind == 3:
            data = data[:i] + _CELLS[rng.integers(len(_CELLS))].encode() + data[i + 1 :]
        elif kind == 4:
            lines = data.split(b"\n")
            rng.shuffle(lines)
            data = b"\n".join(lines[: int(rng.integers(1, len(lines) + 1))])
        else:
            data = data.replace(b",", _SEPARATORS[rng.integers(len(_SEPARATORS))].encode())
    return data


def _line_file(rng: np.random.Generator) -> bytes:
    """A made-up CSV or .points file: random header, separators, field counts, cells."""
    k = int(rng.integers(0, 9))
    header = [_HEADER_CELLS[j] for j in rng.integers(0, len(_HEADER_CELLS), k)]
    if rng.random() < 0.6:  # mostly with the columns needed, to get past the header
        header += ["col", "row", "x", "y"] if rng.random() < 0.5 else ["mapX", "mapY",
                                                                      "sourceX", "sourceY"]
        rng.shuffle(header)
    sep = _SEPARATORS[rng.integers(len(_SEPARATORS))] if rng.random() < 0.4 else ","
    lines = ["#CRS: EPSG:3857"] if rng.random() < 0.2 else []
    lines.append(sep.join(header))
    for _ in range(rng.integers(0, 5)):
        n = len(header) + int(rng.integers(-1, 2)) if rng.random() < 0.3 else len(header)
        lines.append(sep.join(_CELLS[j] for j in rng.integers(0, len(_CELLS), max(n, 0))))
    return "\n".join(lines).encode()


def _json_value(rng: np.random.Generator, depth: int = 0) -> object:
    if depth > 2 or rng.random() < 0.5:
        return copy.deepcopy(_JSON_VALUES[rng.integers(len(_JSON_VALUES))])  # changed later
    if rng.random() < 0.5:
        return [_json_value(rng, depth + 1) for _ in range(rng.integers(0, 4))]
    keys = ("points", "image", "object", "name", "enabled", "crs", "other")
    return {keys[j]: _json_value(rng, depth + 1) for j in rng.integers(0, len(keys), 3)}


def _json_file(rng: np.random.Generator) -> bytes:
    """JSON of a wrong shape: wrong types, lengths, keys; now and then a huge number."""
    items = []
    for _ in range(rng.integers(0, 4)):
        item = {"image": [1.5, 2], "object": [3, 4]}
        for key in rng.choice(["image", "object", "name", "enabled", "crs"], 2):
            item[str(key)] = _json_value(rng)
        items.append(item)
    doc: object = {"points": items} if rng.random() < 0.8 else _json_value(rng)
    if isinstance(doc, dict) and rng.random() < 0.3:
        doc["crs"] = _json_value(rng)
    text = json.dumps(doc)
    if rng.random() < 0.25:  # numbers JSON allows but floats cannot hold, and NaN
        text = text.replace("1.5", rng.choice(["1" * 5000, "1e400", "-1e400", "NaN", "-Infinity",
                                               "1" * 400]), 1)
    return text.encode()


def _bad_inputs() -> list[tuple[str, bytes]]:
    """Distinct garbled control-point files, as (suffix, content), from a seeded generator."""
    rng = np.random.default_rng(20240512)
    found: dict[tuple[str, bytes], None] = {}
    for suffix in SUFFIXES:
        for data in (b"", b"\xef\xbb\xbf", b"\n\r\n", b"# only a comment\n", b"#CRS: x\n",
                     b"\xef\xbb\xbf#CRS: EPSG:4326\n", b"null", b"[]", b"{}", b'{"points": []}',
                     b'{"points": {}}', b'"points"', b"[" * 3000, b"col,row,x,y\n",
                     b"mapX,mapY,sourceX,sourceY\n", b"\xff\xfe" + "col,row".encode("utf-16-le")):
            found[suffix, data] = None
        for _ in range(60):
            found[suffix, rng.bytes(int(rng.integers(1, 120)))] = None
    for number in ("1" * 5000, "1" * 400, "1e400", "-1e400", "NaN", "Infinity", "-0", "1e-400"):
        for doc in ('{"points": [{"image": [%s, 2], "object": [3, 4]}]}',
                    '{"points": [{"image": [1, 2], "object": [3, 4, %s]}]}'):
            found[".json", (doc % number).encode()] = None
    for suffix, texts in _templates().items():
        for text in texts:
            for _ in range(80):
                found[suffix, _garble(rng, text)] = None
    for _ in range(150):
        found[str(rng.choice([".csv", ".points"])), _line_file(rng)] = None
    for _ in range(150):
        found[".json", _json_file(rng)] = None
    return list(found)


BAD_INPUTS = _bad_inputs()


def test_garbled_files_parse_or_raise_an_input_error_naming_the_file(tmp_path):
    assert len(BAD_INPUTS) > 900  # distinct inputs, all tried below
    outcomes = {"parsed": 0, "refused": 0}
    for i, (suffix, data) in enumerate(BAD_INPUTS):
        path = tmp_path / f"garbled{i}{suffix}"
        path.write_bytes(data)
        try:
            pts = read(path)
        except InputError as e:
            message = str(e)
            assert message.startswith(str(path)), (data, message)
            assert "\n" not in message and "\r" not in message, (data, message)
            outcomes["refused"] += 1
        except Exception as e:  # noqa: BLE001 - any other type is the failure looked for
            pytest.fail(f"{suffix} file {data[:200]!r}: {type(e).__name__}: {e}")
        else:
            assert pts.n >= 1 and np.isfinite(pts.image).all() and np.isfinite(pts.object).all()
            outcomes["parsed"] += 1
    # the garbling leaves some files readable, and the rest are refused
    assert outcomes["parsed"] > 20 and outcomes["refused"] > 600, outcomes


def test_surveyed_points_are_read_by_name_each_once():
    assert points.read_survey("name;x;y\nA;1,5;2\nB;3;4\n", "s.csv") == {
        "A": [1.5, 2.0], "B": [3.0, 4.0]}
    with pytest.raises(FileFormatError, match=r"s\.csv, line 3: the name 'A' again \(line 2\)"):
        points.read_survey("name,x,y\nA,1,2\nA,3,4\n", "s.csv")
