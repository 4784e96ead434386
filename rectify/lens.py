"""Lens distortion: OpenCV's Brown–Conrady model with its rational extension.

Pixel coordinates are ``(col, row)`` = ``(u, v)`` with pixel centres at integers, origin at
the centre of the top-left pixel, as OpenCV's camera matrix ``K = [[fx, 0, cx], [0, fy, cy],
[0, 0, 1]]`` uses them. Normalized coordinates are ``x = (u - cx) / fx``,
``y = (v - cy) / fy``. An ideal (pinhole) point ``(x, y)`` is distorted to ``(xd, yd)``::

    r² = x² + y²
    R  = (1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶)
    xd = x R + 2 p1 x y + p2 (r² + 2 x²)
    yd = y R + p1 (r² + 2 y²) + 2 p2 x y
    u' = fx xd + cx,  v' = fy yd + cy

:meth:`Lens.undistort` inverts this by Newton's method with the analytic Jacobian until the
residual is below ``tol`` pixels (OpenCV's default fixed-point iteration stops after 5 steps,
too few for strong distortion: opencv issue #6091). A point is refused
(:class:`~rectify.errors.DegenerateError`) when it does not converge or its solution lies
beyond the model's valid radius, where ``d(r R)/dr`` first changes sign (the model folds
back) or the rational denominator vanishes.

Calibration files (:func:`read_lens`): OpenCV FileStorage YAML or XML with ``camera_matrix``,
``distortion_coefficients`` (or ``dist_coeffs``; 4, 5 or 8 values ``k1 k2 p1 p2 [k3 [k4 k5
k6]]``), ``image_width``, ``image_height`` (node names compared without case); or JSON::

    {"image_size": [640, 480],
     "camera_matrix": [[500, 0, 319.5], [0, 500, 239.5], [0, 0, 1]],
     "distortion": [-0.27, 0.1, 0, 0, 0]}

References: OpenCV calib3d documentation ("Camera Calibration and 3D Reconstruction");
D. C. Brown, "Decentering distortion of lenses", Photogrammetric Engineering 32(3), 1966;
A. E. Conrady, "Decentred lens-systems", MNRAS 79, 1919.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import operator
import os
import re
from dataclasses import dataclass

import cv2
import numpy as np

from rectify import checks
from rectify.errors import DegenerateError, FileFormatError, InputError
from rectify.files import read_text, write_text

__all__ = ["Lens", "read_lens", "write_lens"]

_COEFFS = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")


@dataclass(frozen=True)
class Lens:
    """A camera matrix (no skew), distortion coefficients and the image size
    ``(width, height)`` in pixels they were calibrated at.

    >>> lens = Lens(fx=500, fy=500, cx=319.5, cy=239.5, width=640, height=480, k1=-0.27)
    >>> p = lens.distort([[600.0, 50.0]])
    >>> bool(np.allclose(lens.undistort(p), [[600.0, 50.0]], atol=1e-9))
    True
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0
    k4: float = 0.0
    k5: float = 0.0
    k6: float = 0.0

    def __post_init__(self):
        for name in ("fx", "fy"):
            object.__setattr__(self, name, checks.positive(getattr(self, name), name))
        for name in ("cx", "cy", *_COEFFS):
            object.__setattr__(self, name, checks.number(getattr(self, name), name))
        for name in ("width", "height"):
            value = getattr(self, name)
            try:
                size = operator.index(value)
            except TypeError:
                raise InputError(f"{name}: expected a whole number of pixels, got "
                                 f"{value!r}") from None
            if size <= 0 or isinstance(value, bool):
                raise InputError(f"{name}: expected a positive number of pixels, got {value!r}")
            object.__setattr__(self, name, size)

    @classmethod
    def from_opencv(cls, camera_matrix, distortion, size) -> Lens:
        """The lens of an OpenCV camera matrix (3×3), coefficients (4, 5 or 8) and
        ``size = (width, height)``."""
        k = np.asarray(camera_matrix, dtype=float)
        if k.shape != (3, 3):
            raise InputError(f"camera_matrix: expected a 3×3 matrix, got shape {k.shape}")
        if not np.isfinite(k).all():
            raise InputError("camera_matrix: expected finite numbers, got "
                             f"{k.ravel().tolist()}")
        if not k.any():
            raise InputError("camera_matrix: expected fx, fy > 0, got a matrix of zeros")
        if k[0, 1] != 0.0:
            raise InputError(f"camera_matrix: skew {k[0, 1]:g} at [0][1], expected 0 (a skewed "
                             "camera is not supported)")
        if k[1, 0] != 0.0 or k[2].tolist() != [0.0, 0.0, 1.0]:
            raise InputError("camera_matrix: expected rows [fx, 0, cx], [0, fy, cy], "
                             f"[0, 0, 1], got {k.tolist()}")
        d = np.asarray(distortion, dtype=float).ravel()
        if d.size in (12, 14):
            raise InputError(f"distortion: {d.size} coefficients (thin-prism or tilted-sensor "
                             "model) are not supported, expected 4, 5 or 8")
        if d.size not in (4, 5, 8):
            raise InputError(f"distortion: expected 4, 5 or 8 coefficients, got {d.size}")
        width, height = size
        return cls(fx=k[0, 0], fy=k[1, 1], cx=k[0, 2], cy=k[1, 2], width=width, height=height,
                   **dict(zip(_COEFFS, d.tolist(), strict=False)))

    def to_dict(self) -> dict:
        """The JSON calibration form (module docstring)."""
        return {"image_size": [self.width, self.height],
                "camera_matrix": self.camera_matrix.tolist(),
                "distortion": self.distortion.tolist()}

    @property
    def camera_matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def distortion(self) -> np.ndarray:
        """OpenCV's coefficient vector: 8 values if a rational term is set, else 5."""
        d = np.array([getattr(self, n) for n in _COEFFS])
        return d if d[5:].any() else d[:5]

    def _normalized(self, points) -> np.ndarray:
        p = np.asarray(points, dtype=float)
        if p.ndim != 2 or p.shape[1] != 2:
            raise InputError(f"expected (N, 2) image points, got {p.shape}")
        bad = np.flatnonzero(~np.isfinite(p).all(axis=1))
        if bad.size:
            raise InputError(f"image points: expected finite numbers, got point {bad[0]}: "
                             f"{p[bad[0]].tolist()}")
        return (p - (self.cx, self.cy)) / (self.fx, self.fy)

    def _pixels(self, xy: np.ndarray) -> np.ndarray:
        return xy * (self.fx, self.fy) + (self.cx, self.cy)

    def _model(self, xy: np.ndarray, jacobian: bool = False):
        """Distorted normalized points, and with ``jacobian`` their (N, 2, 2) derivatives."""
        x, y = xy[:, 0], xy[:, 1]
        s = x * x + y * y
        num = 1 + s * (self.k1 + s * (self.k2 + s * self.k3))
        den = 1 + s * (self.k4 + s * (self.k5 + s * self.k6))
        r = num / den
        xd = x * r + 2 * self.p1 * x * y + self.p2 * (s + 2 * x * x)
        yd = y * r + self.p1 * (s + 2 * y * y) + 2 * self.p2 * x * y
        out = np.stack([xd, yd], axis=1)
        if not jacobian:
            return out
        dnum = self.k1 + s * (2 * self.k2 + s * 3 * self.k3)
        dden = self.k4 + s * (2 * self.k5 + s * 3 * self.k6)
        r_s = (dnum * den - num * dden) / (den * den)  # dR/d(r²)
        cross = 2 * x * y * r_s + 2 * self.p1 * x + 2 * self.p2 * y
        jac = np.empty((len(x), 2, 2))
        jac[:, 0, 0] = r + 2 * x * x * r_s + 2 * self.p1 * y + 6 * self.p2 * x
        jac[:, 0, 1] = jac[:, 1, 0] = cross
        jac[:, 1, 1] = r + 2 * y * y * r_s + 6 * self.p1 * y + 2 * self.p2 * x
        return out, jac

    def distort(self, points) -> np.ndarray:
        """Ideal (pinhole) pixel points (N, 2) → where this lens images them."""
        return self._pixels(self._model(self._normalized(points)))

    def reaches(self, points) -> np.ndarray:
        """Which ideal pixel points (N, 2) lie within :attr:`valid_radius` (False for NaN)."""
        p = np.asarray(points, dtype=float)
        with np.errstate(invalid="ignore"):
            return np.hypot((p[:, 0] - self.cx) / self.fx,
                            (p[:, 1] - self.cy) / self.fy) < self.valid_radius

    def distort_within(self, points) -> np.ndarray:
        """:meth:`distort`, NaN for NaN points and those beyond :attr:`valid_radius` (where
        the model folds back and images a point where it does not appear)."""
        p = np.asarray(points, dtype=float)
        out = np.full_like(p, np.nan)
        ok = self.reaches(p)
        out[ok] = self.distort(p[ok])
        return out

    def undistort(self, points, tol: float = 1e-10, max_iter: int = 100, *,
                  names=None, strict: bool = True) -> np.ndarray:
        """Distorted pixel points (N, 2) → ideal pixel points, by Newton's method until
        ``distort`` of the result is within ``tol`` pixels of ``points``.

        Raises :class:`DegenerateError` naming the first point (by ``names`` if given) that
        does not converge in ``max_iter`` steps or whose solution lies beyond
        :attr:`valid_radius`; NaN for such points instead unless ``strict``."""
        target = self._normalized(points)
        xy, error, det = self._newton(target, tol, max_iter)
        radius = np.hypot(*xy.T)
        bad = ~(error <= tol) | (radius >= self.valid_radius) | ~(det > 0)
        if not bad.any() or not strict:
            xy[bad] = np.nan
            return self._pixels(xy)
        i = int(np.flatnonzero(bad)[0])
        name = i if names is None else names[i]
        where = f"undistort: point {name} at {self._pixels(target[i]).tolist()} px"
        if not error[i] <= tol:
            raise DegenerateError(f"{where} does not converge in {max_iter} iterations "
                                  f"(residual {error[i]:.3g} px): it lies outside the lens "
                                  "model's valid radius, or needs more iterations")
        raise DegenerateError(f"{where} undistorts to normalized radius {radius[i]:.6g}, "
                              "where the lens model folds back (its valid radius is "
                              f"{self.valid_radius:.6g})")

    def _newton(self, target: np.ndarray, tol: float, max_iter: int):
        """Newton steps on the points whose residual exceeds ``tol`` pixels; the solutions,
        their residuals (px) and Jacobian determinants."""
        xy = target.copy()
        error = np.full(len(xy), np.inf)
        det = np.zeros(len(xy))
        todo = np.arange(len(xy))
        scale = np.array([self.fx, self.fy])
        with np.errstate(all="ignore"):
            for _ in range(max_iter + 1):
                model, jac = self._model(xy[todo], jacobian=True)
                diff = model - target[todo]
                error[todo] = np.hypot(*(diff * scale).T)
                det[todo] = jac[:, 0, 0] * jac[:, 1, 1] - jac[:, 0, 1] * jac[:, 1, 0]
                keep = ~(error[todo] <= tol)
                todo, diff, jac = todo[keep], diff[keep], jac[keep]
                if not todo.size:
                    break
                step = np.stack([jac[:, 1, 1] * diff[:, 0] - jac[:, 0, 1] * diff[:, 1],
                                 jac[:, 0, 0] * diff[:, 1] - jac[:, 1, 0] * diff[:, 0]], axis=1)
                xy[todo] -= step / det[todo, None]
        return xy, error, det

    @functools.cached_property
    def valid_radius(self) -> float:
        """The normalized radius ``r`` where the radial model first folds back
        (``d(r R)/dr = 0``) or its denominator vanishes; ``inf`` if never."""
        num = np.polynomial.Polynomial([1.0, self.k1, self.k2, self.k3])
        den = np.polynomial.Polynomial([1.0, self.k4, self.k5, self.k6])
        s = np.polynomial.Polynomial([0.0, 1.0])
        slope = num * den + 2 * s * (num.deriv() * den - num * den.deriv())
        roots = np.concatenate([slope.roots(), den.roots()])
        real = roots.real[(abs(roots.imag) <= 1e-12 * abs(roots)) & (roots.real > 0)]
        return float(np.sqrt(real.min())) if real.size else float("inf")

    def jacobian(self, points) -> np.ndarray:
        """(N, 2, 2): how distorted pixels move with ideal pixels ``points`` (N, 2)."""
        _, jac = self._model(self._normalized(points), jacobian=True)
        scale = np.array([self.fx, self.fy])
        return jac * scale[None, :, None] / scale[None, None, :]

    def scaled_to(self, width: int, height: int) -> Lens:
        """The same lens for the calibrated image resized to ``width`` × ``height``
        (each side within a pixel of one common scale): ``f' = f s``,
        ``c' = (c + 0.5) s − 0.5`` (pixel centres at integers), distortion unchanged."""
        target = Lens(self.fx, self.fy, self.cx, self.cy, width, height)
        if abs(target.width * self.height - target.height * self.width) > (
                self.width + self.height):
            raise InputError(f"image size {target.width}×{target.height} has another aspect "
                             f"than the calibrated {self.width}×{self.height}")
        sx, sy = target.width / self.width, target.height / self.height
        A = np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])
        return self.transformed(A, target.width, target.height)

    def transformed(self, A, width: int, height: int) -> Lens:
        """The lens of an image whose pixel coordinates are ``A @ [u, v, 1]ᵀ`` of this one's,
        ``width`` × ``height`` pixels: ``A`` scales each axis, and may flip or swap them
        (an EXIF orientation, a reduced decode). The tangential terms turn with the axes:
        the distortion is ``R r² + (r² I + 2 x xᵀ) (p2, p1)ᵀ`` in normalized ``x``."""
        A = np.asarray(A, dtype=float)
        lin = A[:2, :2]
        perm = np.abs(np.sign(lin))
        if A.shape != (3, 3) or A[2].tolist() != [0.0, 0.0, 1.0] or not (
                perm.sum(axis=0) == 1).all() or not (perm.sum(axis=1) == 1).all():
            raise InputError(f"expected an axis-aligned pixel transform, got {A.tolist()}")
        signs = np.sign(lin)
        f = np.abs(lin) @ np.array([self.fx, self.fy])
        c = lin @ np.array([self.cx, self.cy]) + A[:2, 2]
        p2, p1 = signs @ np.array([self.p2, self.p1])
        return dataclasses.replace(self, fx=f[0], fy=f[1], cx=c[0], cy=c[1], width=width,
                                   height=height, p1=p1, p2=p2)


