"""``rectify calibrate``: a lens calibration file from photographs of a chessboard."""

import math
from pathlib import Path
from typing import Annotated

import typer

from rectify.cli import options as opt
from rectify.cli.app import app


def _table(result) -> list[str]:
    rows = [("view", "RMS px", "distance", "tilt")] + [
        (str(v.path), f"{v.rms:.3f}", f"{v.distance:.4g}", f"{math.degrees(v.tilt):.1f}°")
        for v in result.views]
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    return ["  ".join([r[0].ljust(widths[0])] + [c.rjust(w) for c, w in zip(r[1:], widths[1:])])
            for r in rows]


@app.command("calibrate")
def calibrate_cli(
    images: Annotated[list[Path], typer.Argument(
        help="Photographs of the chessboard, all of one size.", show_default=False)],
    board: Annotated[str, typer.Option(
        "--board", metavar="COLSxROWS", show_default=False,
        help="Inner corners of the chessboard along its rows and its columns (OpenCV's "
        "patternSize): a board of 10 x 7 squares has 9x6.")],
    output: Annotated[Path, typer.Option(
        "--output", "-o", show_default=False,
        help="Calibration file: OpenCV YAML (.yml, .yaml), XML (.xml) or JSON (.json).")],
    square: Annotated[float, typer.Option(
        "--square", help="Side of a square, in any unit: the unit of the distances printed; "
        "the lens does not depend on it.")] = 1.0,
    overwrite: opt.Overwrite = False,
) -> None:
    """Calibrate the lens of IMAGES, photographs of one chessboard from several sides.

    Each view is searched for the board's inner corners (OpenCV's findChessboardCorners,
    on a reduced copy of a large view, then cornerSubPix at full resolution); the views
    with a board, at least 3, determine fx, fy, cx, cy and OpenCV's five distortion
    coefficients k1 k2 p1 p2 k3 (calibrateCamera), each printed ± its standard deviation.
    The views are read as stored, the EXIF orientation not applied: a lens belongs to
    the sensor. Show the board tilted by
    20-45 degrees in several directions, filling much of the frame, corners included.
    Printed: per view the RMS reprojection error (px), the distance to the board's
    centre (in the unit of --square) and the board's tilt; then the lens, and a warning
    when it cannot undistort the whole frame.
    """
    from rectify.jobs.calibrate import PARAMETERS, calibrate_files

    result = calibrate_files(images, board=board, square=square, output=output,
                             overwrite=overwrite)
    lens = result.lens
    value = {name: f"{name} {getattr(lens, name):{spec}} ± {sigma:.2g}" for name, sigma, spec
             in zip(PARAMETERS, result.sigma, [".3f"] * 4 + [".6g"] * 5)}
    typer.echo("\n".join([
        *_table(result),
        f"{len(result.views)} views with a board, RMS {result.rms:.3f} px "
        f"({lens.width} x {lens.height} px)",
        "  ".join(value[n] for n in PARAMETERS[:4]) + " px",
        "  ".join(value[n] for n in PARAMETERS[4:])]))
    if result.without_board:
        typer.echo(f"no board found in: {', '.join(map(str, result.without_board))}", err=True)
    if result.fold is not None:
        typer.echo(f"warning: the lens model folds back before pixel ({result.fold[0]:g}, "
                   f"{result.fold[1]:g}) of the frame, which it cannot undistort: add views "
                   "with the board near the frame's corners", err=True)
    typer.echo(f"wrote {result.output}", err=True)
