"""``rectify ortho``: rectify a photograph onto a plane of a 3D scene, or orthorectify it
over a DEM, from 3D control points (the 11-parameter mapping)."""

from pathlib import Path
from typing import Annotated

import typer

from rectify.cli import options as opt
from rectify.cli.app import app, wrote


def _plane(text: str) -> str:
    """The plane's syntax, checked before any file is read."""
    from rectify.errors import InputError
    from rectify.ortho import parse_plane_spec

    try:
        parse_plane_spec(text)
    except InputError as exc:
        raise typer.BadParameter(str(exc)) from None
    return text


@app.command("ortho")
@opt.grid_options
@opt.warp_options
def ortho_cli(
    image: opt.InputImage,
    points: Annotated[Path, typer.Argument(
        show_default=False, help="3D control points: .csv with col,row,x,y,z columns, or "
        ".json with 3D object coordinates (6 or more, not all in one plane).")],
    output: opt.Output,
    plane: Annotated[str | None, typer.Option(
        "--plane", parser=_plane, show_default=False, help="Rectify onto a plane: 'y=C' "
        "(output axes x right, z up: a façade facing south), 'x=C' (axes y, z: facing east), "
        "'z=C' (axes x, y: ground or map), C a number or 'mean'; or three points "
        "X,Y,Z:X,Y,Z:X,Y,Z (origin, a point along +u, a point on the +v side), e.g. "
        "0,0,0:1,0,0:0,0,1.")] = None,
    dem: Annotated[Path | None, typer.Option(
        "--dem", help="Orthorectify over this single-band elevation raster: a GeoTIFF with "
        "its own georeferencing (any integer or float samples, GDAL_NODATA, tiled and "
        "compressed), or a TIFF with its world file (.tfw).", show_default=False)] = None,
    nodata: Annotated[float | None, typer.Option(
        "--nodata", help="With --dem, the DEM value meaning no data (NaN always does).",
        show_default=False)] = None,
    no_visibility: Annotated[bool, typer.Option(
        "--no-visibility", help="With --dem, keep output pixels the terrain hides from the "
        "camera (they show the terrain in front of them) instead of making them "
        "background.")] = False,
    report: opt.Report = None,
    refine: opt.Refine = False,
    robust: opt.Robust = None,
    camera: opt.Camera = None,
    crs: opt.CrsOption = None,
    *, grid, options,
) -> None:
    """Rectify IMAGE with 3D control points onto a plane (--plane) or a terrain (--dem).

    Use `rectify warp` for one plane measured with 2D coordinates; use `ortho` when the
    points are 3D (x east, y north, z up): several façades of a building from one set of
    points, or a true orthophoto over a DEM. Pixel centres are at integer (col, row); the
    output extent bounds pixel edges; world files carry the centre of the upper-left pixel.
    """
    from rectify.jobs import orthorectify, rectify_plane

    if (plane is None) == (dem is None):
        raise typer.BadParameter("give exactly one of --plane and --dem", param_hint="--plane")
    common = dict(options=options, refine=refine, robust=robust, report=report, camera=camera,
                  crs=crs)
    if plane is not None:
        for name, given in (("--nodata", nodata is not None), ("--no-visibility", no_visibility)):
            if given:
                raise typer.BadParameter("applies only with --dem", param_hint=name)
        wrote(rectify_plane(image, points, output, plane=plane, grid=grid, **common))
    else:
        wrote(orthorectify(image, points, dem, output, grid, nodata=nodata,
                           visibility=not no_visibility, **common))
