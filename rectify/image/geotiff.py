"""GeoTIFF: georeferenced, tiled, compressed TIFF written and read with tifffile.

Conventions
-----------
- Pixels are OpenCV's: ``(H, W)`` grey, ``(H, W, 3)`` BGR, ``(H, W, 4)`` BGRA. The file
  holds RGB(A), as TIFF readers expect; alpha is an unassociated extra sample (2).
- Our :class:`~rectify.georef.GeoTransform` maps pixel **centres** at integers. A GeoTIFF
  marked PixelIsArea (what we write) refers raster coordinates to pixel **corners**: its
  tie point ``(0, 0)`` is the upper-left corner of pixel ``(0, 0)``, our ``(-0.5, -0.5)``.
  PixelIsPoint puts raster ``(0, 0)`` on that pixel's centre, our ``(0, 0)``.
- Overviews are reduced images (NewSubfileType 1) following the full one in the main IFD
  chain, halving each time, as GDAL writes and reads them.

References: the OGC GeoTIFF standard 1.1 (OGC 19-008r4), sections 7.4 (raster space), 7.5
(GeoKey directory); GDAL's GTiff driver for ``GDAL_NODATA`` (tag 42113) and the ESRI PE
citation it reads a WKT from.
"""

from __future__ import annotations

import contextlib
import math
import os
from pathlib import Path

import cv2
import numpy as np
import tifffile

from rectify.errors import InputError, OptionError, OutputError
from rectify.files import OutputSet, check_regular_file, write_error
from rectify.georef import Crs, GeoTransform, parse_crs
from rectify.image.alpha import premultiply, unpremultiply
from rectify.image.formats import TIFF_COMPRESSIONS as COMPRESSIONS
from rectify.image.formats import check_tiff_compression

__all__ = ["COMPRESSIONS", "geokey_directory", "transform_tags", "write_geotiff",
           "read_georeferencing", "check_pixels", "check_compression", "check_placement"]

#: Overviews are written when the larger side exceeds this, down to one tile.
OVERVIEW_THRESHOLD = 2048

# TIFF tags (GeoTIFF 1.1 and GDAL)
MODEL_PIXEL_SCALE, MODEL_TIEPOINT, MODEL_TRANSFORMATION = 33550, 33922, 34264
GEO_KEY_DIRECTORY, GEO_DOUBLE_PARAMS, GEO_ASCII_PARAMS, GDAL_NODATA = 34735, 34736, 34737, 42113
# GeoKeys and their values
GT_MODEL_TYPE, GT_RASTER_TYPE, GT_CITATION, GEOG_CITATION = 1024, 1025, 1026, 2049
GEOGRAPHIC_TYPE, PROJECTED_CS_TYPE, PCS_CITATION = 2048, 3072, 3073
MODEL_PROJECTED, MODEL_GEOGRAPHIC = 1, 2
PIXEL_IS_AREA, PIXEL_IS_POINT = 1, 2
USER_DEFINED = 32767
ESRI_PE = "ESRI PE String = "

_TIFF_DTYPES = tuple(np.dtype(t) for t in (np.uint8, np.uint16, np.int16, np.int32,
                                           np.float32, np.float64))


