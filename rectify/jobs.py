"""Whole jobs on files: control points → projective mapping → output grid → warp → file.

This is the one warp path of the project: ``rectify warp``, ``verticals``, ``ortho`` and
``batch`` all end in :func:`warp_file`, which takes a homography from object (output
plane) coordinates to image ``(col, row)`` and an :class:`~rectify.warp.OutputGrid`.

Conventions are those of :mod:`rectify.warp`: image ``(col, row)`` with pixel centres at
integers and y down; object x right/east, y up/north; grids bound pixel edges. Control
points refer to the image as a viewer shows it (EXIF orientation applied) unless
``WarpOptions.ignore_exif``, except those of a QGIS ``.points`` file: QGIS reads images
through GDAL, which does not apply the EXIF orientation, so their pixel coordinates are
those of the stored image.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from rectify import points as points_io
from rectify import raster
from rectify.camera import PixelFrame
from rectify.checks import below_right_angle, number, positive
from rectify.errors import DegenerateError, InputError, OptionError, OutputError
from rectify.files import (
    RUN_START,
    OutputSet,
    check_distinct,
    check_writable,
    remove_leftovers,
    write_text,
)
from rectify.ortho import (
    DEFAULT_ORTHO_TILE,
    CameraEstimate,
    Dem,
    Plane,
    check_dem_seen,
    check_plane_seen,
    check_plane_view,
    dem_reduction,
    near_plane,
    orthorectify_array,
    plan_dem_grid,
    plan_plane_grid,
    plane_homography,
    recover_camera,
)
from rectify.projective import ProjectiveMapping
from rectify.verticals import (
    VanishingPoint,
    corrected_grid,
    correction_homography,
    estimate_angles,
    focal_length,
)
from rectify.warp import (
    DEFAULT_MAX_PIXELS,
    DEFAULT_TILE,
    INTERPOLATIONS,
    OutputGrid,
    footprint_meets,
    footprint_text,
    image_extent,
    parse_background,
    reduction_factor,
    sees_source,
    warp_array,
)

__all__ = [
    "WarpOptions",
    "GridOptions",
    "VerticalsOptions",
    "WarpResult",
    "fit_points",
    "solve_report",
    "write_report",
    "default_resolution",
    "plan_grid",
    "check_output",
    "check_background_format",
    "warp_pixels",
    "warp_file",
    "write_output",
    "georeference_files",
    "rectify_file",
    "report_text",
    "rectify_plane",
    "orthorectify",
    "correct_file",
    "VerticalsResult",
]

_ALPHA_FORMATS = (".png", ".tif", ".tiff", ".webp")


# --------------------------------------------------------------------------- options


def _checked(check, value, name: str):
    """``check(value, name)`` of :mod:`rectify.checks`, its refusal as an OptionError."""
    try:
        return check(value, name)
    except OptionError:
        raise
    except InputError as exc:
        raise OptionError((name,), str(exc).removeprefix(f"{name}: ")) from None


def _put(obj, name: str, value) -> None:
    object.__setattr__(obj, name, value)


@dataclass(frozen=True)
class WarpOptions:
    """Options shared by every command that writes a warped image."""

    interp: str = "linear"
    background: str | None = None
    max_pixels: int = DEFAULT_MAX_PIXELS
    ignore_exif: bool = False
    quality: int | None = None
    overwrite: bool = False
    world_file: bool = False
    antialias: bool = True
    tile: int = DEFAULT_TILE

    def __post_init__(self):
        if self.interp not in INTERPOLATIONS:
            raise OptionError(("interp",), f"expected one of {', '.join(INTERPOLATIONS)}, "
                              f"got {self.interp!r}")
        _checked(lambda v, _: parse_background(v), self.background, "background")
        if self.max_pixels < 1:
            raise OptionError(("max_pixels",),
                              f"expected a positive number, got {self.max_pixels}")
        if self.quality is not None and not 1 <= self.quality <= 100:
            raise OptionError(("quality",), f"expected 1..100, got {self.quality}")
        if self.tile < 1:
            raise OptionError(("tile",), f"expected a positive number, got {self.tile}")


#: Named extents of :class:`GridOptions`.
EXTENTS = ("points", "image", "dem")


@dataclass(frozen=True)
class GridOptions:
    """The output grid asked for: an ``extent`` and a ``resolution`` or a ``size``.

    ``extent``: ``"points"`` (the control points' box), ``"image"`` (the image's
    footprint), ``"dem"`` or None (the DEM's grid; None is ``"points"`` without a DEM), or
    the pixel edges ``(xmin, ymin, xmax, ymax)`` (a tuple or ``"XMIN,YMIN,XMAX,YMAX"``).
    ``resolution`` in object units per pixel, or ``size`` ``(width, height | None)`` in
    pixels (or ``"W"``, ``"WxH"``); with neither, the job's default.
    """

    extent: Any = "points"
    resolution: float | None = None
    size: tuple[int, int | None] | None = None

    def __post_init__(self):
        if self.resolution is not None and self.size is not None:
            raise OptionError(("resolution", "size"),
                              "give either a resolution or a size, not both")
        if self.resolution is not None:
            _put(self, "resolution", _checked(positive, self.resolution, "resolution"))
        if self.size is not None:
            _put(self, "size", _parse_size(self.size))
        _put(self, "extent", _parse_extent(self.extent))

    def needs_image_size(self) -> bool:
        """Whether planning the grid reads the image's size (``"image"`` or numbers)."""
        return self.extent not in ("points", "dem", None)


def _grid_options(grid: GridOptions | None, args: dict, extent="points") -> GridOptions:
    """``grid``, or one built from the keyword arguments ``extent``, ``resolution``,
    ``size`` (``extent`` defaulting to the job's own)."""
    if grid is None:
        return GridOptions(**{"extent": extent, **args})
    if args:
        raise TypeError(f"give grid or {', '.join(args)}, not both")
    return grid


def _parse_extent(extent):
    if extent is None:
        return None
    parts = extent
    if isinstance(extent, str):
        text = extent.strip().lower()
        if text in EXTENTS:
            return text
        parts = text.split(",")
    try:
        values = tuple(float(v) for v in parts)
    except (TypeError, ValueError):
        values = ()
    if len(values) != 4:
        raise OptionError(("extent",), "expected 'points', 'image', 'dem' or 4 numbers "
                          f"XMIN,YMIN,XMAX,YMAX, got {extent!r}")
    xmin, ymin, xmax, ymax = values
    if not all(math.isfinite(v) for v in values):
        raise OptionError(("extent",), f"expected 4 finite numbers, got {extent!r}")
    if not (xmin < xmax and ymin < ymax):
        raise OptionError(("extent",), f"expected XMIN < XMAX and YMIN < YMAX, got {extent!r}")
    return values


def _parse_size(size) -> tuple[int, int | None]:
    given = size
    if isinstance(size, str):
        size = size.lower().split("x")
    try:
        values = [int(v) for v in size if v is not None]
        whole = all(v is None or float(v) == int(v) for v in size)
    except (TypeError, ValueError):
        raise OptionError(("size",), f"expected W or WxH in pixels, got {given!r}") from None
    if not whole or len(values) not in (1, 2) or len(size) > 2 or min(values) < 1:
        raise OptionError(("size",), f"expected W or WxH in positive pixels, got {given!r}")
    return values[0], values[1] if len(values) == 2 else None


@dataclass(frozen=True)
class VerticalsOptions:
    """What :func:`correct_file` corrects. Angles in radians.

    Manual: the camera's ``tilt`` α (positive looking up, |α| < π/2), ``roll`` β and
    ``pan`` ε. ``auto``: tilt and roll estimated from the image. ``pan``: None (not
    corrected), an angle, or ``"auto"`` (estimated from the horizontal vanishing point).
    ``strength`` (0..1) is the fraction of the tilted-viewplane angles applied, ``aspect``
    (> 0) scales the output's vertical axis, ``crop`` keeps the largest rectangle of valid
    pixels. The focal length: ``focal_px``, or ``focal_mm`` with ``sensor_width_mm``
    (along the image's width), or none (the EXIF).
    """

    tilt: float | None = None
    roll: float = 0.0
    pan: float | str | None = None
    auto: bool = False
    strength: float = 1.0
    aspect: float = 1.0
    crop: bool = False
    focal_px: float | None = None
    focal_mm: float | None = None
    sensor_width_mm: float | None = None

    def __post_init__(self):
        self._check_angles()
        strength = _checked(number, self.strength, "strength")
        if not 0.0 <= strength <= 1.0:
            raise OptionError(("strength",), f"expected a value in 0..1, got {strength:g}")
        _put(self, "strength", strength)
        _put(self, "aspect", _checked(positive, self.aspect, "aspect"))
        _put(self, "crop", bool(self.crop))
        self._check_focal()

    def _check_angles(self) -> None:
        if self.auto and self.tilt is not None:
            raise OptionError(("tilt", "auto"),
                              "give the tilt or ask for its estimate (auto), not both")
        roll = _checked(number, self.roll, "roll")
        if self.auto and roll != 0.0:
            raise OptionError(("roll", "auto"),
                              "the roll is estimated with the tilt (auto); give no roll")
        if not self.auto and self.tilt is None:
            raise OptionError(("tilt", "auto"), "expected the camera's tilt (--tilt DEG) or "
                              "its estimate (--auto)")
        if isinstance(self.pan, str):
            if self.pan != "auto":
                raise OptionError(("pan",), f"expected an angle or 'auto', got {self.pan!r}")
        elif self.pan is not None:
            _put(self, "pan", _checked(below_right_angle, self.pan, "pan"))
        if self.tilt is not None:
            _put(self, "tilt", _checked(below_right_angle, self.tilt, "tilt"))
        _put(self, "roll", roll)

    def _check_focal(self) -> None:
        given = [n for n in ("focal_px", "focal_mm", "sensor_width_mm")
                 if getattr(self, n) is not None]
        if self.focal_px is not None and len(given) > 1:
            raise OptionError(given, "give the focal length in pixels, or in mm with the "
                              "sensor width, not both")
        if (self.focal_mm is None) != (self.sensor_width_mm is None):
            raise OptionError(("focal_mm", "sensor_width_mm"), "a focal length in mm needs "
                              "the sensor width in mm along the image's width, and the reverse")
        for name in given:
            _put(self, name, _checked(positive, getattr(self, name), name))

    @property
    def auto_pan(self) -> bool:
        return self.pan == "auto"


@dataclass
class WarpResult:
    """What :func:`warp_file` did."""

    output: Path
    grid: OutputGrid
    reduction: int
    source_shape: tuple[int, ...]
    orientation: int
    world_file: Path | None = None
    prj: Path | None = None
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "output": str(self.output),
            "grid": self.grid.to_dict(),
            "source_reduction": self.reduction,
            "source_shape": list(self.source_shape),
            "exif_orientation": self.orientation,
            "world_file": None if self.world_file is None else str(self.world_file),
            "prj": None if self.prj is None else str(self.prj),
            **self.extra,
        }


