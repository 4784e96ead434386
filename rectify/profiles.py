"""Lens profiles from the lensfun database, converted to OpenCV's Brown–Conrady model.

With the optional ``lens`` extra (``pip install 'rectify[lens]'``: lensfunpy, whose wheel
bundles lensfun and its database), :func:`profile_from_exif` looks up the camera body
(EXIF Make, Model) and the lens (EXIF LensModel, LensMake) and returns a
:class:`~rectify.lens.Lens` for the image's STORED pixels. Only the database bundled with
lensfunpy is read, so a result depends on the installed lensfunpy version alone.

Pixel coordinates are ``(col, row)``, pixel centres at integers, origin at the centre of
the top-left pixel, as in :mod:`rectify.lens`; lensfun's modifier uses the same frame.

lensfun's conventions (lensfun 0.3.4, which lensfunpy 1.18 bundles, as 0.3.3 in lensfunpy
1.15: ``lfModifier``'s constructor in ``libs/lensfun/modifier.cpp``, the models in
``mod-coord.cpp``; the tests check them against lensfunpy's modifier), for an image
of ``W × H`` pixels taken with a camera of crop factor ``crop``:

- the centre of distortion is ``c = ((W−1)/2 + Cx m/2, (H−1)/2 + Cy m/2)``,
  ``m = min(W−1, H−1)``, ``(Cx, Cy)`` the profile's ``<center>`` (mostly 0);
- the radius is normalized, ``ρ = |u − c| / s`` with
  ``s = hypot(W−1, H−1) / (2 √(1 + a²)) · crop / crop_cal``: ρ = 1 is half the shorter side
  of the sensor the profile was calibrated on (crop factor ``crop_cal``, aspect ratio ``a``
  from ``<aspect-ratio>``, 3:2 by default), at this image's scale;
- the models map undistorted to distorted radii, ``ρd = ρ P(ρ)``, with
  poly3 ``P = 1 − k1 + k1 ρ²``, poly5 ``P = 1 + k1 ρ² + k2 ρ⁴`` and
  ptlens ``P = a ρ³ + b ρ² + c ρ + 1 − a − b − c``;
- the undistorted image is a pinhole of focal length ``f_L = f_real / P(0)`` (Hugin's
  focal length), ``f_real`` the profile's ``<real-focal-length>`` at the focal length
  (interpolated as lensfun does) or else ``P(0)`` times the nominal focal length, so that
  ``f_L`` is then the nominal (EXIF) focal length.

Focal lengths in pixels: ``f_mm · hypot(W, H) / (DIAGONAL_35MM / crop)`` (the image spans
the sensor, whose diagonal is 43.27 mm / crop), with ``crop`` lensfun's crop factor of the
camera body; without an EXIF FocalLength, ``f_mm = FocalLengthIn35mmFilm / crop``.

Conversion: with ``t = tan θ`` of a ray at angle ``θ`` off the axis, lensfun images it at the
distorted radius ``f_L t P(f_L t / s)`` pixels and OpenCV at
``fx t (1 + k1 t² + k2 t⁴ + k3 t⁶) / (1 + k4 t² + k5 t⁴ + k6 t⁶)``, radially about ``c``
(``fx = fy``, ``(cx, cy) = c``, no tangential terms). The coefficients are fitted at 513
values of ``t`` from 0 to the ray lensfun images at the image corner farthest from ``c``,
towards the smallest largest error (:func:`_fit`); ``fx`` absorbs poly3's and ptlens's scale
``P(0)``. poly3 and poly5 convert exactly with k1, k2, k3; ptlens's odd powers of ``ρ`` do
not, and when k1, k2, k3 leave more than :data:`POLYNOMIAL_FIT_PX` the rational k4, k5, k6
are added (their coefficients can be large, the ratio stays well conditioned in the image:
:func:`brown_from_lensfun`). Measured at 24 MP (6000 × 4000; 5200 × 3900 for 4:3
profiles) on 872 ptlens calibrations of lensfun 0.3.4's rectilinear lenses (every eighth):
one folds back in the image; of the other 871 (607 rational) the largest error has median
0.02 px, 90th percentile 0.1 px, and exceeds 0.5 px for 8 (0.9 %). With k1–k3 alone, 37 %
exceed 0.5 px (44 % of all 4780 by plain least squares, median 0.4 px).
The largest difference of the two distorted radii over that range (pixels at the image's
scale, 2049 values of ``t``) is :attr:`Profile.max_error_px`; a conversion worse than
``max_error_px`` (:data:`MAX_ERROR_PX`, 0.5 px, by default) is refused.

References: lensfun, https://lensfun.github.io/manual/latest/ ("Lens distortion models");
H. Dersch, Panorama Tools (ptlens); OpenCV calib3d documentation.
"""

