"""The camera behind an 11-parameter mapping, and the mapping of a camera.

Object frame x east, y north, z up; image ``(col, row)``, y down, pixel centres at integers.
The paper's camera (section *Camera Angles*): ``u = C41 (x − a)``, ``C41 = Y(β) X(α) Z(γ)``
(passive, :mod:`rectify.rotation`), axes u right, v forward, w up; OpenCV's camera axes are
``x_cv = S u``, ``S = [[1, 0, 0], [0, 0, −1], [0, 1, 0]]``. The 11-parameter mapping
(*Projective Mapping*) is ``[f, h, 1]ᵀ ∝ P [xᵀ, 1]ᵀ``, ``P = mapping.matrix`` (3, 4),
``front_sign · (1 + cᵀx) > 0`` in front. Reference: R. Hartley, A. Zisserman (2004), *Multiple
View Geometry in Computer Vision*, 2nd ed., 6.2.4, doi:10.1017/CBO9780511811685.

Space resection (:func:`resect`) with a known lens (interior orientation K and distortion,
:class:`~rectify.lens.Lens`) estimates the exterior orientation only, the 6 parameters
``p = (x0, y0, z0, α, β, γ)`` (camera position ``a`` and the paper's angles)::

    observed = lens.distort(K [R_cv | −R_cv a] [xᵀ, 1]ᵀ),    R_cv = S C41(α, β, γ)

started by ``cv2.solvePnP`` (SQPnP) on the undistorted points, then Gauss–Newton with
Marquardt's damping as step control, analytic Jacobian, normal equations by Cholesky; the
steps turn ``C41`` about the camera's own axes (no gimbal lock looking straight down), the
result and its covariance are in the paper's angles (docs/ortho.md). References: D. W.
Marquardt (1963), doi:10.1137/0111030; G. Terzakis, M. Lourakis (2020), A consistently fast
and globally optimal solution to the perspective-n-point problem, ECCV,
doi:10.1007/978-3-030-58452-8_28 (SQPnP).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from rectify import projective, rotation
from rectify.camera import Camera, PixelFrame
from rectify.errors import DegenerateError, InputError
from rectify.lens import Lens
from rectify.projective import AdjustmentReport, ProjectiveMapping

__all__ = ["CameraEstimate", "recover_camera", "camera_mapping", "LineOfSight",
           "image_from_object", "vector3", "Resection", "resect", "RESECTION_PARAMETERS",
           "LOCKED_PARAMETERS"]

_CV_FROM_PAPER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def image_from_object(mapping: ProjectiveMapping) -> np.ndarray:
    """``front_sign · matrix`` (3, 4) of an 11-parameter mapping: third row positive in front."""
    if mapping.ndim != 3:
        raise InputError(
            "expected the 11-parameter mapping (3D object points), got the 8-parameter one; "
            "a plane-to-plane mapping knows no camera position"
        )
    return mapping.front_sign * mapping.matrix


def vector3(value: Any, name: str) -> np.ndarray:
    """Three finite numbers as a float64 array."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected 3 numbers, got {value!r}") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected 3 finite numbers, got {value!r}")
    return arr


@dataclass(frozen=True)
class LineOfSight:
    """Where the camera is: its centre ``C`` (``P [Cᵀ, 1]ᵀ = 0``), or for an affine mapping
    (parallel projection) the direction ``−(m1 × m2)`` (``= −fx fy r3``) to it at infinity."""

    centre: np.ndarray | None
    direction: np.ndarray | None

    @classmethod
    def of(cls, mapping: ProjectiveMapping) -> LineOfSight:
        P = image_from_object(mapping)
        M, p4 = P[:, :3], P[:, 3]
        if np.all(M[2] == 0.0):
            back = -np.cross(M[0], M[1])
            norm = float(np.linalg.norm(back))
            if norm == 0.0:
                raise DegenerateError("the 11-parameter mapping is singular: no line of sight")
            return cls(None, back / norm)
        try:
            return cls(np.linalg.solve(M, -p4), None)
        except np.linalg.LinAlgError:
            raise DegenerateError(
                "the left 3x3 block of the 11-parameter mapping is singular: the camera "
                "centre is not determined"
            ) from None

    def toward(self, X: np.ndarray) -> np.ndarray:
        """Vectors (N, 3) from points ``X`` toward the camera (unit ones when at infinity)."""
        if self.centre is not None:
            return self.centre[None, :] - X
        return np.broadcast_to(self.direction, X.shape)


