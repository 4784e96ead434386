"""The job of ``rectify calibrate``: a lens (:class:`~rectify.lens.Lens`) from photographs
of a chessboard, by OpenCV's ``findChessboardCorners``, ``cornerSubPix`` and
``calibrateCamera`` (Zhang's method, then a Levenberg–Marquardt adjustment of all views).

Conventions of :mod:`rectify.lens`: pixel ``(col, row)``, centres at integers, origin at the
centre of the top-left pixel; OpenCV's 5-coefficient model ``k1 k2 p1 p2 k3``. The views are
the **stored** pixels, the EXIF orientation not applied: a lens belongs to the sensor, and
a photograph turned for viewing has the same lens. The board has ``cols × rows`` inner
corners (OpenCV's ``patternSize``); corner ``(j, i)`` lies at ``(j·square, i·square, 0)`` on
the board, so the translation is in the unit of ``square`` while the lens is in pixels.

References: Z. Zhang, "A flexible new technique for camera calibration", IEEE TPAMI 22(11),
2000, doi:10.1109/34.888718; OpenCV calib3d documentation ("Camera Calibration and 3D
Reconstruction").
"""

from __future__ import annotations

import json
import operator
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from rectify.checks import as_option, positive
from rectify.errors import DegenerateError, InputError, OptionError, OutputError
from rectify.files import check_distinct, check_writable, write_text
from rectify.image.codecs import image_size, read_image
from rectify.lens import Lens, write_lens

__all__ = ["View", "Calibration", "PARAMETERS", "check_board", "calibrate_files", "find_board",
           "frame_fold", "write_camera"]

#: Views larger than this on their long side are searched for the board reduced to it;
#: the corners are then refined at full resolution.
DETECT_SIZE = 1280
#: Views with a board needed for a calibration (OpenCV needs 3 for Zhang's closed form).
MIN_VIEWS = 3

#: The lens parameters :attr:`Calibration.sigma` gives, in its order.
PARAMETERS = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
#: The extensions of calibration files: OpenCV FileStorage YAML (two), XML; JSON.
FORMATS = (".yml", ".yaml", ".xml", ".json")

_FIND_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | \
    cv2.CALIB_CB_FAST_CHECK
_SUBPIX = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4)
_ADJUST = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-12)


@dataclass(frozen=True)
class View:
    """A view with a board: its file, the RMS of its corners' reprojection errors (px),
    the ``distance`` from the projection centre to the board's centre (in the unit of
    the square) and the board's ``tilt`` (radians, 0 when it faces the camera square-on)."""

    path: Path
    rms: float
    distance: float
    tilt: float


@dataclass(frozen=True)
class Calibration:
    """What :func:`calibrate_files` found: the ``lens``, the standard deviations ``sigma`` of
    its :data:`PARAMETERS` (OpenCV's, from the adjustment's covariance scaled by the
    residuals), the overall RMS reprojection error ``rms`` (px, over all corners), the
    ``views`` with a board in the order given, the views ``without_board``, the ``output``
    written (or None), and ``fold``: None, or the first pixel of the frame's border that
    the lens cannot undistort (:func:`frame_fold`)."""

    lens: Lens
    sigma: tuple[float, ...]
    rms: float
    views: tuple[View, ...]
    without_board: tuple[Path, ...]
    output: Path | None = None
    fold: tuple[float, float] | None = None


def check_board(board, square) -> tuple[tuple[int, int], float]:
    """``board`` (``"COLSxROWS"`` or a pair) as ``(cols, rows)`` inner corners, each at
    least 3, and ``square`` as a positive float; :class:`OptionError` naming ``board`` or
    ``square`` otherwise."""
    parts = board.lower().split("x") if isinstance(board, str) else board
    try:
        cols, rows = (operator.index(int(n) if isinstance(n, str) else n) for n in parts)
    except (TypeError, ValueError):
        raise OptionError(("board",), f"expected COLSxROWS inner corners, e.g. 9x6, got "
                          f"{board!r}") from None
    if min(cols, rows) < 3:
        raise OptionError(("board",), f"expected at least 3x3 inner corners, got {cols}x{rows}")
    return (cols, rows), as_option(positive, square, "square")


def _grey8(pixels: np.ndarray) -> np.ndarray:
    """8-bit grey of any pixels ``read_image`` returns; other depths stretched to 0..255."""
    if pixels.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if pixels.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        pixels = cv2.cvtColor(pixels, code)
    if pixels.dtype == np.uint8:
        return pixels
    finite = np.nan_to_num(pixels.astype(np.float32), nan=0.0, posinf=0.0, neginf=0.0)
    return cv2.normalize(finite, None, 0, 255, cv2.NORM_MINMAX, cv2.CV_8U)