from __future__ import annotations

import functools
import glob
import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import Polynomial

from rectify.camera import DIAGONAL_35MM
from rectify.errors import InputError, shown
from rectify.image.exif import Exif
from rectify.lens import Lens

__all__ = ["Profile", "profile_from_exif", "lens_from_exif", "brown_from_lensfun",
           "MAX_ERROR_PX", "POLYNOMIAL_FIT_PX"]

#: The largest conversion error (pixels at the image's scale) accepted by default.
MAX_ERROR_PX = 0.5

_EXTRA_HINT = "lens profiles need the 'lens' extra: pip install 'rectify[lens]'"
_MODELS = ("poly3", "poly5", "ptlens")  # lensfun's distortion models, lower-case
_SAMPLES = 513
_ITERATIONS = 30
_MAX_CANCELLATION = 100.0  # at most two of float64's 16 digits lost to cancellation

#: A polynomial k1, k2, k3 fit within this many pixels is kept without rational terms.
POLYNOMIAL_FIT_PX = 0.1


@dataclass(frozen=True)
class Profile:
    """A lensfun profile found for an image and its conversion to a :class:`Lens`.

    ``model`` is lensfun's distortion model (``"poly3"``, ``"poly5"``, ``"ptlens"``) with
    ``terms`` interpolated at ``focal_mm``; ``max_error_px`` is the largest difference
    between the lensfun model and ``lens`` in distorted pixels of this image."""

    lens: Lens
    camera: str
    lens_name: str
    model: str
    terms: tuple[float, ...]
    focal_mm: float
    crop_factor: float
    max_error_px: float

    def describe(self) -> str:
        """One line for a report."""
        names = {"poly3": ("k1",), "poly5": ("k1", "k2"), "ptlens": ("a", "b", "c")}[self.model]
        terms = ", ".join(f"{n}={v:.6g}" for n, v in zip(names, self.terms))
        used = ("k1", "k2", "k3", "k4", "k5", "k6") if self.lens.k4 or self.lens.k5 or \
            self.lens.k6 else ("k1", "k2", "k3")
        opencv = " ".join(f"{n}={getattr(self.lens, n):.6g}" for n in used)
        return (f"lensfun profile {self.lens_name} at {self.focal_mm:g} mm on {self.camera} "
                f"({self.model} {terms}): OpenCV {opencv}, f={self.lens.fx:.2f} px, within "
                f"{self.max_error_px:.2g} px")


def lens_from_exif(exif: Exif, width: int, height: int, *, name: str,
                   max_error_px: float = MAX_ERROR_PX) -> Lens:
    """The :class:`Lens` of an image of ``width × height`` stored pixels whose EXIF is
    ``exif``, from lensfun's profile (:func:`profile_from_exif`); ``name`` is the file."""
    return profile_from_exif(exif, width, height, name=name, max_error_px=max_error_px).lens