@dataclass(frozen=True, eq=False)
class CameraEstimate:
    """The camera behind an 11-parameter mapping (:func:`recover_camera`): its centre
    ``position`` (read-only), the paper's angles of ``C41`` (radians; at gimbal lock β = 0),
    and ``K = [[fx, skew, cx], [0, fy, cy], [0, 0, 1]]``, ``principal_point = (cx, cy)``."""

    position: np.ndarray
    alpha: float
    beta: float
    gamma: float
    fx: float
    fy: float
    principal_point: tuple[float, float]
    skew: float

    def __post_init__(self) -> None:
        pos = vector3(self.position, "position").copy()
        pos.setflags(write=False)
        object.__setattr__(self, "position", pos)
        object.__setattr__(self, "principal_point",
                           tuple(float(v) for v in self.principal_point))

    @property
    def focal_px(self) -> float:
        """Focal length of square pixels, ``√(fx fy)``."""
        return math.sqrt(self.fx * self.fy)

    @property
    def aspect(self) -> float:
        return self.fy / self.fx

    @property
    def rotation(self) -> np.ndarray:
        """``C41`` (3, 3): rows are the camera axes u (right), v (forward), w (up)."""
        return rotation.camera_matrix(self.alpha, self.beta, self.gamma)

    @property
    def optical_axis(self) -> np.ndarray:
        """Row v of ``C41``: ``(−cos α sin γ, cos α cos γ, sin α)``."""
        return self.rotation[1]

    @property
    def intrinsic(self) -> np.ndarray:
        cx, cy = self.principal_point
        return np.array([[self.fx, self.skew, cx], [0.0, self.fy, cy], [0.0, 0.0, 1.0]])

    @property
    def rotation_cv(self) -> np.ndarray:
        """``R_cv = S C41`` (rows: OpenCV's camera axes), for ``cv2.projectPoints``."""
        return _CV_FROM_PAPER @ self.rotation

    def to_dict(self) -> dict[str, Any]:
        angles = {"alpha": self.alpha, "beta": self.beta, "gamma": self.gamma}
        return {
            "position": self.position.tolist(), **angles,
            **{f"{k}_deg": math.degrees(v) for k, v in angles.items()},
            "focal_px": self.focal_px, "fx": self.fx, "fy": self.fy, "aspect": self.aspect,
            "principal_point": list(self.principal_point), "skew": self.skew,
            "optical_axis": self.optical_axis.tolist(), "rotation": self.rotation.tolist(),
        }


def _rq(M: np.ndarray) -> tuple[np.ndarray, float, float, float, float, float]:
    """RQ of ``M = λ K R_cv`` by Gram-Schmidt from the last row, ``(R_cv, fx, fy, cx, cy, s)``:
    rows ``m1 = λ(fx r1 + s r2 + cx r3)``, ``m2 = λ(fy r2 + cy r3)``, ``m3 = λ r3``."""
    m1, m2, m3 = M
    lam = float(np.linalg.norm(m3))
    r3 = m3 / lam
    cy = float(m2 @ r3) / lam
    q2 = m2 / lam - cy * r3
    fy = float(np.linalg.norm(q2))
    if fy == 0.0:
        raise DegenerateError("the 11-parameter mapping is singular: rows 2 and 3 are parallel")
    r2 = q2 / fy
    cx, skew = float(m1 @ r3) / lam, float(m1 @ r2) / lam
    q1 = m1 / lam - skew * r2 - cx * r3
    fx = float(np.linalg.norm(q1))
    if fx == 0.0:
        raise DegenerateError("the 11-parameter mapping is singular: its rows are dependent")
    return np.vstack([q1 / fx, r2, r3]), fx, fy, cx, cy, skew


