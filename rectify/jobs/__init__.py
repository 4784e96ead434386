"""Whole jobs on files: points file → mapping → output grid → warp → image file.

Every job checks its outputs once (:func:`check_output`) and writes them together
(:func:`write_output`). The jobs of :mod:`.ortho` and :mod:`.verticals` load on first use.

Conventions of :mod:`rectify.warp`: image ``(col, row)``, pixel centres at integers, y down;
object x right/east, y up/north; an extent bounds pixel edges. Control points refer to the
image as shown (EXIF orientation applied) unless ``WarpOptions.ignore_exif``; those of a
QGIS ``.points`` file to the stored pixels (GDAL ignores the orientation).
"""

from __future__ import annotations

import importlib
import json
import math
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from rectify import points as points_io
from rectify.checks import as_option
from rectify.errors import DegenerateError, InputError, OptionError, OutputError
from rectify.files import RUN_START, OutputSet, check_distinct, check_writable, remove_leftovers
from rectify.georef import (
    aux_xml,
    aux_xml_path,
    georeferencing_files,
    parse_crs,
    world_file_path,
    write_prj,
    write_world_file,
)
from rectify.image.codecs import DEFAULT_MAX_PIXELS, Image, image_size, read_image, write_image
from rectify.image.formats import check_tiff_compression, check_writable_format
from rectify.jobs.lenses import camera_lens, check_lens_options, fit_with_lens
from rectify.lens import Lens
from rectify.projective import ProjectiveMapping
from rectify.sampler import INTERPOLATIONS
from rectify.warp import (
    DEFAULT_TILE,
    GridOptions,
    OutputGrid,
    footprint_meets,
    footprint_text,
    ideal_bounds,
    image_extent,
    local_scale,
    parse_background,
    reduction_factor,
    sees_source,
    warp_array,
)

__all__ = [
    "WarpOptions", "GridOptions", "VerticalsOptions",
    "WarpResult", "PointsResult", "PlaneResult", "OrthoResult", "VerticalsResult",
    "fit_points", "solve_points", "solve_file", "solve_report", "report_text", "plan_grid",
    "check_output", "crs_text",
    "check_background_format",
    "georeference_files", "warp_pixels", "write_output", "warp_file", "rectify_file",
    "rectify_plane", "orthorectify", "correct_file",
]

_ALPHA_FORMATS = (".png", ".tif", ".tiff", ".webp")
_GEOTIFF = (".tif", ".tiff")

_LAZY = {name: module for module, names in (
    ("ortho", ("PlaneResult", "OrthoResult", "rectify_plane", "orthorectify")),
    ("verticals", ("VerticalsOptions", "VerticalsResult", "correct_file"))) for name in names}


def __getattr__(name):
    if name in _LAZY:
        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass(frozen=True)
class WarpOptions:
    """Options shared by every command that writes a warped image.

    ``compress`` and ``cog`` apply to ``.tif`` outputs: the compression
    (:data:`~rectify.image.formats.TIFF_COMPRESSIONS`; default deflate for a GeoTIFF,
    OpenCV's LZW for a TIFF without a CRS) and a cloud-optimised GeoTIFF written through
    rasterio (:func:`rectify.image.cog.write_cog`, extra ``geo``).
    """

    interp: str = "linear"
    background: str | None = None
    max_pixels: int = DEFAULT_MAX_PIXELS
    ignore_exif: bool = False
    quality: int | None = None
    overwrite: bool = False
    world_file: bool = False
    antialias: bool = True
    tile: int = DEFAULT_TILE
    compress: str | None = None
    cog: bool = False

    def __post_init__(self):
        if self.interp not in INTERPOLATIONS:
            raise OptionError(("interp",), f"expected one of {', '.join(INTERPOLATIONS)}, "
                              f"got {self.interp!r}")
        as_option(lambda v, _: parse_background(v), self.background, "background")
        if self.max_pixels < 1:
            raise OptionError(("max_pixels",),
                              f"expected a positive number, got {self.max_pixels}")
        if self.quality is not None and not 1 <= self.quality <= 100:
            raise OptionError(("quality",), f"expected 1..100, got {self.quality}")
        if self.compress is not None:
            check_tiff_compression(self.compress)