def profile_from_exif(exif: Exif, width: int, height: int, *, name: str,
                      max_error_px: float = MAX_ERROR_PX) -> Profile:
    """Look up the camera and lens of ``exif`` in lensfun's database and convert the
    distortion profile at the EXIF focal length for an image of ``width × height`` stored
    pixels (see the module docstring).

    Raises :class:`InputError` (naming ``name`` and what was looked for) when lensfunpy is
    not installed, the EXIF lacks Make/Model or a focal length, no profile matches, the
    profile has no usable distortion calibration, or the conversion error exceeds
    ``max_error_px``."""
    lensfunpy = _import_lensfunpy()
    where = shown(name)
    if not exif.make or not exif.model:
        missing = " and ".join(k for k, v in (("Make", exif.make), ("Model", exif.model))
                               if not v)
        raise InputError(f"{where}: EXIF has no camera {missing}; a lens profile is looked "
                         "up by the EXIF Make, Model and LensModel")
    db, extras = _database()
    camera = _find_camera(db, exif, where)
    found = _find_lens(db, camera, exif, where)
    crop = float(camera.crop_factor)
    focal = _focal_mm(exif, crop, found, where)
    calib = found.interpolate_distortion(focal)
    model = calib.model.name.lower() if calib is not None else None
    model = model if model in _MODELS else None
    if found.type != lensfunpy.LensType.RECTILINEAR or model is None:
        kind = "no distortion calibration" if model is None else f"a {found.type.name} lens"
        raise InputError(f"{where}: lensfun profile {found.model!r} has {kind}, expected a "
                         "rectilinear lens with a poly3, poly5 or ptlens calibration")
    terms = tuple(float(v) for v in calib.terms[:{"poly3": 1, "poly5": 2}.get(model, 3)])
    if _lens_key(found) not in extras:
        raise InputError(f"{where}: lensfun profile {found.model!r} is not in the database "
                         "files lensfunpy bundles; its aspect ratio is unknown")
    aspect, real_focals = extras[_lens_key(found)]
    centre, norm_px = _normalization(found, crop, aspect, width, height)
    real = _real_focal(real_focals, focal)
    p0 = float(_polynomial(model, terms)(0.0))
    focal_px = (real / p0 if real else focal) * math.hypot(width, height) * crop / DIAGONAL_35MM
    try:
        lens, error = brown_from_lensfun(model, terms, width=width, height=height,
                                         centre=centre, focal_px=focal_px, norm_px=norm_px)
    except InputError as exc:
        raise InputError(f"{where}: lensfun profile {found.model!r} at {focal:g} mm: "
                         f"{exc}") from None
    if not error <= max_error_px:
        raise InputError(f"{where}: lensfun profile {found.model!r} at {focal:g} mm ({model}) "
                         f"differs from its nearest OpenCV model (k1 to k6) by up to "
                         f"{error:.2g} px at {width}×{height}, more than {max_error_px:g} px")
    camera_name = (camera.model if camera.model.lower().startswith(camera.maker.lower())
                   else f"{camera.maker} {camera.model}")
    return Profile(lens, camera_name, found.model, model, terms, focal, crop, error)


def _normalization(lens, crop: float, aspect: float, width: int, height: int):
    """lensfun's centre of distortion ``(col, row)`` and pixels per normalized unit for an
    image of ``width × height`` from a camera of crop factor ``crop`` (module docstring;
    ``lfModifier::lfModifier``, which measures sizes between the outer pixel centres)."""
    wm, hm = max(width - 1, 1), max(height - 1, 1)
    half_short = min(wm, hm) / 2
    centre = (wm / 2 + lens.center_x * half_short, hm / 2 + lens.center_y * half_short)
    norm_px = math.hypot(wm, hm) / (2 * math.sqrt(1 + aspect * aspect)) * crop / lens.crop_factor
    return centre, norm_px


