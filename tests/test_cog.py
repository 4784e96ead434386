"""Tests of the cloud-optimised GeoTIFF writer (rectify.image.cog), checked by rio-cogeo's
validator and read back with rasterio (GDAL) as the independent reference."""

import os
import sys
import tempfile

import numpy as np
import pytest
import rasterio  # the test extra installs it and rio-cogeo: never skipped
from rasterio.crs import CRS
from rasterio.enums import ColorInterp, MaskFlags
from rio_cogeo.cogeo import cog_validate

from rectify.errors import OptionError, OutputError
from rectify.files import OutputSet
from rectify.georef import Crs, GeoTransform, parse_crs
from rectify.image.cog import write_cog

# unequal pixel sizes and a corner off the half-pixel grid: x/y or centre/corner swaps show
NORTH_UP = GeoTransform.from_grid(500_123.25, 5_200_456.75, 0.5, 0.25)
ROTATED = GeoTransform(0.5, 0.1, 1000.0, 0.05, -0.4, 2000.0)
UTM33 = parse_crs("EPSG:32633")
# a Transverse Mercator on its own ellipsoid: no EPSG code, GeoKeys hold it
CUSTOM_TM = ('PROJCS["custom TM",GEOGCS["GCS_custom",DATUM["D_custom",SPHEROID["custom",'
             '6378000,300]],PRIMEM["Greenwich",0],UNIT["Degree",0.0174532925199433]],'
             'PROJECTION["Transverse_Mercator"],PARAMETER["False_Easting",12345],'
             'PARAMETER["False_Northing",0],PARAMETER["Central_Meridian",13.5],'
             'PARAMETER["Scale_Factor",0.9999],PARAMETER["Latitude_Of_Origin",0],'
             'UNIT["Meter",1]]')


def bgr_ramp(height=200, width=300, channels=3):
    """B ramps along x, G along y, R constant, A a third ramp: each channel distinct."""
    yy, xx = np.mgrid[0:height, 0:width]
    planes = [xx * 255 // width, yy * 255 // height, np.full_like(xx, 60),
              255 - (xx + yy) * 255 // (width + height)]
    return np.dstack(planes[:channels]).astype(np.uint8)


def rgb_bands(pixels):
    """The bands a reader should find: OpenCV's BGR(A) as R, G, B(, A), band first."""
    order = [2, 1, 0, 3][:pixels.shape[2]]
    return np.moveaxis(pixels[:, :, order], -1, 0)


def folder_names(folder):
    return sorted(os.listdir(folder))


@pytest.fixture
def scratch(tmp_path, monkeypatch):
    """A private system temporary folder: where GDAL's temporary overview file goes."""
    folder = tmp_path / "system-tmp"
    folder.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(folder))
    return folder


IMAGES = {
    "rgb": lambda: bgr_ramp(),
    "grey": lambda: bgr_ramp()[:, :, 0].copy(),
    "bgra": lambda: bgr_ramp(channels=4),
    "large": lambda: bgr_ramp(300, 2100),  # beyond 2048 px: overviews
}


@pytest.mark.parametrize("kind", sorted(IMAGES))
def test_valid_cog_read_back_exactly(kind, tmp_path, scratch):
    pixels = IMAGES[kind]()
    out = write_cog(tmp_path / "map.tif", pixels, NORTH_UP, UTM33)
    assert out == tmp_path / "map.tif"
    assert cog_validate(str(out)) == (True, [], [])
    # the driver's temporary overview file went to the private folder, and is gone
    assert folder_names(tmp_path) == ["map.tif", "system-tmp"]
    assert folder_names(scratch) == []
    with rasterio.open(out) as src:
        assert src.crs.to_epsg() == 32633
        np.testing.assert_allclose(src.transform.to_gdal(), NORTH_UP.to_gdal(), rtol=1e-12,
                                   atol=0)
        expected = pixels[None] if pixels.ndim == 2 else rgb_bands(pixels)
        np.testing.assert_array_equal(src.read(), expected)
        assert src.block_shapes[0] == (512, 512)
        overviews = src.overviews(1)
        if kind == "large":
            assert overviews == [2, 4, 8]
        if kind == "bgra":
            assert src.colorinterp == (ColorInterp.red, ColorInterp.green, ColorInterp.blue,
                                       ColorInterp.alpha)
            assert src.mask_flag_enums[0] == [MaskFlags.per_dataset, MaskFlags.alpha]
        if kind == "rgb":
            assert src.colorinterp == (ColorInterp.red, ColorInterp.green, ColorInterp.blue)


