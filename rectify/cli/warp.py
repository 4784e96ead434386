"""``rectify warp``: rectify an image onto the object plane of its control points."""

from pathlib import Path
from typing import Annotated

import typer

from rectify.cli import options as opt
from rectify.cli.app import app, wrote


@app.command("warp")
@opt.grid_options
@opt.warp_options
def warp_cli(
    image: opt.InputImage,
    points: opt.PointsFile,
    output: opt.Output,
    report: opt.Report = None,
    overlay: Annotated[Path | None, typer.Option(
        "--overlay", help="Write the source with control points, exaggerated residuals and "
        "the rectified area outlined (PNG/JPEG).", show_default=False)] = None,
    refine: opt.Refine = False,
    robust: opt.Robust = None,
    camera: opt.Camera = None,
    estimate_distortion: opt.EstimateDistortion = None,
    crs: opt.CrsOption = None,
    *, grid, options,
) -> None:
    """Rectify IMAGE onto the plane of its control points (façade metres, map units).

    Control points refer to the image as a viewer shows it (EXIF orientation applied)
    unless --ignore-exif; those of QGIS .points files to the stored pixels, as QGIS
    reads them. Pixel centres are at integer (col, row); the output extent
    bounds pixel edges; world files carry the centre of the upper-left pixel.
    """
    from rectify.jobs import rectify_file

    wrote(rectify_file(image, points, output, grid, options=options, refine=refine,
                       robust=robust, report=report, overlay=overlay, camera=camera,
                       estimate_distortion=estimate_distortion, crs=crs))
