"""The job of ``rectify verticals``: :func:`correct_file`, its options and its result;
conventions of :mod:`rectify.verticals` (angles in radians)."""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rectify import jobs
from rectify.camera import PixelFrame
from rectify.checks import as_option, below_right_angle, number, positive
from rectify.errors import InputError, OptionError
from rectify.files import write_text
from rectify.image.codecs import image_size, read_image
from rectify.image.exif import read_exif
from rectify.jobs import WarpOptions, WarpResult, _given_or
from rectify.jobs.lenses import camera_lens
from rectify.lens import Lens
from rectify.verticals import (
    VanishingPoint,
    corrected_grid,
    correction_homography,
    estimate_angles,
    lens_frame,
)
from rectify.warp import OutputGrid

__all__ = ["VerticalsOptions", "VerticalsResult", "correct_file"]


@dataclass(frozen=True)
class VerticalsOptions:
    """What :func:`correct_file` corrects. Angles in radians.

    The camera's ``tilt`` α (positive looking up, |α| < π/2) and ``roll`` β, or ``auto``;
    ``pan`` ε: None (not corrected), an angle, or ``"auto"``. ``strength`` (0..1): the
    fraction of the tilted-viewplane angles applied; ``aspect`` (> 0) scales the output's
    vertical axis. The focal length: ``focal_px``, or ``focal_mm`` with ``sensor_width_mm``
    (along the image's width), or none: the EXIF's, else with ``auto`` the one of the
    vanishing points, else 28 mm-equivalent.
    """

    tilt: float | None = None
    roll: float = 0.0
    pan: float | str | None = None
    auto: bool = False
    strength: float = 1.0
    aspect: float = 1.0
    crop: bool = False
    focal_px: float | None = None
    focal_mm: float | None = None
    sensor_width_mm: float | None = None

    def __post_init__(self):
        self._check_angles()
        strength = as_option(number, self.strength, "strength")
        if not 0.0 <= strength <= 1.0:
            raise OptionError(("strength",), f"expected a value in 0..1, got {strength:g}")
        object.__setattr__(self, "strength", strength)
        object.__setattr__(self, "aspect", as_option(positive, self.aspect, "aspect"))
        object.__setattr__(self, "crop", bool(self.crop))
        self._check_focal()

    def _check_angles(self) -> None:
        if self.auto and self.tilt is not None:
            raise OptionError(("tilt", "auto"), "give --tilt or --auto, not both")
        roll = as_option(number, self.roll, "roll")
        if self.auto and roll != 0.0:
            raise OptionError(("roll", "auto"),
                              "--auto estimates the roll; give --roll only with --tilt")
        if not self.auto and self.tilt is None:
            raise OptionError(("tilt", "auto"), "give the camera's tilt (--tilt DEG) or --auto")
        if isinstance(self.pan, str):
            if self.pan != "auto":
                raise OptionError(("pan",), f"expected an angle or 'auto', got {self.pan!r}")
        elif self.pan is not None:
            object.__setattr__(self, "pan", as_option(below_right_angle, self.pan, "pan"))
        if self.tilt is not None:
            object.__setattr__(self, "tilt", as_option(below_right_angle, self.tilt, "tilt"))
        object.__setattr__(self, "roll", roll)

    def _check_focal(self) -> None:
        given = [n for n in ("focal_px", "focal_mm", "sensor_width_mm")
                 if getattr(self, n) is not None]
        if self.focal_px is not None and len(given) > 1:
            raise OptionError(given, "give --focal-px or --focal-mm with --sensor-width-mm, "
                              "not both")
        if (self.focal_mm is None) != (self.sensor_width_mm is None):
            raise OptionError(("focal_mm", "sensor_width_mm"), "--focal-mm and "
                              "--sensor-width-mm go together (a focal length in mm needs the "
                              "sensor width in mm along the image's width)")
        for name in given:
            object.__setattr__(self, name, as_option(positive, getattr(self, name), name))

    @property
    def auto_pan(self) -> bool:
        return self.pan == "auto"


