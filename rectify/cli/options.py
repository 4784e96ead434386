"""Shared command-line options and their parsing (no mathematics here)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

InputImage = Annotated[
    Path,
    typer.Argument(help="Source image.",
                   show_default=False),
]
PointsFile = Annotated[
    Path,
    typer.Argument(show_default=False,
                   help="Control points: .csv (col,row,x,y[,name][,enabled]), .json or "
                        "QGIS .points."),
]
Output = Annotated[
    Path, typer.Option("--output", "-o", help="Output image (.png, .jpg, .tif).",
                       show_default=False)
]
Overwrite = Annotated[bool, typer.Option("--overwrite", help="Replace existing output files.")]
Interp = Annotated[
    str, typer.Option("--interp", help="Interpolation: nearest, linear, cubic or lanczos.")
]
Background = Annotated[
    str | None,
    typer.Option("--background", help="Outside the source: 'transparent' (adds alpha; PNG/TIFF), "
                 "a grey value V or a colour R,G,B. Default black.", show_default=False),
]
MaxPixels = Annotated[
    float, typer.Option("--max-pixels", help="Refuse outputs larger than this many "
                        "megapixels, and source images (DEMs too) that would decode to more "
                        "(a JPEG counts as decoded reduced).")
]
IgnoreExif = Annotated[
    bool,
    typer.Option("--ignore-exif", help="Use the stored pixel order. By default the EXIF "
                 "orientation is applied: control points refer to the image as a viewer "
                 "shows it; those of QGIS .points files always refer to the stored pixels "
                 "(QGIS reads images through GDAL, which ignores the orientation)."),
]
Quality = Annotated[
    int | None, typer.Option("--quality", min=1, max=100, help="JPEG quality (default 95).",
                                show_default=False)
]
WorldFile = Annotated[
    bool, typer.Option("--world-file", help="Write an ESRI world file beside the output "
                       "(.pgw/.jgw/.tfw), and a .prj when the points carry a CRS.")
]
NoAntialias = Annotated[
    bool, typer.Option("--no-antialias", help="Do not pre-reduce the source when the output "
                       "is much coarser than it.")
]


def parse_numbers(text: str, count: int, what: str) -> tuple[float, ...]:
    """Parse ``count`` comma-separated numbers or raise a usage error naming ``what``."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise typer.BadParameter(f"expected {count} comma-separated numbers, got {text!r}",
                                 param_hint=what) from None
    if len(values) != count:
        raise typer.BadParameter(f"expected {count} comma-separated numbers, got {text!r}",
                                 param_hint=what)
    return values


def parse_extent(text: str | None):
    """``points``, ``image`` or ``XMIN,YMIN,XMAX,YMAX`` (finite, ``XMIN < XMAX``,
    ``YMIN < YMAX``)."""
    if text is None or text.strip().lower() == "points":
        return "points"
    if text.strip().lower() == "image":
        return "image"
    values = parse_numbers(text, 4, "--extent")
    xmin, ymin, xmax, ymax = values
    if not all(math.isfinite(v) for v in values):
        raise typer.BadParameter(f"expected 4 finite numbers, got {text!r}",
                                 param_hint="--extent")
    if not (xmin < xmax and ymin < ymax):
        raise typer.BadParameter(f"expected XMIN < XMAX and YMIN < YMAX, got {text!r}",
                                 param_hint="--extent")
    return values


def parse_size(text: str | None) -> tuple[int, int | None] | None:
    """``W`` or ``WxH`` in pixels."""
    if text is None:
        return None
    parts = text.lower().split("x")
    try:
        values = [int(p) for p in parts]
    except ValueError:
        raise typer.BadParameter(f"expected W or WxH in pixels, got {text!r}",
                                 param_hint="--size") from None
    if len(values) not in (1, 2) or min(values) < 1:
        raise typer.BadParameter(f"expected W or WxH in positive pixels, got {text!r}",
                                 param_hint="--size")
    return (values[0], values[1] if len(values) == 2 else None)