# --------------------------------------------------------------------------- fitting


def fit_points(pts: points_io.ControlPoints, *, refine: bool = False,
               robust: str | None = None) -> ProjectiveMapping:
    """Fit the 8- or 11-parameter mapping to the enabled control points.

    ``robust`` is ``None``, ``"snooping"`` or ``"ransac"`` (see
    :meth:`~rectify.projective.ProjectiveMapping.fit`).
    """
    used = pts.used()
    used.require(4 if pts.dim == 2 else 6)
    return ProjectiveMapping.fit(
        used.object, used.image, names=used.names, refine=refine, robust=robust
    )


def solve_report(pts: points_io.ControlPoints, mapping: ProjectiveMapping) -> dict:
    """The adjustment of ``mapping`` to ``pts`` as plain data (``rectify solve --json``).

    Keys: ``model``, ``matrix``, ``params``, ``front_sign``, ``rms``, ``sigma0``,
    ``redundancy``, ``leave_one_out_rms``, ``condition``, ``rejected``, ``worst``,
    ``points`` (one entry per point of the file, in file order), and the file's ``crs``
    and QGIS row convention. Disabled points are not in the fit; they are reported as
    independent check points with ``"enabled": false`` and their residual
    ``observed - fitted``.
    """
    doc = mapping.to_dict()
    rep = doc["report"]
    by_name = {p["name"]: p for p in rep["points"]}
    fitted_all = mapping(pts.object)
    points = []
    for i, name in enumerate(pts.names):
        if pts.enabled[i]:
            entry = dict(by_name[name])
            entry["enabled"] = True
        else:
            res = pts.image[i] - fitted_all[i]
            entry = {
                "name": name, "object": pts.object[i].tolist(), "image": pts.image[i].tolist(),
                "fitted": _none_if_nan(fitted_all[i]), "residual": _none_if_nan(res),
                "enabled": False, "rejected": False,
            }
        entry["index"] = i
        points.append(entry)
    return {
        "model": f"{doc['n_params']}-parameter",
        "points_file": None if pts.source is None else str(pts.source),
        "crs": pts.crs,
        "qgis_rows": pts.qgis_rows,
        "matrix": mapping.matrix.tolist(),
        "params": mapping.params.tolist(),
        "front_sign": mapping.front_sign,
        **{k: rep[k] for k in ("n_points", "n_params", "redundancy", "rms", "sigma0",
                               "leave_one_out_rms", "condition", "refined", "robust",
                               "rejected", "covariance")},
        # the fit numbers the enabled points only; here ``index`` is the file's, as in points
        "worst": None if rep["worst"] is None else {
            **rep["worst"], "index": pts.names.index(rep["worst"]["name"])},
        "points": points,
    }