def recover_camera(mapping: ProjectiveMapping) -> CameraEstimate:
    """Decompose the 11-parameter mapping into the camera that took the photograph.

    ``P = front_sign · matrix = [M | p4]``, ``M = λ K R_cv``: ``a = −M⁻¹ p4``, ``K`` and
    ``R_cv`` by RQ (:func:`_rq`), ``C41 = Sᵀ R_cv = [r1; r3; −r2]`` (docs/ortho.md).
    """
    position = LineOfSight.of(mapping).centre
    if position is None:
        raise DegenerateError(
            "the mapping is affine (c = 0): a parallel projection has its camera at "
            "infinity, with no position or focal length"
        )
    (r1, r2, r3), fx, fy, cx, cy, skew = _rq(image_from_object(mapping)[:, :3])
    if float(r1 @ np.cross(r2, r3)) < 0.0:
        raise DegenerateError(
            "the 11-parameter mapping mirrors the image (det R = −1): no camera with positive "
            "focal lengths takes it; is the object frame left-handed (x east, y north, z up)?"
        )
    alpha, beta, gamma = _paper_angles(np.vstack([r1, r2, r3]))
    return CameraEstimate(position, alpha, beta, gamma, fx, fy, (cx, cy), skew)


def _paper_angles(rotation_cv: np.ndarray) -> tuple[float, float, float]:
    """``(α, β, γ)`` of ``C41 = Sᵀ R_cv = [r1; r3; −r2]`` (OpenCV's rows r1, r2, r3)."""
    gamma, alpha, beta = rotation.angles(rotation.CAMERA, _CV_FROM_PAPER.T @ rotation_cv)
    return alpha, beta, gamma


def camera_mapping(camera: Camera, *, parallel: bool = False,
                   frame: PixelFrame | None = None) -> ProjectiveMapping:
    """The 11 parameters of a camera: central or parallel projection as a mapping.

    The paper, *Orthogonal Projection*: ``u = C (x − a)``, ``r = d u / v``, ``t = d w / v``
    (central) or ``r = u``, ``t = w`` (parallel). With ``c_i`` the rows of ``C = C41``::

        central:  [d·r, d·t, v]ᵀ ∝ [[d c0ᵀ, −d c0·a], [d c2ᵀ, −d c2·a], [c1ᵀ, −c1·a]] [xᵀ, 1]ᵀ
        parallel: [[c0ᵀ, −c0·a], [c2ᵀ, −c2·a], [0ᵀ, 1]]

    Without ``frame`` it gives the viewplane ``(r, t)``, t up; with a
    :class:`~rectify.camera.PixelFrame` (``focal_px == camera.d`` for a central projection)
    image pixels. Its front is ``v > 0``.
    """
    C, a, d = camera.matrix, np.asarray(camera.position), camera.d
    if parallel:
        P = np.array([[*C[0], -C[0] @ a], [*C[2], -C[2] @ a], [0.0, 0.0, 0.0, 1.0]])
    else:
        P = np.array([[*(d * C[0]), -d * C[0] @ a], [*(d * C[2]), -d * C[2] @ a],
                      [*C[1], -C[1] @ a]])
        if frame is not None and not math.isclose(frame.focal_px, d, rel_tol=1e-12):
            raise InputError(
                f"the pixel frame's focal length {frame.focal_px:g} px differs from the "
                f"camera's viewplane distance d = {d:g}: give the camera d = focal_px"
            )
    if frame is not None:
        P = frame.inverse_matrix @ P
    return ProjectiveMapping.from_matrix(P)


