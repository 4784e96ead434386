"""``rectify warp``: rectify an image onto the object plane of its control points."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rectify.cli import options as opt
from rectify.cli.app import app


@app.command("warp")
def warp_cli(
    image: opt.InputImage,
    points: opt.PointsFile,
    output: opt.Output,
    resolution: Annotated[float | None, typer.Option(
        "--resolution", "-r", help="Object units (metres, map units) per output pixel. "
        "Default: the source's sampling at the control points.", show_default=False)] = None,
    size: Annotated[str | None, typer.Option(
        "--size", help="Output width W, or WxH, in pixels (square pixels; the extent is "
        "fitted inside).", show_default=False)] = None,
    extent: Annotated[str | None, typer.Option(
        "--extent", help="'points' (box of the control points, default), 'image' (the whole "
        "source footprint, clipped near the horizon) or XMIN,YMIN,XMAX,YMAX of the pixel "
        "edges in object units.", show_default=False)] = None,
    interp: opt.Interp = "linear",
    background: opt.Background = None,
    world_file: opt.WorldFile = False,
    report: Annotated[Path | None, typer.Option(
        "--report", help="Write the adjustment report and output grid as JSON.",
        show_default=False)] = None,
    overlay: Annotated[Path | None, typer.Option(
        "--overlay", help="Write the source with control points, exaggerated residuals and "
        "the rectified area outlined (PNG/JPEG).", show_default=False)] = None,
    refine: opt.Refine = False,
    robust: opt.Robust = None,
    quality: opt.Quality = None,
    max_pixels: opt.MaxPixels = 500.0,
    ignore_exif: opt.IgnoreExif = False,
    no_antialias: opt.NoAntialias = False,
    overwrite: opt.Overwrite = False,
) -> None:
    """Rectify IMAGE onto the plane of its control points (façade metres, map units).

    Control points refer to the image as a viewer shows it (EXIF orientation applied)
    unless --ignore-exif; those of QGIS .points files to the stored pixels, as QGIS
    reads them. Pixel centres are at integer (col, row); the output extent
    bounds pixel edges; world files carry the centre of the upper-left pixel.
    """
    from rectify.jobs import rectify_file

    if resolution is not None and size is not None:
        raise typer.BadParameter("give --resolution or --size, not both", param_hint="--size")
    opt.check_positive(resolution, "--resolution")
    extent_value, size_value = opt.parse_extent(extent), opt.parse_size(size)
    robust = opt.check_robust(robust)
    options = opt.warp_options(
        interp=interp, background=background, max_pixels=max_pixels, ignore_exif=ignore_exif,
        quality=quality, overwrite=overwrite, no_antialias=no_antialias, world_file=world_file)
    result = rectify_file(
        image, points, output, extent=extent_value, resolution=resolution, size=size_value,
        options=options, refine=refine, robust=robust, report=report, overlay=overlay,
    )
    g = result.grid
    typer.echo(f"wrote {result.output} ({g.width} x {g.height} px, {g.res:.6g} units/px)",
               err=True)