def _given_or(kind: type, given, args: dict, name: str, **defaults):
    """``given``, or a ``kind`` of the keyword arguments ``args`` over ``defaults``."""
    if given is None:
        return kind(**{**defaults, **args})
    if args:
        raise TypeError(f"give {name} or {', '.join(args)}, not both")
    return given


def _path_or_none(path) -> str | None:
    return None if path is None else str(path)


@dataclass(kw_only=True)
class WarpResult:
    """What :func:`warp_file` did; ``reduction`` is the source's decoding scale."""

    output: Path
    grid: OutputGrid
    reduction: int
    source_shape: tuple[int, ...]
    orientation: int
    world_file: Path | None = None
    prj: Path | None = None
    aux_xml: Path | None = None

    def to_dict(self) -> dict:
        return {"output": str(self.output), "grid": self.grid.to_dict(),
                "source_reduction": self.reduction, "source_shape": list(self.source_shape),
                "exif_orientation": self.orientation,
                "world_file": _path_or_none(self.world_file), "prj": _path_or_none(self.prj),
                "aux_xml": _path_or_none(self.aux_xml), **self._fields()}

    def _fields(self) -> dict:
        return {}


@dataclass(kw_only=True)
class PointsResult(WarpResult):
    """What :func:`rectify_file` did: also its control points and their fit."""

    points: Path
    rms: float
    qgis_rows: str | None = None

    def _fields(self) -> dict:
        qgis = {} if self.qgis_rows is None else {"qgis_rows": self.qgis_rows}
        return {"points": str(self.points), "rms": self.rms, **qgis}


def fit_points(pts: points_io.ControlPoints, *, refine: bool = False,
               robust: str | None = None) -> ProjectiveMapping:
    """Fit the 8- or 11-parameter mapping to the enabled control points
    (:meth:`ProjectiveMapping.fit`)."""
    used = pts.used()
    used.require(4 if pts.dim == 2 else 6)
    return ProjectiveMapping.fit(
        used.object, used.image, names=used.names, refine=refine, robust=robust
    )


def solve_report(pts: points_io.ControlPoints, mapping: ProjectiveMapping, *,
                 lens: Lens | None = None, extra: dict | None = None) -> dict:
    """The adjustment of ``mapping`` to ``pts`` as plain data (``rectify solve --json``):
    ``points`` in file order with the file's ``index``, disabled ones as check points
    (in the frame of the fit's residuals with a ``lens``: ideal or observed pixels), and
    ``extra`` (what a fit with a lens adds: ``camera``, ``distortion``)."""
    doc = mapping.to_dict()
    rep = doc["report"]
    by_name = {p["name"]: p for p in rep["points"]}
    fitted_all, observed = mapping(pts.object), pts.image
    if lens is not None and (extra or {}).get("residuals", "").startswith("ideal"):
        observed = lens.undistort(pts.image, strict=False)  # the frame the fit is in
    elif lens is not None:
        fitted_all = lens.distort_within(fitted_all)
    points = []
    for i, name in enumerate(pts.names):
        if pts.enabled[i] and name in by_name:
            entry = {**by_name[name], "enabled": True}
        else:  # disabled, or rejected by snooping a fit with a lens (not in its report)
            entry = {
                "name": name, "object": pts.object[i].tolist(), "image": pts.image[i].tolist(),
                "fitted": _none_if_nan(fitted_all[i]),
                "residual": _none_if_nan(observed[i] - fitted_all[i]),
                "enabled": bool(pts.enabled[i]), "rejected": bool(pts.enabled[i]),
            }
        points.append({**entry, "index": i})
    return {
        "model": _model_name(doc["n_params"], extra or {}),
        "points_file": _path_or_none(pts.source),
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
        **(extra or {}),
    }


def _model_name(n_params: int, extra: dict) -> str:
    if "resection" in extra:
        return "space resection (6 parameters, known camera)"
    if "distortion" in extra:
        terms = list(extra["distortion"]["terms"])
        return f"{n_params}-parameter with {', '.join(terms)}"
    return f"{n_params}-parameter"