def report_text(pts: points_io.ControlPoints, mapping: ProjectiveMapping,
                result: WarpResult) -> str:
    """The ``--report`` JSON: the adjustment (:func:`solve_report`) and what the warp did."""
    doc = {"adjustment": solve_report(pts, mapping), **result.to_dict()}
    return json.dumps(doc, indent=2) + "\n"


def write_report(path: str | os.PathLike, pts: points_io.ControlPoints,
                 mapping: ProjectiveMapping, result: WarpResult, *, overwrite: bool = False
                 ) -> None:
    """Write ``--report`` (:func:`report_text`) atomically."""
    with OutputSet(overwrite) as outputs:
        outputs.write_text(path, report_text(pts, mapping, result))


def _none_if_nan(v: np.ndarray):
    return None if not np.all(np.isfinite(v)) else [float(a) for a in v]


def default_resolution(mapping: ProjectiveMapping, object_points: np.ndarray) -> float:
    """Object units per pixel that keep the source's sampling at the control points.

    The local scale of the object-to-image homography ``H`` at object point ``x`` is
    ``sqrt(|det H| / w(x)³)`` image pixels per object unit (``w`` the denominator); the
    resolution is the reciprocal of its median over the points.
    """
    H = mapping.matrix
    pts = np.asarray(object_points, dtype=np.float64)
    w = pts @ H[2, :2] + H[2, 2]
    scale = np.sqrt(np.abs(np.linalg.det(H) / w**3))
    res = 1.0 / float(np.median(scale))
    if not (math.isfinite(res) and res > 0):
        raise DegenerateError("cannot derive a resolution from the control points")
    return res


def plan_grid(
    mapping: ProjectiveMapping,
    pts: points_io.ControlPoints,
    spec: GridOptions = GridOptions(),
    *,
    image_size: tuple[int, int] | None = None,
) -> OutputGrid:
    """Output grid from ``--extent`` (``"points"``, ``"image"`` or 4 numbers) and
    ``--resolution`` or ``--size``; with neither, :func:`default_resolution`. With the
    ``image_size``, 4 numbers that the image's footprint does not reach are refused."""
    used = pts.used()
    obj = used.object[:, :2]
    lo, hi = obj.min(axis=0), obj.max(axis=0)
    box = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
    extent, resolution, size = spec.extent, spec.resolution, spec.size
    if extent == "dem":
        raise OptionError(("extent",), "'dem' needs a DEM (--dem)")
    if extent in ("points", None):
        ext = box
    elif extent == "image":
        if image_size is None:
            raise InputError("--extent image needs the image size")
        dx, dy = box[2] - box[0], box[3] - box[1]
        limit = (box[0] - 4 * dx, box[1] - 4 * dy, box[2] + 4 * dx, box[3] + 4 * dy)
        ext = image_extent(mapping, image_size, float(mapping.front_sign), limit)
    else:
        ext = extent
        if image_size is not None and not footprint_meets(mapping, image_size, ext):
            raise InputError(
                f"--extent {','.join(f'{v:g}' for v in ext)} lies outside the image's "
                f"footprint on the object plane"
                f"{footprint_text(mapping.matrix, image_size, mapping.front_sign)}: the "
                "output would be background only")
    if size is not None:
        return OutputGrid.from_size(ext, size[0], size[1])
    if resolution is None:
        resolution = default_resolution(mapping, obj)
    return OutputGrid.from_resolution(ext, resolution)


# --------------------------------------------------------------------------- warping


def check_output(image_path: str | os.PathLike, out: str | os.PathLike | None,
                 options: WarpOptions, *, inputs=(), extras=(), images=(),
                 crs: str | None = None, shape: tuple[int, int] | None = None) -> None:
    """Refuse the outputs of a command before any work.

    The output image ``out`` (None for a dry run) is checked first, then the ``extras``
    (report, overlay; None entries ignored), then its world file and ``.prj`` (with
    ``options.world_file``; the ``.prj`` when there is a ``crs``): they must differ from
    the image, the other ``inputs`` and each other, and may exist only with
    ``overwrite``; their folders must be writable. The existing files that would
    georeference ``out`` wrongly (:func:`georeference_files`) are refused without
    ``overwrite`` (:func:`write_output` removes them). ``--background transparent`` needs
    a format with alpha. The image formats of ``out`` (with ``options.quality`` and, when
    known, its ``shape`` (height, width)) and of the other images written (``images``,
    e.g. an overlay) must hold them.
    """
    image_path = Path(image_path)
    extras = [Path(p) for p in extras if p is not None]
    for path in ([] if out is None else [Path(out)]) + extras:
        check_writable(path, options.overwrite)
    written, stale = ([], []) if out is None else georeference_files(out, options, crs)
    stale = [p for p in stale if os.path.lexists(p)]
    if out is not None:
        _check_not_the_inputs_own(image_path, out, [*written, *stale])
    outputs = ([] if out is None else [Path(out)]) + written + extras
    check_distinct([image_path, *inputs], outputs + stale)
    for path in written:
        check_writable(path, options.overwrite)
    for path in stale:
        if not options.overwrite:
            raise _stale(path, out)
    if out is not None:
        raster.check_writable_format(out, shape=shape, quality=options.quality)
    for path in images:
        if path is not None:
            raster.check_writable_format(path)
    if out is not None:
        check_background_format(out, options)