def geokey_directory(crs: Crs | None) -> tuple[list[int], str | None]:
    """The GeoKeyDirectoryTag's shorts and the GeoAsciiParamsTag's text (or None).

    With an EPSG code: GTModelType 2 for a geographic CRS, else 1 (a code not known to be
    geographic is taken as projected, what maps are drawn in), GTRasterType 1
    (PixelIsArea), and the code in GeographicType (2048) or ProjectedCSType (3072). Without
    one: GTModelType user-defined (32767) and the WKT in PCSCitation (3073) as ``ESRI PE
    String = WKT``, which GDAL reads as the whole CRS for a user-defined model type
    (frmts/gtiff/gt_wkt_srs.cpp). Without a CRS: no directory, ``([], None)``.
    """
    keys: list[tuple[int, int, int, int]] = []  # id, location, count, value or offset
    ascii_params = None
    if crs is None:
        return [], None
    keys.append((GT_RASTER_TYPE, 0, 1, PIXEL_IS_AREA))
    if crs.epsg is not None and crs.epsg < USER_DEFINED:
        geographic = bool(crs.geographic)
        keys.append((GT_MODEL_TYPE, 0, 1, MODEL_GEOGRAPHIC if geographic else MODEL_PROJECTED))
        keys.append((GEOGRAPHIC_TYPE if geographic else PROJECTED_CS_TYPE, 0, 1, crs.epsg))
    elif crs.wkt is not None:
        # '|' ends an ASCII parameter; a WKT holds none outside its quoted names
        ascii_params = ESRI_PE + " ".join(crs.wkt.split()).replace("|", "/") + "|"
        keys.append((GT_MODEL_TYPE, 0, 1, USER_DEFINED))
        keys.append((PCS_CITATION, GEO_ASCII_PARAMS, len(ascii_params.encode()), 0))
    else:
        raise InputError(f"GeoTIFF: EPSG code {crs.epsg} does not fit a GeoKey (below "
                         f"{USER_DEFINED}) and no WKT is known")
    keys.sort()
    directory = [1, 1, 0, len(keys)]
    for key in keys:
        directory.extend(key)
    return directory, ascii_params


