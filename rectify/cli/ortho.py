"""``rectify ortho``: rectify a photograph onto a plane of a 3D scene, or orthorectify it
over a DEM, from 3D control points (the 11-parameter mapping)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rectify.cli import options as opt
from rectify.cli.app import app


def _parse_extent(text: str | None, dem: bool):
    """``points``, ``image``, ``dem`` (with --dem) or ``XMIN,YMIN,XMAX,YMAX``."""
    if text is None:
        return None if dem else "points"
    if text.strip().lower() == "dem":
        if not dem:
            raise typer.BadParameter("'dem' needs --dem", param_hint="--extent")
        return None
    return opt.parse_extent(text)


@app.command("ortho")
def ortho_cli(
    image: opt.InputImage,
    points: Annotated[Path, typer.Argument(
        show_default=False, help="3D control points: .csv with col,row,x,y,z columns, or "
        ".json with 3D object coordinates (6 or more, not all in one plane).")],
    output: opt.Output,
    plane: Annotated[str | None, typer.Option(
        "--plane", help="Rectify onto a plane: 'y=C' (output axes x right, z up: a façade "
        "facing south), 'x=C' (axes y, z: facing east), 'z=C' (axes x, y: ground or map), C a "
        "number or 'mean'; or three points X,Y,Z:X,Y,Z:X,Y,Z (origin, a point along +u, a "
        "point on the +v side), e.g. 0,0,0:1,0,0:0,0,1.", show_default=False)] = None,
    dem: Annotated[Path | None, typer.Option(
        "--dem", help="Orthorectify over this single-band elevation raster (float32 TIFF) "
        "with its world file (.tfw).", show_default=False)] = None,
    resolution: Annotated[float | None, typer.Option(
        "--resolution", "-r", help="Output units per pixel (plane or map units). Default: "
        "the source's sampling on the plane, or the DEM's post spacing.",
        show_default=False)] = None,
    size: Annotated[str | None, typer.Option(
        "--size", help="Output width W, or WxH, in pixels.", show_default=False)] = None,
    extent: Annotated[str | None, typer.Option(
        "--extent", help="Pixel edges XMIN,YMIN,XMAX,YMAX in plane (u, v) or map (x, y) "
        "coordinates; or 'points' (plane default: the box of the control points on the "
        "plane), 'image' (the image's footprint), 'dem' (DEM default: the DEM's grid).",
        show_default=False)] = None,
    nodata: Annotated[float | None, typer.Option(
        "--nodata", help="With --dem, the DEM value meaning no data (NaN always does).",
        show_default=False)] = None,
    no_visibility: Annotated[bool, typer.Option(
        "--no-visibility", help="With --dem, keep output pixels the terrain hides from the "
        "camera (they show the terrain in front of them) instead of making them "
        "background.")] = False,
    interp: opt.Interp = "linear",
    background: opt.Background = None,
    world_file: opt.WorldFile = False,
    report: Annotated[Path | None, typer.Option(
        "--report", help="Write the adjustment, the recovered camera and the output grid as "
        "JSON.", show_default=False)] = None,
    refine: opt.Refine = False,
    robust: opt.Robust = None,
    quality: opt.Quality = None,
    max_pixels: opt.MaxPixels = 500.0,
    ignore_exif: opt.IgnoreExif = False,
    no_antialias: opt.NoAntialias = False,
    overwrite: opt.Overwrite = False,
) -> None:
    """Rectify IMAGE with 3D control points onto a plane (--plane) or a terrain (--dem).

    Use `rectify warp` for one plane measured with 2D coordinates; use `ortho` when the
    points are 3D (x east, y north, z up): several façades of a building from one set of
    points, or a true orthophoto over a DEM. Pixel centres are at integer (col, row); the
    output extent bounds pixel edges; world files carry the centre of the upper-left pixel.
    """
    from rectify.errors import InputError
    from rectify.jobs import orthorectify, rectify_plane
    from rectify.ortho import parse_plane_spec

    if (plane is None) == (dem is None):
        raise typer.BadParameter("give exactly one of --plane and --dem", param_hint="--plane")
    if resolution is not None and size is not None:
        raise typer.BadParameter("give --resolution or --size, not both", param_hint="--size")
    if plane is not None:
        try:
            parse_plane_spec(plane)
        except InputError as exc:
            raise typer.BadParameter(str(exc), param_hint="--plane") from None
        for name, given in (("--nodata", nodata is not None), ("--no-visibility", no_visibility)):
            if given:
                raise typer.BadParameter("applies only with --dem", param_hint=name)
    opt.check_positive(resolution, "--resolution")
    common = dict(extent=_parse_extent(extent, dem is not None), resolution=resolution,
                  size=opt.parse_size(size), refine=refine, robust=opt.check_robust(robust),
                  report=report)
    common["options"] = opt.warp_options(
        interp=interp, background=background, max_pixels=max_pixels, ignore_exif=ignore_exif,
        quality=quality, overwrite=overwrite, no_antialias=no_antialias, world_file=world_file,
    )
    if plane is not None:
        result = rectify_plane(image, points, output, plane=plane, **common)
    else:
        result = orthorectify(image, points, dem, output, nodata=nodata,
                              visibility=not no_visibility, **common)
    g = result.grid
    typer.echo(f"wrote {result.output} ({g.width} x {g.height} px, {g.res:.6g} units/px)",
               err=True)