def check_background_format(out: str | os.PathLike, options: WarpOptions) -> None:
    """Refuse ``--background transparent`` for an output format without alpha."""
    if (parse_background(options.background) == "transparent"
            and Path(out).suffix.lower() not in _ALPHA_FORMATS):
        raise OutputError(
            f"{out}: --background transparent needs a format with alpha "
            f"({', '.join(_ALPHA_FORMATS)}), not {Path(out).suffix or 'no extension'}"
        )


def _check_not_the_inputs_own(image_path: Path, out, paths) -> None:
    """Refuse to replace or remove the input's own world file or ``.prj`` (``scan.jpg`` →
    ``scan.prj`` for ``-o scan.png``, ``a.tif`` → ``a.tfw`` for ``-o a.tiff``)."""
    own = {p.resolve() for p in (*raster.georeferencing_files(image_path),
                                 image_path.with_suffix(".prj"))}
    for path in paths:
        if os.path.lexists(path) and path.resolve() in own:
            raise OutputError(f"{path}: belongs to the input {image_path} and would also "
                              f"georeference {out}; choose another output name")


def _check_footprint(object_to_image: np.ndarray, grid: OutputGrid,
                     image_size: tuple[int, int], valid_sign: float) -> None:
    """Refuse a grid none of whose pixels the image reaches (:func:`sees_source`)."""
    image_from_grid = object_to_image @ grid.object_from_grid
    width, height = image_size
    if sees_source(image_from_grid, (grid.height, grid.width), valid_sign=valid_sign,
                   bounds=(-0.5, -0.5, width - 0.5, height - 0.5)):
        return
    x0, y0, x1, y1 = grid.extent
    raise DegenerateError(
        f"no output pixel falls inside the image: the output (x {x0:.6g} to {x1:.6g}, "
        f"y {y0:.6g} to {y1:.6g}) lies outside the image's footprint"
        f"{footprint_text(object_to_image, image_size, valid_sign)} and would be "
        "background only")


def warp_pixels(
    image_path: str | os.PathLike,
    object_to_image: np.ndarray,
    grid: OutputGrid,
    out: str | os.PathLike,
    options: WarpOptions = WarpOptions(),
    *,
    valid_sign: float = 1.0,
    crs: str | None = None,
) -> tuple[np.ndarray, WarpResult]:
    """Warp an image file onto ``grid``, for :func:`write_output` to write to ``out``.

    The parameters are those of :func:`warp_file`. Before the image is decoded, the output
    size is checked against ``options.max_pixels`` and the outputs by
    :func:`check_output`; a grid none of whose pixel centres maps into the image (the
    output would be background only) is refused; and the image's declared size is checked
    against ``options.max_pixels`` too (:func:`rectify.raster.read_image`). When the
    output is more than about 2x coarser than the source everywhere, the source is decoded
    reduced by a power of two (JPEG: in the decoder) and the scale composed into the
    matrix.

    Returns
    -------
    (ndarray, WarpResult)
        The pixels, and the result naming the world file and ``.prj`` to be written.
    """
    image_path, out = Path(image_path), Path(out)
    grid.check_size(options.max_pixels)
    check_output(image_path, out, options, crs=crs, shape=(grid.height, grid.width))
    object_to_image = np.asarray(object_to_image, dtype=np.float64)
    image_size = raster.image_size(image_path, ignore_exif=options.ignore_exif)
    _check_footprint(object_to_image, grid, image_size, valid_sign)
    image_from_grid = object_to_image @ grid.object_from_grid
    factor = 1
    if options.antialias and options.interp != "nearest":
        factor = reduction_factor(image_from_grid, (grid.height, grid.width),
                                  valid_sign=valid_sign)
    img = raster.read_image(image_path, ignore_exif=options.ignore_exif, reduce=factor,
                            max_pixels=options.max_pixels)
    background = parse_background(options.background)
    # the warp adds alpha (grey becomes BGRA) for a transparent background
    channels = 4 if background == "transparent" else img.channels
    raster.check_writable_format(out, shape=(grid.height, grid.width), dtype=img.pixels.dtype,
                                 channels=channels, quality=options.quality)
    matrix = img.reduced_from_full @ image_from_grid
    # a reduced decode rounds its size up: the source ends at the full image's edge
    full_w, full_h = img.full_size
    edges = np.array([[-0.5, -0.5, 1.0], [full_w - 0.5, full_h - 0.5, 1.0]])
    edges = edges @ img.reduced_from_full.T
    lo, hi = edges[:, :2].min(axis=0), edges[:, :2].max(axis=0)
    pixels = warp_array(
        img.pixels, matrix, (grid.height, grid.width), interp=options.interp,
        background=background, valid_sign=valid_sign,
        tile=options.tile, source_bounds=(lo[0], lo[1], hi[0], hi[1]),
    )
    result = WarpResult(out, grid, img.scale, tuple(img.pixels.shape), img.orientation)
    written, _ = georeference_files(out, options, crs)
    result.world_file = written[0] if written else None
    result.prj = written[1] if len(written) > 1 else None
    return pixels, result


def warp_file(
    image_path: str | os.PathLike,
    object_to_image: np.ndarray,
    grid: OutputGrid,
    out: str | os.PathLike,
    options: WarpOptions = WarpOptions(),
    *,
    valid_sign: float = 1.0,
    crs: str | None = None,
) -> WarpResult:
    """Warp an image file onto ``grid`` and write it (atomically) to ``out``.

    Parameters
    ----------
    image_path : the source image.
    object_to_image : (3, 3) homography, ``[col, row, 1]ᵀ ∝ H @ [x, y, 1]ᵀ``.
    grid : the output grid in object coordinates.
    out : the output file; its extension chooses the format.
    options : :class:`WarpOptions`.
    valid_sign : sign of the homography's weight on the valid side of its horizon.
    crs : CRS text for a ``.prj`` beside the world file.

    :func:`warp_pixels` (which checks everything it can before decoding), then
    :func:`write_output`.
    """
    pixels, result = warp_pixels(image_path, object_to_image, grid, out, options,
                                 valid_sign=valid_sign, crs=crs)
    write_output(out, pixels, grid, options, crs=crs)
    return result