# -- Space resection with a known lens --------------------------------------------------

#: The order of the 6 parameters in :func:`resect`'s covariance and Jacobian.
RESECTION_PARAMETERS = ("x0", "y0", "z0", "alpha", "beta", "gamma")
#: Near gimbal lock (``|cos α|`` below this, within 0.006° of looking straight up or down)
#: β and γ turn about nearly the same axis and their covariance is lost to rounding; the
#: report's covariance is then of small turns about the camera's own axes u, v, w
#: (:data:`LOCKED_PARAMETERS`).
_LOCK_COS = 1e-4
LOCKED_PARAMETERS = ("x0", "y0", "z0", "omega_u", "omega_v", "omega_w")
#: Convergence: the last step moves the camera by at most this fraction of the control
#: points' extent and turns it by at most this many radians.
RESECTION_TOL = 1e-10
_MAX_ITER = 100
_FLAT_TOL = 1e-9  # singular-value ratio of centred points below which they are collinear
_CROSS = np.array([  # [e_k]×, the cross-product matrices of the unit vectors
    [[0, 0, 0], [0, 0, -1], [0, 1, 0]],
    [[0, 0, 1], [0, 0, 0], [-1, 0, 0]],
    [[0, -1, 0], [1, 0, 0], [0, 0, 0]],
], dtype=float)


@dataclass(frozen=True, eq=False)
class Resection:
    """A camera's exterior orientation fitted with a known lens (:func:`resect`).

    ``position`` (3,) is the camera centre ``a`` in object units, ``alpha``, ``beta``,
    ``gamma`` the paper's angles of ``C41`` (radians), ``lens`` the interior orientation it
    was fitted with. ``mapping`` is ``K [R_cv | −R_cv a]`` as an 11-parameter
    :class:`~rectify.projective.ProjectiveMapping` (object → **ideal** pixels; the lens then
    distorts), its ``report`` the adjustment of the **observed** points, with
    ``n_params = 6`` and the covariance of :attr:`parameters`.
    """

    position: np.ndarray
    alpha: float
    beta: float
    gamma: float
    lens: Lens
    mapping: ProjectiveMapping
    iterations: int
    parameters: tuple[str, ...] = RESECTION_PARAMETERS

    def __post_init__(self) -> None:
        pos = vector3(self.position, "position").copy()
        pos.setflags(write=False)
        object.__setattr__(self, "position", pos)

    @property
    def rotation(self) -> np.ndarray:
        """``C41`` (3, 3): rows are the camera axes u (right), v (forward), w (up)."""
        return rotation.camera_matrix(self.alpha, self.beta, self.gamma)

    @property
    def camera(self) -> CameraEstimate:
        """The camera as :func:`recover_camera` gives it, with the lens's K (no skew)."""
        lens = self.lens
        return CameraEstimate(self.position, self.alpha, self.beta, self.gamma, lens.fx,
                              lens.fy, (lens.cx, lens.cy), 0.0)

    @property
    def report(self) -> AdjustmentReport:
        return self.mapping.report

    def to_dict(self) -> dict[str, Any]:
        return {"camera": self.camera.to_dict(), "parameters": list(self.parameters),
                "iterations": self.iterations}


