"""GeoTIFF outputs, read back with rasterio (GDAL): a map from a QGIS .points file with a
CRS lands in that CRS at the world file's transform; a façade without a CRS stays a plain
TIFF."""

import cv2
import numpy as np
import pytest
import rasterio  # the test extra installs it: never skipped
from conftest import invoke

MAP = ["samples/map_scan.jpg", "samples/map.points", "--extent",
       "499650,5399650,503350,5402350", "--resolution", "10", "--world-file"]


def test_a_map_with_a_crs_is_a_geotiff_in_that_crs(runner, tmp_path):
    tif, png = tmp_path / "geo.tif", tmp_path / "plain.png"  # each with its own .prj
    for out in (tif, png):
        r = invoke(runner, "warp", MAP[0], MAP[1], "-o", str(out), *MAP[2:])
        assert r.exit_code == 0, r.stderr
    a, d, b, e, c, f = (float(v) for v in (tmp_path / "geo.tfw").read_text().split())
    with rasterio.open(tif) as src:
        assert src.crs.to_epsg() == 25832  # ETRS89 / UTM 32N, the .points file's #CRS: line
        t = src.transform
        # GDAL's affine maps pixel corners; the world file carries the first pixel's centre
        expected = (a, b, c - a / 2 - b / 2, d, e, f - d / 2 - e / 2)
        got = (t.a, t.b, t.c, t.d, t.e, t.f)
        assert np.allclose(got, expected, rtol=1e-9, atol=0), (got, expected)
        assert src.profile["compress"] == "deflate" and src.profile["tiled"]
        rgb = src.read()
    bgr = cv2.imread(str(png))
    assert np.array_equal(np.moveaxis(rgb, 0, -1)[..., ::-1], bgr)  # lossless, same pixels
    # a map point lands on its pixel: (col, row) = ~transform (x, y), centres at + 0.5
    x, y = 501234.0, 5401111.0
    col, row = ~t @ (x, y)
    assert abs((col - 0.5) - (x - c) / a) < 0.01 and abs((row - 0.5) - (y - f) / e) < 0.01


@pytest.mark.filterwarnings("ignore::rasterio.errors.NotGeoreferencedWarning")
def test_a_facade_without_a_crs_stays_a_plain_tiff(runner, tmp_path):
    out = tmp_path / "facade.tif"
    r = invoke(runner, "warp", "samples/facade.jpg", "samples/facade.csv", "-o", str(out),
               "--resolution", "0.05")
    assert r.exit_code == 0, r.stderr
    with rasterio.open(out) as src:
        assert src.crs is None


def test_crs_overrides_the_points_own(runner, tmp_path):
    out = tmp_path / "map.tif"
    r = invoke(runner, "warp", MAP[0], MAP[1], "-o", str(out), *MAP[2:], "--crs", "EPSG:32632")
    assert r.exit_code == 0, r.stderr
    with rasterio.open(out) as src:
        assert src.crs.to_epsg() == 32632
    assert (tmp_path / "map.prj").read_text().strip() == "EPSG:32632"  # as given


def test_crs_from_a_prj_file_writes_its_wkt(runner, tmp_path):
    wkt = open("samples/map.points").readline().removeprefix("#CRS:").strip()
    prj = tmp_path / "utm.prj"
    prj.write_text(wkt)
    out = tmp_path / "facade.png"
    r = invoke(runner, "warp", "samples/facade.jpg", "samples/facade.csv", "-o", str(out),
               "--resolution", "0.05", "--world-file", "--crs", str(prj))
    assert r.exit_code == 0, r.stderr
    assert (tmp_path / "facade.prj").read_text().strip() == wkt


@pytest.mark.parametrize("value", ["EPSG:abc", "EPSG:0", "EPSG:999999", "EPSG:5703",
                                   'PROJCS["x",GEOGCS["y"]', "metres"])
def test_an_unreadable_crs_is_a_usage_error(runner, tmp_path, value):
    out = tmp_path / "map.tif"
    r = invoke(runner, "warp", MAP[0], MAP[1], "-o", str(out), *MAP[2:], "--crs", value)
    lines = r.stderr.strip().splitlines()
    assert r.exit_code == 2 and len(lines) == 1 and "--crs" in lines[0], r.stderr
    assert list(tmp_path.iterdir()) == []


def test_an_orthophoto_takes_the_crs(runner, tmp_path):
    out = tmp_path / "hill.tif"
    r = invoke(runner, "ortho", "samples/ortho_hill.jpg", "samples/ortho_hill.csv", "--dem",
               "samples/ortho_hill_dem.tif", "-o", str(out), "--resolution", "2", "--crs",
               "EPSG:25832")
    assert r.exit_code == 0, r.stderr
    with rasterio.open(out) as src:
        assert src.crs.to_epsg() == 25832 and src.transform.a == 2.0


def test_batch_spec_takes_the_crs():
    from rectify.batch import BatchSpec
    from rectify.errors import OptionError

    spec = BatchSpec(crs="epsg:32632")
    assert spec.crs == "EPSG:32632" and spec.digest() != BatchSpec().digest()
    assert BatchSpec().digest() == BatchSpec(crs=None).digest()  # earlier summaries unchanged
    with pytest.raises(OptionError, match="crs"):
        BatchSpec(crs="EPSG:abc")
    with pytest.raises(OptionError, match="do not apply to verticals"):
        BatchSpec(verticals="auto", crs="EPSG:32632")


def test_a_points_crs_that_cannot_be_written_is_one_error(runner, tmp_path):
    pts = tmp_path / "map.points"
    lines = open(MAP[1]).read().splitlines()
    pts.write_text("\n".join(["#CRS: EPSG:999999", *lines[1:]]) + "\n")
    out = tmp_path / "map.tif"
    r = invoke(runner, "warp", MAP[0], pts, "-o", str(out), *MAP[2:])
    lines = r.stderr.strip().splitlines()
    assert r.exit_code == 1 and len(lines) == 1, r.stderr
    assert "EPSG:999999 is not a CRS" in lines[0] and "--crs" in lines[0], lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map.points"]
