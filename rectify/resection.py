"""The camera behind an 11-parameter mapping, and the mapping of a camera.

Object frame x east, y north, z up; image ``(col, row)``, y down, pixel centres at integers.
The paper's camera (section *Camera Angles*): ``u = C41 (x − a)``, ``C41 = Y(β) X(α) Z(γ)``
(passive, :mod:`rectify.rotation`), axes u right, v forward, w up; OpenCV's camera axes are
``x_cv = S u``, ``S = [[1, 0, 0], [0, 0, −1], [0, 1, 0]]``. The 11-parameter mapping
(*Projective Mapping*) is ``[f, h, 1]ᵀ ∝ P [xᵀ, 1]ᵀ``, ``P = mapping.matrix`` (3, 4),
``front_sign · (1 + cᵀx) > 0`` in front. Reference: R. Hartley, A. Zisserman (2004), *Multiple
View Geometry in Computer Vision*, 2nd ed., 6.2.4, doi:10.1017/CBO9780511811685.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from rectify import rotation
from rectify.camera import Camera, PixelFrame
from rectify.errors import DegenerateError, InputError
from rectify.projective import ProjectiveMapping

__all__ = ["CameraEstimate", "recover_camera", "camera_mapping", "LineOfSight",
           "image_from_object", "vector3"]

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
    gamma, alpha, beta = rotation.angles(rotation.CAMERA, np.vstack([r1, r3, -r2]))
    return CameraEstimate(position, alpha, beta, gamma, fx, fy, (cx, cy), skew)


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