def solve_file(points_path: str | os.PathLike, *, image: str | os.PathLike | None = None,
               camera=None, estimate_distortion: str | None = None, refine: bool = False,
               robust: str | None = None) -> dict:
    """The report of ``rectify solve`` on a points file (:func:`solve_points`). ``camera``
    and ``estimate_distortion`` (as for :func:`rectify_file`) need the ``image`` for its
    size (only its header is read)."""
    estimate = check_lens_options(estimate_distortion, robust)
    if image is None and (camera is not None or estimate is not None):
        raise OptionError(("image",), "--camera and --estimate-distortion need the image's "
                          "size: give the photograph with --image (only its header is read)")
    pts = points_io.read(points_path)
    ignore = pts.qgis_rows is not None  # QGIS points refer to the stored pixels
    lens = camera_lens(camera, image, ignore_exif=ignore)
    size = None if image is None else image_size(image, ignore_exif=ignore)
    report, _ = solve_points(pts, lens, estimate=estimate, image_size=size, refine=refine,
                             robust=robust)
    return report


def solve_points(pts: points_io.ControlPoints, lens: Lens | None = None, *,
                 estimate: str | None = None, image_size: tuple[int, int] | None = None,
                 refine: bool = False, robust: str | None = None):
    """The report of ``rectify solve`` for ``pts`` (:func:`solve_report` of
    :func:`.lenses.fit_with_lens`, with the camera recovered from an 11-parameter mapping)
    and the fit."""
    fit = fit_with_lens(pts, lens, estimate=estimate, image_size=image_size, refine=refine,
                        robust=robust)
    report = solve_report(pts, fit.mapping, lens=fit.lens, extra=fit.report)
    if pts.dim == 3 and "camera" not in report:
        from rectify.resection import recover_camera

        try:
            report["camera"] = recover_camera(fit.mapping).to_dict()
        except DegenerateError as exc:  # an affine or mirrored mapping has no camera
            report["camera"] = {"error": str(exc)}
    return report, fit


def _none_if_nan(v: np.ndarray):
    return None if not np.all(np.isfinite(v)) else [float(a) for a in v]


def report_text(pts: points_io.ControlPoints, mapping: ProjectiveMapping,
                result: WarpResult, *, lens: Lens | None = None, extra: dict | None = None
                ) -> str:
    """The ``--report`` JSON: the adjustment (:func:`solve_report`) and what the warp did."""
    doc = {"adjustment": solve_report(pts, mapping, lens=lens, extra=extra), **result.to_dict()}
    return json.dumps(doc, indent=2) + "\n"


def _default_resolution(mapping: ProjectiveMapping, object_points: np.ndarray) -> float:
    """Object units per pixel: 1 / the median :func:`rectify.warp.local_scale` at the points."""
    res = 1.0 / float(np.median(local_scale(mapping.matrix, object_points)))
    if not (math.isfinite(res) and res > 0):
        raise DegenerateError("cannot derive a resolution from the control points")
    return res


def plan_grid(mapping: ProjectiveMapping, pts: points_io.ControlPoints, spec: GridOptions,
               image_size: tuple[int, int] | None, lens: Lens | None = None) -> OutputGrid:
    """The output grid of ``rectify warp``; ``"image"``: the footprint clipped to the
    points' box grown 4 times its size each way."""
    obj = pts.used().object[:, :2]
    lo, hi = obj.min(axis=0), obj.max(axis=0)
    box = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
    if spec.extent == "points":
        ext = box
    elif spec.extent == "image":
        dx, dy = box[2] - box[0], box[3] - box[1]
        limit = (box[0] - 4 * dx, box[1] - 4 * dy, box[2] + 4 * dx, box[3] + 4 * dy)
        ext = image_extent(mapping, image_size, float(mapping.front_sign), limit, lens)
    else:
        ext = spec.extent
        if not footprint_meets(mapping, image_size, ext, lens):
            raise InputError(
                f"--extent {','.join(f'{v:g}' for v in ext)} lies outside the image's "
                f"footprint on the object plane"
                f"{footprint_text(mapping.matrix, image_size, mapping.front_sign, lens)}: the "
                "output would be background only")
    if spec.size is not None:
        return OutputGrid.from_size(ext, *spec.size)
    return OutputGrid.from_resolution(ext, spec.resolution or _default_resolution(mapping, obj))


