"""Cloud-optimised GeoTIFF (COG), written through GDAL's COG driver (rasterio: the ``geo``
extra); :mod:`rectify.image.geotiff` writes plain GeoTIFFs without GDAL.

Conventions
-----------
- Pixels are OpenCV's: ``(H, W)`` grey, ``(H, W, 3)`` BGR, ``(H, W, 4)`` BGRA; uint8,
  uint16 or float32. The file holds RGB(A) bands, the fourth with the colour
  interpretation *alpha*, which GDAL (and QGIS) take as the image's mask.
- Our :class:`~rectify.georef.GeoTransform` maps pixel **centres** at integers; GDAL's
  geotransform (:meth:`~rectify.georef.GeoTransform.to_gdal`) pixel **corners**.
- The CRS goes in as its EPSG code when known, else as its WKT (GDAL writes what GeoKeys
  can hold). GDAL's own ``.aux.xml`` is switched off; a CRS without an EPSG code gets
  :func:`rectify.georef.aux_xml` beside the file when this module owns the output set.
- Overviews are what the COG driver makes (``OVERVIEWS=AUTO``: halving while the image is
  larger than one 512-pixel tile) with AVERAGE resampling: each overview pixel is the mean
  of the pixels it covers, the area average that :mod:`.geotiff` uses too, without the
  ringing of the driver's default CUBIC. GDAL leaves no-data pixels and pixels of alpha 0
  out of the mean, colour and alpha alike (half transparent, half opaque averages to
  opaque: no fringe of the colour under transparency); other alpha values are averaged as
  they are, colours not weighted by alpha (where :mod:`.geotiff` premultiplies).

References: GDAL's COG driver (https://gdal.org/drivers/raster/cog.html) and its
``frmts/gtiff/cogdriver.cpp``, which puts its temporary overview file beside the output
unless ``CPL_TMPDIR`` is set; the COG layout is checked by rio-cogeo's ``cog_validate``.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
import warnings
from pathlib import Path

import numpy as np

from rectify.errors import InputError, OptionError, OutputError
from rectify.files import OutputSet, write_error
from rectify.georef import Crs, GeoTransform, aux_xml, aux_xml_path
from rectify.image.geotiff import check_compression, check_pixels, check_placement

__all__ = ["write_cog", "rasterio_module", "OVERVIEW_RESAMPLING", "BLOCK_SIZE"]

#: How the COG driver computes overviews (module notes).
OVERVIEW_RESAMPLING = "AVERAGE"
#: The tile size, the COG driver's default.
BLOCK_SIZE = 512

_DTYPES = tuple(np.dtype(t) for t in (np.uint8, np.uint16, np.float32))
_INSTALL = "pip install 'rectify[geo]'"


def rasterio_module():
    """The rasterio module, or ``OptionError`` naming the extra that installs it."""
    try:
        import rasterio
        import rasterio.errors  # noqa: F401
    except ImportError:
        raise OptionError(("cog",), f"a cloud-optimised GeoTIFF needs rasterio: "
                                    f"{_INSTALL}") from None
    return rasterio


def _check_options(pixels: np.ndarray, compress: str, quality, nodata) -> None:
    check_compression(pixels, compress)
    if quality is not None:
        if compress != "jpeg":
            raise OptionError(("quality",), f"applies to jpeg compression only, not {compress}")
        if isinstance(quality, bool) or not isinstance(quality, (int, np.integer)) \
                or not 1 <= quality <= 100:
            raise OptionError(("quality",), f"expected an integer 1 to 100, got {quality!r}")
    if nodata is not None:
        _check_nodata(nodata, pixels.dtype)


def _check_nodata(nodata, dtype: np.dtype) -> None:
    try:
        value = float(nodata)
    except (TypeError, ValueError):
        raise OptionError(("nodata",), f"expected a number or nan, got {nodata!r}") from None
    if math.isinf(value):
        raise OptionError(("nodata",), f"expected a number or nan, got {nodata!r}")
    if dtype.kind == "u":
        info = np.iinfo(dtype)
        if math.isnan(value) or value != int(value) or not info.min <= value <= info.max:
            raise OptionError(("nodata",), f"{nodata!r} is no {dtype} value (an integer "
                                           f"{info.min} to {info.max})")
    elif not math.isnan(value) and abs(value) > np.finfo(np.float32).max:
        raise OptionError(("nodata",), f"{nodata!r} does not fit float32")


def _rasterio_crs(rasterio, crs: Crs | None):
    """rasterio's CRS from the EPSG code if known, else the WKT; ``OptionError`` if PROJ
    cannot read it."""
    if crs is None:
        return None
    from rasterio.crs import CRS
    try:
        with rasterio.Env():  # its error handler: PROJ's complaints raise, never print
            return _crs_of(CRS, crs)
    except (rasterio.errors.CRSError, ValueError) as exc:
        raise OptionError(("crs",), f"GDAL cannot use {crs}: {exc}") from None


def _crs_of(CRS, crs: Crs):
    if crs.epsg is not None:
        return CRS.from_epsg(crs.epsg)
    if crs.wkt is not None:
        return CRS.from_wkt(crs.wkt)
    raise InputError("CRS: neither an EPSG code nor a WKT")


def _profile(rasterio, path: Path, pixels: np.ndarray, transform: GeoTransform | None,
             crs: Crs | None, compress: str, quality: int | None,
             nodata: float | None) -> dict:
    """``rasterio.open`` keywords: the grid and the COG driver's creation options."""
    check_placement(path, transform, crs)
    threads = str(min(os.cpu_count() or 1, 8))
    profile = dict(driver="COG", width=pixels.shape[1], height=pixels.shape[0],
                   count=1 if pixels.ndim == 2 else pixels.shape[2], dtype=pixels.dtype.name,
                   crs=_rasterio_crs(rasterio, crs), compress=compress.upper(),
                   blocksize=BLOCK_SIZE, overviews="AUTO",
                   overview_resampling=OVERVIEW_RESAMPLING, num_threads=threads,
                   bigtiff="IF_SAFER")
    if transform is not None:
        profile["transform"] = rasterio.Affine.from_gdal(*transform.to_gdal())
    if nodata is not None:
        profile["nodata"] = float(nodata)
    if compress == "jpeg":
        profile["quality"] = 95 if quality is None else int(quality)
    return profile