def transform_tags(transform: GeoTransform) -> list[tuple[int, str, int, tuple]]:
    """tifffile's ``extratags`` placing a grid: ModelPixelScale and ModelTiepoint for a
    north-up transform, ModelTransformation otherwise, both in PixelIsArea raster space."""
    c0, a, b, f0, d, e = transform.to_gdal()  # the corner of pixel (0, 0) and the steps
    if transform.is_north_up:
        return [(MODEL_PIXEL_SCALE, "d", 3, (a, -e, 0.0)),
                (MODEL_TIEPOINT, "d", 6, (0.0, 0.0, 0.0, c0, f0, 0.0))]
    matrix = (a, b, 0.0, c0, d, e, 0.0, f0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    return [(MODEL_TRANSFORMATION, "d", 16, matrix)]


def check_pixels(path: Path, pixels: np.ndarray, dtypes, kind: str) -> None:
    """``OutputError`` unless ``pixels`` are grey, BGR or BGRA of one of ``dtypes`` and
    ``path`` a ``.tif``; ``kind`` names the file type in the message."""
    if not (pixels.ndim == 2 or (pixels.ndim == 3 and pixels.shape[2] in (3, 4))):
        raise OutputError(f"{path}: cannot write an array of shape {pixels.shape}: expected "
                          "(H, W), (H, W, 3) or (H, W, 4)")
    if pixels.dtype not in dtypes or pixels.size == 0:
        names = ", ".join(np.dtype(d).name for d in dtypes)
        raise OutputError(f"{path}: cannot write {pixels.dtype} pixels of shape "
                          f"{pixels.shape} as {kind}: expected {names}")
    if path.suffix.lower() not in (".tif", ".tiff"):
        raise OutputError(f"{path}: {kind} is named .tif or .tiff")


def check_compression(pixels: np.ndarray, compress: str) -> None:
    """``OptionError`` for a compression these pixels cannot be written with
    (:func:`~rectify.image.formats.check_tiff_compression`)."""
    check_tiff_compression(compress, pixels.dtype, 1 if pixels.ndim == 2 else pixels.shape[2])


def check_placement(path: Path, transform: GeoTransform | None, crs: Crs | None) -> None:
    """Refuse a CRS without a transform, and a transform that collapses the grid."""
    if transform is None and crs is not None:
        raise InputError(f"{path}: a CRS needs a transform to place the pixels")
    if transform is not None and not isinstance(transform, GeoTransform):
        raise InputError(f"{path}: expected a GeoTransform, got {transform!r}")
    if transform is not None and transform.determinant == 0.0:
        raise OutputError(f"{path}: the transform {transform} collapses the pixel grid")


def _check_options(path: Path, pixels: np.ndarray, compress: str, tile: int,
                   nodata: float | None) -> None:
    check_pixels(path, pixels, _TIFF_DTYPES, "a GeoTIFF")
    check_compression(pixels, compress)
    if compress in ("lzw", "jpeg") and not _has_imagecodecs():
        raise OptionError(("compress",), f"{compress} needs the imagecodecs package: pip "
                                         "install 'rectify[geo]' (deflate needs nothing more)")
    if isinstance(tile, bool) or not isinstance(tile, int) or tile < 16 or tile % 16:
        raise OptionError(("tile",), f"expected a multiple of 16 pixels, got {tile!r}")
    if nodata is not None:
        try:
            value = float(nodata)
        except (TypeError, ValueError):
            value = None
        if value is None or math.isinf(value):
            raise OptionError(("nodata",), f"expected a number or nan, got {nodata!r}")


def _has_imagecodecs() -> bool:
    try:
        import imagecodecs  # noqa: F401
    except ImportError:
        return False
    return True


def _file_order(pixels: np.ndarray) -> np.ndarray:
    """RGB(A) from BGR(A); grey as it is."""
    if pixels.ndim == 3:
        if pixels.dtype in (np.uint8, np.uint16, np.float32):  # OpenCV's: 10x numpy's speed
            code = cv2.COLOR_BGR2RGB if pixels.shape[2] == 3 else cv2.COLOR_BGRA2RGBA
            return cv2.cvtColor(np.ascontiguousarray(pixels), code)
        order = [2, 1, 0] if pixels.shape[2] == 3 else [2, 1, 0, 3]
        return np.ascontiguousarray(pixels[:, :, order])
    return np.ascontiguousarray(pixels)


def _halve(pixels: np.ndarray, nodata: float | None) -> np.ndarray:
    """The next overview: each ``2 × 2`` block from the top-left corner (edges repeated)
    averaged, premultiplied with alpha; with no-data the block's first pixel, so that no
    no-data value is mixed into a valid one."""
    h, w = pixels.shape[:2]
    h2, w2 = -(-h // 2), -(-w // 2)
    if nodata is not None:
        return np.ascontiguousarray(pixels[::2, ::2])
    if h2 * 2 != h or w2 * 2 != w:
        pixels = cv2.copyMakeBorder(pixels, 0, h2 * 2 - h, 0, w2 * 2 - w, cv2.BORDER_REPLICATE)
    if pixels.ndim == 3 and pixels.shape[2] == 4 and pixels.dtype in (np.uint8, np.uint16,
                                                                      np.float32):
        return unpremultiply(cv2.resize(premultiply(pixels), (w2, h2),
                                        interpolation=cv2.INTER_AREA), dtype=pixels.dtype)
    if pixels.dtype in (np.int32, np.float64):  # types cv2.resize's INTER_AREA refuses
        blocks = pixels.reshape(h2, 2, w2, 2, *pixels.shape[2:]).astype(np.float64)
        mean = blocks.mean(axis=(1, 3))
        return mean if pixels.dtype == np.float64 else np.round(mean).astype(pixels.dtype)
    return cv2.resize(pixels, (w2, h2), interpolation=cv2.INTER_AREA)


def _overviews(pixels: np.ndarray, tile: int, nodata: float | None) -> list[np.ndarray]:
    levels = []
    if max(pixels.shape[:2]) <= OVERVIEW_THRESHOLD:
        return levels
    level = pixels
    while max(level.shape[:2]) > tile:
        level = _halve(level, nodata)
        levels.append(level)
    return levels


def write_geotiff(path: str | os.PathLike, pixels: np.ndarray, transform: GeoTransform | None,
                  crs: Crs | None, *, compress: str = "deflate", quality: int | None = None,
                  tile: int = 256, overviews: bool = True, nodata: float | None = None,
                  overwrite: bool = False, outputs: OutputSet | None = None) -> Path:
    """Write a tiled, compressed GeoTIFF atomically, or into ``outputs`` (its
    ``overwrite`` applies); ``OutputError`` or ``OptionError`` when it cannot be written.

    ``transform`` maps pixel centres (module notes) and ``crs`` is written as GeoKeys
    (:func:`geokey_directory`); both None: a plain tiled TIFF. ``nodata`` as GDAL_NODATA;
    overviews when the larger side exceeds :data:`OVERVIEW_THRESHOLD` pixels and
    ``overviews``. ``compress``: deflate (zlib), lzw or jpeg (8-bit grey or RGB, at
    ``quality``, default 95; these two need imagecodecs) or none.
    """
    path = Path(path)
    pixels = np.asarray(pixels)
    _check_options(path, pixels, compress, tile, nodata)
    check_placement(path, transform, crs)
    data = _file_order(pixels)
    directory, ascii_params = geokey_directory(crs)
    tags = [] if transform is None else transform_tags(transform)
    if directory:
        tags.append((GEO_KEY_DIRECTORY, "H", len(directory), tuple(directory)))
    if ascii_params is not None:
        # as bytes: tifffile takes only 7-bit text, a WKT2 may hold '°' (GDAL reads UTF-8)
        tags.append((GEO_ASCII_PARAMS, "s", 0, ascii_params.encode() + b"\0"))
    if nodata is not None:
        tags.append((GDAL_NODATA, "s", 0, _nodata_text(float(nodata), pixels.dtype)))
    levels = _overviews(data, tile, nodata) if overviews else []
    options = dict(photometric="rgb" if data.ndim == 3 else "minisblack",
                   planarconfig="contig", tile=(tile, tile),
                   compression=None if compress == "none" else compress,
                   compressionargs={"level": 95 if quality is None else int(quality)}
                   if compress == "jpeg" else None,
                   extrasamples=(2,) if data.ndim == 3 and data.shape[2] == 4
                   else None, metadata=None,
                   # zlib and libjpeg release the GIL: tiles compress in parallel
                   maxworkers=min(os.cpu_count() or 1, 8))
    size = sum(level.nbytes for level in (data, *levels))
    with OutputSet(overwrite) if outputs is None else contextlib.nullcontext(outputs) as into:
        tmp = into.new(path)
        try:
            with tifffile.TiffWriter(tmp, bigtiff=size > 2**32 - 2**28) as tif:
                tif.write(data, extratags=tags, **options)
                for level in levels:
                    tif.write(level, subfiletype=1, **options)
        except OSError as exc:
            raise write_error(path, exc) from None
        except (ValueError, KeyError) as exc:  # what tifffile raises for what it cannot encode
            raise OutputError(f"{path}: tifffile could not write the GeoTIFF: {exc}") from None
    return path


def _nodata_text(value: float, dtype: np.dtype) -> str:
    if math.isnan(value):
        return "nan"
    if value == int(value) and np.dtype(dtype).kind in "iu":
        return str(int(value))
    return repr(value)


# --- reading ----------------------------------------------------------------------------


def read_georeferencing(path: str | os.PathLike,
                        ) -> tuple[GeoTransform | None, Crs | None, float | None]:
    """``(transform, crs, nodata)`` of a GeoTIFF's first image, each None when absent.

    The transform maps pixel centres (module notes), from a tie point and a pixel scale or
    a ModelTransformation, PixelIsArea or PixelIsPoint; the CRS from an EPSG code in the
    GeoKeys or a WKT in an ``ESRI PE String`` citation; nodata from GDAL_NODATA.
    ``InputError`` naming the file when it is no TIFF or its georeferencing is malformed.
    """
    path = Path(path)
    check_regular_file(path, "GeoTIFF")
    try:
        with tifffile.TiffFile(path) as tif:
            tags = {tag.code: tag.value for tag in tif.pages.first.tags}
    except (tifffile.TiffFileError, ValueError, OSError) as exc:
        raise InputError(f"{path}: cannot read as TIFF ({exc})") from None
    keys = _geokeys(path, tags)
    transform = _transform(path, tags, keys.get(GT_RASTER_TYPE, PIXEL_IS_AREA))
    return transform, _crs(path, keys), _nodata(path, tags)


def _numbers(path: Path, tags: dict, code: int, name: str) -> list[float] | None:
    if code not in tags:
        return None
    value = tags[code]
    try:
        numbers = [float(v) for v in (value if isinstance(value, (tuple, list, np.ndarray))
                                      else [value])]
    except (TypeError, ValueError):
        raise InputError(f"{path}: {name} (tag {code}) is not numbers: {value!r}") from None
    if not all(math.isfinite(v) for v in numbers):
        raise InputError(f"{path}: {name} (tag {code}) holds {numbers}: not finite")
    return numbers


def _geokeys(path: Path, tags: dict) -> dict[int, int | str | float]:
    """The GeoKey directory as ``{key id: value}``; ``InputError`` when malformed."""
    shorts = _numbers(path, tags, GEO_KEY_DIRECTORY, "GeoKeyDirectory")
    if shorts is None:
        return {}
    bad = f"{path}: malformed GeoKeyDirectory (tag {GEO_KEY_DIRECTORY})"
    shorts = [int(v) for v in shorts]
    if len(shorts) < 4 or shorts[0] != 1 or len(shorts) < 4 + 4 * shorts[3]:
        raise InputError(f"{bad}: header {shorts[:4]} for {len(shorts)} values")
    doubles = _numbers(path, tags, GEO_DOUBLE_PARAMS, "GeoDoubleParams") or []
    raw = tags.get(GEO_ASCII_PARAMS, b"")
    raw = raw.encode("utf-8", "surrogateescape") if isinstance(raw, str) else bytes(raw)
    keys: dict[int, int | str | float] = {}
    for i in range(shorts[3]):
        key, location, count, value = shorts[4 + 4 * i: 8 + 4 * i]
        if location == 0:
            keys[key] = value
        elif location == GEO_ASCII_PARAMS and value + count <= len(raw) + 1:
            keys[key] = raw[value: value + count].decode("utf-8", "replace").rstrip("|\x00")
        elif location == GEO_DOUBLE_PARAMS and value + count <= len(doubles):
            keys[key] = doubles[value] if count == 1 else tuple(doubles[value: value + count])
        else:
            raise InputError(f"{bad}: key {key} points at {count} values from {value} in "
                             f"tag {location}, which has fewer")
    return keys


def _transform(path: Path, tags: dict, raster_type) -> GeoTransform | None:
    if raster_type not in (PIXEL_IS_AREA, PIXEL_IS_POINT):
        raise InputError(f"{path}: GTRasterTypeGeoKey is {raster_type!r}: expected 1 "
                         "(PixelIsArea) or 2 (PixelIsPoint)")
    # raster coordinates of the file → our pixel centres: corners are half a pixel before
    to_raster = GeoTransform.translation(0.5, 0.5) if raster_type == PIXEL_IS_AREA \
        else GeoTransform.identity()
    matrix = _numbers(path, tags, MODEL_TRANSFORMATION, "ModelTransformation")
    if matrix is not None:
        if len(matrix) != 16:
            raise InputError(f"{path}: ModelTransformation holds {len(matrix)} numbers, not 16")
        m = matrix
        return GeoTransform(m[0], m[1], m[3], m[4], m[5], m[7]) @ to_raster
    scale = _numbers(path, tags, MODEL_PIXEL_SCALE, "ModelPixelScale")
    ties = _numbers(path, tags, MODEL_TIEPOINT, "ModelTiepoint")
    if scale is None and ties is None:
        return None
    if scale is None or ties is None or len(scale) < 2 or len(ties) != 6:
        raise InputError(f"{path}: expected one tie point (6 numbers) and a pixel scale, got "
                         f"{ties} and {scale} (several tie points are control points, not a "
                         "grid)")
    sx, sy = scale[:2]
    if sx == 0.0 or sy == 0.0:
        raise InputError(f"{path}: ModelPixelScale {scale[:2]} has a zero step")
    i, j, _, x, y, _ = ties
    raster = GeoTransform(sx, 0.0, x - i * sx, 0.0, -sy, y + j * sy)
    return raster @ to_raster


def _crs(path: Path, keys: dict) -> Crs | None:
    for key in (PROJECTED_CS_TYPE, GEOGRAPHIC_TYPE):
        code = keys.get(key)
        if isinstance(code, int) and 0 < code < USER_DEFINED:
            return Crs(code, None, key == GEOGRAPHIC_TYPE)
    for key in (PCS_CITATION, GT_CITATION, GEOG_CITATION):
        citation = keys.get(key)
        if isinstance(citation, str) and citation.startswith(ESRI_PE):
            try:
                return parse_crs(citation[len(ESRI_PE):])
            except InputError as exc:
                raise InputError(f"{path}: the GeoTIFF's WKT citation: {exc}") from None
    return None


def _nodata(path: Path, tags: dict) -> float | None:
    text = tags.get(GDAL_NODATA)
    if text is None:
        return None
    text = str(text).strip("\x00 ")
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"{path}: GDAL_NODATA (tag {GDAL_NODATA}) is {text!r}, not a "
                         "number") from None
    return value
