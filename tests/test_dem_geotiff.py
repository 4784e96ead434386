"""DEM GeoTIFFs for ``rectify ortho --dem``: written by rasterio (GDAL), read by
:meth:`rectify.ortho.Dem.read` from their own tags, against the float32 TIFF + world file
of the same heights."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import rasterio
import tifffile
from affine import Affine
from conftest import invoke
from rasterio.crs import CRS

import rectify.cli.ortho  # noqa: F401  (registers the command)
from rectify import georef, ortho
from rectify.errors import InputError

SAMPLES = Path(__file__).parents[1] / "samples"
NODATA = -32768
#: Posts set to no data in the int16 DEM: rows 60..65, columns 45..51 (not a square), in
#: terrain the camera sees (rows above 41 are behind the hill).
HOLE = (slice(60, 66), slice(45, 52))


def _write_rasterio(path, z, world, *, crs="EPSG:32633", point=False, **options):
    """``z`` (H, W) or (bands, H, W) as a GeoTIFF by GDAL; ``world`` maps pixel centres."""
    a, d, b, e, c, f = world
    corner = Affine(a, b, c - (a + b) / 2, d, e, f - (d + e) / 2)
    z = z[None] if z.ndim == 2 else z
    with rasterio.open(path, "w", driver="GTiff", width=z.shape[2], height=z.shape[1],
                       count=z.shape[0], dtype=z.dtype, crs=CRS.from_string(crs),
                       transform=corner, **options) as dst:
        if point:
            dst.update_tags(AREA_OR_POINT="Point")
        dst.write(z)
    return path


@pytest.fixture(scope="module")
def hill(tmp_path_factory):
    """The hill sample's heights in whole metres (the sample's are not: rounded, within
    0.5 m) with a no-data hole, as a rasterio int16 GeoTIFF and as a float32 TIFF + .tfw."""
    d = tmp_path_factory.mktemp("demtif")
    src = SAMPLES / "ortho_hill_dem.tif"
    world = georef.read_world_file(src).to_world_file()
    heights = np.round(tifffile.imread(src)).astype(np.int16)
    heights[HOLE] = NODATA
    gdal = _write_rasterio(d / "dem16.tif", heights, world, nodata=NODATA, compress="deflate",
                           tiled=True, blockxsize=256, blockysize=256)
    ref = d / "dem32.tif"
    cv2.imwrite(str(ref), np.where(heights == NODATA, np.nan, heights).astype(np.float32))
    georef.write_world_file(ref, world)
    pts = d / "hill.csv"
    pts.write_text("#CRS: EPSG:32633\n" + (SAMPLES / "ortho_hill.csv").read_text())
    return d, heights, world, gdal, ref, pts


def _ortho(runner, pts, dem, out, *args):
    return invoke(runner, "ortho", SAMPLES / "ortho_hill.jpg", pts, "-o", out, "--dem", dem,
                  "--background", "transparent", *args)


def _failed(result, out, *words):
    lines = result.stderr.strip().splitlines()
    assert result.exit_code == 1, result.stderr
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    for w in words:
        assert w in lines[0], lines[0]
    assert not Path(out).exists()


def test_int16_geotiff_gives_the_orthophoto_of_the_float_tiff_and_world_file(
        tmp_path, runner, hill):
    _, heights, world, gdal, ref, pts = hill
    with tifffile.TiffFile(gdal) as tif:  # what GDAL wrote is what the test claims
        page = tif.pages.first
        assert (page.dtype, page.is_tiled, page.tilewidth) == (np.int16, True, 256)
        assert page.compression == tifffile.COMPRESSION.ADOBE_DEFLATE
    dem = ortho.Dem.read(gdal)
    assert dem.world == pytest.approx(world, rel=1e-12)
    assert dem.crs.epsg == 32633
    assert np.isnan(dem.elevation[HOLE]).all()
    assert np.array_equal(dem.elevation[heights != NODATA], heights[heights != NODATA])
    outs = []
    for name, path in (("gdal", gdal), ("ref", ref)):
        out = tmp_path / f"{name}.png"
        r = _ortho(runner, pts, path, out)
        assert r.exit_code == 0, r.stderr
        outs.append(cv2.imread(str(out), cv2.IMREAD_UNCHANGED).astype(int))
    ours, theirs = outs
    assert ours.shape == theirs.shape == (100, 100, 4)  # the DEM's own grid: pixel = post
    assert np.abs(ours - theirs).max() <= 1
    alpha = ours[..., 3]
    assert (alpha[HOLE] == 0).all()
    # around the hole the terrain is seen: the hole is the no-data posts', not wider
    assert (alpha[58:60, 43:54] == 255).all() and (alpha[66:68, 43:54] == 255).all()
    assert (alpha[60:66, 43:45] == 255).all() and (alpha[60:66, 52:54] == 255).all()


def test_pixel_is_point_geotiff_reads_the_same_posts_as_pixel_is_area(tmp_path, hill):
    _, heights, world, area, _, _ = hill
    point = _write_rasterio(tmp_path / "point.tif", heights, world, point=True,
                            nodata=NODATA)
    ties = []
    for path in (area, point):
        with tifffile.TiffFile(path) as tif:
            ties.append(tif.pages.first.tags["ModelTiepointTag"].value[3:5])
    a, _, _, e, _, _ = world
    # PixelIsPoint ties raster (0, 0) to the first post's centre: half a post from the corner
    assert ties[1][0] - ties[0][0] == pytest.approx(a / 2)
    assert ties[1][1] - ties[0][1] == pytest.approx(e / 2)
    with rasterio.open(point) as src:
        assert src.tags()["AREA_OR_POINT"] == "Point"
        theirs = src.transform
    dem_point, dem_area = ortho.Dem.read(point), ortho.Dem.read(area)
    # GDAL's geotransform refers to pixel corners, ours to centres: post (3, 1) at (7, 197)
    assert dem_point.transform.to_gdal() == pytest.approx(theirs.to_gdal(), rel=1e-12)
    x, y = dem_point.transform(np.array([3.0]), np.array([1.0]))
    assert (x[0], y[0]) == pytest.approx(theirs @ (3.5, 1.5), rel=1e-12)
    assert (x[0], y[0]) == pytest.approx((7.0, 197.0), rel=1e-12)
    assert dem_point.world == pytest.approx(dem_area.world, rel=1e-12)
    assert np.array_equal(dem_point.elevation, dem_area.elevation, equal_nan=True)


def test_sample_types_tiles_and_lzw_by_rasterio(tmp_path):
    """An asymmetric int32 and float64 grid over several 16-post tiles, rotated (D, B ≠ 0)."""
    rng = np.random.default_rng(15)
    z = rng.integers(-50_000, 50_000, size=(40, 56)).astype(np.int32)
    world = (2.0, 0.5, -0.25, -3.0, 1000.0, 5000.0)
    for dtype in (np.int32, np.float64, np.uint16):
        values = np.abs(z).astype(dtype) if dtype == np.uint16 else z.astype(dtype)
        path = _write_rasterio(tmp_path / f"{np.dtype(dtype).name}.tif", values, world,
                               compress="lzw", tiled=True, blockxsize=16, blockysize=16)
        dem = ortho.Dem.read(path)
        assert np.array_equal(dem.elevation, values.astype(np.float32)), dtype
        assert dem.world == pytest.approx(world, rel=1e-12)
        x, y = dem.transform(np.array([55.0]), np.array([0.0]))  # last column, first row
        assert (x[0], y[0]) == pytest.approx((1000 + 2 * 55, 5000 + 0.5 * 55))


def test_nodata_argument_replaces_the_files_tag(tmp_path):
    z = np.array([[0, 5, 7], [9, -5, 0]], np.int16)
    path = _write_rasterio(tmp_path / "zero.tif", z, (1, 0, 0, -1, 0.5, 1.5), nodata=0)
    assert np.isnan(ortho.Dem.read(path).elevation).tolist() == [
        [True, False, False], [False, False, True]]
    # sea level is an elevation after all: -5 is the missing value
    assert np.isnan(ortho.Dem.read(path, nodata=-5).elevation).tolist() == [
        [False, False, False], [False, True, False]]


def test_dem_geotiff_refusals(tmp_path, monkeypatch):
    z = np.arange(12, dtype=np.int16).reshape(3, 4)
    two = _write_rasterio(tmp_path / "two.tif", np.stack([z, z]), (1, 0, 0, -1, 0.5, 2.5))
    with pytest.raises(InputError, match=r"two\.tif: expected a single-band .* 2 channels"):
        ortho.Dem.read(two)
    one = _write_rasterio(tmp_path / "one.tif", z, (1, 0, 0, -1, 0.5, 2.5))

    def no_decoding(*args, **kwargs):
        raise AssertionError("decoded")

    monkeypatch.setattr(tifffile.TiffPage, "asarray", no_decoding)
    with pytest.raises(InputError, match=r"one\.tif: the image is 4 x 3 pixels .* --max-pixels"):
        ortho.Dem.read(one, max_pixels=11)


def test_geotiff_without_georeferencing_is_one_error(tmp_path, runner, hill):
    _, heights, _, _, _, pts = hill
    bare = tmp_path / "bare.tif"
    tifffile.imwrite(bare, heights)
    out = tmp_path / "out.png"
    _failed(_ortho(runner, pts, bare, out), out, "bare.tif", "no georeferencing")


UTM33_WKT = ('PROJCS["WGS 84 / UTM zone 33N",GEOGCS["WGS 84",AUTHORITY["EPSG","4326"]],'
             'UNIT["metre",1],AUTHORITY["EPSG","32633"]]')


@pytest.mark.parametrize("how", ["geotiff", "world file and prj"])
def test_dem_in_another_crs_than_the_points_is_one_error(tmp_path, runner, hill, how):
    _, heights, world, _, _, _ = hill
    if how == "geotiff":
        dem = _write_rasterio(tmp_path / "dem33.tif", heights, world, nodata=NODATA)
    else:
        dem = tmp_path / "dem33.tif"
        cv2.imwrite(str(dem), heights.astype(np.float32))
        georef.write_world_file(dem, world)
        dem.with_suffix(".prj").write_text(UTM33_WKT + "\n")
    assert ortho.Dem.read(dem).crs.epsg == 32633
    pts = tmp_path / "pts32.csv"
    pts.write_text("#CRS: EPSG:32632\n" + (SAMPLES / "ortho_hill.csv").read_text())
    out = tmp_path / "out.png"
    _failed(_ortho(runner, pts, dem, out), out, "dem33.tif", "the DEM is in EPSG:32633",
            "the control points are in EPSG:32632", "reproject")


def test_an_orthophoto_is_in_the_dems_crs_when_the_points_have_none(tmp_path, runner, hill):
    _, _, _, gdal, _, _ = hill
    tif, png = tmp_path / "geo.tif", tmp_path / "plain.png"  # each with its own .prj
    for out in (tif, png):
        r = _ortho(runner, SAMPLES / "ortho_hill.csv", gdal, out, "--world-file")
        assert r.exit_code == 0, r.stderr
    for out in (tif, png):
        with rasterio.open(out) as src:
            assert src.crs.to_epsg() == 32633, out  # GeoKeys, and GDAL's .aux.xml for PNG
    assert (tmp_path / "plain.prj").read_text().strip() == "EPSG:32633"


def test_an_lzw_dem_without_imagecodecs_names_the_extra(tmp_path):
    dem = tmp_path / "lzw.tif"
    tifffile.imwrite(dem, np.arange(64, dtype=np.int16).reshape(8, 8), compression="lzw")
    georef.write_world_file(dem, (1.0, 0.0, 0.0, -1.0, 0.0, 0.0))
    # a fresh process: tifffile looks for imagecodecs once, when imported
    code = ("import sys; sys.modules['imagecodecs'] = None\n"
            "from rectify import ortho\n"
            f"ortho.Dem.read({str(dem)!r})")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert run.returncode == 1
    assert re.search(r"InputError: .*lzw\.tif: cannot decode .*imagecodecs.*rectify\[geo\]",
                     run.stderr), run.stderr[-500:]
