"""``rectify solve``: fit the mapping to a control-point file and print the adjustment."""

import json
import math
from pathlib import Path
from typing import Annotated

import typer

from rectify.cli import options as opt
from rectify.cli.app import app


def _fmt(v, spec=".3f") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return format(v, spec)


@app.command("solve")
def solve_cli(
    points: opt.PointsFile,
    as_json: Annotated[bool, typer.Option("--json", help="Print the report as JSON.")] = False,
    refine: opt.Refine = False,
    robust: opt.Robust = None,
    image: Annotated[Path | None, typer.Option(
        "--image", show_default=False, help="The photograph, for its size and EXIF "
        "orientation (only the header is read): needed by --camera and "
        "--estimate-distortion.")] = None,
    camera: opt.Camera = None,
    estimate_distortion: opt.EstimateDistortion = None,
) -> None:
    """Fit the 8-parameter (2D object points) or 11-parameter (3D) mapping and report it.

    Per point: residual observed − fitted in image pixels, standardized residual,
    leave-one-out error (the point predicted from all the others), and a flag on a
    suspected blunder (standardized residual above the critical value: Student's t at a
    significance of 0.001, 5.96 with 8 points on a plane, tending to 3.29 with many).
    Disabled points are shown as independent check points. With --camera, 2D points are
    fitted undistorted (residuals in ideal pixels) and 3D points by space resection.
    """
    from rectify.jobs import solve_file

    report = solve_file(points, image=image, camera=camera,
                        estimate_distortion=estimate_distortion, refine=refine, robust=robust)
    if as_json:
        typer.echo(json.dumps(report, indent=2))
        return
    _print_table(report)


#: Columns of the per-point table: heading and alignment ("<" left, ">" right, "^" centre).
_COLUMNS = (("point", "<"), ("use", "^"), ("v col", ">"), ("v row", ">"), ("|v| px", ">"),
            ("std", ">"), ("LOO px", ">"), ("", "<"))


def _point_row(p: dict, worst: str | None) -> tuple[str, ...]:
    v, std, loo = p["residual"], p.get("standardized"), p.get("leave_one_out")
    if not p["enabled"]:
        use, flag = "check", "disabled"
    elif p.get("rejected"):
        use, flag = "no", "rejected"
    else:
        use, flag = "yes", "blunder?" if p["name"] == worst else ""
    return (p["name"], use, *(_fmt(None if v is None else x) for x in (v or (0, 0))),
            _fmt(None if v is None else math.hypot(*v)),
            _fmt(None if std is None or None in std else max(map(abs, std)), ".2f"),
            _fmt(None if loo is None or None in loo else math.hypot(*loo)), flag)


def _camera_lines(cam: dict) -> list[str]:
    if "error" in cam:
        return [f"camera: {cam['error']}"]
    (x, y, z), (cx, cy) = cam["position"], cam["principal_point"]
    return [f"camera at ({x:.4f}, {y:.4f}, {z:.4f}); elevation α {cam['alpha_deg']:.3f}°, "
            f"roll β {cam['beta_deg']:.3f}°, azimuth γ {cam['gamma_deg']:.3f}°",
            f"focal length {cam['focal_px']:.2f} px (aspect {cam['aspect']:.5f}), "
            f"principal point ({cx:.2f}, {cy:.2f}), skew {cam['skew']:.3g}"]


def _distortion_lines(dist: dict) -> list[str]:
    norm = dist["normalisation"]
    (cx, cy), (fx, fy) = norm["principal_point"], norm["radius_px"]
    lines = [f"{name} {t['value']:.6g} ± {t['sigma']:.2g} (multiple correlation with the "
             f"mapping {t['correlation']:.3f})" for name, t in dist["terms"].items()]
    if dist.get("k1_k2_correlation") is not None:
        lines.append(f"correlation k1-k2 {dist['k1_k2_correlation']:.3f}")
    lines.append(f"radial distortion about ({cx:.2f}, {cy:.2f}), r = 1 at {fx:.1f} x "
                 f"{fy:.1f} px ({norm['source']})")
    return lines


def _print_table(rep: dict) -> None:
    # plain text, columns as wide as their widest cell: thousands of points print at once
    # (a rich table takes seconds per thousand rows); the title is never wrapped
    worst = rep["worst"]["name"] if rep["worst"] and rep["worst"]["exceeds"] else None
    rows = [tuple(head for head, _ in _COLUMNS)] + [_point_row(p, worst) for p in rep["points"]]
    widths = [max(len(r[i]) for r in rows) for i in range(len(_COLUMNS))]
    lines = ["  ".join(format(cell, f"{align}{w}") for cell, (_, align), w
                       in zip(row, _COLUMNS, widths)).rstrip() for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths).rstrip())
    critical = f", critical |std| {rep['worst']['critical']:.2f}" if rep["worst"] else ""
    lines = [f"{rep['model']} mapping, {rep['points_file']}", *lines,
             f"points {rep['n_points']}, unknowns {rep['n_params']}, redundancy "
             f"{rep['redundancy']}{critical}",
             f"RMS {_fmt(rep['rms'], '.4g')} px, σ0 {_fmt(rep['sigma0'], '.4g')}, "
             f"leave-one-out RMS {_fmt(rep['leave_one_out_rms'], '.4g')} px"]
    if rep["qgis_rows"]:
        lines.append(f"QGIS file with {rep['qgis_rows']} source rows")
    if rep.get("residuals"):  # a known lens, 2D points: fitted undistorted
        lines.append(f"through the camera's lens: residuals in {rep['residuals']}")
    if rep.get("distortion") is not None:
        lines += _distortion_lines(rep["distortion"])
    if rep.get("camera") is not None:
        lines += _camera_lines(rep["camera"])
    typer.echo("\n".join(lines))