def write_output(out: str | os.PathLike, pixels: np.ndarray, grid: OutputGrid,
                 options: WarpOptions, *, crs: str | None = None, extras=()
                 ) -> tuple[Path | None, Path | None]:
    """Write a warped image with its world file and ``.prj`` if asked for, and the
    ``extras``, all or none of them.

    ``extras`` are ``(path, content)`` pairs: text (a report), bytes, or pixels (a check
    picture). Everything is written to temporary files first and renamed into place once
    all are complete (:class:`rectify.files.OutputSet`), the image last; a failure or
    Ctrl-C before then leaves none of them. Temporary files that killed runs left in the
    folders written to are removed first (``since`` the start of this run, and only
    those no live process holds). A world file or ``.prj`` that would georeference
    ``out`` with an earlier image's values (:func:`georeference_files`) is removed with
    ``overwrite``, once the new files are in place (:func:`check_output` refuses it
    without).

    Returns the paths of the world file and the ``.prj`` (None where not written).
    """
    out = Path(out)
    written, stale = georeference_files(out, options, crs)
    stale = [p for p in stale if os.path.lexists(p)]
    for path in stale:
        if not options.overwrite:
            raise _stale(path, out)
    for one_per_folder in {p.parent: p for p in [out, *(Path(p) for p, _ in extras)]}.values():
        remove_leftovers(one_per_folder, since=RUN_START, folder=True)
    world = prj = None
    with OutputSet(options.overwrite) as outputs:
        for path, content in extras:
            _write_extra(outputs, Path(path), content, options)
        if options.world_file:
            world = raster.write_world_file(out, grid.world_file, outputs=outputs)
            if crs:
                prj = raster.write_prj(out, crs, outputs=outputs)
        raster.write_image(out, pixels, quality=options.quality, outputs=outputs)
        for path in stale:
            outputs.remove(path)
    return world, prj


def _write_extra(outputs: OutputSet, path: Path, content, options: WarpOptions) -> None:
    if isinstance(content, str):
        outputs.write_text(path, content)
    elif isinstance(content, bytes):
        outputs.write_bytes(path, content)
    else:
        raster.write_image(path, content, outputs=outputs)


def _stale(path: Path, out) -> OutputError:
    return OutputError(f"{path}: exists already and would georeference the new {out} "
                       "wrongly (use --overwrite to have it removed, or remove it)")


#: Extensions of images that may share a base name, and so a ``.wld`` and ``.prj``.
_IMAGE_EXTENSIONS = frozenset({
    ".png", ".jpg", ".jpeg", ".jpe", ".tif", ".tiff", ".webp", ".gif", ".bmp", ".jp2",
    ".j2k", ".jpx", ".img", ".pgm", ".ppm", ".pnm", ".pbm", ".exr", ".hdr", ".avif",
    ".heic", ".heif", ".jxl", ".ecw", ".sid", ".vrt", ".kea", ".rst", ".sdat", ".asc",
})


def georeference_files(out: str | os.PathLike, options: WarpOptions, crs: str | None = None
                       ) -> tuple[list[Path], list[Path]]:
    """The files beside an output image that georeference it: ``(written, stale)``.

    ``written``: those this run writes: with ``options.world_file`` the world file
    (:func:`rectify.raster.world_file_path`, ``x.png`` → ``x.pgw``) and, with a ``crs``
    too, ``x.prj``. ``stale``: those it does not write that readers would take for the new
    image's (they describe an earlier one; whether they exist is not looked at):

    - world files, in the order GDAL looks for them (``GDALReadWorldFile``): the
      derived extension (``x.pgw``; GDAL tries its upper case too), the extension plus
      ``w`` (``x.pngw``), then ``x.wld``. Readers take the first that exists, so when
      this run writes one, the others are never read and are left alone;
    - ``x.prj``, which ArcGIS, GeoTools, MapServer and others read beside a world file
      (GDAL's PNG and JPEG drivers do not, so QGIS takes the CRS from elsewhere).

    ``x.wld`` and ``x.prj`` carry the base name alone: they may belong to any image
    ``x.EXT`` beside (``x.tif`` with its own ``x.prj``). While such another image
    exists (an extension of :data:`_IMAGE_EXTENSIONS`, any case), they are its, not
    stale, and never removed.
    """
    out = Path(out)
    world = raster.world_file_path(out)
    prj = out.with_suffix(".prj")
    prjs = [prj, out.with_suffix(".PRJ")]
    if options.world_file:
        written = [world, *([prj] if crs else [])]
        stale = [] if crs else prjs
    else:
        written, stale = [], [*raster.georeferencing_files(out), *prjs]
    stale = [p for p in dict.fromkeys(stale) if p not in written]
    shared = {out.with_suffix(".wld"), out.with_suffix(".WLD"), *prjs}
    if any(p in shared for p in stale) and _another_image(out):
        stale = [p for p in stale if p not in shared]
    return written, stale


