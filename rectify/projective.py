"""The projective mapping from object to image: 8 and 11 parameters, by least squares.

Conventions
-----------
- Vectors are column vectors, a matrix applies on the left:
  ``[f, h, 1]ᵀ ∝ matrix @ [xᵀ, 1]ᵀ``.
- Object coordinates ``x``: x right (east), y up (north), z up, in object units. A 2D
  object is a plane, a 3D object is space.
- Image coordinates ``(f, h) = (col, row)``: x right, y down, pixel centres at integer
  coordinates, origin at the centre of the top-left pixel.
- The mapping runs **object → image** (the paper, section *Projective Mapping*)::

      D = 1 + cᵀx,    f = (a0 + aᵀx) / D,    h = (b0 + bᵀx) / D

  parameters in the paper's order ``p = (aᵀ, bᵀ, cᵀ, a0, b0)ᵀ``: 8 for a 2D object (at
  least 4 control points), 11 for a 3D object (at least 6)::

      matrix = [[a1, a2, (a3,) a0],
                [b1, b2, (b3,) b0],
                [c1, c2, (c3,)  1]]          # (3, 3) or (3, 4), matrix[2, -1] == 1

- The horizon ``1 + cᵀx = 0`` images to infinity. The control points lie on its *front*
  side; a point on or beyond it maps to NaN, not to a mirrored point. ``front_sign`` is the
  sign of ``1 + cᵀx`` on the front: +1 unless the object origin itself is beyond the
  horizon (map coordinates of UTM magnitude and a slightly tilted photograph).

Estimation
----------
Each control point gives two rows of the paper's design matrix ``M``::

    [x_iᵀ, 0ᵀ, −f_i x_iᵀ, 1, 0] p = f_i
    [0ᵀ, x_iᵀ, −h_i x_iᵀ, 0, 1] p = h_i

``MᵀWM p = MᵀWq`` is solved by Cholesky in Hartley-normalised frames with corrected
semi-normal equations, optionally refined by Levenberg-Marquardt and made robust by data
snooping or RANSAC; a degenerate configuration raises an error naming the points, never a
NaN or identity matrix. Derivations: ``docs/adjustment.md``.

References
----------
- The paper, section *Projective Mapping*.
- R. I. Hartley (1997), In defense of the eight-point algorithm. IEEE Trans. PAMI 19(6),
  580-593, doi:10.1109/34.601246.
- Å. Björck (1996), *Numerical Methods for Least Squares Problems*. SIAM,
  doi:10.1137/1.9781611971484.
- W. Baarda (1968), *A Testing Procedure for Use in Geodetic Networks*. Netherlands
  Geodetic Commission, Publications on Geodesy 2(5).
- R. D. Cook, S. Weisberg (1982), *Residuals and Influence in Regression*. Chapman and Hall.
- D. W. Marquardt (1963), An algorithm for least-squares estimation of nonlinear
  parameters. J. SIAM 11(2), 431-441, doi:10.1137/0111030.
- M. A. Fischler, R. C. Bolles (1981), Random sample consensus. Comm. ACM 24(6), 381-395,
  doi:10.1145/358669.358692.

>>> import numpy as np
>>> square = [[0, 0], [10, 0], [10, 5], [0, 5]]
>>> photo = [[100, 900], [1900, 950], [1800, 80], [150, 60]]
>>> m = ProjectiveMapping.fit(square, photo)
>>> np.allclose(m(square), photo), np.allclose(m.inverse(photo), square)
(True, True)
>>> m.redundancy, float(m.matrix[2, 2]), m.params.shape
(0, 1.0, (8,))
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from rectify.checks import jsonable, positive
from rectify.errors import DegenerateError, HorizonError, InputError, RectifyError

__all__ = ["BAARDA_CRITICAL", "SNOOPING_ALPHA", "AdjustmentReport", "ProjectiveMapping",
           "report_from_jacobian"]

#: Critical value of a standardized residual in data snooping (Baarda 1968): the two-sided
#: normal quantile at :data:`SNOOPING_ALPHA`, the limit of :attr:`AdjustmentReport.critical`.
BAARDA_CRITICAL = 3.29
#: Two-sided significance level of the test on each standardized residual.
SNOOPING_ALPHA = 0.001

_EPS = float(np.finfo(float).eps)
_FLAT_TOL = 1e-9  # relative flatness (normalised) below which points are collinear/coplanar
_PIVOT_TOL = 1e-14  # smallest Cholesky pivot of the equilibrated normal matrix
_SINGULAR_TOL = 1e-13  # smallest singular-value ratio of an equilibrated mapping matrix
_HORIZON_TOL = 1e-12  # denominators (1 at the centroid) at or below this are on the horizon
_MIN_POINTS = {2: 4, 3: 6}
# Coordinates whose squared differences float64 holds: magnitudes up to about 3.35e153,
# extents of at least about 2.98e-154 (Hartley's normalisation sums and roots them).
_COORD_MAX = 2.0**510
_SPAN_MIN = 2.0**-510
# Smallest eigenvalue of I − H_ii for which the linear fit's leave-one-out solution comes
# from the downdate (which magnifies rounding by its reciprocal) rather than a refit.
_REFIT_BELOW = 1e-3
# Smallest eigenvalue of I − H_ii for which the other points determine the mapping
# without point i (below it (I − H_ii)⁻¹ v_i magnifies rounding by over 1e10).
_LOO_TOL = 1e-10


# -- Linear algebra: Cholesky factorisation and triangular solves (numpy only) ---------


class _SingularError(Exception):
    """The normal matrix is singular to working precision at pivot ``index``."""

    def __init__(self, index: int):
        super().__init__(f"pivot {index}")
        self.index = index


class _Cholesky:
    """Cholesky factorisation ``S A S = L Lᵀ``, ``S = diag(A)^(-1/2)`` (Jacobi scaling, so
    pivots are relative: ``d_k = 1 − Σ_{j<k} l_kj² <= _PIVOT_TOL`` is singular)::

        l_kk = √d_k,    l_ik = (a_ik − Σ_{j<k} l_ij l_kj) / l_kk    (i > k)

    ``A y = b`` is ``L z = S b``, ``Lᵀ w = z``, ``y = S w``.
    """

    def __init__(self, A: np.ndarray):
        diag = np.diag(A).copy()
        if not np.all(diag > 0) or not np.all(np.isfinite(A)):
            k = int(np.argmin(np.where(np.isfinite(diag), diag, -np.inf)))
            raise _SingularError(k)
        self.scale = 1.0 / np.sqrt(diag)
        As = A * self.scale[:, None] * self.scale[None, :]
        n = As.shape[0]
        L = np.zeros_like(As)
        for k in range(n):
            pivot = As[k, k] - L[k, :k] @ L[k, :k]
            if not pivot > _PIVOT_TOL:
                raise _SingularError(k)
            L[k, k] = math.sqrt(pivot)
            L[k + 1 :, k] = (As[k + 1 :, k] - L[k + 1 :, :k] @ L[k, :k]) / L[k, k]
        self.L = L
        self._As = As

    def solve(self, b: np.ndarray) -> np.ndarray:
        """Solve ``A y = b`` for a vector or for the columns of a matrix ``b``."""
        L = self.L
        n = L.shape[0]
        scale = self.scale if b.ndim == 1 else self.scale[:, None]
        z = np.array(b * scale, dtype=float)
        for k in range(n):  # forward substitution, L z = S b
            z[k] = (z[k] - L[k, :k] @ z[:k]) / L[k, k]
        for k in range(n - 1, -1, -1):  # back substitution, Lᵀ w = z
            z[k] = (z[k] - L[k + 1 :, k] @ z[k + 1 :]) / L[k, k]
        return z * scale

    def inverse(self) -> np.ndarray:
        """``A⁻¹``, column by column from the factorisation."""
        return self.solve(np.eye(self.L.shape[0]))

    def condition(self) -> float:
        """The 1-norm condition number of the equilibrated matrix, ``‖S A S‖₁ ‖(S A S)⁻¹‖₁``."""
        inv_scaled = self.inverse() / np.outer(self.scale, self.scale)
        return float(np.abs(self._As).sum(axis=0).max() * np.abs(inv_scaled).sum(axis=0).max())


def _equilibrate(H: np.ndarray) -> np.ndarray:
    """``H`` (or a stack) scaled by rows and columns to entries of at most 1 (four sweeps)."""
    G = np.array(H, dtype=float)
    for _ in range(4):
        rows = np.abs(G).max(axis=-1, keepdims=True)
        rows[rows == 0] = 1.0
        G = G / rows
        cols = np.abs(G).max(axis=-2, keepdims=True)
        cols[cols == 0] = 1.0
        G = G / cols
    return G


def _nonsingular(H: np.ndarray) -> np.ndarray:
    """Whether ``σ3/σ1 > _SINGULAR_TOL`` for each of a stack of (3, k) matrices equilibrated
    (whatever the magnitudes of the coordinates, pixels or UTM metres);
    ``σ3/σ1 ≥ √det(GGᵀ)/‖G‖_F³`` settles most without an SVD."""
    G = _equilibrate(H)
    gram = np.linalg.det(G @ np.swapaxes(G, -1, -2))
    frobenius = (G**2).sum(axis=(-1, -2))
    ok = np.sqrt(np.maximum(gram, 0.0)) > _SINGULAR_TOL * frobenius**1.5
    unsure = np.flatnonzero(~ok)
    if unsure.size:
        s = np.linalg.svd(G[unsure], compute_uv=False)
        ok[unsure] = s[:, -1] > _SINGULAR_TOL * s[:, 0]
    return ok


# -- The paper's equations -------------------------------------------------------------


def _matrix_from_params(p: np.ndarray, d: int, last: Any = 1.0) -> np.ndarray:
    """The homogeneous (..., 3, d+1) matrices of ``p = (aᵀ, bᵀ, cᵀ, a0, b0)`` (..., u);
    ``last`` is the 1."""
    H = np.empty((*p.shape[:-1], 3, d + 1))
    H[..., :, :d] = p[..., : 3 * d].reshape(*p.shape[:-1], 3, d)
    H[..., 0, d], H[..., 1, d], H[..., 2, d] = p[..., 3 * d], p[..., 3 * d + 1], last
    return H


def _params_from_matrix(H: np.ndarray) -> np.ndarray:
    """``p = (aᵀ, bᵀ, cᵀ, a0, b0)`` read off (..., 3, d+1) matrices (the last element is not
    in p)."""
    d = H.shape[-1] - 1
    return np.concatenate([H[..., :, :d].reshape(*H.shape[:-2], 3 * d), H[..., :2, d]], axis=-1)


def _design(x: np.ndarray, fh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The design matrix ``M``, rows ``[xᵀ, 0ᵀ, −f xᵀ, 1, 0]``, ``[0ᵀ, xᵀ, −h xᵀ, 0, 1]``,
    and the right side ``q = (f, h, …)``."""
    n, d = x.shape
    M = np.zeros((2 * n, 3 * d + 2))
    M[0::2, :d] = x
    M[1::2, d : 2 * d] = x
    M[0::2, 2 * d : 3 * d] = -fh[:, :1] * x
    M[1::2, 2 * d : 3 * d] = -fh[:, 1:] * x
    M[0::2, 3 * d] = 1.0
    M[1::2, 3 * d + 1] = 1.0
    return M, fh.reshape(-1)


