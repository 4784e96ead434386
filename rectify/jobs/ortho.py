"""The jobs of ``rectify ortho``: 3D control points onto one plane (:func:`rectify_plane`)
or over a DEM (:func:`orthorectify`); conventions of :mod:`rectify.jobs` and
:mod:`rectify.ortho`."""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rectify import jobs, ortho
from rectify import points as points_io
from rectify.errors import DegenerateError, InputError
from rectify.georef import parse_crs, world_file_path
from rectify.image.codecs import image_size, read_image
from rectify.jobs import GridOptions, WarpOptions, WarpResult, _given_or, _result
from rectify.jobs.lenses import LensFit, camera_lens, fit_with_lens
from rectify.ortho import Dem, OrthoStats, Plane
from rectify.projective import ProjectiveMapping
from rectify.resection import CameraEstimate, recover_camera
from rectify.warp import parse_background

__all__ = ["PlaneResult", "OrthoResult", "rectify_plane", "orthorectify"]

# the shared steps are called as jobs.NAME: the one name tests replace to count a step


@dataclass(kw_only=True)
class _SceneResult(WarpResult):
    """A result of 3D control points: also the camera, None when not recoverable."""

    points: Path
    camera: CameraEstimate | None = None

    def _fields(self) -> dict:
        camera = {} if self.camera is None else {"camera": self.camera.to_dict()}
        return {"points": str(self.points), **self._scene(), **camera}


@dataclass(kw_only=True)
class PlaneResult(_SceneResult):
    """What :func:`rectify_plane` did; ``view_angle``: radians between the line of sight
    and the plane's normal."""

    plane: Plane
    view_angle: float
    extent_from: str
    points_on_plane: int

    def _scene(self) -> dict:
        return {"plane": self.plane.to_dict(), "view_angle_deg": math.degrees(self.view_angle),
                "extent_from": self.extent_from, "points_on_plane": self.points_on_plane}


@dataclass(kw_only=True)
class OrthoResult(_SceneResult):
    """What :func:`orthorectify` did: the DEM, the count of pixels seen, hidden, outside."""

    dem: Dem
    pixels: OrthoStats
    visibility: bool

    def _scene(self) -> dict:
        return {"dem": self.dem.to_dict(), "pixels": self.pixels.to_dict(),
                "visibility": self.visibility}


def _read_3d_points(points_path: str | os.PathLike, crs=None):
    """The 3D control points, their CRS replaced by ``crs`` (:func:`rectify.jobs.crs_text`)."""
    crs = None if crs is None else jobs.crs_text(crs)
    pts = points_io.read(points_path)
    if crs is not None:
        pts = dataclasses.replace(pts, crs=crs)
    if pts.dim != 3:
        raise InputError(
            f"{points_path}: the control points have 2D object coordinates; `rectify ortho` "
            "needs 3D points (x, y, z columns); for one plane with 2D points use `rectify warp`"
        )
    return pts


def _fit(pts, image_path, camera, options: WarpOptions, refine: bool, robust: str | None):
    """The 11-parameter DLT, or with a ``camera`` a space resection."""
    lens = camera_lens(camera, image_path, ignore_exif=options.ignore_exif)
    return fit_with_lens(pts, lens, refine=refine, robust=robust)


def rectify_plane(image_path: str | os.PathLike, points_path: str | os.PathLike,
                  out: str | os.PathLike, *, plane: Plane | str,
                  grid: GridOptions | None = None, options: WarpOptions = WarpOptions(),
                  refine: bool = False, robust: str | None = None,
                  report: str | os.PathLike | None = None, camera=None, crs=None,
                  **grid_args) -> PlaneResult:
    """Rectify a photograph onto one plane of a 3D scene (``rectify ortho --plane``).

    The output is in plane coordinates (x = u, y = v); a ``.prj`` is written only for
    planes ``z = C``, whose (u, v) are map coordinates. ``plane``: a
    :class:`~rectify.ortho.Plane` or its text (:meth:`~rectify.ortho.Plane.parse`);
    ``camera`` and ``crs`` as for :func:`rectify.jobs.rectify_file` (a space resection)."""
    spec = _given_or(GridOptions, grid, grid_args, "grid", extent="points").without_dem()
    pts = _read_3d_points(points_path, crs)
    used = pts.used().object
    if isinstance(plane, str):
        plane = ortho.Plane.parse(plane, used)
    crs = pts.crs if plane.is_map else None
    jobs.check_output(image_path, out, options, inputs=(points_path,), extras=(report,), crs=crs)
    fit = _fit(pts, image_path, camera, options, refine, robust)
    mapping = fit.mapping
    size = image_size(image_path, ignore_exif=options.ignore_exif)
    # the plane is looked at where the control points show it: on it, or projected onto it
    near = ortho.near_plane(plane, used)
    angle = ortho.check_plane_view(
        mapping, plane, plane.to_plane(used[near] if near.sum() >= 3 else used).mean(axis=0))
    out_grid, info = ortho.plan_plane_grid(mapping, plane, used, spec, image_size=size,
                                           lens=fit.lens)
    H = ortho.plane_homography(mapping, plane)
    ortho.check_plane_seen(H, mapping.front_sign, out_grid, size, plane.name, fit.lens)
    pixels, warped = jobs.warp_pixels(image_path, H, out_grid, out, options,
                                      valid_sign=float(mapping.front_sign), crs=crs,
                                      lens=fit.lens)
    result = PlaneResult(**vars(warped), points=Path(points_path), plane=plane,
                         view_angle=angle, extent_from=info["extent_from"],
                         points_on_plane=info["points_on_plane"],
                         camera=_camera_or_none(mapping))
    return _finish(result, pixels, pts, fit, report, options, crs)