def read_lens(path: str | os.PathLike) -> Lens:
    """The lens of an OpenCV FileStorage (YAML, XML) or JSON calibration file."""
    name = os.fsdecode(path)
    text = read_text(path, "calibration file")
    if not text.strip():
        raise FileFormatError(f"{name}: is empty, expected a calibration file")
    try:
        if text.lstrip().startswith(("{", "[")):
            return _from_json(name, text)
        return _from_filestorage(name, text)
    except FileFormatError:
        raise
    except InputError as exc:
        raise FileFormatError(f"{name}: {exc}") from None


def _from_json(name: str, text: str) -> Lens:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FileFormatError(f"{name}, line {exc.lineno}: not JSON: {exc.msg}") from None
    if not isinstance(data, dict):
        raise FileFormatError(f"{name}: expected a JSON object, got {type(data).__name__}")
    for key in ("image_size", "camera_matrix", "distortion"):
        if key not in data:
            raise FileFormatError(f"{name}: no {key!r} entry")
    try:
        size = np.asarray(data["image_size"], dtype=float)
        matrix = np.asarray(data["camera_matrix"], dtype=float)
        distortion = np.asarray(data["distortion"], dtype=float)
    except (TypeError, ValueError):
        raise FileFormatError(f"{name}: image_size, camera_matrix and distortion must be "
                              "numbers") from None
    return Lens.from_opencv(matrix, distortion, _size(size))