Robust = Annotated[
    str | None,
    typer.Option("--robust", help="Reject blunders among many control points: 'snooping' "
                 "(Baarda's data snooping, one point at a time) or 'ransac'. Rejected points "
                 "are listed in the report.", show_default=False),
]
Refine = Annotated[
    bool, typer.Option("--refine", help="Refine the linear fit on the geometric image error.")
]


def check_robust(robust: str | None) -> str | None:
    if robust is not None and robust not in ("snooping", "ransac"):
        raise typer.BadParameter(f"expected 'snooping' or 'ransac', got {robust!r}",
                                 param_hint="--robust")
    return robust


def check_positive(value: float | None, option: str) -> float | None:
    """``value`` if it is None or a finite number > 0, else a usage error naming ``option``."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise typer.BadParameter(f"expected a positive number, got {value:g}",
                                 param_hint=option)
    return value


def check_finite(value: float | None, option: str) -> float | None:
    """``value`` if it is None or finite, else a usage error naming ``option``."""
    if value is not None and not math.isfinite(value):
        raise typer.BadParameter(f"expected a finite number, got {value:g}", param_hint=option)
    return value


def check_angle(degrees: float | None, option: str) -> float | None:
    """``degrees`` if it is None or strictly between -90 and 90, else a usage error."""
    if degrees is not None and not abs(degrees) < 90.0:
        raise typer.BadParameter(f"expected an angle in degrees with |angle| < 90, got "
                                 f"{degrees:g}", param_hint=option)
    return degrees


def check_fraction(value: float, option: str) -> float:
    """``value`` if it is in 0..1 (typer's ``min``/``max`` let NaN through)."""
    if not 0.0 <= value <= 1.0:
        raise typer.BadParameter(f"expected a value in 0..1, got {value:g}", param_hint=option)
    return value


def check_interp(interp: str) -> str:
    """One of the library's interpolations, else a usage error naming ``--interp``."""
    from rectify.warp import INTERPOLATIONS

    if interp not in INTERPOLATIONS:
        raise typer.BadParameter(f"expected one of {', '.join(INTERPOLATIONS)}, got {interp!r}",
                                 param_hint="--interp")
    return interp


def check_background(background: str | None) -> str | None:
    """``transparent``, a grey value or R,G,B, none negative, else a usage error naming
    ``--background`` (whether the values fit the image's dtype is the library's check)."""
    from rectify.errors import InputError
    from rectify.warp import parse_background

    try:
        value = parse_background(background)
    except InputError as exc:
        raise typer.BadParameter(str(exc).removeprefix("background: "),
                                 param_hint="--background") from None
    if isinstance(value, tuple) and min(value) < 0:
        raise typer.BadParameter(f"expected values of 0 or more, got {background!r}",
                                 param_hint="--background")
    return background


def check_max_pixels(max_pixels: float) -> int:
    """``--max-pixels`` in megapixels as a number of pixels, at least one."""
    if not (math.isfinite(max_pixels) and max_pixels > 0):
        raise typer.BadParameter(f"expected a positive number of megapixels, got {max_pixels}",
                                 param_hint="--max-pixels")
    pixels = int(max_pixels * 1e6)
    if pixels < 1:
        raise typer.BadParameter(f"expected at least one pixel (1e-06 megapixels), got "
                                 f"{max_pixels:g}", param_hint="--max-pixels")
    return pixels


def warp_options(*, interp: str, background: str | None, max_pixels: float,
                 ignore_exif: bool, quality: int | None, overwrite: bool, no_antialias: bool,
                 world_file: bool = False):
    """The library's WarpOptions from the shared options (``--max-pixels`` in megapixels);
    a bad ``--interp``, ``--background`` or ``--max-pixels`` is a usage error."""
    from rectify.jobs import WarpOptions

    interp = check_interp(interp)
    background = check_background(background)
    max_pixels = check_max_pixels(max_pixels)
    return WarpOptions(
        interp=interp, background=background, max_pixels=max_pixels,
        ignore_exif=ignore_exif, quality=quality, overwrite=overwrite, world_file=world_file,
        antialias=not no_antialias,
    )