@dataclass
class VerticalsResult:
    """What :func:`correct_file` did, angles in radians: ``image_size`` (width, height) as
    shown, the angles used (pan 0 when not corrected) and ``estimated`` their names found in
    the image, ``homography`` ``image_from_corrected`` (to the ideal image with a camera),
    the fields of the :class:`rectify.verticals.Estimate` (``focal_note``: why a focal
    length was assumed rather than found in the image); ``warp`` None for a dry run."""

    image: Path
    image_size: tuple[int, int]
    tilt: float
    roll: float
    pan: float
    estimated: tuple[str, ...]
    focal_px: float
    focal_source: str
    strength: float
    aspect: float
    crop: bool
    homography: np.ndarray
    grid: OutputGrid
    detected: int | None = None
    vertical: VanishingPoint | None = None
    horizontal: VanishingPoint | None = None
    horizontal_elevation: float | None = None
    focal_note: str | None = None
    warp: WarpResult | None = None

    @property
    def tilt_deg(self) -> float:
        return math.degrees(self.tilt)

    @property
    def roll_deg(self) -> float:
        return math.degrees(self.roll)

    @property
    def segments(self) -> int | None:
        """Segments supporting the vertical vanishing point (auto only)."""
        return None if self.vertical is None else self.vertical.n_inliers

    @property
    def spread_deg(self) -> float | None:
        """Residual spread of the supporting segments, degrees (auto only)."""
        return None if self.vertical is None else math.degrees(self.vertical.spread)

    def to_dict(self) -> dict:
        angles = {name: {"rad": getattr(self, name), "deg": math.degrees(getattr(self, name)),
                         "estimated": name in self.estimated}
                  for name in ("tilt", "roll", "pan")}
        return {
            "image": str(self.image),
            "image_size": list(self.image_size),
            "mode": "auto" if self.estimated else "manual",
            **angles,
            "delta_deg": -math.degrees(self.strength * self.tilt),
            "epsilon_deg": math.degrees(self.strength * self.pan),
            "focal_px": self.focal_px,
            "focal_source": self.focal_source,
            "focal_note": self.focal_note,
            "strength": self.strength,
            "aspect": self.aspect,
            "crop": self.crop,
            "segments_detected": self.detected,
            "vertical_vanishing_point": None if self.vertical is None else self.vertical.to_dict(),
            "horizontal_vanishing_point": (None if self.horizontal is None
                                           else self.horizontal.to_dict()),
            "horizontal_elevation_deg": (None if self.horizontal_elevation is None
                                         else math.degrees(self.horizontal_elevation)),
            "image_from_corrected": self.homography.tolist(),
            "grid": self.grid.to_dict(),
            "dry_run": self.warp is None,
            "output": None if self.warp is None else self.warp.to_dict(),
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2) + "\n"


#: Where the focal length comes from when neither the options nor the EXIF give it.
FOCAL_ASSUMED, FOCAL_FROM_VANISHING_POINTS = "28 mm-equivalent (assumed)", "vanishing points"
#: The focal length assumed, 35 mm-equivalent (darktable's ashift assumes 28 mm too).
ASSUMED_FOCAL_35MM = 28.0


def _focal_length(image_path: str | os.PathLike, width: int, height: int,
                  verticals: VerticalsOptions) -> tuple[float, str]:
    """The focal length in pixels and its source: ``focal_px``, ``focal_mm``, the EXIF
    (:meth:`rectify.image.exif.Exif.focal_length_px`), else 28 mm-equivalent
    (:data:`FOCAL_ASSUMED`)."""
    v = verticals
    if v.focal_px is not None:
        return PixelFrame(width, height, v.focal_px).focal_px, "focal_px"
    if v.focal_mm is not None:
        frame = PixelFrame.from_focal_mm(width, height, v.focal_mm, v.sensor_width_mm)
        return frame.focal_px, "focal_mm"
    exif = read_exif(image_path)
    found = exif.focal_length_px(width, height)
    if found is None:
        return (PixelFrame.from_focal_35mm(width, height, ASSUMED_FOCAL_35MM).focal_px,
                FOCAL_ASSUMED)
    direct = dataclasses.replace(exif, focal_length_35mm=None).focal_length_px(width, height)
    return float(found), ("exif FocalLength" if direct is not None
                          else "exif FocalLengthIn35mmFilm")