def test_overviews_are_area_averages(tmp_path):
    """AVERAGE resampling: an overview pixel is the mean of the 2 x 2 block it covers."""
    rng = np.random.default_rng(3)
    pixels = rng.integers(0, 256, (600, 2100), dtype=np.uint16)
    out = write_cog(tmp_path / "g.tif", pixels, NORTH_UP, UTM33)
    with rasterio.open(out) as src, rasterio.open(out, overview_level=0) as half:
        assert src.overviews(1)[0] == 2
        level = half.read(1)
    mean = pixels.reshape(300, 2, 1050, 2).astype(np.float64).mean(axis=(1, 3))
    assert level.shape == mean.shape
    assert np.abs(level - mean).max() <= 0.5 + 1e-9


def test_transparent_pixels_stay_out_of_overviews(tmp_path):
    """Left half transparent white, right half opaque black, the edge inside a 2 x 2 block:
    the overview keeps that block black and opaque (no white fringe)."""
    pixels = np.zeros((600, 800, 4), np.uint8)
    pixels[:, :401, :3] = 255
    pixels[:, 401:, 3] = 255
    out = write_cog(tmp_path / "a.tif", pixels, NORTH_UP, UTM33)
    with rasterio.open(out, overview_level=0) as half:
        level = half.read()
    assert level.shape == (4, 300, 400)
    assert tuple(level[:, 0, 200]) == (0, 0, 0, 255)
    assert level[3, :, :200].max() == 0 and level[3, :, 201:].min() == 255


def test_known_map_point_lands_on_its_pixel(tmp_path):
    """Pixel (col 37, row 81) is marked; its centre's map coordinates, looked up by GDAL,
    fall on its centre (to 0.01 px) and read back the mark."""
    pixels = bgr_ramp()
    pixels[81, 37] = (1, 2, 250)
    for transform in (NORTH_UP, ROTATED):
        out = write_cog(tmp_path / "m.tif", pixels, transform, UTM33, overwrite=True)
        x, y = transform(37, 81)
        with rasterio.open(out) as src:
            col, row = ~src.transform @ (x, y)  # GDAL: corner-based raster coordinates
            assert abs(col - 37.5) < 0.01 and abs(row - 81.5) < 0.01
            assert src.index(x, y) == (81, 37)
            assert tuple(src.read()[:, 81, 37]) == (250, 2, 1)
            np.testing.assert_allclose(src.transform.to_gdal(), transform.to_gdal(),
                                       rtol=1e-12, atol=0)


def test_crs_without_code_and_geographic(tmp_path):
    # WKT without an EPSG code: GDAL writes it as GeoKeys; standalone, the .aux.xml as well
    crs = parse_crs(CUSTOM_TM)
    assert crs.epsg is None
    out = write_cog(tmp_path / "tm.tif", bgr_ramp(), NORTH_UP, crs)
    assert folder_names(tmp_path) == ["tm.tif", "tm.tif.aux.xml"]
    with rasterio.Env(GDAL_PAM_ENABLED="NO"):  # the file alone
        with rasterio.open(out) as src:
            assert src.crs == CRS.from_wkt(CUSTOM_TM)
            assert src.crs.to_epsg() is None
    # one GeoKeys cannot hold: the sidecar carries it
    equal_earth = CRS.from_proj4("+proj=eqearth +datum=WGS84").to_wkt()
    out = write_cog(tmp_path / "ee.tif", bgr_ramp(), NORTH_UP, Crs(None, equal_earth, False))
    with rasterio.open(out) as src:
        assert src.crs == CRS.from_wkt(equal_earth)
    # GDAL's own sidecar for it is switched off: no stray temporary .aux.xml
    assert folder_names(tmp_path) == ["ee.tif", "ee.tif.aux.xml", "tm.tif", "tm.tif.aux.xml"]
    # into a caller's set: the sidecar is the caller's
    with OutputSet() as into:
        write_cog(tmp_path / "set.tif", bgr_ramp(), NORTH_UP, crs, outputs=into)
    assert not (tmp_path / "set.tif.aux.xml").exists()
    lonlat = GeoTransform.from_grid(10.25, 47.5, 1e-4, 2e-4)
    out = write_cog(tmp_path / "ll.tif", bgr_ramp(), lonlat, parse_crs("EPSG:4326"))
    with rasterio.open(out) as src:
        assert src.crs.to_epsg() == 4326 and src.crs.is_geographic
        np.testing.assert_allclose(src.transform.to_gdal(), lonlat.to_gdal(), rtol=1e-12)