def brown_from_lensfun(model: str, terms, *, width: int, height: int, centre,
                       focal_px: float, norm_px: float) -> tuple[Lens, float]:
    """The OpenCV lens nearest to a lensfun distortion model, and the largest difference of
    their distorted radii in pixels over the image.

    ``model`` and ``terms``: ``"poly3"`` (k1), ``"poly5"`` (k1, k2) or ``"ptlens"`` (a, b, c);
    ``centre``: lensfun's centre of distortion ``(col, row)``; ``focal_px``: the focal length
    ``f_L`` of lensfun's undistorted image; ``norm_px``: pixels per unit of lensfun's
    normalized radius (module docstring). k1, k2, k3 alone when they fit within
    ``POLYNOMIAL_FIT_PX``, else also the rational k4, k5, k6 if they fit better, and their
    terms do not cancel by more than a factor 100 in the image (:func:`_cancellation`);
    a fitted model must not fold back (:attr:`Lens.valid_radius`) in the image. Raises
    :class:`InputError` when the model folds back (its distorted radius stops growing)
    inside the image, or every fitted model does."""
    g = Polynomial([0.0, 1.0]) * _polynomial(model, terms)  # ρ → ρd
    cx, cy = (float(v) for v in centre)
    corner = max(math.hypot(x - cx, y - cy) for x in (-0.5, width - 0.5)
                 for y in (-0.5, height - 0.5))
    t_max = _inverse_radius(g, corner / norm_px) * norm_px / focal_px
    dense = np.linspace(0.0, t_max, 4 * _SAMPLES - 3)  # the fit's samples and 3 between each
    target = g(focal_px * dense / norm_px) * norm_px  # lensfun's distorted radius, px
    best = None
    for rational in (False, True):
        coef = _fit(dense[::4], target[::4], rational)
        k = coef[1:4] / coef[0]
        if coef[0] <= 0 or not np.isfinite(coef).all():
            continue
        lens = Lens(fx=coef[0], fy=coef[0], cx=cx, cy=cy, width=width, height=height,
                    k1=k[0], k2=k[1], k3=k[2], k4=coef[4], k5=coef[5], k6=coef[6])
        if lens.valid_radius <= t_max or _cancellation(coef, dense) > _MAX_CANCELLATION:
            continue
        error = float(np.max(np.abs(_radius(coef, dense) - target)))
        if best is None or error < best[1]:
            best = (lens, error)
        if error <= POLYNOMIAL_FIT_PX:
            break
    if best is None:
        raise InputError("every fitted OpenCV model folds back inside the image (normalized "
                         f"radius {t_max:.4g})")
    return best


def _radius(coef: np.ndarray, t: np.ndarray) -> np.ndarray:
    """OpenCV's distorted radius ``fx t (1 + k1 t² + k2 t⁴ + k3 t⁶) / (1 + k4 t² + …)``
    from ``coef = (fx, fx k1, fx k2, fx k3, k4, k5, k6)``."""
    s = t * t
    num = t * (coef[0] + s * (coef[1] + s * (coef[2] + s * coef[3])))
    return num / (1 + s * (coef[4] + s * (coef[5] + s * coef[6])))


def _cancellation(coef: np.ndarray, t: np.ndarray) -> float:
    """How much the terms of :func:`_radius`'s numerator or denominator cancel in the image
    (sum of their magnitudes over the magnitude of their sum; 1 when none do). A rational
    fit has large coefficients (a pole and a zero close together outside the image, at
    negative ``t²``), which is harmless as long as this stays small."""
    s = t * t
    powers = s[None, :] ** np.arange(4)[:, None]
    num, den = coef[:4, None] * powers, np.concatenate([[1.0], coef[4:]])[:, None] * powers
    with np.errstate(all="ignore"):
        ratio = max(float(np.max(np.abs(part).sum(axis=0) / np.abs(part.sum(axis=0))))
                    for part in (num, den))
    return ratio if np.isfinite(ratio) else math.inf