def _another_image(out: Path) -> bool:
    """Whether an image other than ``out`` with its base name exists beside it."""
    try:
        names = os.listdir(out.parent)
    except OSError:
        return False
    for name in names:
        other = out.parent / name
        if (Path(name).stem == out.stem and Path(name).suffix.lower() in _IMAGE_EXTENSIONS
                and name != out.name and not _same_file(other, out)):
            return True
    return False


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def rectify_file(
    image_path: str | os.PathLike,
    points_path: str | os.PathLike,
    out: str | os.PathLike,
    grid: GridOptions | None = None,
    *,
    options: WarpOptions = WarpOptions(),
    refine: bool = False,
    robust: str | None = None,
    report: str | os.PathLike | None = None,
    overlay: str | os.PathLike | None = None,
    **grid_args,
) -> WarpResult:
    """Rectify an image onto the object plane of its 2D control points (``rectify warp``).

    The image, its world file and ``.prj``, the ``report`` and the ``overlay`` are all
    computed before any is written, and appear together or not at all
    (:func:`write_output`). The points of a QGIS ``.points`` file are taken in the
    stored pixel order (see the module notes): ``options.ignore_exif`` is set for them.
    """
    image_path = Path(image_path)
    grid = _grid_options(grid, grid_args)
    pts = points_io.read(points_path)
    if pts.dim != 2:
        raise InputError(
            f"{points_path}: the control points have 3D object coordinates; use "
            "`rectify ortho` to rectify onto a plane or a terrain"
        )
    if pts.qgis_rows is not None:
        options = replace(options, ignore_exif=True)
    check_output(image_path, out, options, inputs=(points_path,), extras=(report, overlay),
                 images=(overlay,), crs=pts.crs)
    mapping = fit_points(pts, refine=refine, robust=robust)
    sign = float(mapping.front_sign)
    image_size = None
    if grid.needs_image_size():
        image_size = raster.image_size(image_path, ignore_exif=options.ignore_exif)
    grid = plan_grid(mapping, pts, grid, image_size=image_size)
    pixels, result = warp_pixels(image_path, mapping.matrix, grid, out, options,
                                 valid_sign=sign, crs=pts.crs)
    result.extra["points"] = str(points_path)
    result.extra["rms"] = float(mapping.rms)
    if pts.qgis_rows is not None:
        result.extra["qgis_rows"] = pts.qgis_rows
    extras = []
    if report is not None:
        extras.append((report, report_text(pts, mapping, result)))
    if overlay is not None:
        from rectify.overlay import overlay_pixels

        picture, _ = overlay_pixels(image_path, pts, mapping, grid,
                                    ignore_exif=options.ignore_exif, valid_sign=sign,
                                    max_pixels=options.max_pixels)
        extras.append((overlay, picture))
    write_output(out, pixels, grid, options, crs=pts.crs, extras=extras)
    return result


# ---------------------------------------------------------------- ortho


def _read_3d_points(points_path: str | os.PathLike, refine: bool, robust: str | None):
    pts = points_io.read(points_path)
    if pts.dim != 3:
        raise InputError(
            f"{points_path}: the control points have 2D object coordinates; `rectify ortho` "
            "needs 3D points (x, y, z columns); for one plane with 2D points use `rectify warp`"
        )
    return pts, fit_points(pts, refine=refine, robust=robust)


def rectify_plane(
    image_path: str | os.PathLike,
    points_path: str | os.PathLike,
    out: str | os.PathLike,
    *,
    plane: Plane | str,
    grid: GridOptions | None = None,
    options: WarpOptions = WarpOptions(),
    refine: bool = False,
    robust: str | None = None,
    report: str | os.PathLike | None = None,
    **grid_args,
) -> WarpResult:
    """Rectify a photograph onto one plane of a 3D scene (``rectify ortho --plane``).

    The 11-parameter mapping is fitted to the 3D control points, restricted to the plane
    (:func:`plane_homography`) and warped by :func:`rectify.pipeline.warp_file`, the same
    tiled warp as ``rectify warp``. The output is in plane coordinates (x = u, y = v); a
    world file refers to them, and a ``.prj`` is written only for planes ``z = C``, whose
    (u, v) are the object's map coordinates.

    Parameters
    ----------
    image_path, points_path, out : paths
        The photograph, the 3D control points (.csv with a z column, or .json), the output.
    plane : Plane or str
        A :class:`Plane` or its text (:meth:`Plane.parse`, ``mean`` over the used points).
    extent, resolution, size
        As in :func:`plan_plane_grid`.
    options : WarpOptions
    refine, robust
        As in :meth:`rectify.projective.ProjectiveMapping.fit`.
    report : path, optional
        Write the adjustment, the camera, the plane and the grid as JSON.

    Raises
    ------
    InputError
        2D control points, too few points, a malformed plane, bad options.
    DegenerateError
        Coplanar 3D points, a plane seen edge-on or from behind, an extent outside what the
        camera saw.
    OutputError
        The output (or report, world file) exists without ``overwrite``.
    """
    image_path = Path(image_path)
    spec = _grid_options(grid, grid_args)
    if spec.extent == "dem":
        raise OptionError(("extent",), "'dem' needs a DEM (--dem)")
    check_output(image_path, out, options, inputs=(points_path,), extras=(report,))
    pts, mapping = _read_3d_points(points_path, refine, robust)
    used = pts.used().object
    if isinstance(plane, str):
        plane = Plane.parse(plane, used)
    image_size = raster.image_size(image_path, ignore_exif=options.ignore_exif)
    # the plane is looked at where the control points show it: on it, or projected onto it
    near = near_plane(plane, used)
    ref = plane.to_plane(used[near] if near.sum() >= 3 else used).mean(axis=0)
    angle = check_plane_view(mapping, plane, ref)
    grid, info = plan_plane_grid(mapping, plane, used, extent=spec.extent or "points",
                                 resolution=spec.resolution, size=spec.size,
                                 image_size=image_size)
    H = plane_homography(mapping, plane)
    check_plane_seen(H, mapping.front_sign, grid, image_size, plane.name)
    crs = pts.crs if plane.is_map else None
    pixels, result = warp_pixels(image_path, H, grid, out, options,
                                 valid_sign=float(mapping.front_sign), crs=crs)
    result.extra.update({"points": str(points_path), "plane": plane.to_dict(),
                         "view_angle_deg": math.degrees(angle), **info})
    return _finish(result, pixels, pts, mapping, report, options, crs)


def _finish(result: WarpResult, pixels: np.ndarray, pts, mapping: ProjectiveMapping, report,
            options: WarpOptions, crs: str | None) -> WarpResult:
    """Add the recovered camera to the result, and write the image, its world file and
    ``.prj`` and the report together (:func:`rectify.pipeline.write_output`)."""
    camera = _camera_or_none(mapping)
    if camera is not None:
        result.extra["camera"] = camera.to_dict()
    extras = [] if report is None else [(report, report_text(pts, mapping, result))]
    write_output(result.output, pixels, result.grid, options, crs=crs, extras=extras)
    return result