class _Pose:
    """Points in a frame centred on the control points' centroid, the pose there, and the
    model ``observed = lens.distort(K [R_cv | −R_cv a] X)`` with its Jacobian."""

    def __init__(self, X: np.ndarray, lens: Lens):
        self.object_points = X
        self.centroid = X.mean(axis=0)
        self.X = X - self.centroid
        self.extent = float(np.sqrt((self.X**2).sum(axis=1).mean()))
        self.lens = lens

    def camera_points(self, p: np.ndarray) -> np.ndarray:
        """OpenCV camera coordinates ``R_cv (X − a)`` (N, 3): z is the depth."""
        R_cv = _CV_FROM_PAPER @ rotation.camera_matrix(*p[3:])
        return (self.X - p[:3]) @ R_cv.T

    def cost(self, p: np.ndarray, f: np.ndarray, sw: np.ndarray) -> float:
        """``Σ w ‖f − observed(p)‖²``, ``inf`` when a point is not in front of the camera."""
        c = self.camera_points(p)
        if not np.all(c[:, 2] > 0):
            return math.inf
        return float(sw @ ((f - self._pixels(c)).reshape(-1) ** 2))

    def _pixels(self, c: np.ndarray) -> np.ndarray:
        lens = self.lens
        return lens._model(c[:, :2] / c[:, 2:]) * (lens.fx, lens.fy) + (lens.cx, lens.cy)

    def observed(self, p: np.ndarray, jacobian: bool = False, turns: bool = False):
        """Modelled observed pixels (N, 2), with ``jacobian`` also ∂/∂p (N, 2, 6); with
        ``turns`` the last three columns are for turns about the camera's axes u, v, w
        (:func:`_turned`) instead of α, β, γ."""
        if not jacobian:
            return self._pixels(self.camera_points(p))
        lens, d = self.lens, self.X - p[:3]
        Y, X, Z = rotation.y(p[4]), rotation.x(p[3]), rotation.z(p[5])
        C = Y @ X @ Z
        c = d @ (_CV_FROM_PAPER @ C).T
        xy = c[:, :2] / c[:, 2:]
        xd, dist = lens._model(xy, jacobian=True)
        inv = 1.0 / c[:, 2]
        d_xy = np.zeros((len(c), 2, 3))  # ∂(x/z, y/z)/∂c
        d_xy[:, 0, 0] = d_xy[:, 1, 1] = inv
        d_xy[:, :, 2] = -xy * inv[:, None]
        # ∂C41/∂θ with ∂E(θ)/∂θ = −[e]× E(θ) for each elementary rotation E, or for turns
        # about the camera's axes u, v, w −[e_k]× C41
        if turns:
            d_rotation = [-_CROSS[k] @ C for k in range(3)]
        else:
            d_rotation = [Y @ -_CROSS[0] @ X @ Z, -_CROSS[1] @ C, Y @ X @ -_CROSS[2] @ Z]
        d_c = np.empty((len(c), 3, 6))  # ∂c/∂p
        d_c[:, :, :3] = -_CV_FROM_PAPER @ C
        for k, D in enumerate(d_rotation):
            d_c[:, :, 3 + k] = d @ (_CV_FROM_PAPER @ D).T
        focal = np.array([lens.fx, lens.fy])
        J = focal[None, :, None] * np.einsum("nab,nbc,ncd->nad", dist, d_xy, d_c)
        return xd * focal + (lens.cx, lens.cy), J

    def scaled_step(self, step: np.ndarray) -> float:
        """The step's size: camera move over the extent, or turn in radians."""
        return max(float(np.abs(step[:3]).max()) / self.extent, float(np.abs(step[3:]).max()))