def _bands(pixels: np.ndarray) -> tuple[list[np.ndarray], list[str]]:
    """The file's bands (views, RGB(A) order) and their colour interpretations."""
    if pixels.ndim == 2:
        return [pixels], ["gray"]
    order = [2, 1, 0, 3][:pixels.shape[2]]  # from B, G, R(, A)
    return [pixels[:, :, k] for k in order], ["red", "green", "blue", "alpha"][:len(order)]


def write_cog(path: str | os.PathLike, pixels: np.ndarray, transform: GeoTransform | None,
              crs: Crs | None, *, compress: str = "deflate", nodata: float | None = None,
              overwrite: bool = False, outputs: OutputSet | None = None,
              quality: int | None = None) -> Path:
    """Write a cloud-optimised GeoTIFF atomically, or into ``outputs`` (its ``overwrite``
    applies); returns ``path``.

    ``transform`` maps pixel centres (module notes; None with ``crs`` None: no
    georeferencing); ``crs`` as an EPSG code or a WKT; ``nodata`` as GDAL's no-data value;
    ``compress`` deflate, lzw, jpeg (8-bit grey or RGB, at ``quality``, default 95) or none;
    512-pixel tiles and the driver's overviews (:data:`OVERVIEW_RESAMPLING`). Without
    ``outputs``, a CRS without an EPSG code is also written to ``PATH.aux.xml`` (and a stale
    one removed with ``overwrite``); with ``outputs``, that sidecar is the caller's.

    ``OptionError`` without rasterio (naming the ``geo`` extra) and for bad options,
    ``OutputError`` naming the file when it cannot be written; nothing is left behind.
    """
    rasterio = rasterio_module()
    path = Path(path)
    pixels = np.asarray(pixels)
    check_pixels(path, pixels, _DTYPES, "a cloud-optimised GeoTIFF")
    _check_options(pixels, compress, quality, nodata)
    profile = _profile(rasterio, path, pixels, transform, crs, compress, quality, nodata)
    bands, names = _bands(pixels)
    with OutputSet(overwrite) if outputs is None else contextlib.nullcontext(outputs) as into:
        if outputs is None:
            _sidecar(path, crs, into)
        tmp = into.new(path)
        _create_copy(rasterio, tmp, path, bands, names, profile)
    return path


def _sidecar(path: Path, crs: Crs | None, into: OutputSet) -> None:
    """``PATH.aux.xml`` for a CRS without EPSG code; else refuse or remove an old one, which
    GDAL would read as this file's georeferencing."""
    aux = aux_xml_path(path)
    if crs is not None and crs.epsg is None:
        into.write_text(aux, aux_xml(crs))
    elif os.path.lexists(aux):
        if not into.overwrite:
            raise OutputError(f"{aux}: exists already and GDAL would read it as {path}'s "
                              "georeferencing (use --overwrite to remove it)")
        into.remove(aux)


def _create_copy(rasterio, tmp: Path, path: Path, bands: list[np.ndarray],
                 names: list[str], profile: dict) -> None:
    """Write ``tmp``: rasterio fills an in-memory dataset, and on closing it the COG driver
    copies it (GDAL's CreateCopy), with its temporary overview file in a private folder."""
    from rasterio.enums import ColorInterp

    with tempfile.TemporaryDirectory(prefix="rectify-cog-") as scratch:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
                with rasterio.Env(CPL_TMPDIR=scratch, GDAL_PAM_ENABLED="NO",
                                  GDAL_NUM_THREADS=profile["num_threads"]):
                    with rasterio.open(tmp, "w", **profile) as dst:
                        for index, band in enumerate(bands, 1):  # one copy at a time
                            dst.write(np.ascontiguousarray(band), index)
                        dst.colorinterp = [ColorInterp[name] for name in names]
        except rasterio.errors.DriverRegistrationError:
            raise OptionError(("cog",), f"GDAL {rasterio.__gdal_version__} has no COG driver "
                                        "(GDAL 3.1 and later have one): pip install --upgrade "
                                        "rasterio") from None
        except OSError as exc:
            if isinstance(exc, rasterio.errors.RasterioError):
                raise _gdal_error(tmp, path, exc) from None
            raise write_error(path, exc) from None
        except Exception as exc:  # GDAL's errors (CPLE_*) have no public base class
            if type(exc).__module__.startswith("rasterio"):
                raise _gdal_error(tmp, path, exc) from None
            raise


def _gdal_error(tmp: Path, path: Path, exc: Exception) -> OutputError:
    text = " ".join(str(exc).split()).replace(str(tmp), str(path)) or type(exc).__name__
    return OutputError(f"{path}: GDAL could not write the cloud-optimised GeoTIFF: {text}")