def _finish(result, pixels: np.ndarray, pts, fit: LensFit, report, options: WarpOptions,
            crs: str | None):
    extras = [] if report is None else [(report, jobs.report_text(
        pts, fit.mapping, result, lens=fit.lens, extra=fit.report))]
    jobs.write_output(result.output, pixels, result.grid, options, crs=crs, extras=extras)
    return result


def _camera_or_none(mapping: ProjectiveMapping) -> CameraEstimate | None:
    try:
        return recover_camera(mapping)
    except DegenerateError:
        return None


def _check_same_crs(dem: Dem, points_crs: str | None) -> None:
    """``InputError`` when the DEM's and the points' EPSG codes differ: the heights would be
    looked up at the wrong places. A points CRS that does not parse is not compared here."""
    if dem.crs is None or dem.crs.epsg is None or points_crs is None:
        return
    try:
        theirs = parse_crs(points_crs)
    except InputError:
        return
    if theirs.epsg is not None and theirs.epsg != dem.crs.epsg:
        raise InputError(f"{dem.source}: the DEM is in EPSG:{dem.crs.epsg} but the control "
                         f"points are in EPSG:{theirs.epsg}; reproject one of them")


def orthorectify(image_path: str | os.PathLike, points_path: str | os.PathLike,
                 dem_path: str | os.PathLike, out: str | os.PathLike,
                 grid: GridOptions | None = None, *, options: WarpOptions = WarpOptions(),
                 nodata: float | None = None, visibility: bool = True, refine: bool = False,
                 robust: str | None = None, report: str | os.PathLike | None = None,
                 tile: int | None = None, camera=None, crs=None,
                 **grid_args) -> OrthoResult:
    """Orthorectify a photograph over a DEM (``rectify ortho --dem``, read by
    :meth:`~rectify.ortho.Dem.read`); ``visibility`` makes what the terrain hides from the
    camera background; the others as :func:`rectify_plane`. A DEM and control points whose
    CRSs have different EPSG codes are an ``InputError``; where either has no CRS, or its
    CRS no EPSG code (a WKT without an authority), they are not compared. The output is in
    the points' CRS (``crs`` if given), else in the DEM's."""
    spec = _given_or(GridOptions, grid, grid_args, "grid", extent=None)
    pts = _read_3d_points(points_path, crs)
    if pts.crs is None:  # the output is in the DEM's CRS
        found = ortho.Dem.read_crs(dem_path)
        if found is not None:
            pts = dataclasses.replace(pts, crs=found.wkt or f"EPSG:{found.epsg}")
    jobs.check_output(image_path, out, options, extras=(report,), crs=pts.crs,
                      inputs=(points_path, dem_path, world_file_path(dem_path)))
    fit = _fit(pts, image_path, camera, options, refine, robust)
    mapping = fit.mapping
    dem = ortho.Dem.read(dem_path, nodata=nodata, max_pixels=options.max_pixels)
    _check_same_crs(dem, pts.crs)
    size = image_size(image_path, ignore_exif=options.ignore_exif)
    out_grid = ortho.plan_dem_grid(dem, mapping, pts.used().object, spec, image_size=size,
                                   lens=fit.lens)
    out_grid.check_size(options.max_pixels)
    ortho.check_dem_seen(dem, mapping, out_grid, size, fit.lens)
    factor = 1
    if options.antialias and options.interp != "nearest":
        factor = ortho.dem_reduction(mapping, dem, out_grid, fit.lens)
    img = read_image(image_path, ignore_exif=options.ignore_exif, reduce=factor,
                     max_pixels=options.max_pixels)
    pixels, stats = ortho.orthorectify_array(
        img.pixels, mapping, dem, out_grid, source_from_image=img.reduced_from_full,
        image_size=size, interp=options.interp, background=parse_background(options.background),
        visibility=visibility, tile=ortho.DEFAULT_ORTHO_TILE if tile is None else tile,
        lens=fit.lens,
    )
    if stats.seen == 0:
        raise DegenerateError(
            f"the orthophoto lies outside what the camera saw: of {stats.pixels} pixels, "
            f"{stats.no_terrain} have no terrain, {stats.outside} are outside the image or "
            f"behind the camera, {stats.hidden} are hidden by the terrain; the output would "
            "be background only"
        )
    result = _result(OrthoResult, out, out_grid, img, options, pts.crs, points=Path(points_path),
                     dem=dem, pixels=stats, visibility=visibility,
                     camera=_camera_or_none(mapping))
    return _finish(result, pixels, pts, fit, report, options, pts.crs)