def _fit(t: np.ndarray, target: np.ndarray, rational: bool) -> np.ndarray:
    """``(fx, fx k1, fx k2, fx k3, k4, k5, k6)`` whose :func:`_radius` is nearest ``target``
    in the largest error: linear least squares (the rational one linearized by multiplying
    with its denominator, then reweighted by it: Sanathanan & Koerner, IEEE TAC 8(1), 1963,
    doi:10.1109/TAC.1963.1105517), its weights raised where the error is large (Lawson's
    iteration towards the minimax fit); the iterate with the smallest largest error."""
    design = t[:, None] ** np.array([1, 3, 5, 7])
    if rational:
        design = np.column_stack([design, -target[:, None] * t[:, None] ** np.array([2, 4, 6])])
    scale = np.abs(design).max(axis=0)
    scale[scale == 0] = 1.0
    weights, den = np.ones_like(t), np.ones_like(t)
    best, best_peak = np.zeros(7), np.inf
    for _ in range(_ITERATIONS):
        w = np.sqrt(weights) / np.maximum(np.abs(den), 1e-6)
        coef = np.zeros(7)
        coef[: design.shape[1]] = np.linalg.lstsq(design / scale * w[:, None], target * w,
                                                  rcond=None)[0] / scale
        with np.errstate(all="ignore"):
            error = np.abs(_radius(coef, t) - target)
        peak = float(error.max())
        if not np.isfinite(peak):
            break
        if peak < best_peak:
            best, best_peak = coef, peak
        if peak == 0.0:
            break
        den = 1 + t * t * (coef[4] + t * t * (coef[5] + t * t * coef[6]))
        weights = weights * (error / peak + 1e-6)
        weights /= weights.max()
    return best


def _polynomial(model: str, terms) -> Polynomial:
    """lensfun's ``P(ρ)`` with ``ρd = ρ P(ρ)``."""
    if model == "poly3":
        (k1,) = terms
        return Polynomial([1.0 - k1, 0.0, k1])
    if model == "poly5":
        k1, k2 = terms
        return Polynomial([1.0, 0.0, k1, 0.0, k2])
    if model == "ptlens":
        a, b, c = terms
        return Polynomial([1.0 - a - b - c, c, b, a])
    raise InputError(f"expected a lensfun model poly3, poly5 or ptlens, got {model!r}")


def _inverse_radius(g: Polynomial, rho_d: float) -> float:
    """The undistorted radius ``ρ`` with ``g(ρ) = rho_d`` on ``g``'s first rising branch."""
    slope = g.deriv().roots()
    folds = slope.real[(abs(slope.imag) <= 1e-12 * (1 + abs(slope))) & (slope.real > 0)]
    fold = float(folds.min()) if folds.size else math.inf
    if g.deriv()(0.0) <= 0 or (math.isfinite(fold) and g(fold) < rho_d):
        raise InputError(f"the lensfun model folds back at normalized radius {fold:.4g}, "
                         f"inside the image (radius {rho_d:.4g})")
    roots = (g - rho_d).roots()
    real = roots.real[(abs(roots.imag) <= 1e-9 * (1 + abs(roots))) & (roots.real > 0)
                      & (roots.real <= fold * (1 + 1e-12))]
    return float(real.min())


def _real_focal(points: tuple[tuple[float, float], ...], focal: float) -> float | None:
    """The real focal length at ``focal`` from ``(focal, real)`` calibration points, as
    lensfun's ``InterpolateRealFocal`` does: the nearest point outside their range, else a
    cubic Hermite spline through the two neighbours with tangents from the next ones."""
    if not points:
        return None
    exact = [r for f, r in points if f == focal]
    if exact:
        return exact[0]
    below = sorted((p for p in points if p[0] < focal), reverse=True)[:2]
    above = sorted(p for p in points if p[0] > focal)[:2]
    if not below or not above:
        return (below or above)[0][1]
    (f1, y1), (f2, y2) = below[0], above[0]
    t = (focal - f1) / (f2 - f1)
    m1 = (y2 - below[1][1]) / 2 if len(below) > 1 else y2 - y1
    m2 = (above[1][1] - y1) / 2 if len(above) > 1 else y2 - y1
    return ((2 * t**3 - 3 * t**2 + 1) * y1 + (t**3 - 2 * t**2 + t) * m1
            + (-2 * t**3 + 3 * t**2) * y2 + (t**3 - t**2) * m2)


def _import_lensfunpy():
    try:
        import lensfunpy
    except ImportError:
        raise InputError(_EXTRA_HINT) from None
    return lensfunpy


def _db_files() -> list[str]:
    lensfunpy = _import_lensfunpy()
    return sorted(glob.glob(os.path.join(os.path.dirname(lensfunpy.__file__), "db_files",
                                         "*.xml")))