def find_board(grey: np.ndarray, board: tuple[int, int]) -> np.ndarray | None:
    """The ``cols·rows`` inner corners ``(N, 2)`` (col, row) of a chessboard in the 8-bit
    image ``grey``, row by row as OpenCV orders them, or None if no board is found.

    An image longer than :data:`DETECT_SIZE` is searched reduced (pixel centres kept:
    ``c_full = (c + 0.5)·s − 0.5``); the corners are refined at full resolution in a window
    reaching 0.4 of the smallest corner spacing (at most 100 px) on each side, so that no
    neighbouring corner enters it."""
    height, width = grey.shape
    scale = max(width, height) / DETECT_SIZE
    if scale > 1:
        size = (max(1, round(width / scale)), max(1, round(height / scale)))
        small = cv2.resize(grey, size, interpolation=cv2.INTER_AREA)
        found, corners = cv2.findChessboardCorners(small, board, flags=_FIND_FLAGS)
        if found:
            corners = (corners + 0.5) * (width / size[0], height / size[1]) - 0.5
    else:
        found, corners = cv2.findChessboardCorners(grey, board, flags=_FIND_FLAGS)
    if not found:
        return None
    corners = corners.reshape(-1, 2).astype(np.float32)
    grid = corners.reshape(board[1], board[0], 2)
    spacing = min(np.hypot(*np.diff(grid, axis=0).reshape(-1, 2).T).min(),
                  np.hypot(*np.diff(grid, axis=1).reshape(-1, 2).T).min())
    half = int(np.clip(0.4 * spacing, 2, 100))
    cv2.cornerSubPix(grey, corners, (half, half), (-1, -1), _SUBPIX)
    return corners.astype(np.float64)


def _check_views(paths: Sequence) -> tuple[list[Path], tuple[int, int]]:
    """The views as Paths and their common stored size, read from their headers."""
    views = [Path(p) for p in paths]
    if len(views) < MIN_VIEWS:
        raise InputError(f"expected at least {MIN_VIEWS} photographs of the board, got "
                         f"{len(views)}")
    seen: dict[Path, Path] = {}
    for view in views:
        first = seen.setdefault(view.resolve(), view)
        if first is not view:
            also = "" if first == view else f" (also as {first})"
            raise InputError(f"{view}: is given twice{also}")
    size = image_size(views[0], ignore_exif=True)
    for view in views[1:]:
        other = image_size(view, ignore_exif=True)
        if other != size:
            raise InputError(f"{view}: is {other[0]} x {other[1]} px, the first view "
                             f"{views[0]} {size[0]} x {size[1]} px: a calibration needs "
                             "views of one size (stored pixels, EXIF orientation not applied)")
    return views, size


def _board_points(board: tuple[int, int], square: float) -> np.ndarray:
    cols, rows = board
    j, i = np.meshgrid(np.arange(cols), np.arange(rows))
    return np.column_stack([j.ravel(), i.ravel(), np.zeros(cols * rows)]) * square


def _adjust(objects, corners, size):
    """``calibrateCamera`` over the views: the overall RMS, the lens, the σ of its
    :data:`PARAMETERS`, and per view its RMS (px), distance and tilt (:class:`View`)."""
    obj = [o.astype(np.float32) for o in objects]
    img = [c.astype(np.float32).reshape(-1, 1, 2) for c in corners]
    try:
        rms, k, d, rvecs, tvecs, sigma, _, _ = cv2.calibrateCameraExtended(
            obj, img, size, None, None, criteria=_ADJUST)
    except cv2.error as exc:
        raise DegenerateError(f"the calibration failed: {str(exc).strip().splitlines()[-1]}"
                              ) from None
    if not (np.isfinite(k).all() and np.isfinite(d).all() and k[0, 0] > 0 and k[1, 1] > 0):
        raise DegenerateError("the calibration failed: the views do not determine the lens "
                              "(show the board tilted, in several orientations)")
    per_view = []
    for o, c, r, t in zip(obj, corners, rvecs, tvecs):
        projected = cv2.projectPoints(o, r, t, k, d)[0].reshape(-1, 2)
        camera_from_board = cv2.Rodrigues(r)[0]
        centre = camera_from_board @ o.mean(axis=0) + t.ravel()
        tilt = np.arccos(min(1.0, abs(camera_from_board[2, 2])))  # board normal vs the axis
        per_view.append((float(np.sqrt(np.mean(np.sum((projected - c) ** 2, axis=1)))),
                         float(np.linalg.norm(centre)), float(tilt)))
    # OpenCV's order: fx fy cx cy k1 k2 p1 p2 k3, then the coefficients it did not fit
    return (float(rms), Lens.from_opencv(k, d.ravel()[:5], size),
            tuple(float(v) for v in sigma.ravel()[:len(PARAMETERS)]), per_view)


