"""A job's camera: the lens of a calibration file or a lensfun profile for one photograph,
and the control-point fits that use it.

A calibration belongs to the sensor: its camera matrix refers to the **stored** pixels at
its calibrated size. :func:`camera_lens` scales it to the photograph's stored size and turns
it with the EXIF orientation, so that it distorts the ideal (pinhole) image **as shown**,
the frame control points refer to (stored pixels with ``ignore_exif``). Fits
(:func:`fit_with_lens`): the paper's mapping onto ideal pixels, with a known lens (the
observed points undistorted, or a space resection for 3D points) or with radial terms
estimated with it (:func:`rectify.distortion.fit_distortion`).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rectify import points as points_io
from rectify.errors import DegenerateError, InputError, OptionError
from rectify.image.codecs import image_size
from rectify.image.exif import orientation_matrix, read_exif
from rectify.lens import Lens, read_lens
from rectify.projective import ProjectiveMapping

__all__ = ["LensFit", "camera_lens", "fit_with_lens", "check_lens_options"]

_ESTIMATES = ("k1", "k1,k2")


def check_lens_options(estimate: str | None, robust: str | None) -> str | None:
    """``estimate`` as ``"k1"`` or ``"k1,k2"`` (None: none); with it only the robust
    ``"snooping"`` (RANSAC's minimal samples do not determine the distortion)."""
    if estimate is None:
        return None
    text = ",".join(t.strip() for t in str(estimate).lower().split(","))
    if text not in _ESTIMATES:
        raise OptionError(("estimate_distortion",), f"expected k1 or k1,k2, got {estimate!r}")
    if robust == "ransac":
        raise OptionError(("robust", "estimate_distortion"), "RANSAC does not combine with "
                          "estimated distortion (its minimal samples do not determine it): "
                          "use --robust snooping")
    return text


def camera_lens(camera: Any, image_path: str | os.PathLike, *,
                ignore_exif: bool = False) -> Lens | None:
    """The lens of ``camera`` for ``image_path`` as shown (module docstring): None, a
    :class:`Lens` (stored pixels at its own size), a calibration file (:func:`read_lens`),
    or ``"auto"``: lensfun's profile for the EXIF camera and lens (the ``lens`` extra)."""
    if camera is None:
        return None
    stored = image_size(image_path, ignore_exif=True)
    exif = read_exif(image_path)
    if isinstance(camera, Lens):
        lens = camera
    elif str(camera) == "auto":
        from rectify.profiles import lens_from_exif

        lens = lens_from_exif(exif, *stored, name=os.fspath(image_path))
    else:
        lens = read_lens(camera)
    try:
        lens = lens.scaled_to(*stored)
    except InputError as exc:
        source = "the camera" if isinstance(camera, Lens) else camera
        raise InputError(f"{image_path}: {exc} of {source}") from None
    orientation = 1 if ignore_exif else (exif.orientation or 1)
    if orientation == 1:
        return lens
    shown = stored[::-1] if orientation >= 5 else stored
    return lens.transformed(orientation_matrix(orientation, *stored), *shown)


@dataclass(frozen=True, eq=False)
class LensFit:
    """A fit to control points: ``mapping`` onto ideal pixels when ``lens`` is set (the lens
    distorts them), ``report`` what the report adds (``camera``, ``distortion``)."""

    mapping: ProjectiveMapping
    lens: Lens | None = None
    report: dict = field(default_factory=dict)


def fit_with_lens(pts: points_io.ControlPoints, lens: Lens | None, *,
                  estimate: str | None = None, image_size: tuple[int, int] | None = None,
                  refine: bool = False, robust: str | None = None) -> LensFit:
    """The mapping of the enabled control points: the paper's alone without ``lens`` and
    ``estimate``; with ``estimate`` (``"k1"``, ``"k1,k2"``) its radial terms jointly (about
    ``lens``'s principal point, else the centre of ``image_size``); with ``lens`` and 3D
    points a space resection (6 parameters); with ``lens`` and 2D points the mapping of
    the points undistorted."""
    from rectify.jobs import fit_points

    estimate = check_lens_options(estimate, robust)
    if lens is None and estimate is None:
        return LensFit(fit_points(pts, refine=refine, robust=robust))
    used = pts.used()
    if pts.dim == 3 and estimate is None:
        used.require(4, "the space resection (a known camera)")
    else:
        used.require(4 if pts.dim == 2 else 6)
    if pts.dim == 2 and estimate is None:
        ideal = lens.undistort(used.image, names=used.names)
        mapping = ProjectiveMapping.fit(used.object, ideal, names=used.names, refine=refine,
                                        robust=robust)
        return LensFit(mapping, lens, {"lens": lens.to_dict(),
                                       "residuals": "ideal (undistorted) pixels"})
    if robust == "ransac":
        raise OptionError(("robust", "camera"), "RANSAC is not available for a space "
                          "resection: use --robust snooping")
    fit = _nonlinear(used, lens, estimate, image_size)
    if robust is None:
        return fit(np.ones(len(used.names), dtype=bool))
    return _snooped(fit, used)


def _nonlinear(used: points_io.ControlPoints, lens: Lens | None, estimate: str | None,
               image_size) -> Callable[[np.ndarray], LensFit]:
    """The fit of a subset (a mask) of ``used``: distortion estimated with the mapping, or
    a space resection."""
    def fit(keep: np.ndarray) -> LensFit:
        obj, img = used.object[keep], used.image[keep]
        names = tuple(n for n, k in zip(used.names, keep) if k)
        if estimate is not None:
            from rectify.distortion import fit_distortion

            found = fit_distortion(obj, img, image_size, terms=estimate, lens=lens, names=names)
            extra = {k: v for k, v in found.to_dict().items() if k != "mapping"}
            return LensFit(found.mapping, found.lens, {"distortion": extra})
        from rectify.resection import resect

        res = resect(obj, img, lens, names=names)
        return LensFit(res.mapping, lens, {"camera": res.camera.to_dict(),
                                           "resection": res.to_dict(), "lens": lens.to_dict()})
    return fit


def _snooped(fit: Callable[[np.ndarray], LensFit], used: points_io.ControlPoints) -> LensFit:
    """Baarda's data snooping on a non-linear adjustment: the point of largest
    standardized residual is dropped and the rest refitted while it exceeds the critical
    value and the rest still fit (:meth:`ProjectiveMapping.fit`'s ``"snooping"``)."""
    keep = np.ones(len(used.names), dtype=bool)
    found = fit(keep)
    while True:
        rep = found.mapping.report
        if rep.worst is None or not rep.worst_exceeds:
            break
        trial = keep.copy()
        trial[np.flatnonzero(keep)[rep.worst]] = False
        try:
            found, keep = fit(trial), trial
        except DegenerateError:  # too few left to test further
            break
    rejected = [n for n, k in zip(used.names, keep) if not k]
    return LensFit(found.mapping, found.lens, {**found.report, "rejected": rejected,
                                               "robust": "snooping"})