def resect(object_points: Any, image_points: Any, lens: Lens, *,
           names: Sequence[str] | None = None, weights: Any = None) -> Resection:
    """Space resection: the camera position and the paper's angles from 4 or more control
    points photographed through a known ``lens``.

    Minimises ``Σ w ‖observed − lens.distort(K [R_cv | −R_cv a] X)‖²`` over
    ``p = (x0, y0, z0, α, β, γ)`` (module docstring), from ``cv2.solvePnP`` (SQPnP, else
    EPnP) on ``lens.undistort(image_points)``, by Gauss–Newton steps
    ``(JᵀWJ + λ diag(JᵀWJ)) δ = JᵀW v`` (λ lowered tenfold after a step that decreases the
    error, raised tenfold until one does) of the position and of turns about the camera's
    axes u, v, w, until the undamped step ``(JᵀWJ)⁻¹ JᵀW v`` moves the camera by at most
    :data:`RESECTION_TOL` of the points' RMS extent and turns it by at most that many
    radians. The report's covariance is of :attr:`Resection.parameters`: the paper's angles,
    or within 0.006° of looking straight up or down the turns (:data:`LOCKED_PARAMETERS`).

    Parameters
    ----------
    object_points : array_like, (N, 3)
        Object coordinates, N >= 4, not collinear.
    image_points : array_like, (N, 2)
        Observed (distorted) ``(col, row)`` in the lens's image.
    lens : Lens
        The interior orientation (scaled to the image, :meth:`Lens.scaled_to`).
    names, weights
        As for :meth:`ProjectiveMapping.fit`.

    Raises
    ------
    InputError
        Bad shapes, values, names or weights; duplicate object points.
    DegenerateError
        Fewer than 4 points, collinear object or image points, points behind the camera,
        solvePnP failing, a singular adjustment or no convergence.
    """
    X, f, w, labels = _resection_input(object_points, image_points, lens, names, weights)
    pose = _Pose(X, lens)
    p = _start(pose, f, labels)
    p, iterations = _adjust(pose, p, f, w)
    _check_in_front(pose, p, labels, "the adjusted camera")
    return _result(pose, p, f, w, names, iterations)


def _resection_input(object_points, image_points, lens, names, weights):
    """Points (N, 3), (N, 2), weights (N, 2) and labels, checked."""
    if not isinstance(lens, Lens):
        raise InputError(f"lens: expected a rectify.lens.Lens, got {type(lens).__name__}")
    X = projective._as_points(object_points, "object", (3,))
    f = projective._as_points(image_points, "image", (2,))
    if len(f) != len(X):
        raise InputError(f"got {len(X)} object points but {len(f)} image points")
    if names is not None:
        names = tuple(str(s) for s in names)
        if len(names) != len(X):
            raise InputError(f"got {len(names)} names for {len(X)} points")
    labels = projective._Labels(names)
    w = projective._weights(weights, len(X), labels)
    projective._check_finite(X, "object", labels)
    projective._check_finite(f, "image", labels)
    if len(X) < 4:
        raise DegenerateError(f"space resection needs at least 4 control points with 3D object "
                              f"coordinates, got {len(X)}")
    projective._check_duplicates(X, "object", labels)
    return X, f, w, labels


def _check_spread(points: np.ndarray, what: str, labels) -> None:
    centred = points - points.mean(axis=0)
    s = np.linalg.svd(centred, compute_uv=False)
    if not s[1] > _FLAT_TOL * s[0]:
        raise DegenerateError(f"the {what} points are all collinear "
                              f"({labels(range(len(points)))}): space resection needs points "
                              "spread over a plane or a volume")


def _start(pose: _Pose, f: np.ndarray, labels) -> np.ndarray:
    """``p`` from ``cv2.solvePnP`` (SQPnP, else EPnP) on the undistorted image points."""
    _check_spread(pose.X, "object", labels)
    ideal = pose.lens.undistort(f) if pose.lens.distortion.any() else f
    _check_spread(ideal, "image", labels)
    K = pose.lens.camera_matrix
    for flag in (cv2.SOLVEPNP_SQPNP, cv2.SOLVEPNP_EPNP):
        try:
            ok, rvec, tvec = cv2.solvePnP(pose.X, ideal, K, None, flags=flag)
        except cv2.error:
            continue
        if ok and np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec)):
            R_cv = cv2.Rodrigues(rvec)[0]
            p = np.array([*(-R_cv.T @ tvec.ravel()), *_paper_angles(R_cv)])
            _check_in_front(pose, p, labels, "the camera that fits best")
            return p
    raise DegenerateError(f"cv2.solvePnP finds no camera pose for {labels(range(len(f)))}: "
                          "the points do not determine the camera")


