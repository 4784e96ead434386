"""``rectify verticals``: correct converging verticals from known angles or found in the image."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

from rectify.cli import options as opt
from rectify.cli.app import app


def _parse_pan(text: str | None):
    """``None``, ``"auto"`` or an angle in degrees → ``None``, ``"auto"`` or radians."""
    if text is None:
        return None
    if text.strip().lower() == "auto":
        return "auto"
    try:
        value = float(text)
    except ValueError:
        raise typer.BadParameter(f"expected an angle in degrees or 'auto', got {text!r}",
                                 param_hint="--pan") from None
    return math.radians(opt.check_angle(value, "--pan"))


def _check_values(tilt, roll, focal_px, focal_mm, sensor_width_mm, strength,
                  aspect) -> None:
    """Out-of-range numbers are usage errors, as the library would refuse them."""
    opt.check_angle(tilt, "--tilt")
    opt.check_finite(roll, "--roll")
    opt.check_positive(focal_px, "--focal-px")
    opt.check_positive(focal_mm, "--focal-mm")
    opt.check_positive(sensor_width_mm, "--sensor-width-mm")
    opt.check_fraction(strength, "--strength")
    opt.check_positive(aspect, "--aspect")


def _check_usage(output, tilt, roll, auto, focal_px, focal_mm, sensor_width_mm,
                 dry_run) -> None:
    if output is None and not dry_run:
        raise typer.BadParameter("an output image is required (or --dry-run)",
                                 param_hint="--output")
    if auto and tilt is not None:
        raise typer.BadParameter("give --tilt or --auto, not both", param_hint="--tilt")
    if auto and roll is not None:
        raise typer.BadParameter("--auto estimates the roll; give --roll only with --tilt",
                                 param_hint="--roll")
    if not auto and tilt is None:
        raise typer.BadParameter("give the camera's tilt (--tilt DEG) or --auto",
                                 param_hint="--tilt")
    if focal_px is not None and (focal_mm is not None or sensor_width_mm is not None):
        raise typer.BadParameter("give --focal-px or --focal-mm with --sensor-width-mm, "
                                 "not both", param_hint="--focal-px")
    if (focal_mm is None) != (sensor_width_mm is None):
        raise typer.BadParameter("--focal-mm and --sensor-width-mm go together",
                                 param_hint="--focal-mm")


def _deg(value: float | None) -> str:
    return "–" if value is None else f"{math.degrees(value):.3f}°"


@app.command("verticals")
def verticals_cli(
    image: opt.InputImage,
    output: Annotated[Path | None, typer.Option(
        "--output", "-o", help="Output image (.png, .jpg, .tif); not needed with --dry-run.",
        show_default=False)] = None,
    tilt: Annotated[float | None, typer.Option(
        "--tilt", help="Camera elevation in degrees, positive looking up (|tilt| < 90).",
        show_default=False)] = None,
    roll: Annotated[float | None, typer.Option(
        "--roll", help="Camera roll in degrees, positive when the scene appears turned "
        "counter-clockwise (the camera turned clockwise, seen from behind). Default 0.",
        show_default=False)] = None,
    pan: Annotated[str | None, typer.Option(
        "--pan", help="Correct converging horizontals too: the tilted viewplane's epsilon "
        "in degrees, positive when the camera looks right of square-on to the façade, or "
        "'auto' to estimate it from the horizontal vanishing point.",
        show_default=False)] = None,
    auto: Annotated[bool, typer.Option(
        "--auto", help="Estimate tilt and roll from the image's near-vertical lines.")] = False,
    focal_px: Annotated[float | None, typer.Option(
        "--focal-px", help="Focal length in pixels.",
        show_default=False)] = None,
    focal_mm: Annotated[float | None, typer.Option(
        "--focal-mm", help="Focal length in mm (with "
        "--sensor-width-mm).", show_default=False)] = None,
    sensor_width_mm: Annotated[float | None, typer.Option(
        "--sensor-width-mm", help="Sensor width in mm along the "
        "image's width.", show_default=False)] = None,
    strength: Annotated[float, typer.Option(
        "--strength", min=0.0, max=1.0, help="Fraction of the tilt (and pan) correction, "
        "0..1; the roll is always removed in full.")] = 1.0,
    aspect: Annotated[float, typer.Option(
        "--aspect", help="Scale of the output's vertical axis (> 0); below 1 compensates "
        "the apparent stretch of tall façades, and cos(tilt) restores the vertical scale at "
        "the image centre.")] = 1.0,
    crop: Annotated[bool, typer.Option(
        "--crop", help="Keep the largest axis-aligned rectangle of valid pixels.")] = False,
    dry_run: Annotated[bool, typer.Option(
        "--dry-run", help="Print the angles and output size, write no image.")] = False,
    report: Annotated[Path | None, typer.Option(
        "--report", help="Write the angles, their support and the output grid as JSON "
        "(also with --dry-run).", show_default=False)] = None,
    interp: opt.Interp = "linear",
    background: opt.Background = None,
    quality: opt.Quality = None,
    max_pixels: opt.MaxPixels = 500.0,
    ignore_exif: opt.IgnoreExif = False,
    no_antialias: opt.NoAntialias = False,
    overwrite: opt.Overwrite = False,
) -> None:
    """Correct the converging verticals of IMAGE with the seed's tilted viewplane.

    Give the camera's --tilt (and --roll, --pan), or --auto to find them from the
    image's lines. The focal length comes from --focal-px, from --focal-mm with
    --sensor-width-mm, or from the EXIF (FocalLength with FocalPlaneXResolution, or
    FocalLengthIn35mmFilm). The output is in the corrected viewplane's pixels: at the
    image centre the horizontal scale is kept (without --pan) and the vertical scale
    grows by 1/cos(tilt) at full --strength (6.4 % at 20°); --aspect cos(tilt)
    restores it. The angles found are printed on stderr.
    """
    from rectify.jobs import correct_file

    _check_usage(output, tilt, roll, auto, focal_px, focal_mm, sensor_width_mm, dry_run)
    _check_values(tilt, roll, focal_px, focal_mm, sensor_width_mm, strength, aspect)
    pan_value = _parse_pan(pan)
    options = opt.warp_options(
        interp=interp, background=background, max_pixels=max_pixels, ignore_exif=ignore_exif,
        quality=quality, overwrite=overwrite, no_antialias=no_antialias)
    result = correct_file(
        image, output, tilt=None if tilt is None else math.radians(tilt),
        roll=0.0 if roll is None else math.radians(roll), pan=pan_value, auto=auto,
        focal_px=focal_px, focal_mm=focal_mm, sensor_width_mm=sensor_width_mm,
        strength=strength, aspect=aspect, crop=crop, options=options, report=report,
        dry_run=dry_run,
    )
    names = ("tilt", "roll") if pan is None else ("tilt", "roll", "pan")
    angles = ", ".join(
        f"{name} {_deg(getattr(result, name))} "
        f"({'estimated' if name in result.estimated else 'given'})" for name in names)
    typer.echo(f"{angles}; focal length {result.focal_px:.1f} px ({result.focal_source})",
               err=True)
    if result.vertical is not None:
        vp = result.vertical
        typer.echo(f"vertical lines: {vp.n_inliers} of {vp.n_candidates} near-vertical "
                   f"segments support the vanishing point, spread {_deg(vp.spread)}", err=True)
    if result.horizontal is not None:
        hp = result.horizontal
        typer.echo(f"horizontal lines: {hp.n_inliers} of {hp.n_candidates} near-horizontal "
                   f"segments support the vanishing point, spread {_deg(hp.spread)}", err=True)
    g = result.grid
    if result.warp is None:
        typer.echo(f"dry run: the output would be {g.width} x {g.height} px", err=True)
    else:
        typer.echo(f"wrote {result.warp.output} ({g.width} x {g.height} px)", err=True)