def _size(values) -> tuple:
    size = np.asarray(values, dtype=float).ravel()
    if size.shape != (2,) or not np.isfinite(size).all() or (size != np.round(size)).any():
        raise InputError(f"image size: expected two whole numbers, got {size.tolist()}")
    return int(size[0]), int(size[1])


def _from_filestorage(name: str, text: str) -> Lens:
    try:
        fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    except (cv2.error, SystemError) as exc:
        cause = str(exc.__cause__ or exc).strip()
        found = re.search(r"\((\d+)\): (.*?)'?$", cause)
        where = f", line {found[1]}: {found[2]}" if found else f": {cause.splitlines()[-1]}"
        raise FileFormatError(f"{name}: not an OpenCV YAML or XML file{where}") from None
    if not fs.root().isMap():
        raise FileFormatError(f"{name}: expected OpenCV YAML or XML nodes, found none")
    nodes = {key.lower(): fs.getNode(key) for key in fs.root().keys()}

    def node(*keys):
        for key in keys:
            if key in nodes:
                return key, nodes[key]
        raise FileFormatError(f"{name}: no {' or '.join(keys)} node")

    def matrix(*keys):
        key, found = node(*keys)
        value = found.mat()
        if value is None:
            raise FileFormatError(f"{name}: {key}: expected an !!opencv-matrix node")
        return value

    def real(key):
        found = node(key)[1]
        if not found.isReal() and not found.isInt():
            raise FileFormatError(f"{name}: {key}: expected a number")
        return found.real()

    k = matrix("camera_matrix")
    d = matrix("distortion_coefficients", "dist_coeffs")
    return Lens.from_opencv(k, d, _size([real("image_width"), real("image_height")]))


def write_lens(path: str | os.PathLike, lens: Lens, overwrite: bool = False) -> None:
    """Write ``lens`` as OpenCV FileStorage YAML (atomically; XML if ``path`` ends .xml)."""
    suffix = ".xml" if os.fsdecode(path).lower().endswith(".xml") else ".yml"
    fs = cv2.FileStorage(suffix, cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    fs.write("image_width", lens.width)
    fs.write("image_height", lens.height)
    fs.write("camera_matrix", lens.camera_matrix)
    fs.write("distortion_coefficients", lens.distortion.reshape(-1, 1))
    write_text(path, fs.releaseAndGetString(), overwrite=overwrite)
