"""Options shared by two or more commands, each declared once (rasterio's ``rio/options.py``).

=================================================  ==============================
option                                             commands
=================================================  ==============================
POINTS                                             solve, warp
IMAGE                                              warp, ortho, verticals, pick
--report                                           warp, ortho, verticals
--output/-o (an image)                             warp, ortho
--resolution/-r, --size, --extent, --world-file    warp, ortho, batch
--refine, --robust                                 solve, warp, ortho, batch
--interp, --background, --quality, --max-pixels,   warp, ortho, verticals, batch
--ignore-exif, --no-antialias, --overwrite
--focal-px, --focal-mm, --sensor-width-mm,         verticals, batch
--strength, --aspect, --crop
--camera                                           solve, warp, ortho, verticals, batch
--estimate-distortion                              solve, warp, batch
--overwrite                                        calibrate
--crs, --compress, --cog                           warp, ortho, batch
=================================================  ==============================

The library checks every value (:class:`rectify.errors.OptionError`, which the app shows
as a usage error naming the flag); the parsers here convert units only: degrees to
radians, megapixels to pixels. ``--robust`` names are refused here too, before any file is read.
"""

import functools
import inspect
import math
from pathlib import Path
from typing import Annotated

import typer


def _fail(what: str, text) -> typer.BadParameter:
    return typer.BadParameter(f"expected {what}, got {text!r}")


def _float(text) -> float:
    try:
        return float(text)
    except ValueError:
        raise typer.BadParameter(f"{text!r} is not a valid float.") from None


def radians(text) -> float:
    """An angle in degrees, as radians."""
    return math.radians(_float(text))


def pan(text) -> float | str:
    """``auto`` or an angle in degrees (as radians)."""
    if str(text).strip().lower() == "auto":
        return "auto"
    try:
        return math.radians(float(text))
    except ValueError:
        raise _fail("an angle in degrees or 'auto'", text) from None


def megapixels(text) -> int:
    """A number of megapixels, as pixels: at least one."""
    value = _float(text)
    if not (math.isfinite(value) and value > 0):
        raise typer.BadParameter(f"expected a positive number of megapixels, got {text}")
    if value * 1e6 < 1:
        raise typer.BadParameter(f"expected at least one pixel (1e-06 megapixels), got {text}")
    return int(value * 1e6)


def robust(text: str) -> str:
    if text not in ("snooping", "ransac"):
        raise _fail("'snooping' or 'ransac'", text)
    return text


def _option(kind, *decls: str, help: str, **kw):
    return Annotated[kind, typer.Option(*decls, help=help, **kw)]


InputImage = Annotated[Path, typer.Argument(help="Source image.", show_default=False)]
PointsFile = Annotated[Path, typer.Argument(
    show_default=False, help="Control points: .csv (col,row,x,y[,name][,enabled]), .json or "
    "QGIS .points.")]
Output = _option(Path, "--output", "-o", help="Output image (.png, .jpg, .tif).")
Report = _option(Path | None, "--report", help="Write the adjustment or the angles found, "
                 "and the output grid, as JSON.")
Resolution = _option(float | None, "--resolution", "-r", help="Object units (metres, map "
                     "units) per output pixel. Default: the source's sampling at the control "
                     "points (ortho --dem: the DEM's spacing).")
Size = _option(str | None, "--size", metavar="W[xH]", help="Output width W, or WxH, in pixels "
               "(square pixels; the extent is fitted inside).")
Extent = _option(str | None, "--extent", help="'points' (the control points' box, default), "
                 "'image' (the source's footprint, clipped near the horizon), 'dem' (ortho "
                 "--dem: the DEM's grid, its default) or XMIN,YMIN,XMAX,YMAX of the pixel "
                 "edges in object units.")
Refine = _option(bool, "--refine", help="Refine the linear fit on the geometric image error.")
Robust = _option(str | None, "--robust", parser=robust, metavar="METHOD", help="Reject "
                 "blunders among many control points: 'snooping' (Baarda's data snooping, one "
                 "point at a time) or 'ransac'. Rejected points are listed in the report.")
Interp = _option(str, "--interp", help="Interpolation: nearest, linear, cubic or lanczos.")
Background = _option(str | None, "--background", metavar="V|R,G,B",
                     help="Outside the source: 'transparent' (adds alpha; PNG/TIFF), a grey "
                     "value V or a colour R,G,B. Default black.")
Quality = _option(int | None, "--quality", help="JPEG/WebP quality, 1..100 (default 95; also "
                  "a .tif's with --compress jpeg).")
MaxPixels = _option(int, "--max-pixels", parser=megapixels, metavar="MP", help="Refuse "
                    "outputs larger than this many megapixels, and source images (DEMs too) "
                    "that would decode to more (a JPEG counts as decoded reduced).")
IgnoreExif = _option(bool, "--ignore-exif", help="Use the stored pixel order. By default the "
                     "EXIF orientation is applied: control points refer to the image as a "
                     "viewer shows it; those of QGIS .points files always refer to the stored "
                     "pixels (QGIS reads images through GDAL, which ignores the orientation).")
NoAntialias = _option(bool, "--no-antialias", help="Do not pre-reduce the source when the "
                      "output is much coarser.")