def test_overwrite_removes_a_stale_sidecar(tmp_path):
    out = write_cog(tmp_path / "tm.tif", bgr_ramp(), NORTH_UP, parse_crs(CUSTOM_TM))
    write_cog(out, bgr_ramp(), NORTH_UP, UTM33, overwrite=True)
    assert folder_names(tmp_path) == ["tm.tif"]
    with rasterio.open(out) as src:
        assert src.crs.to_epsg() == 32633
    (tmp_path / "new.tif.aux.xml").write_text("<PAMDataset/>")
    with pytest.raises(OutputError, match=r"new\.tif\.aux\.xml: exists already"):
        write_cog(tmp_path / "new.tif", bgr_ramp(), NORTH_UP, UTM33)
    assert not (tmp_path / "new.tif").exists()


def test_types_nodata_compressions(tmp_path):
    rng = np.random.default_rng(1)
    wide = (rng.random((120, 160)) * 60000).astype(np.uint16)
    heights = rng.normal(300.0, 50.0, (120, 160)).astype(np.float32)
    heights[5:9, 7:20] = np.nan
    cases = [("u16.tif", wide, dict(nodata=0, compress="lzw"), 0.0),
             ("f32.tif", heights, dict(nodata=float("nan"), compress="none"), None),
             ("bgra.tif", bgr_ramp(120, 160, 4), dict(compress="none"), None)]
    for name, pixels, options, nodata in cases:
        out = write_cog(tmp_path / name, pixels, NORTH_UP, UTM33, **options)
        assert cog_validate(str(out)) == (True, [], []), name
        with rasterio.open(out) as src:
            data = src.read()
            assert src.dtypes[0] == pixels.dtype.name
            if nodata is not None:
                assert src.nodata == nodata
            if pixels.dtype == np.float32:
                assert np.isnan(src.nodata)
            expected = pixels[None] if pixels.ndim == 2 else rgb_bands(pixels)
            np.testing.assert_array_equal(data, expected)
    photo = bgr_ramp(240, 320)
    out = write_cog(tmp_path / "j.tif", photo, NORTH_UP, UTM33, compress="jpeg", quality=90)
    assert cog_validate(str(out)) == (True, [], [])
    with rasterio.open(out) as src:
        assert src.compression.name == "jpeg"
        error = np.abs(src.read().astype(int) - rgb_bands(photo).astype(int))
    assert error.mean() < 2.0 and error.max() < 40  # lossy, but no channel swapped


@pytest.mark.filterwarnings("ignore::rasterio.errors.NotGeoreferencedWarning")
def test_no_georeferencing(tmp_path):
    out = write_cog(tmp_path / "plain.tif", bgr_ramp(), None, None)
    assert cog_validate(str(out)) == (True, [], [])
    with rasterio.open(out) as src:
        assert src.crs is None and src.transform.is_identity


BAD = [
    (dict(compress="zstd"), OptionError, r"compress: expected one of deflate, lzw, jpeg, none"),
    (dict(compress="jpeg", channels=4), OptionError, r"compress: JPEG holds 8-bit"),
    (dict(quality=80), OptionError, r"quality: applies to jpeg"),
    (dict(compress="jpeg", quality=0), OptionError, r"quality: expected an integer 1 to 100"),
    (dict(nodata=300), OptionError, r"nodata: 300 is no uint8 value"),
    (dict(nodata="none"), OptionError, r"nodata: expected a number"),
    (dict(dtype=np.int16), OutputError, r"map\.tif: cannot write int16"),
    (dict(name="map.png"), OutputError, r"map\.png: a cloud-optimised GeoTIFF is named"),
    (dict(crs=Crs(None, 'PROJCS["x",GEOGCS["y"],PROJECTION["nonsense"]]', False)),
     OptionError, r"crs: GDAL cannot use PROJCS"),
    (dict(transform=GeoTransform(1.0, 2.0, 0.0, 0.5, 1.0, 0.0)), OutputError,
     r"map\.tif: the transform .* collapses"),
]


