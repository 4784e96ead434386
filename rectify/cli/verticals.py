"""``rectify verticals``: correct converging verticals from known angles or found in the image."""

import math
from pathlib import Path
from typing import Annotated

import typer

from rectify.cli import options as opt
from rectify.cli.app import app


def _deg(value: float | None) -> str:
    return "–" if value is None else f"{math.degrees(value):.3f}°"


@app.command("verticals")
@opt.image_options
@opt.correction_options
def verticals_cli(
    image: opt.InputImage,
    output: Annotated[Path | None, typer.Option(
        "--output", "-o", help="Output image (.png, .jpg, .tif); not needed with --dry-run.",
        show_default=False)] = None,
    tilt: Annotated[float | None, typer.Option(
        "--tilt", parser=opt.radians, metavar="DEG", show_default=False,
        help="Camera elevation in degrees, positive looking up (|tilt| < 90).")] = None,
    roll: Annotated[float | None, typer.Option(
        "--roll", parser=opt.radians, metavar="DEG", show_default=False,
        help="Camera roll in degrees, positive when the scene appears turned "
        "counter-clockwise (the camera turned clockwise, seen from behind). Default 0.")] = None,
    pan: Annotated[str | None, typer.Option(
        "--pan", parser=opt.pan, metavar="DEG|auto", show_default=False, help="Correct "
        "converging horizontals too: the tilted viewplane's epsilon in degrees, positive when "
        "the camera looks right of square-on to the façade, or 'auto' to estimate it from the "
        "horizontal vanishing point.")] = None,
    auto: Annotated[bool, typer.Option(
        "--auto", help="Estimate tilt and roll from the image's near-vertical lines.")] = False,
    dry_run: Annotated[bool, typer.Option(
        "--dry-run", help="Print the angles and output size, write no image.")] = False,
    report: opt.Report = None,
    camera: opt.Camera = None,
    *, correction, options,
) -> None:
    """Correct the converging verticals of IMAGE with the paper's tilted viewplane.

    Give the camera's --tilt (and --roll, --pan), or --auto to find them from the
    image's lines. The focal length comes from --focal-px, from --focal-mm with
    --sensor-width-mm, or from the EXIF (FocalLength with FocalPlaneXResolution, or
    FocalLengthIn35mmFilm); without any, --auto estimates it from the vertical and the
    horizontal vanishing point where both exist, else a 28 mm-equivalent focal length is
    assumed (and said so). The output is in the corrected viewplane's pixels: at the
    image centre the horizontal scale is kept (without --pan) and the vertical scale
    grows by 1/cos(tilt) at full --strength (6.4 % at 20°); --aspect cos(tilt)
    restores it. The angles found are printed on stderr.
    """
    from rectify.jobs import VerticalsOptions, correct_file

    if output is None and not dry_run:
        raise typer.BadParameter("an output image is required (or --dry-run)",
                                 param_hint="--output")
    verticals = VerticalsOptions(tilt=tilt, roll=0.0 if roll is None else roll, pan=pan,
                                 auto=auto, **correction)
    result = correct_file(image, output, verticals, options=options, report=report,
                          dry_run=dry_run, camera=camera)
    names = ("tilt", "roll") if pan is None else ("tilt", "roll", "pan")
    angles = ", ".join(f"{name} {_deg(getattr(result, name))} "
                       f"({'estimated' if name in result.estimated else 'given'})"
                       for name in names)
    g, found = result.grid, (("vertical", result.vertical), ("horizontal", result.horizontal))
    lines = [f"{angles}; focal length {result.focal_px:.1f} px ({result.focal_source})",
             *([] if result.focal_note is None
               else [f"no focal length from the image: {result.focal_note}"]),
             *(f"{kind} lines: {vp.n_inliers} of {vp.n_candidates} near-{kind} segments "
               f"support the vanishing point, spread {_deg(vp.spread)}"
               for kind, vp in found if vp is not None),
             f"dry run: the output would be {g.width} x {g.height} px" if result.warp is None
             else f"wrote {result.warp.output} ({g.width} x {g.height} px)"]
    typer.echo("\n".join(lines), err=True)
