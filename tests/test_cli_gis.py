"""Maps as a GIS reads them: PNG + world file + GDAL's ``.aux.xml``, GeoTIFF compression,
and a point of known map coordinates on its output pixel, all read back with rasterio."""

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import rasterio  # the test extra installs it: never skipped
import tifffile
from conftest import invoke

from rectify import points as points_io
from rectify.image.geotiff import read_georeferencing

ROOT = Path(__file__).parents[1]
MAP = ["samples/map_scan.jpg", "samples/map.points", "--extent",
       "499650,5399650,503350,5402350", "--resolution", "10"]


def _world(path):
    a, d, b, e, c, f = (float(v) for v in path.read_text().split())
    return a, b, c, d, e, f


def _corner_transform(world):
    """GDAL's corner-based affine of a world file's centre-based six numbers."""
    a, b, c, d, e, f = world
    return a, b, c - a / 2 - b / 2, d, e, f - d / 2 - e / 2


def _one_error(r, code):
    lines = r.stderr.strip().splitlines()
    assert r.exit_code == code and len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    return lines[0]


def test_png_with_sidecars_opens_in_the_points_crs_at_the_world_files_transform(
        runner, tmp_path):
    out = tmp_path / "map.png"
    r = invoke(runner, "warp", *MAP[:2], "-o", out, *MAP[2:], "--world-file", "--report",
               tmp_path / "r.json")
    assert r.exit_code == 0, r.stderr
    aux = tmp_path / "map.png.aux.xml"
    assert aux.is_file() and (tmp_path / "map.prj").is_file()
    assert json.loads((tmp_path / "r.json").read_text())["aux_xml"] == str(aux)
    with rasterio.open(out) as src:
        assert src.crs.to_epsg() == 25832  # from the .aux.xml: GDAL ignores the .prj
        got = tuple(src.transform)[:6]
        pixels = src.read()
    expected = _corner_transform(_world(tmp_path / "map.pgw"))
    assert np.allclose(got, expected, rtol=1e-9, atol=0), (got, expected)
    assert np.array_equal(np.moveaxis(pixels, 0, -1)[..., ::-1], cv2.imread(str(out)))


def test_without_the_sidecar_gdal_does_not_know_the_crs(runner, tmp_path):
    """The reason for the .aux.xml: with the world file and .prj alone, GDAL reads no CRS."""
    out = tmp_path / "map.png"
    r = invoke(runner, "warp", *MAP[:2], "-o", out, *MAP[2:], "--world-file")
    assert r.exit_code == 0, r.stderr
    (tmp_path / "map.png.aux.xml").unlink()
    with rasterio.open(out) as src:
        assert src.crs is None and src.transform.a == 10.0


@pytest.fixture(scope="module")
def dot_scan(tmp_path_factory):
    """A scan with a Gaussian dot whose centre is at known (col, row) and so at known map
    coordinates, through an affine map with rotation and shear; its points in a .points
    file with a CRS."""
    d = tmp_path_factory.mktemp("dot")
    h, w, sigma = 240, 320, 5.0
    dot = np.array([171.37, 96.81])  # col != row, not on a half pixel
    rows, cols = np.mgrid[0:h, 0:w]
    image = 20 + 60000 * np.exp(-((cols - dot[0]) ** 2 + (rows - dot[1]) ** 2) / (2 * sigma**2))
    cv2.imwrite(str(d / "scan.png"), np.round(image).astype(np.uint16))  # 16 bits: no bias
    a = np.array([[2.0, 0.3, 500000.0], [0.1, -2.0, 5400000.0]])  # map x, y of (col, row, 1)
    corners = np.array([[0.0, 0], [319, 0], [319, 239], [0, 239], [40, 200]])
    mapped = corners @ a[:, :2].T + a[:, 2]
    pts = points_io.ControlPoints(image=corners, object=mapped, crs="EPSG:25832")
    points_io.write(pts, d / "scan.points")
    return d, a @ [*dot, 1.0]