@pytest.mark.parametrize("case, error, message", BAD, ids=lambda v: str(v)[:24])
def test_bad_options_write_nothing(case, error, message, tmp_path, capfd):
    case = dict(case)
    pixels = bgr_ramp(channels=case.pop("channels", 3)).astype(case.pop("dtype", np.uint8))
    name = case.pop("name", "map.tif")
    args = dict(transform=case.pop("transform", NORTH_UP), crs=case.pop("crs", UTM33))
    with pytest.raises(error, match=message):
        write_cog(tmp_path / name, pixels, args["transform"], args["crs"], **case)
    assert folder_names(tmp_path) == []
    assert capfd.readouterr().err == ""  # GDAL and PROJ print nothing


def test_existing_file_kept_without_overwrite(tmp_path):
    (tmp_path / "map.tif").write_bytes(b"old")
    with pytest.raises(OutputError, match=r"map\.tif: exists already"):
        write_cog(tmp_path / "map.tif", bgr_ramp(), NORTH_UP, UTM33)
    assert (tmp_path / "map.tif").read_bytes() == b"old"
    assert folder_names(tmp_path) == ["map.tif"]


class _Sabotaged(OutputSet):
    """An output set whose temporary file is swapped for a folder, which GDAL cannot
    create a file over (even as root)."""

    def new(self, path):
        tmp = super().new(path)
        os.unlink(tmp)
        os.mkdir(tmp)
        self.folder = tmp
        return tmp

    def abort(self):
        os.rmdir(self.folder)
        super().abort()


def test_gdal_failure_is_an_output_error_leaving_nothing(tmp_path, scratch):
    target = tmp_path / "map.tif"
    with pytest.raises(OutputError) as caught, _Sabotaged() as into:
        write_cog(target, bgr_ramp(300, 2100), NORTH_UP, UTM33, outputs=into)
    text = str(caught.value)
    assert text.startswith(f"{target}: GDAL could not write the cloud-optimised GeoTIFF")
    assert ".rectify-tmp" not in text  # the temporary name is not shown
    assert folder_names(tmp_path) == ["system-tmp"]
    assert folder_names(scratch) == []


def test_driver_temporary_file_goes_to_the_private_folder(tmp_path, monkeypatch):
    """The COG driver writes its overviews to a temporary file first, beside the output
    unless told otherwise (a killed run would leave it there): pointed at a private folder
    that is missing, the write fails, which shows that the file goes there."""
    import contextlib

    from rectify.image import cog

    monkeypatch.setattr(cog.tempfile, "TemporaryDirectory",
                        lambda **_: contextlib.nullcontext(str(tmp_path / "missing")))
    with pytest.raises(OutputError, match=r"map\.tif: GDAL could not write"):
        write_cog(tmp_path / "map.tif", bgr_ramp(300, 2100), NORTH_UP, UTM33)
    assert folder_names(tmp_path) == []


def test_without_rasterio_names_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "rasterio", None)
    with pytest.raises(OptionError, match=r"needs rasterio: pip install 'rectify\[geo\]'") \
            as caught:
        write_cog(tmp_path / "map.tif", bgr_ramp(), NORTH_UP, UTM33)
    assert caught.value.names == ("cog",)
    assert folder_names(tmp_path) == []


def test_gdal_without_the_cog_driver(tmp_path, monkeypatch):
    def no_driver(*args, **kwargs):
        raise rasterio.errors.DriverRegistrationError("unrecognized driver: COG")

    monkeypatch.setattr(rasterio, "open", no_driver)
    with pytest.raises(OptionError, match=r"cog: GDAL .* has no COG driver"):
        write_cog(tmp_path / "map.tif", bgr_ramp(), NORTH_UP, UTM33)
    assert folder_names(tmp_path) == []