def check_output(image_path: str | os.PathLike, out: str | os.PathLike | None,
                 options: WarpOptions, *, inputs=(), extras=(), images=(),
                 crs: str | None = None, shape: tuple[int, int] | None = None) -> None:
    """Refuse the outputs of a job before any work: ``out`` (None for a dry run), the
    ``extras`` and the georeferencing files must be distinct from the inputs and each
    other, new unless ``overwrite``, writable, and in formats that hold them."""
    image_path = Path(image_path)
    extras = [Path(p) for p in extras if p is not None]
    for path in ([] if out is None else [Path(out)]) + extras:
        check_writable(path, options.overwrite)
    if out is not None:
        _writable_crs(out, options, crs)
    written, stale = ([], []) if out is None else _georeferencing(out, options, crs)
    if out is not None:
        _check_not_the_inputs_own(image_path, out, [*written, *stale])
    outputs = ([] if out is None else [Path(out)]) + written + extras
    check_distinct([image_path, *inputs], outputs + stale)
    for path in written:
        check_writable(path, options.overwrite)
    _refuse_stale(stale, out, options)
    if out is not None:
        check_writable_format(out, shape=shape, quality=options.quality,
                              compress=options.compress)
        check_background_format(out, options)
        _check_cog(out, options)
    for path in images:
        if path is not None:
            check_writable_format(path)


def _check_cog(out, options: WarpOptions) -> None:
    if not options.cog:
        return
    if Path(out).suffix.lower() not in _GEOTIFF:
        raise OptionError(("cog",), f"{out}: a cloud-optimised GeoTIFF is named .tif or .tiff")
    from rectify.image.cog import rasterio_module

    rasterio_module()  # installed, before any work


def check_background_format(out: str | os.PathLike, options: WarpOptions) -> None:
    """Refuse ``--background transparent`` for an output format without alpha."""
    if (parse_background(options.background) == "transparent"
            and Path(out).suffix.lower() not in _ALPHA_FORMATS):
        raise OutputError(
            f"{out}: --background transparent needs a format with alpha "
            f"({', '.join(_ALPHA_FORMATS)}), not {Path(out).suffix or 'no extension'}"
        )


def _check_not_the_inputs_own(image_path: Path, out, paths) -> None:
    """Refuse to replace or remove the input's own world file or ``.prj`` (``scan.prj`` of
    ``scan.jpg`` for ``-o scan.png``)."""
    own = {p.resolve() for p in (*georeferencing_files(image_path),
                                 image_path.with_suffix(".prj"))}
    for path in paths:
        if os.path.lexists(path) and path.resolve() in own:
            raise OutputError(f"{path}: belongs to the input {image_path} and would also "
                              f"georeference {out}; choose another output name")


def _georeferencing(out, options: WarpOptions, crs: str | None
                    ) -> tuple[list[Path], list[Path]]:
    """:func:`georeference_files`, with only the stale files that exist."""
    written, stale = georeference_files(out, options, crs)
    return written, [p for p in stale if os.path.lexists(p)]