def _camera_or_none(mapping: ProjectiveMapping) -> CameraEstimate | None:
    try:
        return recover_camera(mapping)
    except DegenerateError:
        return None


def orthorectify(
    image_path: str | os.PathLike,
    points_path: str | os.PathLike,
    dem_path: str | os.PathLike,
    out: str | os.PathLike,
    grid: GridOptions | None = None,
    *,
    options: WarpOptions = WarpOptions(),
    nodata: float | None = None,
    visibility: bool = True,
    refine: bool = False,
    robust: str | None = None,
    report: str | os.PathLike | None = None,
    tile: int = DEFAULT_ORTHO_TILE,
    **grid_args,
) -> WarpResult:
    """Orthorectify a photograph over a DEM (``rectify ortho --dem``).

    The 11-parameter mapping is fitted to the 3D control points; the DEM (a single-band
    raster with a world file, :meth:`Dem.read`) lifts every output pixel onto the terrain,
    :func:`orthorectify_array` samples the image there, and the result is written
    atomically by :func:`rectify.pipeline.write_output` (world file and ``.prj`` with
    ``options.world_file``).

    Parameters
    ----------
    extent, resolution, size
        As in :func:`plan_dem_grid` (default: the DEM's own grid).
    options : WarpOptions
        Interpolation, background, size limit, EXIF, quality, overwrite, world file,
        antialiasing (the source is decoded reduced when the orthophoto is more than about
        2x coarser than it everywhere).
    nodata : float, optional
        DEM value meaning "no data".
    visibility : bool
        Turn output pixels the terrain hides from the camera into background.
    refine, robust, report
        As in :func:`rectify_plane`.
    tile : int
        Output tile edge of the remap.

    Raises
    ------
    InputError
        2D or too few control points, a DEM that is not single-band or has no world file.
    DegenerateError
        Coplanar points; no output pixel seen by the camera.
    OutputError
        Existing output without ``overwrite``; an output larger than the limit.
    """
    image_path = Path(image_path)
    spec = _grid_options(grid, grid_args, extent=None)
    check_output(image_path, out, options, inputs=(points_path, dem_path,
                                                   raster.world_file_path(dem_path)),
                 extras=(report,))
    dem = Dem.read(dem_path, nodata=nodata, max_pixels=options.max_pixels)
    pts, mapping = _read_3d_points(points_path, refine, robust)
    image_size = raster.image_size(image_path, ignore_exif=options.ignore_exif)
    grid = plan_dem_grid(dem, mapping, pts.used().object, extent=spec.extent,
                         resolution=spec.resolution, size=spec.size, image_size=image_size)
    grid.check_size(options.max_pixels)
    check_dem_seen(dem, mapping, grid, image_size)
    factor = 1
    if options.antialias and options.interp != "nearest":
        factor = dem_reduction(mapping, dem, grid)
    img = raster.read_image(image_path, ignore_exif=options.ignore_exif, reduce=factor,
                            max_pixels=options.max_pixels)
    pixels, stats = orthorectify_array(
        img.pixels, mapping, dem, grid, source_from_image=img.reduced_from_full,
        image_size=image_size, interp=options.interp,
        background=parse_background(options.background), visibility=visibility, tile=tile,
    )
    if stats.seen == 0:
        raise DegenerateError(
            f"the orthophoto lies outside what the camera saw: of {stats.pixels} pixels, "
            f"{stats.no_terrain} have no terrain, {stats.outside} are outside the image or "
            f"behind the camera, {stats.hidden} are hidden by the terrain; the output would "
            "be background only"
        )
    result = WarpResult(Path(out), grid, img.scale, tuple(img.pixels.shape), img.orientation)
    written, _ = georeference_files(out, options, pts.crs)
    result.world_file = written[0] if written else None
    result.prj = written[1] if len(written) > 1 else None
    result.extra.update({"points": str(points_path), "dem": dem.to_dict(),
                         "pixels": stats.to_dict(), "visibility": visibility})
    return _finish(result, pixels, pts, mapping, report, options, pts.crs)


# ---------------------------------------------------------------- verticals


@dataclass
class VerticalsResult:
    """What :func:`correct_file` did. Angles in radians; ``*_deg`` properties in degrees.

    Attributes
    ----------
    image : Path
    image_size : (width, height) of the source as shown (EXIF orientation applied unless
        ignored).
    tilt, roll, pan : float
        The camera angles used (α, β and ε; pan 0 when not corrected).
    estimated : tuple of str
        Which of ``"tilt"``, ``"roll"``, ``"pan"`` were estimated from the image.
    focal_px : float
    focal_source : str
        See :func:`focal_length`.
    strength, aspect : float
    crop : bool
    homography : (3, 3) ndarray
        ``image_from_corrected`` (:func:`correction_homography`).
    grid : OutputGrid
    detected : int or None
        Segments detected (auto only).
    vertical, horizontal : VanishingPoint or None
        The vanishing points behind the estimate.
    horizontal_elevation : float or None
        See :func:`pan_from_vanishing_point`.
    warp : WarpResult or None
        None for a dry run.
    """

    image: Path
    image_size: tuple[int, int]
    tilt: float
    roll: float
    pan: float
    estimated: tuple[str, ...]
    focal_px: float
    focal_source: str
    strength: float
    aspect: float
    crop: bool
    homography: np.ndarray
    grid: OutputGrid
    detected: int | None = None
    vertical: VanishingPoint | None = None
    horizontal: VanishingPoint | None = None
    horizontal_elevation: float | None = None
    warp: WarpResult | None = None

    @property
    def tilt_deg(self) -> float:
        return math.degrees(self.tilt)

    @property
    def roll_deg(self) -> float:
        return math.degrees(self.roll)

    @property
    def pan_deg(self) -> float:
        return math.degrees(self.pan)

    @property
    def segments(self) -> int | None:
        """Segments supporting the vertical vanishing point (auto only)."""
        return None if self.vertical is None else self.vertical.n_inliers

    @property
    def spread_deg(self) -> float | None:
        """Residual spread of the supporting segments, degrees (auto only)."""
        return None if self.vertical is None else math.degrees(self.vertical.spread)

    def to_dict(self) -> dict:
        angles = {}
        for name in ("tilt", "roll", "pan"):
            value = getattr(self, name)
            angles[name] = {"rad": value, "deg": math.degrees(value),
                            "estimated": name in self.estimated}
        return {
            "image": str(self.image),
            "image_size": list(self.image_size),
            "mode": "auto" if self.estimated else "manual",
            **angles,
            "delta_deg": -math.degrees(self.strength * self.tilt),
            "epsilon_deg": math.degrees(self.strength * self.pan),
            "focal_px": self.focal_px,
            "focal_source": self.focal_source,
            "strength": self.strength,
            "aspect": self.aspect,
            "crop": self.crop,
            "segments_detected": self.detected,
            "vertical_vanishing_point": (None if self.vertical is None
                                         else self.vertical.to_dict()),
            "horizontal_vanishing_point": (None if self.horizontal is None
                                           else self.horizontal.to_dict()),
            "horizontal_elevation_deg": (None if self.horizontal_elevation is None
                                         else math.degrees(self.horizontal_elevation)),
            "image_from_corrected": self.homography.tolist(),
            "grid": self.grid.to_dict(),
            "dry_run": self.warp is None,
            "output": None if self.warp is None else self.warp.to_dict(),
        }