@functools.lru_cache(maxsize=1)
def _database():
    """lensfunpy's database of the bundled files, and from the same files what lensfunpy
    does not expose: ``{lens key: (aspect ratio, ((focal, real focal), …))}``."""
    lensfunpy = _import_lensfunpy()
    files = _db_files()
    db = lensfunpy.Database(paths=files, load_common=False, load_bundled=False)
    extras = {}
    for path in files:
        for element in ET.parse(path).getroot().iter("lens"):
            value = (_aspect(element), tuple(
                (float(e.get("focal", 0)), float(e.get("real-focal", 0)))
                for e in element.iter("real-focal-length") if float(e.get("real-focal", 0)) > 0))
            for key in _element_keys(element):
                extras[key] = value
    return db, extras


def _lens_key(lens) -> tuple:
    return (lens.maker.strip(), lens.model.strip(), round(float(lens.crop_factor), 3),
            tuple(sorted(lens.mounts)))


def _element_keys(element) -> list[tuple]:
    """The keys :func:`_lens_key` gives a lens read from ``element``: one per ``<model>``
    without a ``lang`` attribute (lensfun keeps the last as the lens's name)."""
    def defaults(tag):
        return [e.text.strip() for e in element.findall(tag) if "lang" not in e.attrib
                and e.text and e.text.strip()]

    makers, crop = defaults("maker"), element.findtext("cropfactor")
    if not crop:
        return []
    mounts = tuple(sorted(e.text.strip() for e in element.findall("mount") if e.text))
    return [(makers[-1] if makers else "", model, round(float(crop), 3), mounts)
            for model in defaults("model")]


def _aspect(element) -> float:
    text = (element.findtext("aspect-ratio") or "").strip()
    if not text:
        return 1.5
    num, _, den = text.partition(":")
    return float(num) / float(den) if den else float(num)


def _find_camera(db, exif: Exif, where: str):
    # no loose search: it takes "iPhone 6" for an "iPhone XS", of another crop factor
    cameras = db.find_cameras(exif.make, exif.model)
    if cameras:
        return cameras[0]
    raise InputError(f"{where}: no lensfun camera profile matches EXIF make {exif.make!r}, "
                     f"model {exif.model!r} (lens {exif.lens_model!r})")


def _find_lens(db, camera, exif: Exif, where: str):
    looked = (f"EXIF make {exif.make!r}, model {exif.model!r}, lens {exif.lens_model!r}"
              + (f" (lens make {exif.lens_make!r})" if exif.lens_make else ""))
    if not exif.lens_model:  # a compact camera's built-in lens is the only one on its mount
        lenses = db.find_lenses(camera)
        if len(lenses) == 1:
            return lenses[0]
        raise InputError(f"{where}: no lensfun lens profile matches {looked}: the EXIF names "
                         f"no lens (LensModel) and lensfun has {len(lenses)} lenses for this "
                         "camera")
    lenses = db.find_lenses(camera, exif.lens_make, exif.lens_model)
    if not lenses:
        raise InputError(f"{where}: no lensfun lens profile matches {looked}")
    best = [lens for lens in lenses if lens.score == lenses[0].score]
    if len({lens.model for lens in best}) > 1:
        names = ", ".join(repr(lens.model) for lens in best[:4])
        raise InputError(f"{where}: {looked} matches several lensfun lens profiles equally "
                         f"well: {names}")
    return best[0]


def _focal_mm(exif: Exif, crop: float, lens, where: str) -> float:
    focal = exif.focal_length_mm
    if focal is None and exif.focal_length_35mm:
        focal = exif.focal_length_35mm / crop
    if focal is None:
        raise InputError(f"{where}: EXIF has no focal length (FocalLength or "
                         "FocalLengthIn35mmFilm); the lens profile is interpolated at it")
    low, high = float(lens.min_focal), float(lens.max_focal)
    if not low * 0.98 <= focal <= high * 1.02:
        raise InputError(f"{where}: EXIF focal length {focal:g} mm is outside the range "
                         f"{low:g}–{high:g} mm of lensfun profile {lens.model!r}")
    return float(focal)
