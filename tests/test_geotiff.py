"""Tests of GeoTIFF writing and reading (rectify.image.geotiff) and CRS parsing and PAM
sidecars (rectify.georef), read back with rasterio (GDAL) as the independent reference."""

import numpy as np
import pytest
import rasterio  # the test extra installs it: never skipped
import tifffile
from rasterio.crs import CRS

from rectify.errors import InputError, OptionError, OutputError
from rectify.georef import (
    Crs,
    GeoTransform,
    aux_xml,
    parse_crs,
    write_world_file,
)
from rectify.image import geotiff
from rectify.image.geotiff import read_georeferencing, write_geotiff

# unequal pixel sizes and a corner off the half-pixel grid: x/y or centre/corner swaps show
NORTH_UP = GeoTransform.from_grid(500_123.25, 5_200_456.75, 0.5, 0.25)
ROTATED = GeoTransform(0.5, 0.1, 1000.0, 0.05, -0.4, 2000.0)


def bgr_ramp(height=200, width=300, alpha=False):
    """B ramps along x, G along y, R constant, A a third ramp: each channel distinct."""
    yy, xx = np.mgrid[0:height, 0:width]
    planes = [xx * 255 // width, yy * 255 // height, np.full_like(xx, 60)]
    if alpha:
        planes.append(255 - (xx + yy) * 255 // (width + height))
    return np.dstack(planes).astype(np.uint8)


def assert_gdal_transform(src, transform):
    np.testing.assert_allclose(tuple(src.transform.to_gdal()), transform.to_gdal(),
                               rtol=1e-9, atol=0)


# --- CRS ------------------------------------------------------------------------------

WKT1_UTM = CRS.from_epsg(32633).to_wkt()
WKT2_UTM = CRS.from_epsg(32633).to_wkt(version="WKT2_2019")


def without_top_authority(wkt):
    """The WKT with its root node's last authority removed; nested ones kept."""
    cut = max(wkt.rfind(",AUTHORITY["), wkt.rfind(",ID["))
    return wkt[:cut] + "]"


def test_parse_crs_epsg_strings():
    assert parse_crs("EPSG:32633") == Crs(32633, None, False)
    assert parse_crs(" epsg : 4326 ") == Crs(4326, None, True)
    assert parse_crs("Epsg:3857").geographic is False  # every code's kind is known (test_epsg)


@pytest.mark.parametrize("wkt", [WKT1_UTM, WKT2_UTM], ids=["wkt1", "wkt2"])
def test_parse_crs_takes_only_the_top_level_authority(wkt):
    crs = parse_crs(wkt)
    assert (crs.epsg, crs.geographic, crs.wkt) == (32633, False, wkt)
    bare = without_top_authority(wkt)
    assert "4326" in bare  # the base geographic CRS keeps its code: it must not be taken
    assert parse_crs(bare) == Crs(None, bare, False)


def test_parse_crs_geographic_wkt_and_prj_file(tmp_path):
    wkt2 = CRS.from_epsg(4258).to_wkt(version="WKT2_2019")
    assert (parse_crs(wkt2).epsg, parse_crs(wkt2).geographic) == (4258, True)
    prj = tmp_path / "map.prj"
    prj.write_text(WKT1_UTM + "\n", encoding="utf-8")
    assert parse_crs(prj) == parse_crs(str(prj)) == Crs(32633, WKT1_UTM, False)


@pytest.mark.parametrize("text, message", [
    ("EPSG:abc", "'EPSG:abc'"), ("EPSG:0", "'EPSG:0'"), ("EPSG:", "EPSG"),
    ("EPSG:999999", "EPSG:999999 is not a CRS"), ("EPSG:5703", "EPSG:5703 is a vertical CRS"),
    ('PROJCS["x",GEOGCS["y"]', "unbalanced"), ('PROJCS["x"]]', "unbalanced"),
    ('PROJCS["x",GEOGCS["y")]', "unexpected '\\)' at character 22"),
    ('FOO["x"]', "'FOO'"), ("hello", "'hello'"),
])
def test_parse_crs_errors_name_the_value(text, message):
    with pytest.raises(InputError, match=message.replace("[", r"\[")):
        parse_crs(text)


def test_parse_crs_missing_prj_names_the_file(tmp_path):
    with pytest.raises(InputError, match="nothing.prj"):
        parse_crs(tmp_path / "nothing.prj")


# --- writing, read back by GDAL ---------------------------------------------------------


def test_written_geotiff_as_gdal_reads_it(tmp_path):
    path = tmp_path / "map.tif"
    pixels = bgr_ramp()
    write_geotiff(path, pixels, NORTH_UP, parse_crs("EPSG:32633"), nodata=0)
    with rasterio.open(path) as src:
        assert_gdal_transform(src, NORTH_UP)
        assert src.crs.to_epsg() == 32633
        assert src.nodata == 0
        profile = src.profile
        assert (profile["tiled"], profile["blockxsize"], profile["blockysize"]) == (True, 256, 256)
        assert profile["compress"] == "deflate"
        assert src.overviews(1) == []
        np.testing.assert_array_equal(src.read().transpose(1, 2, 0), pixels[:, :, ::-1])
    transform, crs, nodata = read_georeferencing(path)
    assert transform == NORTH_UP and crs == Crs(32633, None, False) and nodata == 0.0


def test_tiepoint_is_the_corner_of_the_first_pixel(tmp_path):
    # our (0, 0) is the first pixel's centre; PixelIsArea's tie point its upper-left corner
    path = tmp_path / "map.tif"
    write_geotiff(path, np.zeros((4, 6), np.uint8), NORTH_UP, None)
    with tifffile.TiffFile(path) as tif:
        tags = tif.pages.first.tags
        tie, scale = tags[33922].value, tags[33550].value
    assert NORTH_UP(-0.5, -0.5) == (500_123.25, 5_200_456.75)
    assert NORTH_UP(0, 0) == (500_123.5, 5_200_456.625)
    assert tie == (0.0, 0.0, 0.0, 500_123.25, 5_200_456.75, 0.0)
    assert scale == pytest.approx((0.5, 0.25, 0.0))


def test_rotated_transform_geographic_crs_and_alpha(tmp_path):
    path = tmp_path / "map.tif"
    pixels = bgr_ramp(alpha=True)
    write_geotiff(path, pixels, ROTATED, parse_crs("EPSG:4326"))
    with rasterio.open(path) as src:
        assert_gdal_transform(src, ROTATED)
        assert src.crs.to_epsg() == 4326 and src.crs.is_geographic
        assert src.colorinterp[3] == rasterio.enums.ColorInterp.alpha
        np.testing.assert_array_equal(src.read().transpose(1, 2, 0), pixels[:, :, [2, 1, 0, 3]])
    with tifffile.TiffFile(path) as tif:
        assert tif.pages.first.extrasamples == (2,)  # unassociated alpha
        assert 34264 in tif.pages.first.tags and 33922 not in tif.pages.first.tags
    assert read_georeferencing(path)[0] == ROTATED


@pytest.mark.parametrize("wkt", [without_top_authority(WKT1_UTM),
                                 without_top_authority(WKT2_UTM)], ids=["wkt1", "wkt2"])
def test_crs_without_code_is_written_as_its_wkt(tmp_path, wkt):
    path = tmp_path / "map.tif"
    crs = parse_crs(wkt)
    write_geotiff(path, np.zeros((8, 8), np.uint16), NORTH_UP, crs)
    with rasterio.open(path) as src:
        assert src.crs == CRS.from_epsg(32633)  # GDAL rebuilds the whole CRS from the WKT
    back = read_georeferencing(path)[1]
    assert back.epsg is None and back.wkt == " ".join(wkt.split()) and back.geographic is False


def test_overviews_for_a_large_output_only(tmp_path):
    large, small = tmp_path / "large.tif", tmp_path / "small.tif"
    pixels = np.zeros((3000, 1000), np.uint8)
    pixels[::3] = 200
    write_geotiff(large, pixels, NORTH_UP, None)
    write_geotiff(small, pixels[:2048, :1000], NORTH_UP, None)
    with rasterio.open(large) as src:
        assert src.overviews(1) == [2, 4, 8, 16]  # halved until one 256-px tile
        assert src.profile["compress"] == "deflate"
        overview = src.read(1, out_shape=(375, 125))  # GDAL picks the 8x reduced image
        assert overview.mean() == pytest.approx(pixels.mean(), abs=1.0)
    with rasterio.open(small) as src:
        assert src.overviews(1) == []


@pytest.mark.parametrize("compress", ["lzw", "jpeg", "none"])
def test_other_compressions(tmp_path, compress):
    path = tmp_path / "map.tif"
    pixels = bgr_ramp()
    write_geotiff(path, pixels, NORTH_UP, parse_crs("EPSG:32633"), compress=compress)
    with rasterio.open(path) as src:
        assert src.profile.get("compress") == (None if compress == "none" else compress)
        got = src.read().transpose(1, 2, 0).astype(int)
    error = np.abs(got - pixels[:, :, ::-1])
    if compress == "jpeg":  # lossy: a smooth ramp comes back within a few levels, in RGB
        assert error.mean() < 2 and np.percentile(error, 99) <= 12
    else:
        assert error.max() == 0


def test_write_refusals_leave_no_file(tmp_path):
    path = tmp_path / "map.tif"
    grey = np.zeros((8, 8), np.uint8)
    with pytest.raises(OptionError, match="compress"):
        write_geotiff(path, grey, NORTH_UP, None, compress="zip")
    with pytest.raises(OptionError, match="JPEG"):
        write_geotiff(path, bgr_ramp(alpha=True), NORTH_UP, None, compress="jpeg")
    with pytest.raises(OptionError, match="tile"):
        write_geotiff(path, grey, NORTH_UP, None, tile=100)
    with pytest.raises(OutputError, match="map.png"):
        write_geotiff(tmp_path / "map.png", grey, NORTH_UP, None)
    assert list(tmp_path.iterdir()) == []
    write_geotiff(path, grey, NORTH_UP, None)
    with pytest.raises(OutputError, match="map.tif"):
        write_geotiff(path, grey + 1, NORTH_UP, None)
    assert [p.name for p in tmp_path.iterdir()] == ["map.tif"]
    write_geotiff(path, grey + 1, NORTH_UP, None, overwrite=True)
    with rasterio.open(path) as src:
        assert src.read(1)[0, 0] == 1


# --- reading what GDAL wrote --------------------------------------------------------------


@pytest.mark.parametrize("area_or_point", ["Area", "Point"])
def test_read_a_dem_written_by_gdal(tmp_path, area_or_point):
    path = tmp_path / "dem.tif"
    g = np.random.default_rng(20261217)
    heights = g.integers(-500, 3000, (300, 280)).astype(np.int16)
    heights[:5, :7] = -32768
    gdal_transform = rasterio.Affine(2.0, 0.0, 400_010.0, 0.0, -3.0, 6_000_020.0)
    with rasterio.open(path, "w", driver="GTiff", width=280, height=300, count=1,
                       dtype="int16", crs="EPSG:25832", transform=gdal_transform,
                       nodata=-32768, compress="deflate", tiled=True, blockxsize=256,
                       blockysize=256) as dst:
        dst.update_tags(AREA_OR_POINT=area_or_point)
        dst.write(heights, 1)
    with rasterio.open(path) as src:
        expected = src.transform.to_gdal()
        assert src.tags()["AREA_OR_POINT"] == area_or_point
    with tifffile.TiffFile(path) as tif:
        tie = tif.pages.first.tags[33922].value
    # PixelIsPoint: GDAL puts the tie point on the first pixel's centre, half a step inside
    assert tie[3] == (400_011.0 if area_or_point == "Point" else 400_010.0)
    transform, crs, nodata = read_georeferencing(path)
    np.testing.assert_allclose(transform.to_gdal(), expected, rtol=1e-12, atol=0)
    assert transform(0, 0) == (400_011.0, 6_000_018.5)
    assert crs == Crs(25832, None, False) and nodata == -32768.0


def test_read_plain_tiff_and_malformed_directories(tmp_path):
    plain = tmp_path / "plain.tif"
    tifffile.imwrite(plain, np.zeros((4, 4), np.uint8))
    assert read_georeferencing(plain) == (None, None, None)
    bad = tmp_path / "bad.tif"
    tifffile.imwrite(bad, np.zeros((4, 4), np.uint8),
                     extratags=[(34735, "H", 8, (1, 1, 0, 5, 1024, 0, 1, 1))])
    with pytest.raises(InputError, match="bad.tif.*GeoKeyDirectory"):
        read_georeferencing(bad)
    gcps = tmp_path / "gcps.tif"
    tifffile.imwrite(gcps, np.zeros((4, 4), np.uint8),
                     extratags=[(33922, "d", 12, (0, 0, 0, 1, 2, 0, 3, 3, 0, 4, 5, 0))])
    with pytest.raises(InputError, match="gcps.tif.*tie point"):
        read_georeferencing(gcps)
    with pytest.raises(InputError, match="none.tif"):
        read_georeferencing(tmp_path / "none.tif")
    not_tiff = tmp_path / "text.tif"
    not_tiff.write_text("hello", encoding="utf-8")
    with pytest.raises(InputError, match="text.tif"):
        read_georeferencing(not_tiff)


# --- PAM sidecars -----------------------------------------------------------------------


@pytest.mark.parametrize("crs_text", ["EPSG:32633", without_top_authority(WKT1_UTM)],
                         ids=["epsg", "wkt"])
def test_png_with_world_file_and_aux_xml(tmp_path, crs_text):
    import cv2

    path = tmp_path / "map.png"
    pixels = bgr_ramp()
    assert cv2.imwrite(str(path), pixels)
    write_world_file(path, NORTH_UP)
    (tmp_path / "map.png.aux.xml").write_text(aux_xml(parse_crs(crs_text)), encoding="utf-8")
    with rasterio.open(path) as src:
        assert src.crs == CRS.from_epsg(32633)
        assert_gdal_transform(src, NORTH_UP)
        np.testing.assert_array_equal(src.read(1), pixels[:, :, 2])  # band 1 is red


def test_aux_xml_escapes_the_wkt():
    text = aux_xml(Crs(None, 'LOCAL_CS["a & <b>"]', None))
    assert "a &amp; &lt;b&gt;" in text and text.startswith("<PAMDataset>")
    with pytest.raises(InputError):
        aux_xml(Crs(None, None, None))


def test_lzw_and_jpeg_without_imagecodecs_say_what_to_install(tmp_path, monkeypatch):
    monkeypatch.setattr(geotiff, "_has_imagecodecs", lambda: False)
    for compress in ("lzw", "jpeg"):
        with pytest.raises(OptionError, match="imagecodecs"):
            write_geotiff(tmp_path / "map.tif", bgr_ramp(), NORTH_UP, None, compress=compress)
    assert list(tmp_path.iterdir()) == []


def test_a_dem_with_nodata_round_trip_and_projected_code_outside_the_table(tmp_path):
    path = tmp_path / "dem.tif"
    heights = np.arange(2100 * 40, dtype=np.int16).reshape(40, 2100) % 3000
    heights[:, 1::2] = -32768  # every other post missing: an averaged overview would mix them
    write_geotiff(path, heights, NORTH_UP, parse_crs("EPSG:3857"), nodata=-32768)
    with rasterio.open(path) as src:
        assert src.crs.to_epsg() == 3857 and src.nodata == -32768 and src.dtypes == ("int16",)
        np.testing.assert_array_equal(src.read(1), heights)
        assert src.overviews(1) == [2, 4, 8, 16]
        reduced = src.read(1, out_shape=(20, 1050))
    assert np.isin(reduced, heights[:, ::2]).all()  # posts picked, never averaged with -32768
    transform, crs, nodata = read_georeferencing(path)
    assert transform == NORTH_UP and crs == Crs(3857, None, False) and nodata == -32768.0