def correct_file(image_path, out, verticals: VerticalsOptions | None = None, *,
                 options=WarpOptions(), report=None, dry_run=False,
                 **verticals_args) -> VerticalsResult:
    """Correct the converging verticals of an image file (``rectify verticals``).

    Manual: the camera's ``tilt`` α and ``roll`` β (and ``pan`` ε) are given. Automatic
    (``auto=True``): tilt and roll are estimated with :func:`estimate_angles`. The pan is
    ``None`` (not corrected, ε = 0), a number, or ``"auto"``: estimated from the
    horizontal vanishing point, with the given or the estimated tilt and roll. Then one
    warp through :func:`rectify.pipeline.warp_pixels` with :func:`correction_homography`
    onto :func:`corrected_grid`, written with its report, both or neither
    (:func:`rectify.pipeline.write_output`).

    Parameters
    ----------
    image_path : path
        The source image.
    out : path or None
        The output image (None only for a dry run). Never overwritten without
        ``options.overwrite``; written atomically.
    tilt : float or None
        α, radians, positive looking up; |α| < π/2. Required unless ``auto``.
    roll : float
        β, radians; must stay 0 with ``auto``.
    pan : float, "auto" or None
        ε, radians, |ε| < π/2 (see :func:`correction_homography`).
    auto : bool
        Estimate tilt and roll from the image.
    focal_px, focal_mm, sensor_width_mm : float or None
        The focal length (see :func:`focal_length`); with none, the EXIF.
    strength : float
        0..1, the fraction of the tilted-viewplane angles applied (module notes).
    aspect : float
        Scale of the output's vertical axis, > 0.
    crop : bool
        Keep the largest axis-aligned rectangle of valid pixels.
    options : WarpOptions
        Interpolation, background, quality, size limit, EXIF orientation, overwriting,
        antialiasing, as for ``rectify warp``.
    report : path or None
        Write :meth:`VerticalsResult.to_dict` as JSON (also on a dry run).
    dry_run : bool
        Estimate and plan the output, write no image.

    Returns
    -------
    VerticalsResult

    Raises
    ------
    InputError
        Conflicting or missing angles, no focal length, bad values.
    DegenerateError
        Too few supporting lines for an estimate.
    HorizonError
        The correction would fold the image.
    OutputError
        The output exists, cannot be written or would be too large.
    """
    image_path = Path(image_path)
    if verticals is None:
        verticals = VerticalsOptions(**verticals_args)
    elif verticals_args:
        raise TypeError(f"give verticals or {', '.join(verticals_args)}, not both")
    v = verticals
    auto, auto_pan = v.auto, v.auto_pan
    tilt_value, roll_value = v.tilt, v.roll
    pan_value = v.pan if isinstance(v.pan, float) else 0.0
    strength, aspect, crop = v.strength, v.aspect, v.crop
    if not dry_run and out is None:
        raise InputError("expected an output image (or a dry run)")
    check_output(image_path, None if dry_run else out, options, extras=(report,))

    width, height = raster.image_size(image_path, ignore_exif=options.ignore_exif)
    f_px, f_source = focal_length(image_path, width, height, focal_px=v.focal_px,
                                  focal_mm=v.focal_mm, sensor_width_mm=v.sensor_width_mm)
    frame = PixelFrame(width, height, f_px)

    estimated: list[str] = []
    found = None
    if auto or auto_pan:
        pixels = raster.read_image(image_path, ignore_exif=options.ignore_exif,
                                   max_pixels=options.max_pixels).pixels
        if auto:
            found = estimate_angles(pixels, frame, pan=auto_pan)
            tilt_value, roll_value = found.tilt, found.roll
            estimated += ["tilt", "roll"]
        else:
            found = estimate_angles(pixels, frame, pan=True, tilt=tilt_value, roll=roll_value)
        del pixels
        if auto_pan:
            pan_value = found.pan
            estimated.append("pan")

    H = correction_homography(frame, tilt_value, roll_value, pan_value, strength, aspect)
    grid = corrected_grid(H, frame, crop=crop, interp=options.interp,
                          max_pixels=options.max_pixels)
    result = VerticalsResult(
        image=image_path, image_size=(width, height), tilt=tilt_value, roll=roll_value,
        pan=pan_value, estimated=tuple(estimated), focal_px=f_px, focal_source=f_source,
        strength=strength, aspect=aspect, crop=bool(crop), homography=H, grid=grid,
        detected=None if found is None else found.detected,
        vertical=None if found is None else found.vertical,
        horizontal=None if found is None else found.horizontal,
        horizontal_elevation=None if found is None else found.horizontal_elevation,
    )
    if dry_run:
        if report is not None:
            write_text(report, json.dumps(result.to_dict(), indent=2) + "\n",
                       overwrite=options.overwrite)
        return result
    pixels, result.warp = warp_pixels(image_path, H, grid, out, options, valid_sign=1.0)
    extras = [] if report is None else [(report, json.dumps(result.to_dict(), indent=2) + "\n")]
    write_output(out, pixels, grid, options, extras=extras)  # image and report together
    return result
