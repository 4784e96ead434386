"""Radial lens distortion estimated jointly with the projective mapping, by Gauss–Newton.

Model
-----
An object point ``x`` (2D façade or map: the paper's 8 parameters; 3D: its 11) is imaged
first by the paper's projective mapping onto *ideal* (undistorted, pinhole) pixels and then
by a :class:`~rectify.lens.Lens` onto the observed pixels::

    observed = lens.distort(m(x; p)),    m: the paper's f = (a0 + aᵀx)/(1 + cᵀx), h = …

with ``p = (aᵀ, bᵀ, cᵀ, a0, b0)`` (the paper, section *Projective Mapping*) and the radial
terms ``k1`` (and ``k2``) of the lens estimated with ``p``; every other lens value (camera
matrix, ``p1``, ``p2``, ``k3``, ``k4``–``k6``) is held fixed. Pixels are ``(col, row)``, x
right, y down, pixel centres at integers, origin at the centre of the top-left pixel.

Normalisation of the terms: radial distortion is about the principal point ``(cx, cy)`` in
the lens's normalized coordinates ``((u − cx)/fx, (v − cy)/fy)``. Without a lens the
principal point is the image centre ``((W − 1)/2, (H − 1)/2)`` and ``fx = fy =
hypot(W, H)/2``, half the image diagonal: ``r = 1`` at the corners, so ``k1`` is the relative
radial displacement there (``k1 = −0.01``: the corners move 1 % of the half-diagonal
inwards). With a lens (a ``--camera`` file) its own camera matrix normalizes, as OpenCV does.

Estimation
----------
Levenberg–Marquardt (Marquardt 1963) on ``Σ w ‖observed − model‖²`` from the linear fit
to the points undistorted by the fixed part of the lens, terms 0. The mapping is carried in
Hartley-normalised frames (Hartley 1997); the analytic Jacobian is the chain
``∂observed/∂ideal · ∂ideal/∂p`` (the lens's and the paper's), with ``∂/∂k_j = F (x, y)
r^(2j)/den``, ``F = diag(fx, fy)``. Normal equations are solved by the Jacobi-scaled
Cholesky factorisation of :mod:`rectify.projective`. Converged when the Gauss–Newton step
moves the modelled points by at most ``STEP_TOL`` times ``hypot(W, H)/2`` (RMS), or by at
most 1e-4 of the RMS residual when a step no longer decreases the cost (the decrease is
lost in its rounding); else
:class:`~rectify.errors.DegenerateError`. The report (residuals, σ0, redundancy
``2N − u − k``, standardized and leave-one-out residuals, covariance of ``(p, k)``) is the
joint adjustment's, from its Jacobian at the solution. Derivations and the refusals:
``docs/adjustment.md``.

References
----------
- The paper, section *Projective Mapping*.
- D. C. Brown (1971), Close-range camera calibration. Photogrammetric Engineering 37(8),
  855-866.
- D. W. Marquardt (1963), An algorithm for least-squares estimation of nonlinear
  parameters. J. SIAM 11(2), 431-441, doi:10.1137/0111030.
- R. I. Hartley (1997), In defense of the eight-point algorithm. IEEE Trans. PAMI 19(6),
  580-593, doi:10.1109/34.601246.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rectify.checks import jsonable
from rectify.errors import DegenerateError, InputError, OptionError
from rectify.lens import Lens
from rectify.projective import (
    ProjectiveMapping,
    _Cholesky,
    _fit_input,
    _Frame,
    _Labels,
    _matrix_from_params,
    _model,
    _model_jacobian,
    _params_from_matrix,
    _project,
    _SingularError,
    report_from_jacobian,
)

__all__ = ["MAX_CORRELATION", "MIN_RADIUS_FRACTION", "MIN_REDUNDANCY", "DistortionFit",
           "TermEstimate", "fit_distortion"]

#: Smallest redundancy ``2N − u − k`` accepted: σ0 then has a relative standard deviation
#: of at most about ``1/√(2r)`` = 29 %, and the standardized residuals ``r − 2`` ≥ 4
#: degrees of freedom. Points needed: 8 (2D, k1 or k1, k2), 9 (3D, k1), 10 (3D, k1, k2).
MIN_REDUNDANCY = 6
#: The control points must reach this fraction of the image's corner radius (normalized,
#: from the principal point): nearer the centre, ``k1 r³`` is too small to separate from
#: the mapping's own curvature.
MIN_RADIUS_FRACTION = 0.25
#: Largest multiple correlation of a term with the mapping's parameters: above it the
#: variance inflation ``1/(1 − ρ²)`` exceeds 100 and the term is not determinable.
MAX_CORRELATION = 0.995
#: Convergence: the Gauss–Newton step moves the modelled points (RMS) by at most this
#: fraction of half the image diagonal; or, when a step fails to decrease the cost
#: (noisy points: the decrease is lost in the cost's rounding), by at most ``_NEAR`` of the
#: RMS residual, where the parameters are within about ``_NEAR √N`` of their standard
#: deviations from the minimum.
STEP_TOL = 1e-12
_NEAR = 1e-4
_MAX_ITER = 100
_HORIZON_TOL = 1e-12


@dataclass(frozen=True)
class TermEstimate:
    """One estimated radial term: its value, its standard deviation ``σ0 √(N⁻¹)_kk`` and
    ``correlation``, its multiple correlation with the mapping's parameters,
    ``ρ = √(1 − 1/(N_kk (N⁻¹)_kk))`` of the normal matrix of the mapping and this term."""

    name: str
    value: float
    sigma: float
    correlation: float


@dataclass(frozen=True, eq=False)
class DistortionFit:
    """The joint adjustment: ``lens`` with the estimated terms, ``mapping`` from object to
    ideal pixels (its ``report`` is the joint adjustment's, its parameters the paper's
    followed by the terms), the terms, the correlation of the k1 and k2 estimates (None
    for k1 alone), the number of iterations, and whether the terms are normalised by the
    image centre and half diagonal (``centred``) or by the given lens."""

    lens: Lens
    mapping: ProjectiveMapping
    terms: tuple[TermEstimate, ...]
    k1_k2_correlation: float | None
    iterations: int
    centred: bool

    def __call__(self, object_points: Any) -> np.ndarray:
        """Observed (distorted) pixels of object points (N, d)."""
        return self.lens.distort(self.mapping(object_points))

    def to_dict(self) -> dict[str, Any]:
        """Terms, normalisation, lens (the JSON calibration form of :mod:`rectify.lens`) and
        the mapping with the joint report, as plain data for JSON."""
        lens = self.lens
        return jsonable({
            "terms": {t.name: {"value": t.value, "sigma": t.sigma, "correlation": t.correlation}
                      for t in self.terms},
            "k1_k2_correlation": self.k1_k2_correlation,
            "normalisation": {
                "principal_point": [lens.cx, lens.cy],
                "radius_px": [lens.fx, lens.fy],  # pixels at normalized radius r = 1 in x, y
                "source": "image centre, half diagonal" if self.centred else "camera",
            },
            "lens": {"image_size": [lens.width, lens.height],
                     "camera_matrix": lens.camera_matrix, "distortion": lens.distortion},
            "iterations": self.iterations,
            "mapping": self.mapping.to_dict(),
        })


def fit_distortion(object_points: Any, image_points: Any, image_size: Sequence[int], *,
                   terms: Sequence[str] | str = ("k1",), lens: Lens | None = None,
                   names: Sequence[str] | None = None, weights: Any = None) -> DistortionFit:
    """Fit the paper's mapping onto ideal pixels and the radial ``terms`` of the lens to
    control points (see the module docstring).

    Parameters
    ----------
    object_points : array_like, (N, 2) or (N, 3)
        (N, 2): the 8-parameter mapping; (N, 3): 11 parameters.
    image_points : array_like, (N, 2)
        Observed (distorted) ``(col, row)``.
    image_size : (width, height)
        Of the photograph; ``lens`` is scaled to it when calibrated at another size.
    terms : ("k1",) or ("k1", "k2"), or "k1" / "k1,k2"
    lens : Lens, optional
        Camera matrix and fixed coefficients; without it, the image-centre normalisation.
    names, weights
        As for :meth:`ProjectiveMapping.fit`.

    Raises
    ------
    OptionError
        Unknown ``terms``.
    InputError
        Bad points, weights, names or image size.
    DegenerateError
        Redundancy below :data:`MIN_REDUNDANCY`; points within :data:`MIN_RADIUS_FRACTION`
        of the corner radius or a term correlated above :data:`MAX_CORRELATION`; a singular
        normal matrix; no convergence; observed points the fixed part of ``lens`` cannot
        undistort (beyond its valid radius: :meth:`Lens.undistort`).
    """
    terms = _checked_terms(terms)
    x, f, w, names = _fit_input(object_points, image_points, weights, names)
    base, centred = _base_lens(lens, image_size, terms)
    labels = _Labels(names)
    _check_redundancy(len(x), x.shape[1], terms)
    _check_reach(base, f, terms, labels)
    problem = _Problem(x, f, w, base, terms, labels)
    theta, iterations = problem.solve(problem.start(names))
    return problem.result(theta, iterations, names, centred)


def _checked_terms(terms: Sequence[str] | str) -> tuple[str, ...]:
    if isinstance(terms, str):
        terms = [t.strip() for t in terms.split(",")]
    terms = tuple(str(t).strip().lower() for t in terms)
    if terms not in (("k1",), ("k1", "k2")):
        raise OptionError(("terms",), f"expected k1 or k1,k2, got {','.join(terms) or 'none'}")
    return terms


def _base_lens(lens: Lens | None, image_size: Sequence[int], terms: tuple[str, ...]):
    """The lens with the estimated terms 0 at the image size, and whether it is the
    image-centre normalisation."""
    try:
        width, height = image_size
    except (TypeError, ValueError):
        raise InputError(f"image_size: expected (width, height), got {image_size!r}") from None
    if lens is None:
        half_diagonal = math.hypot(width, height) / 2
        return Lens(fx=half_diagonal, fy=half_diagonal, cx=(width - 1) / 2,
                    cy=(height - 1) / 2, width=width, height=height), True
    if not isinstance(lens, Lens):
        raise InputError(f"lens: expected a rectify.lens.Lens, got {type(lens).__name__}")
    if (lens.width, lens.height) != (width, height):
        lens = lens.scaled_to(width, height)
    return dataclasses.replace(lens, **dict.fromkeys(terms, 0.0)), False


def _check_redundancy(n: int, d: int, terms: tuple[str, ...]) -> None:
    u = 3 * d + 2
    r = 2 * n - u - len(terms)
    if r < MIN_REDUNDANCY:
        needed = math.ceil((u + len(terms) + MIN_REDUNDANCY) / 2)
        raise DegenerateError(
            f"estimating {','.join(terms)} with the {u}-parameter mapping needs a redundancy "
            f"2N − {u} − {len(terms)} of at least {MIN_REDUNDANCY}, that is at least {needed} "
            f"control points; got {n} (redundancy {r})")


def _check_reach(lens: Lens, f: np.ndarray, terms: tuple[str, ...], labels: _Labels) -> None:
    """Refuse points that all lie near the principal point (normalized radius)."""
    w, h = lens.width - 1, lens.height - 1
    corners = np.array([[0.0, 0.0], [w, 0.0], [0.0, h], [w, h]])
    corner = float(np.hypot(*lens._normalized(corners).T).max())
    radius = np.hypot(*lens._normalized(f).T)
    far = int(np.argmax(radius))
    if radius[far] < MIN_RADIUS_FRACTION * corner:
        raise DegenerateError(
            f"{','.join(terms)} cannot be determined: the control points reach only "
            f"{radius[far] / corner:.1%} of the image's corner radius from the principal point "
            f"({lens.cx:g}, {lens.cy:g}) (the farthest, {labels([far])}, at normalized radius "
            f"{radius[far]:.4g} of {corner:.4g}); at least {MIN_RADIUS_FRACTION:.0%} is "
            "needed: add points towards the corners")


class _Problem:
    """The joint least-squares problem in Hartley-normalised frames: parameters
    ``θ = (p', k)``, ``p'`` the mapping from normalised object to normalised image
    coordinates (``1 + cᵀx' = 1`` at the object centroid)."""

    def __init__(self, x, f, w, base: Lens, terms: tuple[str, ...], labels: _Labels):
        self.x, self.f, self.w, self.base, self.terms, self.labels = x, f, w, base, terms, labels
        self.obj, self.img = _Frame.of(x), _Frame.of(f)
        self.xn = self.obj.apply(x)
        self.d = x.shape[1]
        self.u = 3 * self.d + 2
        self.scale = np.array([base.fx, base.fy])
        self.tol = STEP_TOL * math.hypot(base.width, base.height) / 2
        letters = [f"{c}{i}" for c in "abc" for i in range(1, self.d + 1)]
        self.param_names = (*letters, "a0", "b0", *terms)

    def lens(self, k: np.ndarray) -> Lens:
        return dataclasses.replace(self.base, **dict(zip(self.terms, k.tolist())))

    def start(self, names) -> np.ndarray:
        """The linear fit to the points undistorted by the fixed lens, terms 0."""
        ideal = self.base.undistort(self.f, names=names)
        m = ProjectiveMapping.fit(self.x, ideal, self.w, names=names)
        H = self.img.matrix() @ m.matrix @ self.obj.inverse_matrix()
        return np.concatenate([_params_from_matrix(H / H[2, -1]), np.zeros(len(self.terms))])

    def ideal(self, theta: np.ndarray):
        """Ideal pixels and the denominators ``1 + cᵀx'`` (1 at the centroid)."""
        fn, D = _model(theta[: self.u], self.xn)
        return self.img.centroid + fn / self.img.scale, D

    def modelled(self, theta: np.ndarray) -> np.ndarray | None:
        """The modelled observed pixels; None where a point reaches the horizon or the
        lens's valid radius (the model folds there): no step that does is taken, so the
        solution has every point in front of the horizon and inside the valid radius, as
        the start (undistorted by the fixed lens, which refuses points beyond its own) has."""
        ideal, D = self.ideal(theta)
        lens = self.lens(theta[self.u:])
        if not np.all(D > _HORIZON_TOL):
            return None
        if not np.hypot(*lens._normalized(ideal).T).max() < lens.valid_radius:
            return None
        return lens.distort(ideal)

    def decrease(self, old: np.ndarray, new: np.ndarray) -> float:
        """The decrease of ``Σ w ‖observed − model‖²`` from model ``old`` to ``new``, as
        ``Σ w (new − old)(2 observed − old − new)``: exact to the rounding of the change,
        where a difference of the two sums would lose it in theirs (about ε times the
        pixel coordinates times the residuals)."""
        return float(self.w.reshape(-1) @ ((new - old) * (2 * self.f - old - new)).reshape(-1))

    def linearized(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Observed minus modelled (2N,) and the Jacobian (2N, u + k) of the model: the
        lens's ``F J_d F⁻¹`` (pixels) times the paper's ``∂ideal/∂p'``, and
        ``∂/∂k_j = F (x, y) r^(2j) / den``."""
        _, _, p_jac = _model_jacobian(theta[: self.u], self.xn)
        ideal, _ = self.ideal(theta)
        lens = self.lens(theta[self.u:])
        xy = lens._normalized(ideal)
        xd, jd = lens._model(xy, jacobian=True)
        jd_px = jd * self.scale[None, :, None] / self.scale[None, None, :]
        n = len(xy)
        J = np.empty((n, 2, self.u + len(self.terms)))
        J[:, :, : self.u] = np.einsum("iab,ibk->iak", jd_px,
                                      p_jac.reshape(n, 2, -1) / self.img.scale)
        s = (xy**2).sum(axis=1)
        den = 1 + s * (lens.k4 + s * (lens.k5 + s * lens.k6))
        for j in range(len(self.terms)):
            J[:, :, self.u + j] = xy * self.scale * (s ** (j + 1) / den)[:, None]
        return (self.f - lens._pixels(xd)).reshape(-1), J.reshape(2 * n, -1)

    def normal(self, J: np.ndarray) -> _Cholesky:
        try:
            return _Cholesky((J.T * self.w.reshape(-1)) @ J)
        except _SingularError as exc:
            raise DegenerateError(
                f"the normal equations of the mapping with {','.join(self.terms)} are singular "
                f"(Cholesky pivot {exc.index}, parameter {self.param_names[exc.index]}): "
                f"{self.labels(range(len(self.x)))} do not determine them") from None

    def solve(self, theta: np.ndarray) -> tuple[np.ndarray, int]:
        """Levenberg–Marquardt until the Gauss–Newton step moves the model by at most
        ``tol`` pixels (RMS), or by at most ``_NEAR`` of the RMS residual and the step fails
        to decrease the cost."""
        sw = self.w.reshape(-1)
        current, lam = self.modelled(theta), 1e-3
        for iteration in range(_MAX_ITER):
            e, J = self.linearized(theta)
            normal = self.normal(J)
            g = J.T @ (sw * e)
            moved = float(np.sqrt(((J @ normal.solve(g)) ** 2).sum() / len(self.x)))
            if moved <= self.tol:
                return theta, iteration
            # so near the minimum the cost's decrease (~ moved²) is lost in its rounding
            # (~ ε × pixel coordinates × residuals): a step that fails there ends
            near = moved <= _NEAR * math.sqrt(float(e @ e) / len(self.x))
            A = (J.T * sw) @ J
            while True:
                try:
                    step = _Cholesky(A + lam * np.diag(np.diag(A))).solve(g)
                    new = self.modelled(theta + step)
                except _SingularError:
                    new = None
                if new is not None and self.decrease(current, new) > 0:
                    theta, current, lam = theta + step, new, max(lam / 10, 1e-12)
                    break
                if near:
                    return theta, iteration
                lam *= 10
                if lam > 1e16:
                    raise DegenerateError(
                        f"the adjustment of the mapping with {','.join(self.terms)} stalled "
                        f"after {iteration} iterations: no step decreases the error, the "
                        f"Gauss–Newton step still moves the points by {moved:.3g} px "
                        f"(tolerance {self.tol:.3g} px)")
        raise DegenerateError(
            f"the adjustment of the mapping with {','.join(self.terms)} did not converge in "
            f"{_MAX_ITER} iterations (last step {moved:.3g} px, tolerance {self.tol:.3g} px)")

    def result(self, theta: np.ndarray, iterations: int, names, centred: bool) -> DistortionFit:
        """The fit at ``theta``: the paper's matrix, and the report of the joint adjustment
        from the normalised Jacobian (well conditioned also for object coordinates of UTM
        magnitude; the hat-matrix statistics do not depend on the parametrisation) with
        the covariance propagated to the paper's parameters and the terms."""
        k = theta[self.u:]
        lens = self.lens(k)
        matrix, front_sign = self._paper_matrix(theta)
        ideal, _ = _project(matrix, self.x)
        modelled = lens.distort(ideal)
        _, J_n = self.linearized(theta)
        correlations, k1_k2 = self._correlations(J_n)
        report = report_from_jacobian(self.x, self.f, modelled, J_n.reshape(len(self.x), 2, -1),
                                      names=names, weights=self.w)
        to_paper = np.eye(len(theta))
        to_paper[: self.u, : self.u] = self._paper_jacobian(theta)
        covariance = to_paper @ report.covariance @ to_paper.T
        covariance.setflags(write=False)
        report = dataclasses.replace(report, covariance=covariance)
        sigma = np.sqrt(np.diag(covariance)[self.u:])
        estimates = tuple(TermEstimate(t, float(v), float(s), float(c)) for t, v, s, c
                          in zip(self.terms, k, sigma, correlations))
        mapping = ProjectiveMapping(matrix, front_sign, report)
        return DistortionFit(lens, mapping, estimates, k1_k2, iterations, centred)

    def _paper_jacobian(self, theta: np.ndarray) -> np.ndarray:
        """``∂p/∂p'`` for ``p = params(G) / G[2, -1]``, ``G(p') = T_img⁻¹ H'(p') T_obj``
        linear in ``p'`` (``docs/adjustment.md``, the covariance of the paper's parameters)."""
        Ti, To = self.img.inverse_matrix(), self.obj.matrix()
        G = Ti @ _matrix_from_params(theta[: self.u], self.d) @ To
        p = _params_from_matrix(G) / G[2, -1]
        dG = Ti @ _matrix_from_params(np.eye(self.u), self.d, last=0.0) @ To  # ∂G/∂p'_j
        return ((_params_from_matrix(dG) - dG[:, 2, -1, None] * p) / G[2, -1]).T

    def _paper_matrix(self, theta: np.ndarray) -> tuple[np.ndarray, int]:
        """``image_from_object = T_img⁻¹ H' T_obj`` in the paper's form and its front sign."""
        G = (self.img.inverse_matrix() @ _matrix_from_params(theta[: self.u], self.d)
             @ self.obj.matrix())
        origin = G[2, -1]
        if abs(origin) <= _HORIZON_TOL * max(1.0, float(np.abs(G[2, :-1] @ self.obj.centroid))):
            raise DegenerateError("the origin of the object coordinates lies on the horizon of "
                                  "the mapping, where the paper's form 1 + cᵀx cannot be "
                                  "normalised: shift the object coordinates")
        matrix = G / origin
        matrix[2, -1] = 1.0
        return matrix, 1 if origin > 0 else -1

    def _correlations(self, J: np.ndarray) -> tuple[list[float], float | None]:
        """Each term's multiple correlation with the mapping's parameters (the normal
        matrix of the mapping and that term), refused above :data:`MAX_CORRELATION`; and
        the correlation of the k1 and k2 estimates."""
        N = (J.T * self.w.reshape(-1)) @ J
        out = []
        for j, term in enumerate(self.terms):
            keep = [*range(self.u), self.u + j]
            inv_kk = self.normal(J[:, keep]).inverse()[-1, -1]
            rho = math.sqrt(max(0.0, 1.0 - 1.0 / (N[self.u + j, self.u + j] * inv_kk)))
            if rho > MAX_CORRELATION:
                raise DegenerateError(
                    f"{term} cannot be determined: its multiple correlation with the mapping's "
                    f"{self.u} parameters is {rho:.5f} (above {MAX_CORRELATION}): spread the "
                    "control points over the image, out to its corners")
            out.append(rho)
        if len(self.terms) < 2:
            return out, None
        C = self.normal(J).inverse()
        return out, float(C[-2, -1] / math.sqrt(C[-2, -2] * C[-1, -1]))