def _project(H: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Image points ``(f, h)`` and denominators ``D = 1 + cᵀx`` of points (..., d)."""
    d = H.shape[1] - 1
    D = x @ H[2, :d] + H[2, d]
    with np.errstate(divide="ignore", invalid="ignore"):
        fh = (x @ H[:2, :d].T + H[:2, d]) / D[..., None]
    return fh, D


def _model(p: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return _project(_matrix_from_params(p, x.shape[1]), x)


def _model_jacobian(p: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Model ``(f, h)``, ``D`` and ``J = ∂(f, h)/∂p``: the rows of ``M`` with the modelled
    ``(f, h)``, divided by ``D``."""
    fh, D = _model(p, x)
    J, _ = _design(x, fh)
    return fh, D, J / np.repeat(D, 2)[:, None]


class _Frame(NamedTuple):
    """Hartley's normalisation ``x' = s (x − centroid)`` of a point set."""

    centroid: np.ndarray
    scale: float

    @classmethod
    def of(cls, points: np.ndarray) -> _Frame:
        """Centroid to the origin, mean distance from it √d (Hartley 1997)."""
        centroid = points.mean(axis=0)
        mean_distance = float(np.sqrt(((points - centroid) ** 2).sum(axis=1)).mean())
        return cls(centroid, math.sqrt(points.shape[1]) / mean_distance)

    def apply(self, points: np.ndarray) -> np.ndarray:
        return (points - self.centroid) * self.scale

    def matrix(self) -> np.ndarray:
        """``T`` with ``[x'ᵀ, 1]ᵀ = T [xᵀ, 1]ᵀ``."""
        return self._affine(self.scale, -self.scale * self.centroid)

    def inverse_matrix(self) -> np.ndarray:
        """``T⁻¹`` with ``[xᵀ, 1]ᵀ = T⁻¹ [x'ᵀ, 1]ᵀ``."""
        return self._affine(1.0 / self.scale, self.centroid)

    def _affine(self, scale: float, shift: np.ndarray) -> np.ndarray:
        d = self.centroid.shape[0]
        T = np.eye(d + 1)
        T[:d, :d] *= scale
        T[:d, d] = shift
        return T


class _Solution(NamedTuple):
    """A fitted mapping with the normalisation it was fitted in."""

    matrix: np.ndarray  # the paper's form, matrix[2, -1] == 1
    front_sign: int
    params_n: np.ndarray  # parameters in the normalised frames
    object_frame: _Frame
    image_frame: _Frame
    normal: _Cholesky  # the factorised normal matrix of the (last) linear step


# -- Input checks ----------------------------------------------------------------------


class _Labels:
    """Names points in messages: by name when names were given, else by index."""

    def __init__(self, names: tuple[str, ...] | None, index: np.ndarray | None = None):
        self.names = names
        self.index = index  # positions of a subset in the caller's list

    def __call__(self, idx: Sequence[int] | np.ndarray) -> str:
        idx = [int(i) for i in np.atleast_1d(idx)]
        if self.index is not None:
            idx = [int(self.index[i]) for i in idx]
        text = [self.names[i] if self.names is not None else str(i) for i in idx]
        if len(text) > 12:
            text = text[:10] + [f"… ({len(text) - 10} more)"]
        word = "point" if len(idx) == 1 else "points"
        return f"{word} {', '.join(text)}"


def _lie(idx: np.ndarray) -> str:
    return "lies" if len(idx) == 1 else "lie"


def _as_points(values: Any, what: str, dims: tuple[int, ...]) -> np.ndarray:
    expected = " or ".join(f"(N, {d})" for d in dims)
    try:
        arr = np.array(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"expected {expected} {what} points as numbers: {exc}") from None
    if arr.ndim != 2 or arr.shape[1] not in dims:
        raise InputError(f"expected {expected} {what} points, got shape {arr.shape}")
    return arr


def _check_finite(arr: np.ndarray, what: str, labels: _Labels) -> None:
    bad = np.flatnonzero(~np.all(np.isfinite(arr), axis=1))
    if bad.size:
        raise InputError(f"{what} {labels(bad)}: coordinates are not finite (NaN or inf)")


def _check_duplicates(arr: np.ndarray, what: str, labels: _Labels) -> None:
    # + 0.0 turns -0.0 into 0.0, which np.unique would otherwise tell apart
    _, inverse, counts = np.unique(arr + 0.0, axis=0, return_inverse=True, return_counts=True)
    if np.any(counts > 1):
        group = int(np.flatnonzero(counts > 1)[0])
        members = np.flatnonzero(inverse.reshape(-1) == group)
        raise InputError(f"{what} {labels(members)} are duplicates: the same coordinates twice")


def _check_range(arr: np.ndarray, what: str) -> None:
    """Magnitudes up to ``_COORD_MAX``, an extent of at least ``_SPAN_MIN``: in that range
    the fit and its report do not depend on the units."""
    magnitude = float(np.abs(arr).max())
    if magnitude > _COORD_MAX:
        raise InputError(f"{what} coordinates of magnitude {magnitude:.3g} overflow float64 in the "
                         f"fit (above {_COORD_MAX:.3g} the squares of their differences exceed its "
                         "range): express them in larger units")
    span = float(np.ptp(arr, axis=0).max())
    if span < _SPAN_MIN:
        raise InputError(f"{what} points span {span:.3g} units: too small to fit (below "
                         f"{_SPAN_MIN:.3g} the squares of their differences underflow float64): "
                         "express them in smaller units")


def _flatness(centred: np.ndarray) -> np.ndarray:
    """Singular values of centred points over the largest one (1, s2/s1, s3/s1)."""
    s = np.linalg.svd(centred, compute_uv=False)
    return s / s[0]


def _collinear_triple(points: np.ndarray) -> tuple[int, int, int] | None:
    """Among 4 points, a triple within ``_FLAT_TOL`` (of the longest side) of a line."""
    for triple in ((0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)):
        p, q, r = points[list(triple)]
        longest = max(np.hypot(*(q - p)), np.hypot(*(r - p)), np.hypot(*(r - q)))
        cross = (q - p)[0] * (r - p)[1] - (q - p)[1] * (r - p)[0]
        if abs(cross) <= _FLAT_TOL * longest**2:
            return triple
    return None


def _all_but_one_flat(points: np.ndarray) -> int | None:
    """A point without which the others are collinear (2D) or coplanar (3D): candidates from
    the downdated scatter ``C − n/(n−1) (x_i − m)(x_i − m)ᵀ``, confirmed by an SVD."""
    n, k = points.shape
    centred = points - points.mean(axis=0)
    scatter = centred.T @ centred
    downdated = scatter - (n / (n - 1)) * centred[:, :, None] * centred[:, None, :]
    eig = np.linalg.eigvalsh(downdated)  # ascending, per point
    candidates = np.flatnonzero(eig[:, 0] <= 1e-10 * eig[:, -1])
    for i in candidates:
        others = np.delete(points, i, axis=0)
        if _flatness(others - others.mean(axis=0))[k - 1] <= _FLAT_TOL:
            return int(i)
    return None


def _check_geometry(xn: np.ndarray, fn: np.ndarray, labels: _Labels) -> None:
    """Refuse, in normalised coordinates, object or image points of which 3 of 4 are
    collinear, all are collinear, all 3D ones coplanar, or all but one collinear (2D) or
    coplanar (3D): configurations that do not determine the mapping."""
    n, d = xn.shape
    minimum = _MIN_POINTS[d]
    for what, pts in (("object", xn), ("image", fn)):
        k = pts.shape[1]  # 2: points in a plane, 3: points in space
        if k == 2 and n == 4:
            triple = _collinear_triple(pts)
            if triple is not None:
                raise DegenerateError(f"{what} {labels(triple)} are collinear: the 8-parameter "
                                      "mapping needs 4 points of which no 3 lie on one line")
        flat = _flatness(pts)
        if flat[1] <= _FLAT_TOL:
            raise DegenerateError(f"{what} points are all collinear ({labels(range(n))}): the "
                                  f"mapping needs at least {minimum} points spread over a "
                                  f"{'plane' if k == 2 else 'volume'}")
        if k == 3 and flat[2] <= _FLAT_TOL:
            raise DegenerateError(f"the 3D object points are all coplanar ({labels(range(n))}): "
                                  "they do not determine the 11-parameter mapping; for a plane "
                                  "use the 8-parameter mapping (`rectify warp` with 2D points in "
                                  "the plane)")
        if n > 4:
            i = _all_but_one_flat(pts)
            if i is not None:
                shape, locus = ("collinear", "line") if k == 2 else ("coplanar", "plane")
                raise DegenerateError(f"{what} {labels(np.delete(np.arange(n), i))} are {shape} "
                                      f"and only {labels([i])} lies off their {locus}: the points "
                                      "do not determine the mapping")


# -- Fitting ---------------------------------------------------------------------------


def _solve_linear(xn: np.ndarray, fn: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, _Cholesky]:
    """``MᵀWM p = MᵀWq`` by Cholesky, then up to three corrections with the residual from
    ``M`` itself, ``p ← p + (MᵀWM)⁻¹ MᵀW (q − Mp)`` (Björck 1996)."""
    M, q = _design(xn, fn)
    sw = w.reshape(-1)
    MtW = M.T * sw
    chol = _Cholesky(MtW @ M)
    p = chol.solve(MtW @ q)
    for _ in range(3):
        dp = chol.solve(MtW @ (q - M @ p))
        p = p + dp
        if np.linalg.norm(dp) <= 4 * _EPS * np.linalg.norm(p):
            break
    return p, chol


def _refine(p: np.ndarray, xn: np.ndarray, fn: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Levenberg-Marquardt on ``Σ w ‖(f, h)_obs − (f, h)(p)‖²``: steps
    ``(JᵀWJ + λ diag(JᵀWJ)) δ = JᵀW e`` (Marquardt 1963); one that puts a control point on
    or beyond the horizon counts as increasing the error."""
    sw = w.reshape(-1)

    def cost(params: np.ndarray) -> float:
        fh, D = _model(params, xn)
        if not np.all(D > _HORIZON_TOL):
            return math.inf
        return float(sw @ ((fn - fh).reshape(-1) ** 2))

    current = cost(p)
    lam = 1e-3
    for _ in range(100):
        fh, _, J = _model_jacobian(p, xn)
        e = (fn - fh).reshape(-1)
        JtW = J.T * sw
        A = JtW @ J
        g = JtW @ e
        while lam < 1e16:
            try:
                step = _Cholesky(A + lam * np.diag(np.diag(A))).solve(g)
            except _SingularError:
                lam *= 10.0
                continue
            trial = p + step
            new = cost(trial)
            if new < current:
                lam = max(lam / 10.0, 1e-12)
                break
            lam *= 10.0
        else:  # no λ decreases the error
            break
        gain = current - new
        p, current = trial, new
        if gain <= 1e-14 * current or np.linalg.norm(step) <= 1e-13 * np.linalg.norm(p):
            break
    return p


def _fit(x: np.ndarray, f: np.ndarray, w: np.ndarray, labels: _Labels, refine: bool) -> _Solution:
    """Fit to points already checked for shape, finiteness and duplicates."""
    d = x.shape[1]
    obj, img = _Frame.of(x), _Frame.of(f)
    xn, fn = obj.apply(x), img.apply(f)
    try:
        p, chol = _solve_linear(xn, fn, w)
    except _SingularError as exc:
        raise DegenerateError("the normal equations are singular to working precision (Cholesky "
                              f"pivot {exc.index}): {labels(range(len(x)))} do not determine the "
                              "mapping") from None
    if refine:
        p = _refine(p, xn, fn, w)

    # D is 1 at the centroid of the object points; all of them must be on its side.
    _, D = _model(p, xn)
    on = np.flatnonzero(np.abs(D) <= _HORIZON_TOL)
    if on.size:
        raise HorizonError(f"control {labels(on)} {_lie(on)} on the horizon (1 + cᵀx = 0) of the "
                           "fitted mapping: check that the points correspond")
    behind = np.flatnonzero(D < 0)
    if behind.size:
        front = np.flatnonzero(D > 0)
        few, many = (behind, front) if behind.size <= front.size else (front, behind)
        raise HorizonError(f"control {labels(few)} {_lie(few)} on the other side of the horizon (1 "
                           f"+ cᵀx = 0) from {labels(many)}: the fitted mapping folds; check the "
                           "order and correspondence of the points")

    # Back from the normalised frames: image_from_object = T_img⁻¹ H' T_obj, scaled so that
    # its last element is 1.
    image_from_object = img.inverse_matrix() @ _matrix_from_params(p, d) @ obj.matrix()
    origin = image_from_object[2, -1]  # D at the object origin, relative to the centroid's
    tilt = float(np.abs(image_from_object[2, :-1] @ obj.centroid))
    if abs(origin) <= _HORIZON_TOL * max(1.0, tilt):
        raise DegenerateError("the origin of the object coordinates lies on the horizon of the "
                              "mapping, where the paper's form 1 + cᵀx cannot be normalised: shift "
                              "the object coordinates")
    matrix = image_from_object / origin
    matrix[2, -1] = 1.0
    if not _nonsingular(matrix[None])[0]:
        raise DegenerateError(f"the mapping fitted to {labels(range(len(x)))} is singular: it maps "
                              "the object onto a line; check the image points")
    return _Solution(matrix, 1 if origin > 0 else -1, p, obj, img, chol)


def _covariance_to_params(sol: _Solution, cov_n: np.ndarray) -> np.ndarray:
    """``C = J C' Jᵀ`` for the paper's parameters ``p = params(G) / G[2, -1]``,
    ``G(p') = T_img⁻¹ H'(p') T_obj``: ``∂p/∂p'_j = (params(∂G/∂p'_j) − p ∂G[2, -1]/∂p'_j) /
    G[2, -1]``."""
    d = sol.object_frame.centroid.shape[0]
    u = 3 * d + 2
    Ti, To = sol.image_frame.inverse_matrix(), sol.object_frame.matrix()
    G = Ti @ _matrix_from_params(sol.params_n, d) @ To
    p = _params_from_matrix(G) / G[2, -1]
    dG = Ti @ _matrix_from_params(np.eye(u), d, last=0.0) @ To  # ∂G/∂p'_j, stacked over j
    jac = ((_params_from_matrix(dG) - dG[:, 2, -1, None] * p) / G[2, -1]).T
    return jac @ cov_n @ jac.T


def _ransac(x: np.ndarray, f: np.ndarray, w: np.ndarray, threshold: float, seed: int) -> np.ndarray:
    """Inliers of the largest consensus set of minimal-sample fits (Fischler and Bolles),
    drawn until one is free of blunders with probability 0.999 (at most 2000); ties broken
    by the truncated squared error (MSAC)."""
    n, d = x.shape
    k = _MIN_POINTS[d]
    rng = np.random.default_rng(seed)
    best, best_score = None, (-1, -math.inf)
    needed, trials = 2000, 0
    while trials < needed:
        trials += 1
        sample = rng.choice(n, size=k, replace=False)
        try:
            sol = _fit(x[sample], f[sample], w[sample], _Labels(None), refine=False)
        except RectifyError:
            continue
        err2 = ((f - _evaluate(sol.matrix, sol.front_sign, x)) ** 2).sum(axis=1)
        err2 = np.where(np.isfinite(err2), err2, math.inf)
        inliers = err2 <= threshold**2
        score = (int(inliers.sum()), -float(np.minimum(err2, threshold**2).sum()))
        if score > best_score:
            best, best_score = inliers, score
            ratio = score[0] / n
            if ratio >= 1.0:
                break
            needed = min(2000, math.ceil(math.log(1e-3) / math.log1p(-(ratio**k))))
    if best is None or best.sum() <= min(k, n - 1):
        found = 0 if best is None else int(best.sum())
        raise DegenerateError(f"RANSAC found no consensus: at most {found} of {n} control points "
                              f"agree with a mapping to within {threshold:g} image units (a sample "
                              f"of {k} always does)")
    return best


def _evaluate(matrix: np.ndarray, front_sign: int, points: np.ndarray) -> np.ndarray:
    """``(f, h)`` of points (..., d); NaN on and beyond the horizon."""
    fh, D = _project(matrix, points)
    fh[~(front_sign * D > 0)] = np.nan
    return fh


# -- The adjustment report -------------------------------------------------------------


def _readonly(a: np.ndarray | None, dtype: type = float) -> np.ndarray | None:
    if a is not None:
        a = np.array(a, dtype=dtype)
        a.setflags(write=False)
    return a


def _rows(a: np.ndarray | None, n: int = 0) -> list:
    """Rows as lists, NaN and inf as None (``n`` Nones for None): :func:`jsonable` at once."""
    if a is None:
        return [None] * n
    rows = a.tolist()
    for i, j in np.argwhere(~np.isfinite(a)).tolist():
        rows[i][j] = None
    return rows


def _student_inside(t: float, df: int) -> float:
    """``P(|T| < t)`` for Student's t, ``df`` ≥ 1: the finite series of Abramowitz and Stegun
    26.7.3 (odd ``df``) and 26.7.4 (even) as cumulative products."""
    theta = math.atan(t / math.sqrt(df))
    s, c2 = math.sin(theta), math.cos(theta) ** 2
    if df % 2:  # (2/π)(θ + sin θ (cos θ + 2/3 cos³θ + … + 2·4…(df−3)/(1·3…(df−2)) cos^(df−2) θ))
        k = np.arange(1, (df - 1) // 2)
        terms = math.cos(theta) * np.cumprod(2 * k / (2 * k + 1) * c2)
        total = math.cos(theta) + float(terms.sum()) if df > 1 else 0.0
        return 2 / math.pi * (theta + s * total)
    # sin θ (1 + 1/2 cos²θ + … + 1·3…(df−3)/(2·4…(df−2)) cos^(df−2) θ)
    k = np.arange(1, df // 2)
    return s * (1.0 + float(np.cumprod((2 * k - 1) / (2 * k) * c2).sum()))


def _critical(df: int) -> float:
    """Two-sided Student's t quantile at :data:`SNOOPING_ALPHA`, by bisection;
    :data:`BAARDA_CRITICAL` for ``df < 1``."""
    if df < 1:
        return BAARDA_CRITICAL
    inside = 1.0 - SNOOPING_ALPHA
    lo, hi = 0.0, BAARDA_CRITICAL
    while _student_inside(hi, df) < inside:
        lo, hi = hi, 2.0 * hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _student_inside(mid, df) < inside else (lo, mid)
    return hi


@dataclass(frozen=True, eq=False)
class AdjustmentReport:
    """How well a projective mapping fits its control points (least-squares adjustment).

    Point arrays have one row per control point given to :meth:`ProjectiveMapping.fit`,
    rejected ones included (``inliers`` False), in image units ``(col, row)``:
    ``residuals`` are ``v = f_obs − f(x)``; ``n_params`` is ``u`` (8 or 11), ``redundancy``
    ``r = 2n − u`` and ``rms`` ``√(Σ ‖v_i‖² / n)`` over the ``n`` inliers. The statistics
    are those of the geometric adjustment (``docs/adjustment.md``); None when ``r = 0``.

    Attributes
    ----------
    sigma0 : float or None
        ``σ0 = √(vᵀWv / r)``, ``v`` of a linear solution carried one Gauss–Newton step on.
    covariance : ndarray, (u, u), or None
        ``σ0² N⁻¹`` of the paper's parameters, ``N = JᵀWJ``, ``J = ∂f/∂p``.
    redundancy_numbers : ndarray, (N, 2), or None
        Diagonal of ``Q_vv W``, ``Q_vv = W⁻¹ − J N⁻¹ Jᵀ`` (summing to ``r``); NaN if rejected.
    standardized : ndarray, (N, 2), or None
        ``v_k / (σ0_(i) √q_kk)``, externally studentized (``σ0_(i)`` without point ``i``,
        Student's t with ``r − 2`` degrees of freedom); NaN when ``r ≤ 2``.
    leave_one_out : ndarray, (N, 2)
        Observed minus the prediction by the other inliers' mapping; NaN where they
        determine none or predict beyond the horizon; for rejected points their residual.
    condition : float
        1-norm condition number of ``MᵀWM`` as solved (equilibrated, normalised).
    critical : float
        Student's t quantile for ``r − 2`` degrees of freedom at :data:`SNOOPING_ALPHA`
        (5.96 for ``r = 8``, tending to :data:`BAARDA_CRITICAL`).
    """

    names: tuple[str, ...] | None
    object_points: np.ndarray
    image_points: np.ndarray
    weights: np.ndarray
    fitted: np.ndarray
    residuals: np.ndarray
    inliers: np.ndarray
    n_params: int
    redundancy: int
    rms: float
    sigma0: float | None
    covariance: np.ndarray | None
    redundancy_numbers: np.ndarray | None
    standardized: np.ndarray | None
    leave_one_out: np.ndarray
    condition: float
    refined: bool
    robust: str | None
    critical: float = BAARDA_CRITICAL

    def name(self, index: int) -> str:
        """The name of a point, or its index as text."""
        return self.names[index] if self.names is not None else str(index)

    @property
    def rejected(self) -> tuple[int, ...]:
        """Indices of the points the robust fit rejected."""
        return tuple(int(i) for i in np.flatnonzero(~self.inliers))

    @property
    def worst(self) -> int | None:
        """Index of the inlier with the largest standardized residual (None when ``r = 0``)."""
        if self.standardized is None:
            return None
        # the larger |w| of the two coordinates; NaN (no estimate) counts as -1 (fmax skips it)
        score = np.fmax.reduce(np.abs(self.standardized), axis=1, initial=-1.0)
        score = np.where(self.inliers, score, -1.0)
        return int(np.argmax(score)) if np.any(score >= 0) else None

    @property
    def worst_exceeds(self) -> bool:
        """Whether the worst inlier's standardized residual exceeds :attr:`critical`."""
        i = self.worst
        return i is not None and float(np.nanmax(np.abs(self.standardized[i]))) > self.critical

    @property
    def leave_one_out_rms(self) -> float | None:
        """RMS length of the leave-one-out residuals of the inliers where they exist."""
        loo = self.leave_one_out[self.inliers]
        ok = np.all(np.isfinite(loo), axis=1)
        return float(np.sqrt((loo[ok] ** 2).sum(axis=1).mean())) if ok.any() else None

    def to_dict(self) -> dict[str, Any]:
        """The report as plain Python data for JSON (NaN and missing values are None)."""
        n = len(self.image_points)
        columns = {
            "object": _rows(self.object_points), "image": _rows(self.image_points),
            "weight": _rows(self.weights), "fitted": _rows(self.fitted),
            "residual": _rows(self.residuals), "standardized": _rows(self.standardized, n),
            "redundancy_number": _rows(self.redundancy_numbers, n),
            "leave_one_out": _rows(self.leave_one_out), "rejected": (~self.inliers).tolist(),
        }
        points = [{"index": i, "name": None if self.names is None else self.names[i],
                   **{key: column[i] for key, column in columns.items()}} for i in range(n)]
        worst = self.worst
        data = {
            "n_points": int(self.inliers.sum()), "n_params": self.n_params,
            "redundancy": self.redundancy, "rms": self.rms, "sigma0": self.sigma0,
            "leave_one_out_rms": self.leave_one_out_rms, "condition": self.condition,
            "refined": self.refined, "robust": self.robust,
            "rejected": [self.name(i) for i in self.rejected],
            "worst": None if worst is None else {
                "index": worst, "name": self.name(worst),
                "standardized": float(np.nanmax(np.abs(self.standardized[worst]))),
                "critical": self.critical, "exceeds": self.worst_exceeds,
            },
            "covariance": self.covariance,
        }
        return {**jsonable(data), "points": points}


def _report(sol: _Solution, x: np.ndarray, f: np.ndarray, w: np.ndarray, inliers: np.ndarray,
            names: tuple[str, ...] | None, refine: bool, robust: str | None,
            leave_one_out: bool = True) -> AdjustmentReport:
    """The report of a fit, all from the one fit in O(n); sums of squares in the normalised
    image frame, where they cannot under- or overflow whatever the image units."""
    n_all, d = x.shape
    u = 3 * d + 2
    fitted = _evaluate(sol.matrix, sol.front_sign, x)
    v = f - fitted
    n = int(inliers.sum())
    r = 2 * n - u
    t = sol.image_frame.scale
    vn = v * t  # residuals in the normalised image frame, f' = t (f − centroid)
    stats = _Statistics.of(sol, x, vn, w, inliers, r)
    loo = v.copy()
    idx = np.flatnonzero(inliers)
    loo[idx] = np.nan
    if leave_one_out and n - 1 >= _MIN_POINTS[d]:
        if not refine:
            loo[idx] = _leave_one_out_linear(sol, x[idx], f[idx], w[idx])
        elif stats.Qii is not None:
            loo[idx] = _leave_one_out_geometric(stats.Qii[idx], stats.vi[idx], w[idx]) / t
    return AdjustmentReport(
        names=names, object_points=_readonly(x), image_points=_readonly(f),
        weights=_readonly(w), fitted=_readonly(fitted), residuals=_readonly(v),
        inliers=_readonly(inliers, bool), n_params=u, redundancy=r,
        rms=float(np.sqrt((vn[inliers] ** 2).sum(axis=1).mean())) / t,
        sigma0=None if stats.sigma0_n is None else stats.sigma0_n / t,
        covariance=_readonly(stats.covariance),
        redundancy_numbers=_readonly(stats.redundancy_numbers),
        standardized=_readonly(stats.standardized), leave_one_out=_readonly(loo),
        condition=sol.normal.condition(), refined=refine, robust=robust,
        critical=_critical(r - 2),
    )


class _Statistics(NamedTuple):
    """The geometric adjustment's statistics, in the normalised frames."""

    sigma0_n: float | None = None
    covariance: np.ndarray | None = None
    redundancy_numbers: np.ndarray | None = None
    standardized: np.ndarray | None = None
    Qii: np.ndarray | None = None  # 2 x 2 blocks of Q_vv per point
    vi: np.ndarray | None = None  # least-squares residuals per point

    @classmethod
    def of(cls, sol: _Solution, x: np.ndarray, vn: np.ndarray, w: np.ndarray,
           inliers: np.ndarray, r: int) -> _Statistics:
        """From the hat matrix of the geometric model's Jacobian in the normalised frames,
        residuals of a linear solution first carried one Gauss–Newton step on
        (``docs/adjustment.md``)."""
        n_all = len(x)
        _, _, J = _model_jacobian(sol.params_n, sol.object_frame.apply(x))
        win = np.repeat(inliers, 2)
        sw = w.reshape(-1)
        try:
            Ninv = _Cholesky((J[win].T * sw[win]) @ J[win]).inverse()
        except _SingularError:
            return cls()
        if r <= 0:
            return cls()
        vv = vn.reshape(-1)
        vv = vv - J @ (Ninv @ (J[win].T @ (sw[win] * vv[win])))
        stats = _hat_statistics(J, Ninv, vv.reshape(n_all, 2), w, inliers, r)
        return stats._replace(covariance=_covariance_to_params(sol, stats.covariance))


def report_from_jacobian(object_points: Any, image_points: Any, fitted: Any, jacobian: Any, *,
                         names: Sequence[str] | None = None, weights: Any = None,
                         robust: str | None = None) -> AdjustmentReport:
    """The report of any non-linear least-squares fit to image points ended at its minimum
    (distortion estimated with the mapping, a space resection), as :meth:`ProjectiveMapping.fit`
    reports its own: ``jacobian`` (N, 2, u) is ``∂fitted/∂params`` there, ``covariance``
    that of those parameters; the leave-one-out residuals are the geometric
    ``(I − H_ii)⁻¹ v_i``. DegenerateError when ``JᵀWJ`` is singular."""
    x = np.asarray(object_points, dtype=float)
    f = np.asarray(image_points, dtype=float)
    fitted = np.asarray(fitted, dtype=float)
    n, u = len(f), np.shape(jacobian)[-1]
    J = np.asarray(jacobian, dtype=float).reshape(2 * n, u)
    w = np.ones((n, 2)) if weights is None else np.broadcast_to(
        np.asarray(weights, dtype=float).reshape(n, -1), (n, 2)).copy()
    v = f - fitted
    try:
        normal = _Cholesky((J.T * w.reshape(-1)) @ J)
    except _SingularError as exc:
        raise DegenerateError(f"the adjustment's normal equations are singular (pivot "
                              f"{exc.index}): the points do not determine its "
                              f"{u} parameters") from None
    Ninv = normal.inverse()
    r = 2 * n - u
    stats = _hat_statistics(J, Ninv, v, w, np.ones(n, dtype=bool), r)
    loo = (np.full((n, 2), np.nan) if stats.Qii is None
           else _leave_one_out_geometric(stats.Qii, v, w))
    return AdjustmentReport(
        names=None if names is None else tuple(names), object_points=_readonly(x),
        image_points=_readonly(f), weights=_readonly(w), fitted=_readonly(fitted),
        residuals=_readonly(v), inliers=_readonly(np.ones(n, dtype=bool), bool), n_params=u,
        redundancy=r, rms=float(np.sqrt((v**2).sum(axis=1).mean())),
        sigma0=stats.sigma0_n, covariance=_readonly(stats.covariance),
        redundancy_numbers=_readonly(stats.redundancy_numbers),
        standardized=_readonly(stats.standardized), leave_one_out=_readonly(loo),
        condition=normal.condition(), refined=True, robust=robust, critical=_critical(r - 2))


def _hat_statistics(J: np.ndarray, Ninv: np.ndarray, v: np.ndarray, w: np.ndarray,
                    inliers: np.ndarray, r: int) -> _Statistics:
    """σ0, ``σ0² N⁻¹``, redundancy numbers, standardized residuals and the ``Q_ii`` blocks
    of least-squares residuals ``v`` (N, 2) with Jacobian ``J`` (2N, u) over all points
    and ``N⁻¹`` over the inliers'."""
    n_all = len(v)
    win = np.repeat(inliers, 2)
    sw = w.reshape(-1)
    vv = v.reshape(-1)
    ssr = float(sw[win] @ vv[win] ** 2)
    if r <= 0:
        return _Statistics()
    sigma0 = math.sqrt(ssr / r)
    leverage = np.einsum("ij,jk,ik->i", J, Ninv, J)  # diag(J N⁻¹ Jᵀ)
    qvv = 1.0 / sw + np.where(win, -leverage, leverage)
    Ji = J.reshape(n_all, 2, -1)
    Qii = -np.einsum("iak,kl,ibl->iab", Ji, Ninv, Ji)
    Qii[:, [0, 1], [0, 1]] += 1.0 / w
    with np.errstate(divide="ignore", invalid="ignore"):
        qvv_pos = np.where(qvv > 0, qvv, np.nan)
        variance = np.where(inliers, _deleted_variance(Qii, v, ssr, r), sigma0**2)
        standardized = v / np.sqrt(variance[:, None] * qvv_pos.reshape(n_all, 2))
    return _Statistics(sigma0, sigma0**2 * Ninv,
                       np.where(win, qvv * sw, np.nan).reshape(n_all, 2), standardized, Qii, v)


def _deleted_variance(Qii: np.ndarray, vi: np.ndarray, ssr: float, r: int) -> np.ndarray:
    """σ0² without point i, both of its coordinates (a blunder of an image point is in
    both): ``(vᵀWv − v_iᵀ Q_ii⁻¹ v_i) / (r − 2)``; NaN for ``r ≤ 2``."""
    if r <= 2:
        return np.full(len(vi), np.nan)
    det = Qii[:, 0, 0] * Qii[:, 1, 1] - Qii[:, 0, 1] * Qii[:, 1, 0]
    share = (Qii[:, 1, 1] * vi[:, 0] ** 2 - 2 * Qii[:, 0, 1] * vi[:, 0] * vi[:, 1]
             + Qii[:, 0, 0] * vi[:, 1] ** 2) / det
    deleted = (ssr - share) / (r - 2)
    return np.where((det > 0) & (deleted > 0), deleted, np.nan)


def _inverse_2x2(Q: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverses of symmetric 2 x 2 blocks ``Q_ii`` and the smaller eigenvalue of each
    ``I − H_ii = Q_ii W_i`` (that of ``W_i^½ Q_ii W_i^½``)."""
    a, b, c = Q[:, 0, 0], 0.5 * (Q[:, 0, 1] + Q[:, 1, 0]), Q[:, 1, 1]
    det = a * c - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.stack([np.stack([c, -b], -1), np.stack([-b, a], -1)], -2) / det[:, None, None]
    sa, sb, sc = a * w[:, 0], b * np.sqrt(w[:, 0] * w[:, 1]), c * w[:, 1]
    smallest = 0.5 * (sa + sc - np.hypot(sa - sc, 2 * sb))
    return inv, smallest


def _leave_one_out_geometric(Qii: np.ndarray, vi: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``(I − H_ii)⁻¹ v_i = W_i⁻¹ Q_ii⁻¹ v_i`` (Cook and Weisberg 1982); NaN where an
    eigenvalue of ``I − H_ii`` is below ``_LOO_TOL``."""
    inv, smallest = _inverse_2x2(Qii, w)
    loo = np.einsum("iab,ib->ia", inv, vi) / w
    loo[~(smallest > _LOO_TOL)] = np.nan
    return loo


def _leave_one_out_linear(sol: _Solution, x: np.ndarray, f: np.ndarray,
                          w: np.ndarray) -> np.ndarray:
    """Each point's observed minus its prediction by the linear solution of the others, for
    all points from the one factorisation of ``MᵀWM`` (Cook and Weisberg 1982), with the
    move of the normalising centroid; NaN where that refit fails (``docs/adjustment.md``).
    Points whose ``I − H_ii`` has an eigenvalue below ``_REFIT_BELOW`` are refitted."""
    n, d = x.shape
    xn = sol.object_frame.apply(x)
    hp, hc, smallest = _downdated_params(sol, xn, sol.image_frame.apply(f), w)
    img = sol.image_frame
    H = _matrix_from_params(hp, d, last=hc)
    with np.errstate(divide="ignore", invalid="ignore"):
        fhd = np.einsum("iab,ib->ia", H[:, :, :d], xn) + H[:, :, d]
        loo = f - (img.centroid + fhd[:, :2] / fhd[:, 2:] / img.scale)
    ok = fhd[:, 2] > 0
    ok &= _others_in_front(H[:, 2, :d], hc, xn, sol.params_n)
    ok &= _paper_form_exists(H, sol, x)
    loo[~ok] = np.nan
    # near-singular I − H_ii loses digits in the downdate (1e-8 measured for the last point
    # but four on a plane); the leverages add up to u, so at most u points are refitted
    for i in np.flatnonzero(~(smallest >= _REFIT_BELOW)):
        keep = np.arange(n) != i
        try:
            other = _fit(x[keep], f[keep], w[keep], _Labels(None), False)
        except RectifyError:
            loo[i] = np.nan
            continue
        loo[i] = f[i] - _evaluate(other.matrix, other.front_sign, x[i])
    return loo


def _downdated_params(sol: _Solution, xn: np.ndarray, fn: np.ndarray,
                      w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per point ``i``, the homogeneous solution ``(p, c0)`` without it, scaled so that
    ``1 + cᵀx`` is 1 at the others' centroid, and the smaller eigenvalue of ``I − H_ii``::

        p̂ = p − B_iᵀ Q_i⁻¹ e_i,   ρ = eᵀWe − e_iᵀ Q_i⁻¹ e_i,   g = (0ᵀ, 0ᵀ, δᵀ, 0, 0)ᵀ
        (p, c0) ∝ ((1 + gᵀp̂) p̂ + ρ N_(i)⁻¹ g,  1 + gᵀp̂),   δ = −x'_i / (n − 1)
    """
    n, d = xn.shape
    u = 3 * d + 2
    M, q = _design(xn, fn)
    p = sol.params_n
    Ninv = sol.normal.inverse()
    Mi = M.reshape(n, 2, u)
    Bi = (M @ Ninv).reshape(n, 2, u)
    Q = -np.einsum("iak,ibk->iab", Bi, Mi)
    Q[:, [0, 1], [0, 1]] += 1.0 / w
    Qinv, smallest = _inverse_2x2(Q, w)
    e = (q - M @ p).reshape(n, 2)
    Qe = np.einsum("iab,ib->ia", Qinv, e)
    p_hat = p - np.einsum("iak,ia->ik", Bi, Qe)
    rho = np.maximum(float(w.reshape(-1) @ e.reshape(-1) ** 2) - (e * Qe).sum(axis=1), 0.0)
    g = np.zeros((n, u))
    g[:, 2 * d : 3 * d] = -xn / (n - 1)
    Bg = np.einsum("iak,ik->ia", Bi, g)
    Ng = g @ Ninv + np.einsum("iak,ia->ik", Bi, np.einsum("iab,ib->ia", Qinv, Bg))
    beta = 1.0 + (g * p_hat).sum(axis=1)
    hp = beta[:, None] * p_hat + rho[:, None] * Ng
    # the scale (1 + gᵀp̂)² + ρ gᵀN_(i)⁻¹g is positive
    at_centroid = (g * hp).sum(axis=1) + beta
    return hp / at_centroid[:, None], beta / at_centroid, smallest


def _others_in_front(c: np.ndarray, c0: np.ndarray, xn: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Whether all points but ``i`` have ``c_iᵀx'_k + c0_i > _HORIZON_TOL``, for each ``i``:
    the bound ``min_{k≠i} D_k − ‖c_i − c‖ max‖x'‖ − |c0_i − 1|`` settles most at once."""
    n, d = xn.shape
    c_fit = p[2 * d : 3 * d]
    D = xn @ c_fit + 1.0
    order = np.argpartition(D, 1)[:2] if n > 2 else np.argsort(D)
    order = order[np.argsort(D[order])]
    others_min = np.where(np.arange(n) == order[0], D[order[1]], D[order[0]])
    radius = float(np.sqrt((xn**2).sum(axis=1)).max())
    bound = (others_min - np.sqrt(((c - c_fit) ** 2).sum(axis=1)) * radius
             - np.abs(c0 - 1.0))
    ok = bound > 2 * _HORIZON_TOL
    for i in np.flatnonzero(~ok):
        Di = np.delete(xn, i, axis=0) @ c[i] + c0[i]
        ok[i] = bool(np.all(Di > _HORIZON_TOL))
    return ok


def _paper_form_exists(H: np.ndarray, sol: _Solution, x: np.ndarray) -> np.ndarray:
    """Whether each leave-one-out mapping ``H`` (normalised) passes :func:`_fit`'s last
    checks (the object origin off its horizon, a mapping not singular)."""
    n = len(x)
    G = sol.image_frame.inverse_matrix() @ H @ sol.object_frame.matrix()
    centroid = x.mean(axis=0)
    others = centroid + (centroid - x) / (n - 1)
    origin = G[:, 2, -1]
    tilt = np.abs((G[:, 2, :-1] * others).sum(axis=1))
    ok = np.abs(origin) > _HORIZON_TOL * np.maximum(1.0, tilt)
    ok[ok] = _nonsingular(G[ok] / origin[ok, None, None])
    return ok


# -- The mapping -----------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ProjectiveMapping:
    """The paper's projective mapping from object to image (section *Projective Mapping*):
    ``matrix`` (3, 3) or (3, 4) ``[[aᵀ, a0], [bᵀ, b0], [cᵀ, 1]]`` and ``front_sign``, the sign
    of ``1 + cᵀx`` where it is valid, as in the module docstring; ``report`` is the
    adjustment of a fitted mapping. A value object: equal when matrix and front sign are.
    """

    matrix: np.ndarray
    front_sign: int = 1
    report: AdjustmentReport | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        H = _checked_matrix(self.matrix)
        if H[2, -1] != 1.0:
            raise InputError("matrix[2, -1] must be 1 (use ProjectiveMapping.from_matrix), got "
                             f"{H[2, -1]!r}")
        if self.front_sign not in (1, -1):
            raise InputError(f"front_sign must be 1 or -1, got {self.front_sign!r}")
        H.setflags(write=False)
        object.__setattr__(self, "matrix", H)
        object.__setattr__(self, "front_sign", int(self.front_sign))

    @classmethod
    def fit(cls, object_points: Any, image_points: Any, weights: Any = None, *,
            refine: bool = False, robust: str | None = None, names: Sequence[str] | None = None,
            threshold: float = 3.0, seed: int = 0) -> ProjectiveMapping:
        """Fit the mapping to control points by least squares (see the module docstring).

        Parameters
        ----------
        object_points : array_like, (N, 2) or (N, 3)
            (N, 2): the 8-parameter mapping (N >= 4); (N, 3): 11 parameters (N >= 6).
        image_points : array_like, (N, 2)
            Observed ``(col, row)``.
        weights : array_like, (N,) or (N, 2), optional
            Positive weights per point or per coordinate, inverse to the variances.
        refine : bool
            Levenberg-Marquardt on the image error ``Σ w ‖f_obs − f(x)‖²``.
        robust : {None, "snooping", "ransac"}
            ``"snooping"`` removes the point of largest standardized residual while it
            exceeds :attr:`~AdjustmentReport.critical` (keeping one more than the minimum);
            ``"ransac"`` keeps the largest set within ``threshold`` image units of a
            minimal-sample mapping (drawn with ``seed``), refitted until stable. Rejected
            points are in ``report.rejected``.
        names : sequence of str, optional
            Point names for messages and the report.

        Raises
        ------
        InputError
            Bad shapes, values, weights or names; duplicate points.
        DegenerateError
            Too few, collinear or (3D) coplanar points; a singular normal matrix or mapping.
        HorizonError
            Control points on both sides of the fitted mapping's horizon.
        """
        x, f, w, names = _fit_input(object_points, image_points, weights, names)
        if robust not in (None, "snooping", "ransac"):
            raise InputError(f"robust must be None, 'snooping' or 'ransac', got {robust!r}")
        threshold = positive(threshold, "threshold")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise InputError(f"seed: expected an integer, got {seed!r}")
        _check_geometry(_Frame.of(x).apply(x), _Frame.of(f).apply(f), _Labels(names))
        if robust == "ransac":
            sol, inliers = _fit_ransac(x, f, w, names, refine, threshold, seed)
        else:
            sol, inliers = _fit(x, f, w, _Labels(names), refine), np.ones(len(x), dtype=bool)
        if robust == "snooping":
            sol, inliers = _snoop(sol, x, f, w, inliers, names, refine)
        report = _report(sol, x, f, w, inliers, names, refine, robust)
        return cls(sol.matrix, sol.front_sign, report)

    @classmethod
    def from_matrix(cls, matrix: Any) -> ProjectiveMapping:
        """The mapping of a homogeneous (3, 3) or (3, 4) matrix scaled to ``matrix[2, -1] = 1``;
        the front is where its third row is positive (in front of the camera for
        ``P = K[R|t]``, ``det(KR) > 0``). DegenerateError for ``matrix[2, -1] = 0`` or rank < 3.
        """
        H = _checked_matrix(matrix)
        last = H[2, -1]
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            scaled = H / last
        if last == 0 or not np.all(np.isfinite(scaled)):
            raise DegenerateError("matrix[2, -1] is 0: the object origin lies on the horizon and "
                                  "the paper's form 1 + cᵀx does not exist; shift the object "
                                  "coordinates")
        if not _nonsingular(scaled[None])[0]:
            raise DegenerateError(f"the {H.shape[0]}x{H.shape[1]} matrix is singular (rank < 3)")
        scaled[2, -1] = 1.0
        return cls(scaled, 1 if last > 0 else -1)

    @classmethod
    def from_params(cls, params: Any) -> ProjectiveMapping:
        """The mapping of the paper's 8 or 11 parameters ``(aᵀ, bᵀ, cᵀ, a0, b0)``."""
        p = np.array(params, dtype=float).reshape(-1)
        if p.size not in (8, 11):
            raise InputError(f"expected 8 or 11 parameters, got {p.size}")
        return cls.from_matrix(_matrix_from_params(p, (p.size - 2) // 3))

    @property
    def ndim(self) -> int:
        """Dimension of the object points: 2 or 3."""
        return self.matrix.shape[1] - 1

    @property
    def params(self) -> np.ndarray:
        """The paper's parameters ``p = (aᵀ, bᵀ, cᵀ, a0, b0)``: 8 or 11 values."""
        p = _params_from_matrix(self.matrix)
        p.setflags(write=False)
        return p

    def _fitted(self) -> AdjustmentReport:
        if self.report is None:
            raise AttributeError("this mapping was not fitted to control points: no report")
        return self.report

    @property
    def residuals(self) -> np.ndarray:
        """Observed minus fitted image points, (N, 2) (see :class:`AdjustmentReport`)."""
        return self._fitted().residuals

    @property
    def rms(self) -> float:
        """RMS residual length over the inliers, in image units."""
        return self._fitted().rms

    @property
    def sigma0(self) -> float | None:
        """Standard deviation of unit weight ``√(vᵀWv / r)``; None when ``r = 0``."""
        return self._fitted().sigma0

    @property
    def redundancy(self) -> int:
        """``r = 2N − u``: observations minus unknowns."""
        return self._fitted().redundancy

    def _query(self, points: Any, d: int, what: str) -> np.ndarray:
        arr = np.asarray(points, dtype=float)
        if arr.ndim == 0 or arr.shape[-1] != d:
            raise InputError(f"expected (..., {d}) {what} points, got shape {arr.shape}")
        return arr

    def __call__(self, object_points: Any) -> np.ndarray:
        """Image points ``(col, row)`` of object points (..., d); NaN on or beyond the horizon."""
        x = self._query(object_points, self.ndim, "object")
        return _evaluate(self.matrix, self.front_sign, x)

    def beyond_horizon(self, object_points: Any) -> np.ndarray:
        """Object points (..., d) with ``front_sign·(1 + cᵀx) <= 0`` (NaN points: False)."""
        x = self._query(object_points, self.ndim, "object")
        return self.front_sign * (x @ self.matrix[2, :-1] + 1.0) <= 0

    def inverse(self, image_points: Any) -> np.ndarray:
        """Object points of image points (..., 2): ``[xᵀ, 1]ᵀ / D = matrix⁻¹ [f, h, 1]ᵀ``, NaN
        where ``1/D`` is beyond the horizon; DegenerateError for the 11-parameter mapping."""
        if self.ndim == 3:
            raise DegenerateError("the 11-parameter mapping has no inverse: an image point fixes a "
                                  "ray in space, not a point (intersect the ray with a surface, as "
                                  "`rectify ortho` does)")
        fh = self._query(image_points, 2, "image")
        inv = np.linalg.inv(self.matrix)
        xw = fh @ inv[:, :2].T + inv[:, 2]
        w = xw[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            x = xw[..., :2] / w[..., None]
        x[~(self.front_sign * w > 0)] = np.nan
        return x

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ProjectiveMapping):
            return NotImplemented
        return self.front_sign == other.front_sign and np.array_equal(self.matrix, other.matrix)

    def __hash__(self) -> int:
        # + 0.0 turns -0.0 into 0.0: the two compare equal, so they must hash alike
        return hash((self.matrix.shape, (self.matrix + 0.0).tobytes(), self.front_sign))

    def __repr__(self) -> str:
        fitted = "" if self.report is None else f", rms={self.report.rms:.4g}"
        return (f"ProjectiveMapping({3 * self.ndim + 2} parameters, "
                f"matrix={self.matrix.tolist()!r}, front_sign={self.front_sign}{fitted})")

    def to_dict(self) -> dict[str, Any]:
        """Parameters, matrix and report as plain Python data for JSON."""
        return {"n_params": 3 * self.ndim + 2, "params": self.params.tolist(),
                "matrix": self.matrix.tolist(), "front_sign": self.front_sign,
                "report": None if self.report is None else self.report.to_dict()}


def _fit_input(object_points: Any, image_points: Any, weights: Any,
               names: Sequence[str] | None):
    """Points, weights (n, 2) and names checked for shape, finiteness, number, duplicates
    and range, in that order."""
    x = _as_points(object_points, "object", (2, 3))
    f = _as_points(image_points, "image", (2,))
    n, d = x.shape
    if len(f) != n:
        raise InputError(f"got {n} object points but {len(f)} image points")
    if names is not None:
        names = tuple(str(s) for s in names)
        if len(names) != n:
            raise InputError(f"got {len(names)} names for {n} points")
    labels = _Labels(names)
    w = _weights(weights, n, labels)
    _check_finite(x, "object", labels)
    _check_finite(f, "image", labels)
    if n < _MIN_POINTS[d]:
        raise DegenerateError(f"the {3 * d + 2}-parameter mapping needs at least {_MIN_POINTS[d]} "
                              f"control points with {d}D object coordinates, got {n}")
    for what, arr in (("object", x), ("image", f)):
        _check_duplicates(arr, what, labels)
    for what, arr in (("object", x), ("image", f)):
        _check_range(arr, what)
    return x, f, w, names


def _fit_subset(x, f, w, names, refine: bool, inliers: np.ndarray) -> _Solution:
    idx = np.flatnonzero(inliers)
    return _fit(x[idx], f[idx], w[idx], _Labels(names, idx), refine)


def _fit_ransac(x, f, w, names, refine: bool, threshold: float,
                seed: int) -> tuple[_Solution, np.ndarray]:
    """RANSAC's consensus set, refitted until it is stable (at most 10 rounds)."""
    inliers = _ransac(x, f, w, threshold, seed)
    for _ in range(10):
        sol = _fit_subset(x, f, w, names, refine, inliers)
        err2 = ((f - _evaluate(sol.matrix, sol.front_sign, x)) ** 2).sum(axis=1)
        new = np.nan_to_num(err2, nan=math.inf) <= threshold**2
        if np.array_equal(new, inliers) or new.sum() < _MIN_POINTS[x.shape[1]]:
            return sol, inliers
        inliers = new
    return _fit_subset(x, f, w, names, refine, inliers), inliers


def _snoop(sol: _Solution, x, f, w, inliers: np.ndarray, names, refine: bool):
    """Data snooping (Baarda 1968): reject the worst point while it exceeds the critical
    value, keeping one point more than the minimum."""
    while inliers.sum() - 1 > _MIN_POINTS[x.shape[1]]:
        rep = _report(sol, x, f, w, inliers, names, refine, "snooping", leave_one_out=False)
        if rep.worst is None or not rep.worst_exceeds:
            break
        trial = inliers.copy()
        trial[rep.worst] = False
        try:
            sol = _fit_subset(x, f, w, names, refine, trial)
        except RectifyError:
            break
        inliers = trial
    return sol, inliers


def _checked_matrix(matrix: Any) -> np.ndarray:
    H = np.array(matrix, dtype=float)
    if H.shape not in ((3, 3), (3, 4)):
        raise InputError(f"expected a (3, 3) or (3, 4) matrix, got shape {H.shape}")
    bad = np.argwhere(~np.isfinite(H))
    if bad.size:
        i, j = (int(v) for v in bad[0])
        raise InputError(f"expected a finite mapping matrix, element [{i}, {j}] is {H[i, j]}")
    return H


def _weights(weights: Any, n: int, labels: _Labels) -> np.ndarray:
    """Weights as (n, 2): one per image coordinate."""
    if weights is None:
        return np.ones((n, 2))
    try:
        w = np.array(weights, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"weights must be numbers: {exc}") from None
    if w.shape == (n,):
        w = np.repeat(w[:, None], 2, axis=1)
    if w.shape != (n, 2):
        raise InputError(f"expected ({n},) or ({n}, 2) weights, got shape {w.shape}")
    bad = np.flatnonzero(~np.all(np.isfinite(w) & (w > 0), axis=1))
    if bad.size:
        raise InputError(f"weights of {labels(bad)} are not positive and finite")
    return w