def test_a_point_of_known_map_coordinates_lands_on_its_output_pixel(runner, tmp_path, dot_scan):
    d, dot_xy = dot_scan
    out = tmp_path / "dot.tif"
    r = invoke(runner, "warp", d / "scan.png", d / "scan.points", "-o", out, "--resolution",
               "1.7", "--extent", f"{dot_xy[0] - 60},{dot_xy[1] - 60},{dot_xy[0] + 60},"
               f"{dot_xy[1] + 60}", "--interp", "cubic")
    assert r.exit_code == 0, r.stderr
    with rasterio.open(out) as src:
        assert src.crs.to_epsg() == 25832
        grey = src.read(1).astype(np.float64) - 20
        # the dot's pixel by GDAL's convention: (col, row) + 0.5 at the pixel's centre
        col, row = ~src.transform @ tuple(dot_xy)
    rows, cols = np.mgrid[0:grey.shape[0], 0:grey.shape[1]]
    weight = np.clip(grey, 0, None)
    centroid = np.array([(weight * cols).sum(), (weight * rows).sum()]) / weight.sum()
    error = np.hypot(*(centroid - (col - 0.5, row - 0.5)))
    assert error < 0.01, f"the dot is {error:.4f} px from its map position"


@pytest.mark.parametrize("compress", ["lzw", "jpeg", "none"])
def test_geotiff_compression(runner, tmp_path, compress):
    out = tmp_path / "map.tif"
    extra = ["--quality", "80"] if compress == "jpeg" else []
    r = invoke(runner, "warp", *MAP[:2], "-o", out, *MAP[2:], "--compress", compress, *extra)
    assert r.exit_code == 0, r.stderr
    with rasterio.open(out) as src:
        assert src.crs.to_epsg() == 25832 and src.profile["tiled"]
        assert src.profile.get("compress", "none") == compress
        pixels = np.moveaxis(src.read(), 0, -1)[..., ::-1]
    reference = tmp_path / "ref.png"
    assert invoke(runner, "warp", *MAP[:2], "-o", reference, *MAP[2:]).exit_code == 0
    difference = np.abs(pixels.astype(int) - cv2.imread(str(reference))).mean()
    assert difference < (6 if compress == "jpeg" else 1e-9), difference


def test_compression_of_a_tiff_without_a_crs(runner, tmp_path):
    out = tmp_path / "facade.tif"
    r = invoke(runner, "warp", "samples/facade.jpg", "samples/facade.csv", "-o", out,
               "--resolution", "0.05", "--compress", "deflate")
    assert r.exit_code == 0, r.stderr
    with tifffile.TiffFile(out) as tif:
        page = tif.pages.first
        assert page.is_tiled and page.compression in (8, 32946) and not tif.is_geotiff


@pytest.mark.parametrize("args, words", [
    (["-o", "map.png", "--compress", "lzw"], ["--compress", "applies to .tif"]),
    (["-o", "map.tif", "--compress", "zstd"], ["--compress", "deflate, lzw, jpeg, none"]),
    (["-o", "map.tif", "--compress", "jpeg", "--background", "transparent"],
     ["--compress", "without alpha"]),
    (["-o", "map.png", "--cog"], ["--cog", ".tif"]),
])
def test_compression_refusals_are_usage_errors(runner, tmp_path, monkeypatch, args, words):
    for name in MAP[:2]:
        shutil.copy(ROOT / name, tmp_path)
    monkeypatch.chdir(tmp_path)
    r = invoke(runner, "warp", "map_scan.jpg", "map.points", *args, *MAP[2:])
    line = _one_error(r, 2)
    for word in words:
        assert word in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map.points", "map_scan.jpg"]


def test_quality_of_a_tiff_needs_jpeg_compression(runner, tmp_path):
    r = invoke(runner, "warp", *MAP[:2], "-o", tmp_path / "map.tif", *MAP[2:], "--quality", "80")
    assert "quality applies to" in _one_error(r, 1)
    assert list(tmp_path.iterdir()) == []


def test_a_stale_aux_xml_is_refused_then_removed(runner, tmp_path):
    """A PAM file left beside an output would give GDAL its old CRS (GDAL reads it first)."""
    out = tmp_path / "map.tif"
    aux = tmp_path / "map.tif.aux.xml"
    aux.write_text("<PAMDataset><SRS>EPSG:4326</SRS></PAMDataset>\n")
    r = invoke(runner, "warp", *MAP[:2], "-o", out, *MAP[2:])
    assert "map.tif.aux.xml" in _one_error(r, 1) and not out.exists()
    r = invoke(runner, "warp", *MAP[:2], "-o", out, *MAP[2:], "--overwrite")
    assert r.exit_code == 0, r.stderr
    assert not aux.exists()
    with rasterio.open(out) as src:
        assert src.crs.to_epsg() == 25832