def _refuse_stale(stale: list[Path], out, options: WarpOptions) -> None:
    if stale and not options.overwrite:
        raise OutputError(f"{stale[0]}: exists already and would georeference the new {out} "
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

    ``written``: with ``options.world_file`` the world file and, with a ``crs``, ``x.prj``
    and GDAL's ``x.png.aux.xml`` holding the CRS (GDAL ignores a ``.prj`` beside a
    raster); for a ``.tif`` with a CRS that has no EPSG code, its ``.aux.xml`` too (the
    WKT as given, beside the GeoTIFF's GeoKeys). ``stale``: the other files readers would
    take for the new image's (existing or not), but ``x.wld`` and ``x.prj`` while another
    image ``x.EXT`` beside owns them."""
    out = Path(out)
    prjs = [out.with_suffix(".prj"), out.with_suffix(".PRJ")]
    aux = [aux_xml_path(out)]
    if options.world_file:
        written = [world_file_path(out), *prjs[:1 if crs else 0]]
        stale = [] if crs else prjs
    else:
        written, stale = [], [*georeferencing_files(out), *prjs]
    tiff = out.suffix.lower() in _GEOTIFF
    if crs and ((options.world_file and not tiff) or (tiff and parse_crs(crs).epsg is None)):
        written += aux
    else:
        stale += aux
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
    return any(Path(name).stem == out.stem and Path(name).suffix.lower() in _IMAGE_EXTENSIONS
               and name != out.name and not _same_file(out.parent / name, out)
               for name in names)


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def crs_text(crs) -> str:
    """The text a job carries for ``--crs`` (``"EPSG:N"``, a WKT or a ``.prj`` file): the
    WKT when there is one, else ``"EPSG:N"``; an :class:`OptionError` on ``crs`` if it
    cannot be read."""
    try:
        found = parse_crs(crs)
    except InputError as exc:
        raise OptionError(("crs",), str(exc)) from None
    return found.wkt if found.wkt is not None else f"EPSG:{found.epsg}"


def _writable_crs(out, options: WarpOptions, crs: str | None) -> None:
    """Refuse a CRS that cannot be written where the output holds one: in a ``.tif``
    (GeoKeys) or, with a world file, in GDAL's ``.aux.xml``."""
    if not crs or not (options.world_file or Path(out).suffix.lower() in _GEOTIFF):
        return
    try:
        parse_crs(crs)
    except InputError as exc:
        raise InputError(f"the output's CRS (of the control points or the DEM) cannot be "
                         f"written into {out}'s georeferencing: {exc} (give one with --crs)"
                         ) from None


#: Folders swept of temporary files older than this process (once is enough: what a killed
#: writer leaves from now on is newer than RUN_START), so a batch lists each folder once.
_SWEPT: set[str] = set()


def write_output(out: str | os.PathLike, pixels: np.ndarray, grid: OutputGrid,
                 options: WarpOptions, *, crs: str | None = None, extras=()
                 ) -> tuple[Path | None, Path | None]:
    """Write a warped image, the files that georeference it (:func:`georeference_files`)
    and the ``extras`` (``(path, content)``: text, bytes or pixels), all or none of them
    (the image last), removing stale georeferencing files; returns the world file and
    ``.prj`` written. A ``.tif`` output with a ``crs`` is a GeoTIFF: tiled, compressed
    (``options.compress``, default deflate), with overviews beyond 2048 pixels, its
    transform and CRS inside (:func:`rectify.image.geotiff.write_geotiff`); with
    ``options.cog`` a cloud-optimised GeoTIFF (:func:`rectify.image.cog.write_cog`)."""
    out = Path(out)
    written, stale = _georeferencing(out, options, crs)
    _refuse_stale(stale, out, options)
    for one_per_folder in {p.parent: p for p in [out, *(Path(p) for p, _ in extras)]}.values():
        folder = os.path.abspath(one_per_folder.parent)
        if folder not in _SWEPT:
            remove_leftovers(one_per_folder, since=RUN_START, folder=True)
            _SWEPT.add(folder)
    world = prj = None
    with OutputSet(options.overwrite) as outputs:
        for path, content in extras:
            if isinstance(content, str):
                outputs.write_text(path, content)
            elif isinstance(content, bytes):
                outputs.write_bytes(path, content)
            else:
                write_image(path, content, outputs=outputs)
        if options.world_file:
            world = write_world_file(out, grid.world_file, outputs=outputs)
            if crs:
                prj = write_prj(out, crs, outputs=outputs)
        if aux_xml_path(out) in written:
            outputs.write_text(aux_xml_path(out), aux_xml(parse_crs(crs)))
        _write_image(out, pixels, grid, options, crs, outputs)
        for path in stale:
            outputs.remove(path)
    return world, prj


def _write_image(out: Path, pixels: np.ndarray, grid: OutputGrid, options: WarpOptions,
                 crs: str | None, outputs: OutputSet) -> None:
    """The output image: a COG, a GeoTIFF, a tiled TIFF (``compress``) or as OpenCV writes
    it."""
    geo = parse_crs(crs) if crs and out.suffix.lower() in _GEOTIFF else None
    transform = None if geo is None else grid.transform  # georeferenced with a CRS only
    kind = {"compress": options.compress or "deflate", "quality": options.quality,
            "outputs": outputs}
    if options.cog:
        from rectify.image.cog import write_cog

        write_cog(out, pixels, transform, geo, **kind)
    elif geo is not None or options.compress is not None:
        from rectify.image.geotiff import write_geotiff

        write_geotiff(out, pixels, transform, geo, **kind)
    else:
        write_image(out, pixels, quality=options.quality, outputs=outputs)


def _check_footprint(object_to_image: np.ndarray, grid: OutputGrid,
                     image_size: tuple[int, int], valid_sign: float,
                     lens: Lens | None = None) -> None:
    """Refuse a grid none of whose pixels the image reaches (:func:`sees_source`; through a
    lens, the box of its ideal image)."""
    if sees_source(object_to_image @ grid.object_from_grid, (grid.height, grid.width),
                   valid_sign=valid_sign, bounds=ideal_bounds(image_size, lens)):
        return
    x0, y0, x1, y1 = grid.extent
    raise DegenerateError(
        f"no output pixel falls inside the image: the output (x {x0:.6g} to {x1:.6g}, "
        f"y {y0:.6g} to {y1:.6g}) lies outside the image's footprint"
        f"{footprint_text(object_to_image, image_size, valid_sign, lens)} and would be "
        "background only")


def _result(kind, out, grid: OutputGrid, img: Image, options: WarpOptions, crs, **fields):
    """A result of ``kind`` naming the georeferencing files that will be written."""
    written, _ = georeference_files(out, options, crs)
    by_kind = {p.suffix.lower() if p.suffix.lower() in (".prj", ".xml") else "world": p
               for p in written}
    return kind(output=Path(out), grid=grid, reduction=img.scale,
                source_shape=tuple(img.pixels.shape), orientation=img.orientation,
                world_file=by_kind.get("world"), prj=by_kind.get(".prj"),
                aux_xml=by_kind.get(".xml"), **fields)


def warp_pixels(source: str | os.PathLike | Image, object_to_image: np.ndarray,
                grid: OutputGrid, out: str | os.PathLike, options: WarpOptions = WarpOptions(),
                *, valid_sign: float = 1.0, crs: str | None = None, lens: Lens | None = None
                ) -> tuple[np.ndarray, WarpResult]:
    """Warp an image file or decoded :class:`~rectify.image.codecs.Image` onto ``grid``,
    for :func:`write_output` to write to ``out``; the source is decoded reduced by a power
    of two where the output is coarser. Parameters as :func:`warp_file`."""
    out = Path(out)
    image = source if isinstance(source, Image) else None
    image_path = Path(source.path) if image is not None else Path(source)
    grid.check_size(options.max_pixels)
    check_writable_format(out, shape=(grid.height, grid.width), quality=options.quality,
                          compress=options.compress)
    object_to_image = np.asarray(object_to_image, dtype=np.float64)
    size = image.full_size if image is not None else image_size(
        image_path, ignore_exif=options.ignore_exif)
    _check_footprint(object_to_image, grid, size, valid_sign, lens)
    image_from_grid = object_to_image @ grid.object_from_grid
    factor = 1
    if options.antialias and options.interp != "nearest":
        factor = reduction_factor(image_from_grid, (grid.height, grid.width),
                                  valid_sign=valid_sign, lens=lens)
    if image is None or image.scale != factor:
        image = read_image(image_path, ignore_exif=options.ignore_exif, reduce=factor,
                           max_pixels=options.max_pixels)
    background = parse_background(options.background)
    # the warp adds alpha (grey becomes BGRA) for a transparent background
    channels = 4 if background == "transparent" else image.channels
    check_writable_format(out, shape=(grid.height, grid.width), dtype=image.pixels.dtype,
                          channels=channels, quality=options.quality, compress=options.compress)
    # a reduced decode rounds its size up: the source ends at the full image's edge
    full_w, full_h = image.full_size
    edges = np.array([[-0.5, -0.5, 1.0], [full_w - 0.5, full_h - 0.5, 1.0]])
    edges = edges @ image.reduced_from_full.T
    lo, hi = edges[:, :2].min(axis=0), edges[:, :2].max(axis=0)
    pixels = warp_array(
        image.pixels, image.reduced_from_full @ image_from_grid, (grid.height, grid.width),
        interp=options.interp, background=background, valid_sign=valid_sign,
        tile=options.tile, source_bounds=(lo[0], lo[1], hi[0], hi[1]),
        lens=None if lens is None else lens.transformed(image.reduced_from_full, image.width,
                                                         image.height),
    )
    return pixels, _result(WarpResult, out, grid, image, options, crs)


def warp_file(image_path: str | os.PathLike, object_to_image: np.ndarray, grid: OutputGrid,
              out: str | os.PathLike, options: WarpOptions = WarpOptions(), *,
              valid_sign: float = 1.0, crs: str | None = None,
              lens: Lens | None = None) -> WarpResult:
    """Warp an image file onto ``grid`` and write it atomically to ``out``.

    ``object_to_image``: the (3, 3) homography ``[col, row, 1]ᵀ ∝ H @ [x, y, 1]ᵀ``, onto
    ideal pixels that ``lens`` (at the image's full size, as shown) distorts if given;
    ``valid_sign``: the sign of its weight on the valid side of its horizon; ``crs``: the
    text of a ``.prj`` beside the world file."""
    check_output(image_path, out, options, crs=crs, shape=(grid.height, grid.width))
    pixels, result = warp_pixels(image_path, object_to_image, grid, out, options,
                                 valid_sign=valid_sign, crs=crs, lens=lens)
    write_output(out, pixels, grid, options, crs=crs)
    return result


def rectify_file(image_path: str | os.PathLike, points_path: str | os.PathLike,
                 out: str | os.PathLike, grid: GridOptions | None = None, *,
                 options: WarpOptions = WarpOptions(), refine: bool = False,
                 robust: str | None = None, report: str | os.PathLike | None = None,
                 overlay: str | os.PathLike | None = None, camera=None,
                 estimate_distortion: str | None = None, crs=None,
                 **grid_args) -> PointsResult:
    """Rectify an image onto the object plane of its 2D control points (``rectify warp``);
    a QGIS ``.points`` file sets ``options.ignore_exif``. ``camera``: a calibration file,
    a :class:`~rectify.lens.Lens` or ``"auto"`` (:func:`.lenses.camera_lens`);
    ``estimate_distortion``: ``"k1"`` or ``"k1,k2"`` (:func:`.lenses.fit_with_lens`);
    ``crs`` (``"EPSG:N"``, a WKT or a ``.prj`` file) overrides the points' own."""
    grid = _given_or(GridOptions, grid, grid_args, "grid", extent="points").without_dem()
    estimate = check_lens_options(estimate_distortion, robust)
    crs = None if crs is None else crs_text(crs)
    pts = points_io.read(points_path)
    if crs is not None:
        pts = replace(pts, crs=crs)
    if pts.dim != 2:
        raise InputError(
            f"{points_path}: the control points have 3D object coordinates; use "
            "`rectify ortho` to rectify onto a plane or a terrain"
        )
    if pts.qgis_rows is not None:
        options = replace(options, ignore_exif=True)
    check_output(image_path, out, options, inputs=(points_path,), extras=(report, overlay),
                 images=(overlay,), crs=pts.crs)
    lens = camera_lens(camera, image_path, ignore_exif=options.ignore_exif)
    size = None
    if grid.extent != "points" or lens is not None or estimate is not None:
        size = image_size(image_path, ignore_exif=options.ignore_exif)
    fit = fit_with_lens(pts, lens, estimate=estimate, image_size=size, refine=refine,
                        robust=robust)
    mapping, lens = fit.mapping, fit.lens
    sign = float(mapping.front_sign)
    out_grid = plan_grid(mapping, pts, grid, size, lens)
    pixels, warped = warp_pixels(image_path, mapping.matrix, out_grid, out, options,
                                 valid_sign=sign, crs=pts.crs, lens=lens)
    result = PointsResult(**vars(warped), points=Path(points_path), rms=float(mapping.rms),
                          qgis_rows=pts.qgis_rows)
    extras = [] if report is None else [
        (report, report_text(pts, mapping, result, lens=lens, extra=fit.report))]
    if overlay is not None:
        from rectify.overlay import overlay_pixels

        picture, _ = overlay_pixels(image_path, pts, mapping, out_grid,
                                    ignore_exif=options.ignore_exif, valid_sign=sign,
                                    max_pixels=options.max_pixels, lens=lens)
        extras.append((overlay, picture))
    write_output(out, pixels, out_grid, options, crs=pts.crs, extras=extras)
    return result