def calibrate_files(paths: Sequence[str | os.PathLike], *, board=(9, 6), square: float = 1.0,
                    output: str | os.PathLike | None = None,
                    overwrite: bool = False) -> Calibration:
    """Calibrate the lens of the photographs ``paths`` of a chessboard with ``board``
    ``(cols, rows)`` inner corners of side ``square``, and write it to ``output`` if given
    (:func:`write_camera`; checked before any image is read).

    Raises :class:`OptionError` for a bad ``board`` or ``square``, :class:`InputError`
    for views of different sizes, an unreadable view, or fewer than :data:`MIN_VIEWS`
    views with a board (naming those without), :class:`DegenerateError` when the views do
    not determine the lens."""
    board, square = check_board(board, square)
    if output is not None:
        check_distinct(paths, [output])
        output = _check_output(output, overwrite)
    views, size = _check_views(paths)
    found, corners, without = [], [], []
    for view in views:
        points = find_board(_grey8(read_image(view, ignore_exif=True).pixels), board)
        if points is None:
            without.append(view)
        else:
            found.append(view)
            corners.append(points)
    if len(found) < MIN_VIEWS:  # then some of the MIN_VIEWS or more views had none
        raise InputError(f"a board of {board[0]}x{board[1]} inner corners found in "
                         f"{len(found)} of {len(views)} views, at least {MIN_VIEWS} needed; "
                         f"none in: {', '.join(map(str, without))}")
    rms, lens, sigma, per_view = _adjust([_board_points(board, square)] * len(found), corners, size)
    if output is not None:
        write_camera(output, lens, overwrite=overwrite)
    views = tuple(View(path, *errors) for path, errors in zip(found, per_view))
    return Calibration(lens=lens, sigma=sigma, rms=rms, views=views, without_board=tuple(without),
                       output=output, fold=frame_fold(lens))


def _check_output(path: str | os.PathLike, overwrite: bool) -> Path:
    path = check_writable(path, overwrite)
    if path.suffix.lower() not in FORMATS:
        raise OutputError(f"{path}: cannot write {path.suffix or 'a file without extension'}"
                          f" as a calibration file: expected one of {', '.join(FORMATS)}")
    return path


def write_camera(path: str | os.PathLike, lens: Lens, overwrite: bool = False) -> Path:
    """Write ``lens`` atomically in the format of its extension (:data:`FORMATS`): the
    JSON form of :mod:`rectify.lens`, or :func:`~rectify.lens.write_lens`'s OpenCV
    FileStorage."""
    path = _check_output(path, overwrite)
    if path.suffix.lower() == ".json":
        doc = {"image_size": [lens.width, lens.height],
               "camera_matrix": lens.camera_matrix.tolist(),
               "distortion": lens.distortion.tolist()}
        write_text(path, json.dumps(doc, indent=2) + "\n", overwrite=overwrite)
    else:
        write_lens(path, lens, overwrite=overwrite)
    return path


def frame_fold(lens: Lens, step: int = 8) -> tuple[float, float] | None:
    """The first pixel on the border of the calibrated frame, every ``step`` pixels and
    its corners, that ``lens`` cannot undistort (its model folds back before it), or None.

    Views whose boards never reach the frame's corners leave ``k2``, ``k3`` free to bend
    the model there; a warp through the lens would then refuse those pixels."""
    w, h = lens.width - 1, lens.height - 1
    cols = np.unique(np.append(np.arange(0, w, step), w))
    rows = np.unique(np.append(np.arange(0, h, step), h))
    border = np.concatenate([np.column_stack([cols, np.zeros_like(cols)]),
                             np.column_stack([cols, np.full_like(cols, h)]),
                             np.column_stack([np.zeros_like(rows), rows]),
                             np.column_stack([np.full_like(rows, w), rows])]).astype(float)
    lo, hi = 0, len(border)  # border[:lo] undistorts; border[lo:hi] holds a refused point
    try:
        lens.undistort(border)
        return None
    except DegenerateError:
        while hi - lo > 1:  # bisection: a few calls instead of one a point
            mid = (lo + hi) // 2
            try:
                lens.undistort(border[lo:mid])
                lo = mid
            except DegenerateError:
                hi = mid
    return float(border[lo, 0]), float(border[lo, 1])