Overwrite = _option(bool, "--overwrite", help="Replace existing output files.")
WorldFile = _option(bool, "--world-file", help="Write an ESRI world file beside the output "
                    "(.pgw/.jgw/.tfw) and, when the output has a CRS, a .prj and the "
                    ".aux.xml that GDAL and QGIS read it from.")
Compress = _option(str | None, "--compress", metavar="deflate|lzw|jpeg|none",
                   show_default=False, help="Compression of a .tif output (default deflate; "
                   "jpeg: 8-bit without alpha, at --quality).")
Cog = _option(bool, "--cog", help="Write a .tif output as a cloud-optimised GeoTIFF through "
              "GDAL (pip install 'rectify[geo]').")
FocalPx = _option(float | None, "--focal-px", help="Focal length in pixels (default: from "
                  "the EXIF).")
FocalMm = _option(float | None, "--focal-mm", help="Focal length in mm (with "
                  "--sensor-width-mm).")
SensorWidth = _option(float | None, "--sensor-width-mm", help="Sensor width in mm along the "
                      "image's width.")
Strength = _option(float, "--strength", help="Fraction of the tilt (and pan) correction, "
                   "0..1; the roll is always removed in full.")
Aspect = _option(float, "--aspect", help="Scale of the output's vertical axis (> 0); below 1 "
                 "compensates the apparent stretch of tall façades, cos(tilt) restores the "
                 "vertical scale at the centre.")
Camera = _option(str | None, "--camera", metavar="FILE|auto", show_default=False,
                 help="The lens: an OpenCV calibration file (YAML/XML as `rectify calibrate` "
                 "or OpenCV's tools write it, or JSON), scaled to the photo's size and turned "
                 "with its EXIF orientation; 'auto' looks up the EXIF camera and lens in "
                 "lensfun's profiles (pip install 'rectify[lens]'). The warp samples through "
                 "the lens once; 3D points give a space resection (6 parameters, 4+ points).")
EstimateDistortion = _option(str | None, "--estimate-distortion",
                             metavar="k1|k1,k2", show_default=False,
                             help="Estimate radial distortion with the mapping from the "
                             "control points (about the principal point of --camera, else the "
                             "image centre); the report gives each term with its σ and its "
                             "correlation with the mapping.")
CrsOption = _option(str | None, "--crs", metavar="EPSG:N|WKT|FILE.prj", show_default=False,
                    help="The output's coordinate reference system, overriding the control "
                    "points' (a QGIS .points file's #CRS: line; ortho --dem takes the DEM's "
                    "when neither gives one): written into a .tif output (GeoTIFF) and, with "
                    "--world-file, into the .prj and .aux.xml.")
Crop = _option(bool, "--crop", help="Keep the largest axis-aligned rectangle of valid pixels.")


def _collect(into: str, build, params):
    """A decorator adding ``params`` ``(name, annotation, default)`` to a command's
    signature, after its own; the command gets ``build(**their values)`` as ``into``."""
    def decorate(func):
        sig = inspect.signature(func, eval_str=True)
        added = [inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, annotation=kind,
                                   default=default) for name, kind, default in params]

        @functools.wraps(func)
        def command(*args, **kwargs):
            kwargs[into] = build(**{name: kwargs.pop(name) for name, _, _ in params})
            return func(*args, **kwargs)

        own = [p for p in sig.parameters.values() if p.name != into]
        command.__signature__ = sig.replace(parameters=own + added)
        command.__annotations__ = {p.name: p.annotation for p in own + added}
        return command
    return decorate


def _warp_options(*, no_antialias: bool, **options):
    from rectify.jobs import WarpOptions

    return WarpOptions(antialias=not no_antialias, **options)


def _grid_options(**grid):
    from rectify.jobs import GridOptions

    return GridOptions(**grid)


_WARP = (("interp", Interp, "linear"), ("background", Background, None),
         ("quality", Quality, None), ("max_pixels", MaxPixels, 500.0),
         ("ignore_exif", IgnoreExif, False), ("no_antialias", NoAntialias, False),
         ("overwrite", Overwrite, False))


#: The flags of the library's ``WarpOptions``, passed as ``options``; ``image_options``
#: without ``--world-file``, ``--compress`` and ``--cog``.
warp_options = _collect("options", _warp_options, _WARP + (
    ("world_file", WorldFile, False), ("compress", Compress, None), ("cog", Cog, False)))
image_options = _collect("options", _warp_options, _WARP)


#: ``--resolution``, ``--size``, ``--extent``, passed as ``grid`` (a ``GridOptions``).
grid_options = _collect("grid", _grid_options, (
    ("resolution", Resolution, None), ("size", Size, None), ("extent", Extent, None)))

#: The focal length and the correction's ``--strength``, ``--aspect``, ``--crop``, passed
#: as ``correction`` (a dict of the library's names).
correction_options = _collect("correction", dict, (
    ("focal_px", FocalPx, None), ("focal_mm", FocalMm, None),
    ("sensor_width_mm", SensorWidth, None), ("strength", Strength, 1.0),
    ("aspect", Aspect, 1.0), ("crop", Crop, False)))