def _correction_frame(image_path: Path, width: int, height: int, verticals: VerticalsOptions,
                      camera: Lens | None) -> tuple[PixelFrame, np.ndarray, str]:
    """The frame the correction is found and made in, ``ideal_from_frame`` (the identity
    without a camera) and the focal length's source (:func:`_focal_length`, or ``camera``:
    :func:`rectify.verticals.lens_frame`)."""
    if camera is None:
        f_px, source = _focal_length(image_path, width, height, verticals)
        return PixelFrame(width, height, f_px), np.eye(3), source
    given = [n for n in ("focal_px", "focal_mm", "sensor_width_mm")
             if getattr(verticals, n) is not None]
    if given:
        raise OptionError((*given, "camera"), "the camera gives the focal length: give a "
                          "camera or a focal length, not both")
    frame, ideal_from_frame = lens_frame(camera)
    return frame, ideal_from_frame, "camera"


def correct_file(image_path: str | os.PathLike, out: str | os.PathLike | None,
                 verticals: VerticalsOptions | None = None, *,
                 options: WarpOptions = WarpOptions(),
                 report: str | os.PathLike | None = None, dry_run: bool = False,
                 camera=None, **verticals_args) -> VerticalsResult:
    """Correct the converging verticals of an image file (``rectify verticals``).

    The angles are given or estimated (:func:`rectify.verticals.estimate_angles`) on the
    image decoded once for the estimate and the warp; the image and its ``report``
    (:meth:`VerticalsResult.to_dict`, also on a ``dry_run``) are written both or neither.
    ``camera``: as for :func:`rectify.jobs.rectify_file` (:func:`.lenses.camera_lens`
    gives the lens of the image as shown); the focal length is its ``fx``,
    the correction is about its principal point, found on undistorted segments and
    resampled through the lens (``homography`` then maps to the ideal image).
    ``verticals_args``: the fields of :class:`VerticalsOptions` in place of ``verticals``."""
    v = _given_or(VerticalsOptions, verticals, verticals_args, "verticals")
    image_path = Path(image_path)
    if not dry_run and out is None:
        raise InputError("expected an output image (or a dry run)")
    jobs.check_output(image_path, None if dry_run else out, options, extras=(report,))
    width, height = image_size(image_path, ignore_exif=options.ignore_exif)
    camera = camera_lens(camera, image_path, ignore_exif=options.ignore_exif)
    frame, ideal_from_frame, f_source = _correction_frame(image_path, width, height, v, camera)
    image = found = None
    if v.auto or v.auto_pan:
        image = read_image(image_path, ignore_exif=options.ignore_exif,
                           max_pixels=options.max_pixels)
        given = {} if v.auto else {"tilt": v.tilt, "roll": v.roll}
        found = estimate_angles(image.pixels, frame, pan=v.auto_pan, lens=camera,
                                focal=v.auto and f_source == FOCAL_ASSUMED, **given)
        if found.focal_estimated:
            frame = dataclasses.replace(frame, focal_px=found.focal_px)
            f_source = FOCAL_FROM_VANISHING_POINTS
    tilt, roll = (found.tilt, found.roll) if v.auto else (v.tilt, v.roll)
    pan = found.pan if v.auto_pan else (v.pan or 0.0)
    H = correction_homography(frame, tilt, roll, pan, v.strength, v.aspect)
    grid = corrected_grid(H, frame, crop=v.crop, interp=options.interp,
                          max_pixels=options.max_pixels, lens=camera)
    estimated = ("tilt", "roll") * v.auto + ("pan",) * v.auto_pan
    result = VerticalsResult(
        image=image_path, image_size=(width, height), tilt=tilt, roll=roll, pan=pan,
        estimated=estimated, focal_px=frame.focal_px, focal_source=f_source,
        strength=v.strength, aspect=v.aspect, crop=v.crop, homography=ideal_from_frame @ H,
        grid=grid, **({} if found is None else {
            "detected": found.detected, "vertical": found.vertical,
            "horizontal": found.horizontal, "horizontal_elevation": found.horizontal_elevation,
            "focal_note": found.focal_note}),
    )
    if dry_run:
        if report is not None:
            write_text(report, result.to_json(), overwrite=options.overwrite)
        return result
    pixels, result.warp = jobs.warp_pixels(image or image_path, result.homography, grid, out,
                                           options, lens=camera)
    del image
    extras = [] if report is None else [(report, result.to_json())]
    jobs.write_output(out, pixels, grid, options, extras=extras)  # image and report together
    return result