def _check_in_front(pose: _Pose, p: np.ndarray, labels, which: str) -> None:
    behind = np.flatnonzero(~(pose.camera_points(p)[:, 2] > 0))
    if behind.size:
        raise DegenerateError(f"{labels(behind)} {projective._lie(behind)} behind {which} "
                              f"(at {(p[:3] + pose.centroid).tolist()}): is a point's object "
                              "or image position wrong?")


def _adjust(pose: _Pose, p: np.ndarray, f: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, int]:
    """Gauss–Newton with Marquardt's damping from ``p``, in steps of the position and turns
    about the camera's axes (:func:`_turned`: no gimbal lock); the solution and its number
    of iterations. Converged when the undamped step is within :data:`RESECTION_TOL`."""
    sw = w.reshape(-1)
    current, lam = pose.cost(p, f, sw), 1e-6
    for iteration in range(1, _MAX_ITER + 1):
        fitted, J = pose.observed(p, jacobian=True, turns=True)
        J = J.reshape(-1, 6)
        JtW = J.T * sw
        A, g = JtW @ J, JtW @ (f - fitted).reshape(-1)
        try:
            newton = projective._Cholesky(A).solve(g)
        except projective._SingularError as exc:
            raise DegenerateError(f"the normal equations of the space resection are singular "
                                  f"(pivot {exc.index}): the points do not determine the "
                                  "camera") from None
        if pose.scaled_step(newton) <= RESECTION_TOL:
            trial = _turned(p, newton)
            return (trial if pose.cost(trial, f, sw) <= current else p), iteration
        while lam < 1e16:
            trial = _turned(p, projective._Cholesky(A + lam * np.diag(np.diag(A))).solve(g))
            new = pose.cost(trial, f, sw)
            if new <= current:
                p, current, lam = trial, new, max(lam / 10.0, 1e-15)
                break
            lam *= 10.0
        else:  # no step lowers the error: at its minimum to rounding
            return p, iteration
    raise DegenerateError(f"space resection does not converge in {_MAX_ITER} iterations (last "
                          f"step {pose.scaled_step(newton):.3g}, tolerance {RESECTION_TOL:g}): "
                          "the points hardly determine the camera")


def _turned(p: np.ndarray, step: np.ndarray) -> np.ndarray:
    """``p`` moved by ``step[:3]`` and turned by ``step[3:]`` about the camera's axes u, v, w
    (``C41 ← Z(ω_w) Y(ω_v) X(ω_u) C41``), as the paper's angles again."""
    turn = rotation.z(step[5]) @ rotation.y(step[4]) @ rotation.x(step[3])
    gamma, alpha, beta = rotation.angles(rotation.CAMERA, turn @ rotation.camera_matrix(*p[3:]))
    return np.array([*(p[:3] + step[:3]), alpha, beta, gamma])


def _result(pose: _Pose, p: np.ndarray, f: np.ndarray, w: np.ndarray, names,
            iterations: int) -> Resection:
    """The :class:`Resection` of the adjusted ``p``, its report from the Jacobian there."""
    locked = abs(math.cos(p[3])) < _LOCK_COS
    fitted, J = pose.observed(p, jacobian=True, turns=locked)
    report = projective.report_from_jacobian(pose.object_points, f, fitted, J,
                                             names=names, weights=w)
    a = p[:3] + pose.centroid
    R_cv = _CV_FROM_PAPER @ rotation.camera_matrix(*p[3:])
    P = pose.lens.camera_matrix @ np.column_stack([R_cv, -R_cv @ a])
    mapping = dataclasses.replace(ProjectiveMapping.from_matrix(P), report=report)
    return Resection(a, float(p[3]), float(p[4]), float(p[5]), pose.lens, mapping, iterations,
                     LOCKED_PARAMETERS if locked else RESECTION_PARAMETERS)