def test_a_wkt_without_a_code_goes_into_the_geotiff_and_its_aux_xml(runner, tmp_path):
    wkt = open("samples/map.points").readline().removeprefix("#CRS:").strip()
    wkt = wkt[:wkt.rindex(',ID["EPSG",25832]')] + "]"  # the same CRS without its code
    out = tmp_path / "map.tif"
    r = invoke(runner, "warp", *MAP[:2], "-o", out, *MAP[2:], "--crs", wkt)
    assert r.exit_code == 0, r.stderr
    assert wkt in (tmp_path / "map.tif.aux.xml").read_text()
    with rasterio.open(out) as src:
        assert src.crs.to_dict().get("zone") == 32 and "UTM zone 32N" in src.crs.to_wkt()
    assert read_georeferencing(out)[1].epsg is None  # no code in the GeoKeys


def _batch_input(tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    shutil.copy("samples/map_scan.jpg", src / "a.jpg")
    shutil.copy("samples/map.points", src / "a.points")
    return src


def test_batch_writes_geotiffs_with_their_sidecars_listed(runner, tmp_path):
    src = _batch_input(tmp_path)
    out = tmp_path / "out"
    r = invoke(runner, "batch", src, "-o", out, "--format", "tif", "--compress", "lzw",
               "--world-file", "--resolution", "10", "--quiet")
    assert r.exit_code == 0, r.stderr
    with rasterio.open(out / "a.tif") as tif:
        assert tif.crs.to_epsg() == 25832 and tif.profile["compress"] == "lzw"
    summary = json.loads((out / "rectify-batch.json").read_text())
    (record,) = summary["images"]
    assert set(record["files"]) == {"a.tif", "a.tfw", "a.prj"}  # no .aux.xml: GeoKeys
    r = invoke(runner, "batch", src, "-o", tmp_path / "out2", "--compress", "lzw", "--quiet")
    assert "--format tif" in _one_error(r, 2)
    assert not (tmp_path / "out2").exists()


def test_cog_output_is_a_valid_cloud_optimised_geotiff(runner, tmp_path):
    from rio_cogeo.cogeo import cog_validate

    out = tmp_path / "map.tif"
    r = invoke(runner, "warp", *MAP[:2], "-o", out, *MAP[2:-1], "2.5", "--cog", "--world-file")
    assert r.exit_code == 0, r.stderr
    valid, errors, warnings = cog_validate(str(out))
    assert valid and not errors and not warnings, (errors, warnings)
    with rasterio.open(out) as src:
        assert src.crs.to_epsg() == 25832 and src.overviews(1)  # 1480 x 1080 px
        got = tuple(src.transform)[:6]
    expected = _corner_transform(_world(tmp_path / "map.tfw"))
    assert np.allclose(got, expected, rtol=1e-9, atol=0), (got, expected)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map.prj", "map.tfw", "map.tif"]


def test_cog_without_the_geo_extra_names_it(runner, tmp_path, monkeypatch):
    monkeypatch.setitem(__import__("sys").modules, "rasterio", None)  # as if not installed
    r = invoke(runner, "warp", *MAP[:2], "-o", tmp_path / "map.tif", *MAP[2:], "--cog")
    line = _one_error(r, 2)
    assert "--cog" in line and "rectify[geo]" in line, line
    assert list(tmp_path.iterdir()) == []


def test_batch_resumes_and_removes_png_sidecars(runner, tmp_path):
    src, out = _batch_input(tmp_path), tmp_path / "out"
    args = ["batch", src, "-o", out, "--format", "png", "--resolution", "10", "--quiet"]
    assert invoke(runner, *args, "--world-file").exit_code == 0
    sidecars = {"a.png", "a.pgw", "a.prj", "a.png.aux.xml"}
    (record,) = json.loads((out / "rectify-batch.json").read_text())["images"]
    assert set(record["files"]) == sidecars
    r = invoke(runner, *args, "--world-file", "--resume")
    assert r.exit_code == 0, r.stderr
    (record,) = json.loads((out / "rectify-batch.json").read_text())["images"]
    assert record["status"] == "skipped"
    with rasterio.open(out / "a.png") as png:
        assert png.crs.to_epsg() == 25832
    r = invoke(runner, *args, "--overwrite")  # without --world-file: the sidecars go
    assert r.exit_code == 0, r.stderr
    assert {p.name for p in out.iterdir()} == {"a.png", "rectify-batch.json"}


def test_batch_cog_without_the_geo_extra_is_refused_before_any_image(monkeypatch):
    from rectify.batch import BatchSpec
    from rectify.errors import OptionError
    from rectify.jobs import WarpOptions

    monkeypatch.setitem(__import__("sys").modules, "rasterio", None)  # as if not installed
    with pytest.raises(OptionError, match=r"rectify\[geo\]"):
        BatchSpec(format="tif", options=WarpOptions(cog=True))
