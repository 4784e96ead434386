"""The 11-parameter mapping put to work: rectification onto any plane of a 3D scene,
orthophotos over a terrain model, the camera behind the mapping, and the seed's drawings
of a cube.

Conventions
-----------
- Vectors are column vectors; a matrix applies on the left; frames are right-handed.
- **Object frame**: x right or east, y up or north, z up, in metres or map units.
- **Image**: ``(col, row)``, x right, y **down**, pixel centres at integer coordinates,
  origin at the centre of the top-left pixel (OpenCV, scikit-image).
- Rotations are passive coordinate transformations, ``x2 = R21 @ x1``
  (:mod:`rectify.rotation`). The seed's camera (section *Camera Angles*): ``u = C41 (x − a)``
  for a camera at ``a``, ``C41 = Y(β) X(α) Z(γ)``, camera axes u right, v forward along the
  optical axis, w up.
- The **11-parameter mapping** runs object → image (seed, *Projective Mapping*):
  ``[f, h, 1]ᵀ ∝ P [xᵀ, 1]ᵀ`` with ``P = mapping.matrix`` of shape (3, 4) and
  ``P[2, 3] = 1``; ``front_sign · (1 + cᵀx) > 0`` in front of the camera.
- A **plane** has an origin ``o`` and orthonormal axes ``e_u``, ``e_v``; its points are
  ``X(u, v) = o + u e_u + v e_v``. Its front is the side of the normal
  ``n = e_u × e_v``: seen from the front, u runs to the right and v up. The output raster
  of a plane rectification is an :class:`~rectify.warp.OutputGrid` in plane coordinates,
  **output x = u, output y = v** (row 0 at the top, at the largest v). The presets:

  ============  ==========  ==========  ==================================================
  plane         (u, v)      normal      seen from
  ============  ==========  ==========  ==================================================
  ``y=C``       (x, z)      (0, −1, 0)  the south (−y): a façade facing south
  ``x=C``       (y, z)      (1, 0, 0)   the east (+x): a façade facing east
  ``z=C``       (x, y)      (0, 0, 1)   above: the ground, (u, v) are map coordinates
  ============  ==========  ==========  ==================================================

  and a general plane through three points ``p0`` (origin), ``p1`` (on the +u axis) and
  ``p2`` (on the +v side of it).
- An **orthophoto** is an :class:`~rectify.warp.OutputGrid` in the object's (x, y), north
  up; every output pixel centre ``(x, y)`` is lifted to the terrain ``z = Z(x, y)`` of a
  DEM and mapped into the image through the 11 parameters.

What is here
------------
- :class:`Plane`, :func:`plane_homography`, :func:`check_plane_view`,
  :func:`plan_plane_grid`, :func:`rectify_plane` (``rectify ortho --plane``): the plane's
  parametrisation composed with the 11-parameter mapping is a 3x3 homography, warped by the
  project's one tiled warp, :func:`rectify.pipeline.warp_file`.
- :class:`Dem`, :func:`orthorectify_array`, :func:`orthorectify` (``rectify ortho --dem``):
  per-pixel image coordinates through the 11 parameters, ``cv2.remap`` on fixed-point maps
  in tiles, terrain occlusion by the angle-based radial sweep: a visibility test along
  each line of sight, shared by all points on its ground track.
- :func:`recover_camera` and :class:`CameraEstimate`: position, the seed's camera angles,
  focal length, principal point and skew from the 11 parameters.
- :func:`camera_mapping`, :func:`isometric`, :func:`oblique`, :func:`cabinet`,
  :func:`cavalier`, :func:`in_viewport`: the seed's first application of the mapping,
  "map cube to image (drawing perspective, parallel, isometric, cabinet)".

References
----------
- G. Hoffmann, *Euler Angles and Projections*, sections *Camera Angles*, *Orthogonal
  Projection* and *Projective Mapping* (the seed).
- R. Hartley, A. Zisserman (2004), *Multiple View Geometry in Computer Vision*, 2nd ed.,
  section 6.2.4 (decomposition of the camera matrix), doi:10.1017/CBO9780511811685.
- A. F. Habib, E.-M. Kim, C.-J. Kim (2007), New methodologies for true orthophoto
  generation. Photogrammetric Engineering & Remote Sensing 73(1), 25-36,
  doi:10.14358/PERS.73.1.25 (occlusion detection in true orthophotos: z-buffer,
  height-based ray tracing, the angle-based radial sweep).
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from rectify import raster, rotation
from rectify.camera import Camera, PixelFrame
from rectify.errors import DegenerateError, FileFormatError, InputError
from rectify.projective import ProjectiveMapping
from rectify.raster import unpremultiply
from rectify.warp import (
    INTERPOLATIONS,
    OutputGrid,
    image_border,
    image_extent,
    local_scale,
    parse_background,
    prepare_source,
    translation,
)

__all__ = [
    "CameraEstimate",
    "recover_camera",
    "camera_mapping",
    "isometric",
    "oblique",
    "cabinet",
    "cavalier",
    "in_viewport",
    "Plane",
    "parse_plane_spec",
    "plane_homography",
    "check_plane_view",
    "plan_plane_grid",
    "Dem",
    "OrthoStats",
    "orthorectify_array",
    "plan_dem_grid",
    "EDGE_ON_SINE",
    "NEAR_PLANE",
    "DEFAULT_ORTHO_TILE",
]

EDGE_ON_SINE = 0.01
"""A plane is seen edge-on when the line of sight meets it at an angle whose sine is below
this (0.57°): the rectification would stretch the image more than 100 times."""

NEAR_PLANE = 0.02
"""Control points within this fraction of the points' extent (the diagonal of their box) of
a plane count as lying on it, for the default extent of a plane rectification."""

DEFAULT_ORTHO_TILE = 512
"""Output tile edge of the orthophoto remap, in pixels: a tile's coordinates and maps take
about 120 bytes per output pixel, 200 with the visibility test (30 and 50 MB for a
512 x 512 tile)."""

_SHRT_MAX = 32767
"""OpenCV's ``remap`` asserts image and map sizes below ``SHRT_MAX`` (opencv/opencv#26860)
and its fixed-point maps hold 16-bit integer coordinates."""

_REMAP_MARGIN = 5
"""Source pixels kept around a tile's footprint, and how far beyond the image edge a point
is still sampled: more than the largest kernel radius (Lanczos-4)."""

_HORIZON_SAMPLES = 8_000_000
"""Most samples of the polar grid of the occlusion sweep (:class:`_Horizon`), 64 MB."""

_OUTSIDE = -1.0e4
"""Map coordinate given to output pixels that are not to be sampled: far outside any crop,
within the 16-bit range of fixed-point maps, so ``remap`` returns the border value."""

# x_cv = S u: OpenCV's camera axes (x right, y down, z forward) in the seed's camera frame
# (u right, v forward, w up): x_cv = u, y_cv = -w, z_cv = v.
_CV_FROM_SEED = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


# --------------------------------------------------------------------------- helpers


def _require_3d(mapping: ProjectiveMapping) -> np.ndarray:
    if not isinstance(mapping, ProjectiveMapping):
        raise InputError(f"expected a ProjectiveMapping, got {type(mapping).__name__}")
    if mapping.ndim != 3:
        raise InputError(
            "expected the 11-parameter mapping (3D object points), got the 8-parameter one; "
            "a plane-to-plane mapping knows no camera position"
        )
    return mapping.front_sign * mapping.matrix


def _vector3(value: Any, name: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected 3 numbers, got {value!r}") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected 3 finite numbers, got {value!r}")
    return arr


def _points3(value: Any, name: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected (N, 3) numbers, got {value!r}") from None
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"{name}: expected (N, 3) object points, got shape {arr.shape}")
    return arr


@dataclass(frozen=True)
class _LineOfSight:
    """Where the camera of an 11-parameter mapping is, seen from an object point.

    A finite camera has its centre ``C``, the right null vector of ``P``; an affine
    mapping (``c = 0``, a parallel projection) has its camera at infinity, in the direction
    ``−(m1 × m2)``: for ``P = [[fx r1 + s r2, ·], [fy r2, ·], [0, 0, 0, 1]]`` with camera
    rows ``r1`` (right), ``r2`` (down), ``r3 = r1 × r2`` (forward), ``m1 × m2 = fx fy r3``.
    """

    centre: np.ndarray | None
    direction: np.ndarray | None

    @classmethod
    def of(cls, mapping: ProjectiveMapping) -> _LineOfSight:
        P = _require_3d(mapping)
        M, p4 = P[:, :3], P[:, 3]
        if np.all(M[2] == 0.0):
            back = -np.cross(M[0], M[1])
            norm = float(np.linalg.norm(back))
            if norm == 0.0:
                raise DegenerateError("the 11-parameter mapping is singular: no line of sight")
            return cls(None, back / norm)
        try:
            centre = np.linalg.solve(M, -p4)
        except np.linalg.LinAlgError:
            raise DegenerateError(
                "the left 3x3 block of the 11-parameter mapping is singular: the camera "
                "centre is not determined"
            ) from None
        return cls(centre, None)

    def toward(self, X: np.ndarray) -> np.ndarray:
        """Vectors (N, 3) from object points ``X`` toward the camera (to its centre when
        finite, unit vectors when at infinity)."""
        if self.centre is not None:
            return self.centre[None, :] - X
        return np.broadcast_to(self.direction, X.shape)


# --------------------------------------------------------------------------- camera recovery


@dataclass(frozen=True, eq=False)
class CameraEstimate:
    """The camera behind an 11-parameter mapping (see :func:`recover_camera`).

    Parameters
    ----------
    position : (3,) ndarray
        Centre of projection ``a`` in object coordinates (read-only).
    alpha, beta, gamma : float
        The seed's camera angles of ``C41 = Y(β) X(α) Z(γ)``, radians: elevation α
        (positive looking up), roll β, azimuth γ (counter-clockwise from north seen from
        above). At gimbal lock (looking straight up or down) β is 0 and γ carries the turn,
        as in :func:`rectify.rotation.angles`; :meth:`rectify.camera.Camera.look_at`
        chooses the other way (γ = 0, the roll carrying the turn), so a nadir camera made
        by it comes back with other angles but the same matrix C41.
    fx, fy : float
        Focal lengths in pixels along the image columns and rows, > 0.
    principal_point : (float, float)
        ``(cx, cy)``, image ``(col, row)`` of the optical axis.
    skew : float
        ``s`` of ``K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]``; 0 for a real camera.
    """

    position: np.ndarray
    alpha: float
    beta: float
    gamma: float
    fx: float
    fy: float
    principal_point: tuple[float, float]
    skew: float

    def __post_init__(self) -> None:
        pos = _vector3(self.position, "position").copy()
        pos.setflags(write=False)
        object.__setattr__(self, "position", pos)
        pp = tuple(float(v) for v in self.principal_point)
        object.__setattr__(self, "principal_point", pp)

    @property
    def focal_px(self) -> float:
        """Focal length of square pixels, ``√(fx fy)``."""
        return math.sqrt(self.fx * self.fy)

    @property
    def aspect(self) -> float:
        """Pixel aspect ``fy / fx``: 1 for square pixels."""
        return self.fy / self.fx

    @property
    def rotation(self) -> np.ndarray:
        """``C41`` (3, 3): its rows are the camera axes u (right), v (forward), w (up)."""
        return rotation.camera_matrix(self.alpha, self.beta, self.gamma)

    @property
    def optical_axis(self) -> np.ndarray:
        """The direction of view, row 2 of ``C41``: ``(−cos α sin γ, cos α cos γ, sin α)``."""
        return self.rotation[1]

    @property
    def intrinsic(self) -> np.ndarray:
        """``K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` for OpenCV's camera axes."""
        cx, cy = self.principal_point
        return np.array([[self.fx, self.skew, cx], [0.0, self.fy, cy], [0.0, 0.0, 1.0]])

    @property
    def rotation_cv(self) -> np.ndarray:
        """``R_cv = S C41``: OpenCV's camera axes x right, y down, z forward, in object
        coordinates (rows), for ``cv2.projectPoints`` with ``rvec = Rodrigues(R_cv)``."""
        return _CV_FROM_SEED @ self.rotation

    @property
    def projection(self) -> np.ndarray:
        """``K R_cv [I | −a]`` (3, 4): its third row gives the depth ``r3ᵀ(x − a)``;
        ``ProjectiveMapping.from_matrix`` turns it into the seed's form."""
        return self.intrinsic @ self.rotation_cv @ np.hstack([np.eye(3), -self.position[:, None]])

    def camera(self) -> Camera:
        """The seed's :class:`~rectify.camera.Camera` at ``position`` with these angles and
        ``d = focal_px``, whose viewplane is measured in pixels (:class:`PixelFrame`)."""
        return Camera(tuple(self.position), self.alpha, self.beta, self.gamma, self.focal_px)

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON.

        Keys: ``position`` [x, y, z]; ``alpha``, ``beta``, ``gamma`` (radians) and
        ``alpha_deg``, ``beta_deg``, ``gamma_deg``; ``focal_px``, ``fx``, ``fy``, ``aspect``,
        ``principal_point`` [cx, cy], ``skew``; ``optical_axis`` [x, y, z]; ``rotation``
        (C41, rows u, v, w).
        """
        return {
            "position": self.position.tolist(),
            "alpha": self.alpha,
            "beta": self.beta,
            "gamma": self.gamma,
            "alpha_deg": math.degrees(self.alpha),
            "beta_deg": math.degrees(self.beta),
            "gamma_deg": math.degrees(self.gamma),
            "focal_px": self.focal_px,
            "fx": self.fx,
            "fy": self.fy,
            "aspect": self.aspect,
            "principal_point": list(self.principal_point),
            "skew": self.skew,
            "optical_axis": self.optical_axis.tolist(),
            "rotation": self.rotation.tolist(),
        }


def recover_camera(mapping: ProjectiveMapping) -> CameraEstimate:
    """Decompose the 11-parameter mapping into the camera that took the photograph.

    The mapping is a camera matrix up to scale (seed, *Projective Mapping*; Hartley and
    Zisserman 2004, section 6.2.4). Sign and notation::

        P = front_sign · matrix = [M | p4],    M = λ K R_cv  with λ > 0

    (``front_sign`` makes the third row positive in front of the camera, where the depth
    ``r3ᵀ(x − a)`` is positive).

    **Position**: the centre of projection ``a`` is the right null vector of ``P``,
    ``P [aᵀ, 1]ᵀ = 0``, so ``a = −M⁻¹ p4``.

    **K and R** by an RQ decomposition of ``M`` with positive focal lengths, written out as
    Gram-Schmidt from the last row. With ``K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` and
    ``R_cv`` of rows ``r1, r2, r3`` the rows of ``M`` are ``m1 = λ(fx r1 + s r2 + cx r3)``,
    ``m2 = λ(fy r2 + cy r3)``, ``m3 = λ r3``, so::

        λ  = ‖m3‖,             r3 = m3 / λ
        cy = m2·r3 / λ,        fy = ‖m2/λ − cy r3‖,           r2 = (m2/λ − cy r3) / fy
        cx = m1·r3 / λ,        s  = m1·r2 / λ
        fx = ‖m1/λ − s r2 − cx r3‖,                            r1 = (m1/λ − s r2 − cx r3) / fx

    ``det R_cv = r1·(r2 × r3)`` is +1 for a camera; −1 means a mirrored image (or a
    left-handed object frame), which no camera with positive focal lengths takes.

    **The seed's angles.** ``R_cv`` holds OpenCV's camera axes (x right, y down, z forward)
    as rows in object coordinates; the seed's camera frame has u right, v forward, w up
    (section *Camera Angles*: the optical axis is y). Both are right-handed and::

        x_cv = u,   y_cv = −w,   z_cv = v       x_cv = S u,   S = [[1, 0, 0],
                                                                   [0, 0, −1],
                                                                   [0, 1, 0]]
        K R_cv [I | −a] = K S C41 [I | −a],    R_cv = S C41,    C41 = Sᵀ R_cv = [r1; r3; −r2]

    and ``(γ, α, β) = rotation.angles("zxy", C41)``. In pixels,
    ``col = fx u/v − s w/v + cx`` and ``row = cy − fy w/v``: with ``fx = fy = d`` and
    ``s = 0`` this is the seed's ``r = d u / v``, ``t = d w / v`` in a
    :class:`~rectify.camera.PixelFrame` (``col = cx + r``, ``row = cy − t``).

    Parameters
    ----------
    mapping : ProjectiveMapping
        The 11-parameter mapping (object points (N, 3)).

    Returns
    -------
    CameraEstimate

    Raises
    ------
    InputError
        An 8-parameter mapping.
    DegenerateError
        An affine mapping (``c = 0``: a parallel projection, the camera at infinity), a
        singular one, or one that mirrors the image.
    """
    P = _require_3d(mapping)
    M, p4 = P[:, :3], P[:, 3]
    m1, m2, m3 = M
    lam = float(np.linalg.norm(m3))
    if lam == 0.0:
        raise DegenerateError(
            "the mapping is affine (c = 0): a parallel projection has its camera at "
            "infinity, with no position or focal length"
        )
    try:
        position = np.linalg.solve(M, -p4)
    except np.linalg.LinAlgError:
        raise DegenerateError(
            "the left 3x3 block of the 11-parameter mapping is singular: no camera centre"
        ) from None
    r3 = m3 / lam
    cy = float(m2 @ r3) / lam
    q2 = m2 / lam - cy * r3
    fy = float(np.linalg.norm(q2))
    if fy == 0.0:
        raise DegenerateError("the 11-parameter mapping is singular: rows 2 and 3 are parallel")
    r2 = q2 / fy
    cx = float(m1 @ r3) / lam
    skew = float(m1 @ r2) / lam
    q1 = m1 / lam - skew * r2 - cx * r3
    fx = float(np.linalg.norm(q1))
    if fx == 0.0:
        raise DegenerateError("the 11-parameter mapping is singular: its rows are dependent")
    r1 = q1 / fx
    if float(r1 @ np.cross(r2, r3)) < 0.0:
        raise DegenerateError(
            "the 11-parameter mapping mirrors the image (det R = −1): no camera with positive "
            "focal lengths takes it; is the object frame left-handed (x east, y north, z up)?"
        )
    C41 = np.vstack([r1, r3, -r2])
    gamma, alpha, beta = rotation.angles(rotation.CAMERA, C41)
    return CameraEstimate(position, alpha, beta, gamma, fx, fy, (cx, cy), skew)


# --------------------------------------------------------------------------- drawings


def camera_mapping(
    camera: Camera, *, parallel: bool = False, frame: PixelFrame | None = None
) -> ProjectiveMapping:
    """The 11 parameters of a seed camera: central or parallel projection as a mapping.

    Seed, *Orthogonal Projection*: ``u = C (x − a)``, ``r = d u / v``, ``t = d w / v``
    (central), ``r = u``, ``t = w`` (parallel). With ``c_i`` the rows of ``C = C41`` the
    central projection is, homogeneously, ::

        [d·r, d·t, v]ᵀ ∝ [[d c0ᵀ, −d c0·a],
                          [d c2ᵀ, −d c2·a],
                          [  c1ᵀ,   −c1·a]] [xᵀ, 1]ᵀ

    scaled so that its last element is 1 (seed form, *Projective Mapping*), and the parallel
    projection is the affine ``[[c0ᵀ, −c0·a], [c2ᵀ, −c2·a], [0ᵀ, 1]]``. With a
    :class:`~rectify.camera.PixelFrame` the viewplane goes on to image pixels,
    ``[col, row, 1]ᵀ = frame.inverse_matrix [r, t, 1]ᵀ`` (``col = cx + r``,
    ``row = cy − t``).

    Parameters
    ----------
    camera : Camera
        Position ``a``, angles α, β, γ and viewplane distance ``d``.
    parallel : bool
        Parallel projection along the optical axis instead of central projection.
    frame : PixelFrame, optional
        Map to image pixels of this frame; its ``focal_px`` must equal ``camera.d`` for a
        central projection (the viewplane is then measured in pixels). Without a frame the
        mapping gives viewplane coordinates ``(r, t)``, **t up**, the drawing plane of
        :func:`in_viewport`.

    Returns
    -------
    ProjectiveMapping
        11 parameters; its front is the side ``v > 0`` (in front of the camera).

    Raises
    ------
    InputError
        ``frame.focal_px`` differs from ``camera.d`` for a central projection.
    DegenerateError
        Central projection with the object origin on the camera's plane ``v = 0``: the
        seed's form ``1 + cᵀx`` does not exist (shift the object coordinates).
    """
    if not isinstance(camera, Camera):
        raise InputError(f"expected a Camera, got {type(camera).__name__}")
    C = camera.matrix
    a = np.asarray(camera.position)
    d = camera.d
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


def isometric() -> ProjectiveMapping:
    """The isometric drawing: a parallel projection along a body diagonal of the axes.

    The camera looks from the south-west and above, toward north-east and down, at azimuth
    γ = −45° and elevation α = −atan(1/√2) = −35.26° (roll 0), so that the three axes are
    foreshortened equally, by √(2/3). From D41 (seed, *Camera Angles*),
    ``c0 = (1, −1, 0)/√2``, ``c2 = (1, 1, 2)/√6``, and on the drawing plane (r right,
    t up)::

        x axis → (1/√2, 1/√6): to the right, rising 30°
        y axis → (−1/√2, 1/√6): to the left, rising 30°
        z axis → (0, √(2/3)):   straight up

    the classic isometric picture, edges at 120° to each other around the near corner.
    The visible faces of the unit cube are ``x = 0``, ``y = 0`` and ``z = 1``.
    """
    cam = Camera((0.0, 0.0, 0.0), -math.atan(1.0 / math.sqrt(2.0)), 0.0, -math.pi / 4, 1.0)
    return camera_mapping(cam, parallel=True)


def oblique(angle: float, depth: float) -> ProjectiveMapping:
    """An oblique parallel drawing: the front plane ``y = const`` in true shape, the
    receding y axis drawn at ``angle`` to the r axis and shortened by ``depth``::

        r = x + depth cos(angle) y,    t = z + depth sin(angle) y

    The seed's 11 parameters with ``c = 0`` (an affine mapping): ``a = (1, k cos φ, 0)``,
    ``b = (0, k sin φ, 1)``, ``a0 = b0 = 0``. No camera of the seed gives it, since the
    projection rays are not orthogonal to the drawing plane: it is the seed's "general
    algorithm without any fictitious camera".

    Parameters
    ----------
    angle : float
        Direction of the receding axis on the drawing plane, radians, counter-clockwise
        from r (t up).
    depth : float
        Scale of the receding axis, > 0: 1/2 for cabinet, 1 for cavalier drawings.
    """
    angle, depth = float(angle), float(depth)
    if not (math.isfinite(angle) and math.isfinite(depth) and depth > 0):
        raise InputError(f"oblique: expected a finite angle and depth > 0, got {angle}, {depth}")
    k_c, k_s = depth * math.cos(angle), depth * math.sin(angle)
    return ProjectiveMapping.from_matrix(
        [[1.0, k_c, 0.0, 0.0], [0.0, k_s, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
    )


def cabinet(angle: float = math.pi / 4) -> ProjectiveMapping:
    """The cabinet drawing: :func:`oblique` with the receding axis at half length."""
    return oblique(angle, 0.5)


def cavalier(angle: float = math.pi / 4) -> ProjectiveMapping:
    """The cavalier drawing: :func:`oblique` with the receding axis at full length."""
    return oblique(angle, 1.0)


def in_viewport(
    mapping: ProjectiveMapping, window: Sequence[float], size: tuple[int, int]
) -> ProjectiveMapping:
    """Put a frame on the drawing plane and show it in an image (the seed's workstation
    transformation, section *Orthogonal Projection*).

    The window ``(rmin, tmin, rmax, tmax)`` of the drawing plane (t up) is scaled uniformly
    by ``k`` to fit a ``width x height`` image and centred in it; pixel centres are at
    integers with y down::

        col = (width − 1)/2 + k (r − r_c),    row = (height − 1)/2 − k (t − t_c)

    with ``(r_c, t_c)`` the window's centre and ``k = min(width / (rmax − rmin),
    height / (tmax − tmin))``. The composed mapping keeps the front of ``mapping``.
    """
    try:
        rmin, tmin, rmax, tmax = (float(v) for v in window)
    except (TypeError, ValueError):
        raise InputError(f"window: expected RMIN,TMIN,RMAX,TMAX, got {window!r}") from None
    width, height = (int(v) for v in size)
    if not (rmax > rmin and tmax > tmin and width > 0 and height > 0):
        raise InputError(f"window {window!r} or size {size!r} is empty")
    k = min(width / (rmax - rmin), height / (tmax - tmin))
    rc, tc = (rmin + rmax) / 2, (tmin + tmax) / 2
    W = np.array([[k, 0.0, (width - 1) / 2 - k * rc],
                  [0.0, -k, (height - 1) / 2 + k * tc],
                  [0.0, 0.0, 1.0]])
    return ProjectiveMapping.from_matrix(mapping.front_sign * (W @ mapping.matrix))


# --------------------------------------------------------------------------- planes

_AXIS_PLANES = {
    # axis: (u axis, v axis); normal = u × v
    "x": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "y": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "z": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
}
_AXIS_SPEC = re.compile(r"^\s*([xyz])\s*=\s*(\S+)\s*$", re.IGNORECASE)
_PLANE_SYNTAX = ("expected x=C, y=C or z=C (C a number or 'mean'), or three points "
                 "X,Y,Z:X,Y,Z:X,Y,Z (origin, a point on +u, a point on the +v side)")


def parse_plane_spec(text: str) -> tuple:
    """The syntax of a plane: ``(axis, C)`` for ``x=C``, ``y=C``, ``z=C`` (C a float or
    ``"mean"``), or three points ``(p0, p1, p2)`` for ``X,Y,Z:X,Y,Z:X,Y,Z``.

    Raises :class:`~rectify.errors.InputError` naming the accepted forms.
    """
    if isinstance(text, str):
        m = _AXIS_SPEC.match(text)
        if m:
            key, value = m.group(1).lower(), m.group(2)
            if value.lower() == "mean":
                return (key, "mean")
            try:
                number = float(value)
            except ValueError:
                number = math.nan
            if math.isfinite(number):
                return (key, number)
        parts = text.split(":")
        if len(parts) == 3:
            try:
                pts = tuple(tuple(float(v) for v in part.split(",")) for part in parts)
            except ValueError:
                pts = ()
            if pts and all(len(p) == 3 and all(map(math.isfinite, p)) for p in pts):
                return pts
    raise InputError(f"plane: {_PLANE_SYNTAX}, got {text!r}")


@dataclass(frozen=True)
class Plane:
    """A plane of the object with its own 2D frame: ``X(u, v) = o + u e_u + v e_v``.

    Parameters
    ----------
    origin : (3,) tuple
        ``o``, the point ``(u, v) = (0, 0)``.
    u_axis, v_axis : (3,) tuple
        Orthonormal ``e_u``, ``e_v``; the normal ``n = e_u × e_v`` points to the front, from
        where u runs to the right and v up.
    name : str
        How the plane was given (``"y=2"``, ``"0,0,0:1,0,0:0,0,1"``), for messages.

    Use :meth:`axis`, :meth:`through` or :meth:`parse` to build one.
    """

    origin: tuple[float, float, float]
    u_axis: tuple[float, float, float]
    v_axis: tuple[float, float, float]
    name: str = ""

    def __post_init__(self) -> None:
        o = _vector3(self.origin, "plane origin")
        eu = _vector3(self.u_axis, "plane u axis")
        ev = _vector3(self.v_axis, "plane v axis")
        if (abs(np.linalg.norm(eu) - 1) > 1e-9 or abs(np.linalg.norm(ev) - 1) > 1e-9
                or abs(eu @ ev) > 1e-9):
            raise InputError(f"plane axes must be orthonormal, got {eu.tolist()}, {ev.tolist()}")
        for name, value in (("origin", o), ("u_axis", eu), ("v_axis", ev)):
            object.__setattr__(self, name, tuple(float(v) for v in value))

    @classmethod
    def axis(cls, axis: str, value: float) -> Plane:
        """The plane ``x = C``, ``y = C`` or ``z = C`` with the axes of the module table."""
        key = str(axis).lower()
        if key not in _AXIS_PLANES:
            raise InputError(f"plane: expected axis x, y or z, got {axis!r}")
        value = float(value)
        if not math.isfinite(value):
            raise InputError(f"plane {key}=C: C must be finite, got {value}")
        o = [0.0, 0.0, 0.0]
        o["xyz".index(key)] = value
        eu, ev = _AXIS_PLANES[key]
        return cls(tuple(o), eu, ev, f"{key}={value:g}")

    @classmethod
    def through(cls, p0: Any, p1: Any, p2: Any, name: str | None = None) -> Plane:
        """The plane through ``p0`` (origin), ``p1`` (on the +u axis), ``p2`` (+v side).

        ``e_u = (p1 − p0)/‖p1 − p0‖``; ``e_v`` is the part of ``p2 − p0`` orthogonal to
        ``e_u``, normalised (Gram-Schmidt). Raises
        :class:`~rectify.errors.DegenerateError` for collinear points.
        """
        a, b, c = (_vector3(p, f"plane point {i}") for i, p in enumerate((p0, p1, p2)))
        du, dv = b - a, c - a
        lu = float(np.linalg.norm(du))
        scale = max(lu, float(np.linalg.norm(dv)))
        if lu <= 1e-12 * max(scale, 1.0):
            raise DegenerateError("plane: the origin and the +u point coincide")
        eu = du / lu
        w = dv - (dv @ eu) * eu
        lw = float(np.linalg.norm(w))
        if lw <= 1e-9 * scale:
            raise DegenerateError(
                f"plane: the points {a.tolist()}, {b.tolist()}, {c.tolist()} are collinear"
            )
        if name is None:
            name = ":".join(",".join(f"{v:g}" for v in p) for p in (a, b, c))
        return cls(tuple(a), tuple(eu), tuple(w / lw), name)

    @classmethod
    def parse(cls, text: str, object_points: Any = None) -> Plane:
        """The plane of ``x=C``, ``y=C``, ``z=C`` or ``X,Y,Z:X,Y,Z:X,Y,Z``
        (:func:`parse_plane_spec`).

        ``C`` may be ``mean``: the mean of that coordinate over ``object_points`` (N, 3),
        for instance ``z=mean`` for the mean terrain height.
        """
        spec = parse_plane_spec(text)
        if len(spec) == 3:
            return cls.through(*spec, name=text.strip())
        key, value = spec
        if value == "mean":
            if object_points is None:
                raise InputError(f"plane {text!r}: 'mean' needs the control points")
            number = float(_points3(object_points, "object points")[:, "xyz".index(key)].mean())
            plane = cls.axis(key, number)
            return Plane(plane.origin, plane.u_axis, plane.v_axis, f"{key}=mean ({number:g})")
        return cls.axis(key, value)

    @property
    def normal(self) -> np.ndarray:
        """``n = e_u × e_v``, the unit normal toward the front."""
        return np.cross(self.u_axis, self.v_axis)

    @property
    def object_from_plane(self) -> np.ndarray:
        """``B`` (4, 3): ``[Xᵀ, 1]ᵀ = B [u, v, 1]ᵀ``, columns ``e_u``, ``e_v``, ``o`` over
        ``(0, 0, 1)``."""
        B = np.zeros((4, 3))
        B[:3, 0], B[:3, 1], B[:3, 2] = self.u_axis, self.v_axis, self.origin
        B[3, 2] = 1.0
        return B

    @property
    def is_map(self) -> bool:
        """True for planes ``z = C``: their (u, v) are the object's (x, y), so a CRS of the
        object coordinates applies to the output."""
        return self.u_axis == (1.0, 0.0, 0.0) and self.v_axis == (0.0, 1.0, 0.0)

    def to_plane(self, points: Any) -> np.ndarray:
        """``(u, v)`` (N, 2) of the orthogonal projections of object points (N, 3):
        ``u = e_u·(X − o)``, ``v = e_v·(X − o)``."""
        d = _points3(points, "points") - np.asarray(self.origin)
        return np.column_stack([d @ np.asarray(self.u_axis), d @ np.asarray(self.v_axis)])

    def distance(self, points: Any) -> np.ndarray:
        """Signed distances (N,) of object points from the plane, positive in front."""
        return (_points3(points, "points") - np.asarray(self.origin)) @ self.normal

    def to_object(self, uv: Any) -> np.ndarray:
        """Object points (N, 3) of plane points ``(u, v)`` (N, 2)."""
        uv = np.atleast_2d(np.asarray(uv, dtype=np.float64))
        if uv.ndim != 2 or uv.shape[1] != 2:
            raise InputError(f"expected (N, 2) plane points, got shape {uv.shape}")
        return (np.asarray(self.origin) + uv[:, :1] * np.asarray(self.u_axis)
                + uv[:, 1:] * np.asarray(self.v_axis))

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "origin": list(self.origin), "u_axis": list(self.u_axis),
                "v_axis": list(self.v_axis), "normal": self.normal.tolist()}


def plane_homography(mapping: ProjectiveMapping, plane: Plane) -> np.ndarray:
    """``image_from_plane`` (3, 3): the 11-parameter mapping restricted to a plane.

    With ``P = mapping.matrix`` (3, 4) and the plane's parametrisation
    ``[Xᵀ, 1]ᵀ = B [u, v, 1]ᵀ``, ``B = [[e_u, e_v, o], [0, 0, 1]]``::

        [col, row, 1]ᵀ ∝ P B [u, v, 1]ᵀ = H [u, v, 1]ᵀ

    ``H`` is a plane-to-plane homography in the seed's 8-parameter form up to scale; its
    third row gives ``1 + cᵀX`` on the plane, so ``mapping.front_sign`` is its valid sign.
    """
    _require_3d(mapping)
    return mapping.matrix @ plane.object_from_plane


def check_plane_view(mapping: ProjectiveMapping, plane: Plane, at: Sequence[float]) -> float:
    """The angle at which the camera sees the plane at ``at = (u, v)``; raise if it cannot.

    **Edge-on**: with ``g`` the vector from ``X(u, v)`` toward the camera (to its centre,
    or the direction to a camera at infinity), the sine of the angle between the line of
    sight and the plane is ``|n·g| / ‖g‖``; below :data:`EDGE_ON_SINE` the plane is seen
    edge-on (at 0 it passes through the camera and images to a line).

    **From behind**: the Jacobian of ``(u, v) → (col, row)`` of ``H`` is
    ``det H / w³`` with ``w`` of sign ``front_sign`` on the visible side. Seen from the
    front, u runs right and v up, so col grows with u and row (y down) falls with v: the
    determinant is negative. A positive one, ``front_sign · det H > 0``, means the camera
    looks at the back of the plane and the rectified image would be mirrored.

    Returns
    -------
    float
        The angle between the line of sight and the plane, radians, in (0, π/2].

    Raises
    ------
    DegenerateError
        Seen edge-on, or from behind, or ``at`` beyond the horizon (behind the camera).
    """
    H = plane_homography(mapping, plane)
    at = np.asarray(at, dtype=np.float64)
    if at.shape != (2,) or not np.all(np.isfinite(at)):
        raise InputError(f"plane {plane.name}: expected a finite point (u, v), got {at.tolist()}")
    u, v = float(at[0]), float(at[1])
    X = plane.to_object([[u, v]])
    if mapping.beyond_horizon(X)[0]:
        raise DegenerateError(
            f"plane {plane.name}: the point (u, v) = ({u:g}, {v:g}) is behind the camera, "
            "outside what the camera saw"
        )
    g = _LineOfSight.of(mapping).toward(X)[0]
    sine = abs(float(plane.normal @ g)) / float(np.linalg.norm(g))
    if not sine >= EDGE_ON_SINE:
        raise DegenerateError(
            f"plane {plane.name} is seen edge-on (the line of sight meets it at "
            f"{math.degrees(math.asin(sine)):.2g}°, less than "
            f"{math.degrees(math.asin(EDGE_ON_SINE)):.2g}°): it has no usable image"
        )
    if mapping.front_sign * np.linalg.det(H) > 0:
        n = ", ".join(f"{c:.3g}" for c in plane.normal + 0.0)
        raise DegenerateError(
            f"plane {plane.name} is seen from behind: its front (normal ({n})) faces away "
            "from the camera and the rectified image would be mirrored; give the plane by "
            "three points ORIGIN:U:V with u running to the right as the camera sees it"
        )
    return math.asin(min(1.0, sine))


def near_plane(plane: Plane, obj: np.ndarray) -> np.ndarray:
    """Which points lie on the plane, within :data:`NEAR_PLANE` of the points' extent."""
    span = float(np.linalg.norm(obj.max(axis=0) - obj.min(axis=0)))
    return np.abs(plane.distance(obj)) <= NEAR_PLANE * span


def _box(uv: np.ndarray) -> tuple[float, float, float, float]:
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


def plan_plane_grid(
    mapping: ProjectiveMapping,
    plane: Plane,
    object_points: Any,
    *,
    extent: Any = "points",
    resolution: float | None = None,
    size: tuple[int, int | None] | None = None,
    image_size: tuple[int, int] | None = None,
) -> tuple[OutputGrid, dict[str, Any]]:
    """The output grid of a plane rectification, in plane coordinates (x = u, y = v).

    Parameters
    ----------
    mapping : ProjectiveMapping
        The 11-parameter mapping.
    plane : Plane
    object_points : (N, 3) array_like
        The control points used in the fit.
    extent : "points", "image" or (umin, vmin, umax, vmax)
        ``"points"``: the box of the control points that lie on the plane (within
        :data:`NEAR_PLANE` of the points' extent), which is the façade a user picks with
        ``--plane``; when fewer than three lie on it or they span no area, the box of all
        points projected onto the plane. ``"image"``: the footprint of the whole image on
        the plane, clipped to that box grown 4 times its size each way (toward the
        horizon the footprint grows without bound). Numbers: the pixel edges.
    resolution, size
        Plane units per pixel, or ``(width, height | None)`` in pixels; with neither, the
        source's sampling on the plane: the reciprocal of the median local scale
        ``√|det H / w³|`` (image pixels per plane unit) at the box's points.
    image_size : (width, height), needed for ``extent="image"``.

    Returns
    -------
    (OutputGrid, dict)
        The grid, and ``{"extent_from": "points on the plane" | "all points" | "image" |
        "given", "points_on_plane": n}``.
    """
    obj = _points3(object_points, "object points")
    H = plane_homography(mapping, plane)
    uv = plane.to_plane(obj)
    near = near_plane(plane, obj)
    box_uv, source = uv, "all points"
    if near.sum() >= 3:
        b = _box(uv[near])
        if b[2] > b[0] and b[3] > b[1]:
            box_uv, source = uv[near], "points on the plane"
    box = _box(box_uv)
    if resolution is not None and size is not None:
        raise InputError("give either a resolution or a size, not both")
    if isinstance(extent, str) and extent == "points":
        if not (box[2] > box[0] and box[3] > box[1]):
            raise DegenerateError(
                f"the control points span no area on plane {plane.name}; give --extent"
            )
        ext = box
    elif isinstance(extent, str) and extent == "image":
        if image_size is None:
            raise InputError("extent 'image' needs the image size")
        ext = _plane_footprint(H, mapping.front_sign, box_uv, box, image_size)
        source = "image"
    elif isinstance(extent, str):
        raise InputError(f"extent: expected 'points', 'image' or 4 numbers, got {extent!r}")
    else:
        ext = tuple(float(v) for v in extent)
        source = "given"
    info = {"extent_from": source, "points_on_plane": int(near.sum())}
    if size is not None:
        return OutputGrid.from_size(ext, size[0], size[1]), info
    if resolution is None:
        front = (box_uv @ H[2, :2] + H[2, 2]) * mapping.front_sign > 0
        scale = local_scale(H, box_uv[front]) if front.any() else np.array([])
        res = 1.0 / float(np.median(scale)) if scale.size else math.nan
        if not (math.isfinite(res) and res > 0):
            raise DegenerateError(
                f"cannot derive a resolution on plane {plane.name} from the control points; "
                "give --resolution"
            )
        resolution = res
    return OutputGrid.from_resolution(ext, resolution), info


def _plane_footprint(H: np.ndarray, sign: int, box_uv: np.ndarray, box, image_size):
    """The image's footprint on the plane (:func:`rectify.pipeline.image_extent`).

    ``image_extent`` takes a mapping in the seed's form, whose ``1 + cᵀx`` needs a plane
    origin off the horizon: the plane coordinates are shifted to the control points'
    centroid ``m``, where ``w(m)`` has the valid sign, and back.
    """
    m = box_uv.mean(axis=0)
    shifted = ProjectiveMapping.from_matrix(sign * (H @ translation(m[0], m[1])))
    dx, dy = box[2] - box[0], box[3] - box[1]
    limit = (box[0] - 4 * dx - m[0], box[1] - 4 * dy - m[1],
             box[2] + 4 * dx - m[0], box[3] + 4 * dy - m[1])
    e = image_extent(shifted, image_size, float(shifted.front_sign), limit)
    return (e[0] + m[0], e[1] + m[1], e[2] + m[0], e[3] + m[1])


def check_plane_seen(H: np.ndarray, sign: int, grid: OutputGrid, image_size, name: str):
    """Raise unless some of ``grid`` is in the image.

    Two samples, so that neither a small image footprint inside a large grid nor a small
    grid inside the footprint is missed: a 65 x 65 lattice of the grid's pixel centres
    mapped into the image, and the image's border and centre mapped onto the plane.
    """
    width, height = image_size
    jj, ii = np.meshgrid(np.linspace(0, grid.width - 1, 65), np.linspace(0, grid.height - 1, 65))
    lattice = np.column_stack([jj.ravel(), ii.ravel(), np.ones(jj.size)])
    h = lattice @ (H @ grid.object_from_grid).T
    with np.errstate(divide="ignore", invalid="ignore"):
        col, row = h[:, 0] / h[:, 2], h[:, 1] / h[:, 2]
    seen = ((h[:, 2] * sign > 0) & (col >= -0.5) & (col <= width - 0.5)
            & (row >= -0.5) & (row <= height - 0.5))
    if seen.any():
        return
    border = np.concatenate([image_border(width, height, 33),
                             [[(width - 1) / 2, (height - 1) / 2]]])
    back = np.column_stack([border, np.ones(len(border))]) @ np.linalg.inv(H).T
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = back[:, :2] / back[:, 2:3]
    w = uv @ H[2, :2] + H[2, 2]
    xmin, ymin, xmax, ymax = grid.extent
    inside = ((w * sign > 0) & (uv[:, 0] >= xmin) & (uv[:, 0] <= xmax)
              & (uv[:, 1] >= ymin) & (uv[:, 1] <= ymax))
    if not inside.any():
        raise DegenerateError(
            f"the output extent {', '.join(f'{v:g}' for v in grid.extent)} on plane {name} "
            "lies outside what the camera saw: no part of it is in the image, the output "
            "would be background only"
        )


# --------------------------------------------------------------------------- DEM


@dataclass(frozen=True, eq=False)
class Dem:
    """A gridded elevation model: posts ``Z[row, col]`` georeferenced by a world file.

    The world file ``(A, D, B, E, C, F)`` places post ``(col, row)`` at
    ``x = A col + B row + C``, ``y = D col + E row + F`` (ESRI; ``(C, F)`` is the centre of
    the upper-left post). Between posts the terrain is the bilinear surface through the
    four surrounding posts: with ``(col, row) = (j + a, i + b)``, ``0 <= a, b < 1``, ::

        Z = (1 − a)(1 − b) Z[i, j] + a (1 − b) Z[i, j+1] + (1 − a) b Z[i+1, j] + a b Z[i+1, j+1]

    Outside the posts' hull, or next to a post without data (NaN), there is no terrain.

    Parameters
    ----------
    elevation : (H, W) array_like
        Heights in object units (z up); NaN marks posts without data. Stored as float32,
        read-only.
    world : 6 floats
        ``(A, D, B, E, C, F)``.
    source : path, optional
        The file, for messages.
    """

    elevation: np.ndarray
    world: tuple[float, float, float, float, float, float]
    source: Path | None = None
    _inverse: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        z = np.array(self.elevation, dtype=np.float32)
        if z.ndim != 2 or min(z.shape) < 2:
            raise InputError(f"{self._label}: expected a single-band DEM of at least 2 x 2 "
                             f"posts, got shape {z.shape}")
        if np.isinf(z).any():
            raise InputError(f"{self._label}: the DEM has infinite elevations")
        if not np.isfinite(z).any():
            raise InputError(f"{self._label}: the DEM has no elevations (all no-data)")
        z.setflags(write=False)
        try:
            world = tuple(float(v) for v in self.world)
        except (TypeError, ValueError):
            raise InputError(f"{self._label}: expected 6 world-file numbers, got "
                             f"{self.world!r}") from None
        if len(world) != 6 or not all(math.isfinite(v) for v in world):
            raise InputError(f"{self._label}: expected 6 finite world-file numbers, got "
                             f"{self.world!r}")
        A, D, B, E, _, _ = world
        det = A * E - B * D
        if det == 0.0:
            raise DegenerateError(f"{self._label}: the world file's A·E − B·D is 0")
        object.__setattr__(self, "elevation", z)
        object.__setattr__(self, "world", world)
        object.__setattr__(self, "_inverse", np.array([[E, -B], [-D, A]]) / det)

    @property
    def _label(self) -> str:
        return "DEM" if self.source is None else f"{self.source}"

    @classmethod
    def read(cls, path: str | os.PathLike, *, nodata: float | None = None,
             max_pixels: int | None = raster.DEFAULT_MAX_PIXELS) -> Dem:
        """Read a single-band elevation raster (float32 TIFF, or 8/16-bit) and its world
        file (``.tfw``, ``.tifw`` or ``.wld`` beside it) through OpenCV.

        Parameters
        ----------
        path : path
        nodata : float, optional
            Elevation value meaning "no data" (as well as NaN).
        max_pixels : int, optional
            Refuse a raster whose header declares more posts, before decoding it.

        Raises
        ------
        InputError
            Not a single-band image; no world file (the DEM has no georeferencing).
        """
        path = Path(path)
        img = raster.read_image(path, ignore_exif=True, max_pixels=max_pixels)
        if img.channels != 1:
            raise InputError(f"{path}: expected a single-band elevation raster, got "
                             f"{img.channels} channels")
        try:
            world = raster.read_world_file(path)
        except InputError as exc:
            if isinstance(exc, FileFormatError):
                raise
            detail = str(exc).removeprefix(f"{path}: ")
            raise InputError(f"{path}: the DEM has no georeferencing: {detail}") from None
        z = img.pixels.astype(np.float32)
        if nodata is not None:
            z[z == np.float32(nodata)] = np.nan
        return cls(z, world, path)

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)`` of posts."""
        return self.elevation.shape

    @property
    def z_range(self) -> tuple[float, float]:
        """Lowest and highest elevation."""
        return float(np.nanmin(self.elevation)), float(np.nanmax(self.elevation))

    def object_from_post(self, col: np.ndarray, row: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(x, y)`` of post coordinates, by the world file."""
        A, D, B, E, C, F = self.world
        return A * col + B * row + C, D * col + E * row + F

    def post_from_object(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(col, row)`` of object points, by the inverse world file."""
        _, _, _, _, C, F = self.world
        inv = self._inverse
        dx, dy = np.asarray(x) - C, np.asarray(y) - F
        return inv[0, 0] * dx + inv[0, 1] * dy, inv[1, 0] * dx + inv[1, 1] * dy

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the posts' centres (where the terrain is defined)."""
        h, w = self.shape
        x, y = self.object_from_post(np.array([0.0, w - 1, 0.0, w - 1]),
                                     np.array([0.0, 0.0, h - 1, h - 1]))
        return float(x.min()), float(y.min()), float(x.max()), float(y.max())

    @property
    def spacing(self) -> float:
        """The smaller post spacing, in object units."""
        A, D, B, E, _, _ = self.world
        return min(math.hypot(A, D), math.hypot(B, E))

    def grid(self) -> OutputGrid:
        """The DEM's own grid as an output grid: one output pixel per post.

        Needs a north-up world file with square posts (``B = D = 0``, ``A = −E > 0``);
        the pixel edges lie half a post outside the posts' centres.
        """
        A, D, B, E, C, F = self.world
        if not (B == 0 and D == 0 and A > 0 and math.isclose(A, -E, rel_tol=1e-9)):
            raise InputError(
                f"{self._label}: the DEM grid is rotated or its posts are not square "
                f"(A, D, B, E = {A:g}, {D:g}, {B:g}, {E:g}): give a resolution or size"
            )
        h, w = self.shape
        return OutputGrid(C - A / 2, F - E / 2, A, w, h)

    def extent(self) -> tuple[float, float, float, float]:
        """The box of the posts' cells (pixel edges), ``(xmin, ymin, xmax, ymax)``."""
        h, w = self.shape
        x, y = self.object_from_post(np.array([-0.5, w - 0.5, -0.5, w - 0.5]),
                                     np.array([-0.5, -0.5, h - 0.5, h - 0.5]))
        return float(x.min()), float(y.min()), float(x.max()), float(y.max())

    def sample(self, x: Any, y: Any) -> np.ndarray:
        """Bilinear elevations at object points ``(x, y)`` (any shape); NaN without terrain.

        A post coordinate within 1e-9 of a whole number counts as on it (also beyond the
        last row or column), so the DEM's own grid samples its posts exactly. Only the
        neighbours with a weight above zero contribute: a point on a post, or on the line
        between two posts, is defined when those posts are, whatever their other
        neighbours; a point with a no-data post among its weighted neighbours is NaN.
        """
        col, row = self.post_from_object(np.asarray(x, dtype=np.float64),
                                         np.asarray(y, dtype=np.float64))
        h, w = self.shape
        eps = 1e-9
        ok = (col >= -eps) & (col <= w - 1 + eps) & (row >= -eps) & (row <= h - 1 + eps)
        col = np.where(np.abs(col - np.round(col)) <= eps, np.round(col), col)
        row = np.where(np.abs(row - np.round(row)) <= eps, np.round(row), row)
        j = np.clip(np.floor(col), 0, w - 2).astype(np.intp)
        i = np.clip(np.floor(row), 0, h - 2).astype(np.intp)
        a = np.clip(col - j, 0.0, 1.0)
        b = np.clip(row - i, 0.0, 1.0)
        Z = self.elevation
        z = np.zeros(np.broadcast(a, b).shape)
        for weight, zi in (((1 - a) * (1 - b), Z[i, j]), (a * (1 - b), Z[i, j + 1]),
                           ((1 - a) * b, Z[i + 1, j]), (a * b, Z[i + 1, j + 1])):
            # 0 · NaN is NaN: a no-data neighbour with no weight must not void the point
            z = z + np.where(weight > 0, weight * zi, 0.0)
        return np.where(ok, z, np.nan)

    def to_dict(self) -> dict[str, Any]:
        lo, hi = self.z_range
        return {"source": None if self.source is None else str(self.source),
                "shape": list(self.shape), "world_file": list(self.world),
                "z_range": [lo, hi]}


@dataclass
class OrthoStats:
    """What happened to the output pixels of an orthophoto.

    ``seen``: sampled from the image; ``no_terrain``: outside the DEM or next to no-data;
    ``outside``: their terrain point is behind the camera or outside the image;
    ``hidden``: the terrain hides them from the camera.
    """

    pixels: int = 0
    seen: int = 0
    no_terrain: int = 0
    outside: int = 0
    hidden: int = 0

    def to_dict(self) -> dict[str, int]:
        return {"pixels": self.pixels, "seen": self.seen, "no_terrain": self.no_terrain,
                "outside": self.outside, "hidden": self.hidden}


class _Horizon:
    """Terrain occlusion by the angle-based radial sweep (Habib et al. 2007).

    Seen from the camera at ``C``, let ``N = (Cx, Cy)`` be its nadir and, for a terrain
    point ``p`` at horizontal distance ``r_p`` from ``N``, ``k(p) = (Cz − z_p) / r_p``
    the slope of its line of sight. The line of sight of ``p`` passes over the radial line
    from ``N`` through ``p``, at height ``Cz − k(p) r`` above the point at distance ``r``;
    a terrain point ``q`` on that radial line with ``r_q < r_p`` rises above it exactly
    when ``k(q) < k(p)``. So::

        p is hidden  ⇔  k(p) > min { k(q) : q on p's radial line, r_q < r_p − Δ }

    a running minimum along each radial line, shared by all points on it. ``Δ`` (one post
    spacing) keeps a point's own bilinear patch from hiding it, and ``k(p)`` must exceed
    the minimum by ``τ / r_p``, ``τ = 10⁻⁶ (Δ + z_max − z_min)``, against rounding. The
    sign of ``Cz − z`` does not matter: the equivalence holds for a camera below the
    terrain point too.

    The sweep samples the DEM's bilinear surface (the one that lifts the output pixels) on
    a polar grid around ``N``, covering the DEM's box (the full circle when the nadir lies
    inside it, else the sector the box subtends), at half the post spacing along and
    across the radial lines; for large DEMs the spacing grows so that the grid stays
    within :data:`_HORIZON_SAMPLES` samples. An output point takes the running minimum of
    the two radial lines beside it, interpolated linearly in angle. A camera at infinity
    (an affine mapping) is replaced by one 1000 DEM extents away along its direction.

    Why not the alternatives: marching along each pixel's line of sight costs
    ``(z_max − z) / (Δ tan e)`` DEM samples per pixel at an elevation angle e of the line
    of sight (hundreds for a relief of a hundred posts), where the sweep costs a few per
    DEM post and one lookup per pixel. A
    z-buffer of the DEM projected into the image needs the terrain rasterised at the
    image's resolution (posts splatted as points leave holes where the DEM is coarser
    than the image) and a depth bias; the sweep needs neither.
    """

    def __init__(self, dem: Dem, sight: _LineOfSight):
        zmin, zmax = dem.z_range
        xmin, ymin, xmax, ymax = dem.bounds
        self.step = dem.spacing
        self.tol = 1e-6 * (self.step + zmax - zmin)
        if sight.centre is not None:
            C = sight.centre
        else:
            far = 1000.0 * math.hypot(xmax - xmin, ymax - ymin)
            mid = np.array([(xmin + xmax) / 2, (ymin + ymax) / 2, (zmin + zmax) / 2])
            C = mid + far * sight.direction
        self.nadir = C[:2].copy()
        self.height = float(C[2])
        corners = np.array([[xmin, ymin], [xmax, ymin], [xmin, ymax], [xmax, ymax]]) - C[:2]
        r_corner = np.hypot(corners[:, 0], corners[:, 1])
        pad = self.step
        inside = (xmin - pad <= C[0] <= xmax + pad) and (ymin - pad <= C[1] <= ymax + pad)
        if inside:
            self.theta_c, lo, hi, r0 = 0.0, -math.pi, math.pi, 0.0
        else:
            centre = np.array([(xmin + xmax) / 2, (ymin + ymax) / 2]) - C[:2]
            self.theta_c = math.atan2(centre[1], centre[0])
            rel = self._wrap(np.arctan2(corners[:, 1], corners[:, 0]) - self.theta_c)
            lo, hi = float(rel.min()), float(rel.max())
            dx = max(xmin - C[0], 0.0, C[0] - xmax)
            dy = max(ymin - C[1], 0.0, C[1] - ymax)
            r0 = math.hypot(dx, dy)
        r1 = float(r_corner.max())
        ds = 0.5 * self.step
        area = (hi - lo) * r1 * (r1 - r0)
        ds = max(ds, math.sqrt(area / _HORIZON_SAMPLES))
        self.dr = ds
        self.r0 = r0
        n_r = max(2, math.ceil((r1 - r0) / ds) + 1)
        self.dtheta = ds / max(r1, ds)
        self.theta_lo = lo
        n_t = max(2, math.ceil((hi - lo) / self.dtheta) + 2)
        radii = r0 + ds * (np.arange(n_r) + 0.5)
        M = np.empty((n_t, n_r))
        chunk = max(1, _HORIZON_SAMPLES // (8 * n_r))
        for l0 in range(0, n_t, chunk):
            theta = self.theta_c + lo + self.dtheta * np.arange(l0, min(n_t, l0 + chunk))
            x = self.nadir[0] + np.cos(theta)[:, None] * radii
            y = self.nadir[1] + np.sin(theta)[:, None] * radii
            k = (self.height - dem.sample(x, y)) / radii
            M[l0 : l0 + len(theta)] = np.minimum.accumulate(np.nan_to_num(k, nan=np.inf), axis=1)
        self.M = M

    @staticmethod
    def _wrap(a):
        return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi

    def hidden(self, X: np.ndarray) -> np.ndarray:
        """Which terrain points ``X`` (N, 3) the terrain hides from the camera."""
        dx, dy = X[:, 0] - self.nadir[0], X[:, 1] - self.nadir[1]
        r = np.hypot(dx, dy)
        with np.errstate(divide="ignore", invalid="ignore"):
            k_p = (self.height - X[:, 2]) / r
        n_t, n_r = self.M.shape
        # samples at radii r0 + (m + ½) dr up to r − Δ
        m = np.floor((r - self.step - self.r0) / self.dr - 0.5)
        has = (m >= 0) & (r > 0)
        m = np.clip(m, 0, n_r - 1).astype(np.intp)
        t = (self._wrap(np.arctan2(dy, dx) - self.theta_c) - self.theta_lo) / self.dtheta
        l0 = np.clip(np.floor(t), 0, n_t - 2).astype(np.intp)
        f = np.clip(t - l0, 0.0, 1.0)
        a, b = self.M[l0, m], self.M[l0 + 1, m]
        with np.errstate(invalid="ignore"):
            low = np.where(np.isfinite(a) & np.isfinite(b), (1 - f) * a + f * b, np.inf)
            return has & (k_p > low + self.tol / r)


def orthorectify_array(
    src: np.ndarray,
    mapping: ProjectiveMapping,
    dem: Dem,
    grid: OutputGrid,
    *,
    source_from_image: np.ndarray | None = None,
    image_size: tuple[int, int] | None = None,
    interp: str = "linear",
    background: Any = None,
    visibility: bool = True,
    tile: int = DEFAULT_ORTHO_TILE,
) -> tuple[np.ndarray, OrthoStats]:
    """Orthophoto of ``src`` over ``dem`` on ``grid``: per-pixel lookup through the DLT.

    For output pixel ``(i, j)`` with centre ``(x, y) = (xmin + (j + ½) res,
    ymax − (i + ½) res)`` the terrain point is ``X = (x, y, Z(x, y))`` (:meth:`Dem.sample`)
    and its image point the seed's ::

        D = 1 + cᵀX,    col = (a0 + aᵀX) / D,    row = (b0 + bᵀX) / D

    valid where ``front_sign · D > 0``. The image is sampled there by ``cv2.remap``, tile by
    tile: the maps are built for one output tile at a time, the source is cropped to the
    tile's footprint (tiles whose footprint reaches ``SHRT_MAX`` are split, as in
    :func:`rectify.warp.warp_array`), and the float maps are converted to OpenCV's
    fixed-point form (``cv2.convertMaps`` to ``CV_16SC2``: coordinates rounded to 1/32
    pixel, OpenCV's ``INTER_BITS``), which ``remap`` reads faster than float maps. Peak
    memory is source + output + one tile's maps (+ the occlusion sweep's polar grid, at
    most 64 MB).

    Output pixels without terrain, behind the camera, outside the image or hidden by the
    terrain (``visibility``; the radial sweep of :class:`_Horizon`) are background; the
    image's edge is hard, as in :func:`rectify.warp.warp_array`: a pixel shows the source
    when its point falls inside the image's pixel edges, the edge pixels replicated for
    the interpolation kernel.

    Parameters
    ----------
    src : (H, W[, C]) array
        The image, uint8, uint16 or float32, C in 1, 3, 4 (BGR(A)).
    mapping : ProjectiveMapping
        The 11-parameter mapping, object → image ``(col, row)`` of the full image.
    dem : Dem
    grid : OutputGrid
        In the object's (x, y).
    source_from_image : (3, 3) array, optional
        Affine map from full-image coordinates to ``src`` (a reduced decode:
        :attr:`rectify.raster.Image.reduced_from_full`); default identity.
    image_size : (width, height), optional
        Of the full image, for the "outside" count; default ``src``'s.
    interp : "nearest", "linear", "cubic" or "lanczos"
    background : None, "transparent" or colour values (:func:`rectify.warp.parse_background`)
    visibility : bool
        Turn pixels the terrain hides into background.
    tile : int
        Output tile edge in pixels.

    Returns
    -------
    (ndarray, OrthoStats)
        The orthophoto (height, width[, C']) in the source's dtype (C' = C + 1 when an alpha
        channel was added), and what happened to its pixels.
    """
    if interp not in INTERPOLATIONS:
        raise InputError(f"interpolation: expected one of {', '.join(INTERPOLATIONS)}, "
                         f"got {interp!r}")
    if isinstance(background, str):
        background = parse_background(background)
    P = _require_3d(mapping)  # third row positive in front of the camera
    S = np.eye(3) if source_from_image is None else np.asarray(source_from_image, float)
    if S.shape != (3, 3) or np.any(S[2] != (0.0, 0.0, 1.0)):
        raise InputError("source_from_image must be a (3, 3) affine matrix")
    tile = int(tile)
    if not 1 <= tile < _SHRT_MAX:
        raise InputError(f"tile: expected 1 to {_SHRT_MAX - 1} pixels, got {tile}")
    work, border, fill, has_alpha = prepare_source(src, background)
    src_h, src_w = work.shape[:2]
    full_w, full_h = image_size if image_size is not None else (src_w, src_h)
    horizon = _Horizon(dem, _LineOfSight.of(mapping)) if visibility else None
    flags = INTERPOLATIONS[interp]
    out_ch = 1 if work.ndim == 2 else work.shape[2]
    out = np.empty((grid.height, grid.width) if out_ch == 1 else
                   (grid.height, grid.width, out_ch), dtype=work.dtype)
    stats = OrthoStats(pixels=grid.pixels)

    todo = [(r0, min(grid.height, r0 + tile), c0, min(grid.width, c0 + tile))
            for r0 in range(0, grid.height, tile) for c0 in range(0, grid.width, tile)]
    todo.reverse()
    while todo:
        r0, r1, c0, c1 = todo.pop()
        block = out[r0:r1, c0:c1]
        jj, ii = np.meshgrid(np.arange(c0, c1, dtype=np.float64),
                             np.arange(r0, r1, dtype=np.float64))
        x = grid.xmin + (jj + 0.5) * grid.res
        y = grid.ymax - (ii + 0.5) * grid.res
        z = dem.sample(x, y)
        terrain = np.isfinite(z)
        zz = np.where(terrain, z, 0.0)
        w = P[2, 0] * x + P[2, 1] * y + P[2, 2] * zz + P[2, 3]
        front = terrain & (w > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            col = (P[0, 0] * x + P[0, 1] * y + P[0, 2] * zz + P[0, 3]) / w
            row = (P[1, 0] * x + P[1, 1] * y + P[1, 2] * zz + P[1, 3]) / w
        inside = (front & (col >= -0.5) & (col <= full_w - 0.5)
                  & (row >= -0.5) & (row <= full_h - 0.5))
        sc = S[0, 0] * col + S[0, 1] * row + S[0, 2]
        sr = S[1, 0] * col + S[1, 1] * row + S[1, 2]
        # only points inside the image's pixel edges are sampled (a hard edge, as in
        # warp_array); the source's edge pixels are replicated for the kernel
        reach = inside
        if reach.any():
            x0 = max(0, int(np.floor(sc[reach].min())) - _REMAP_MARGIN)
            y0 = max(0, int(np.floor(sr[reach].min())) - _REMAP_MARGIN)
            x1 = min(src_w, int(np.ceil(sc[reach].max())) + _REMAP_MARGIN + 1)
            y1 = min(src_h, int(np.ceil(sr[reach].max())) + _REMAP_MARGIN + 1)
            if max(x1 - x0, y1 - y0) >= _SHRT_MAX and max(r1 - r0, c1 - c0) > 1:
                rm, cm = (r0 + r1 + 1) // 2, (c0 + c1 + 1) // 2
                todo.extend(t for t in ((r0, rm, c0, cm), (r0, rm, cm, c1), (rm, r1, c0, cm),
                                        (rm, r1, cm, c1)) if t[0] < t[1] and t[2] < t[3])
                continue
        sample = reach.copy()
        if horizon is not None and reach.any():
            hid = horizon.hidden(np.column_stack([x[reach], y[reach], z[reach]]))
            sample[reach] = ~hid
            stats.hidden += int((inside & ~sample).sum())
        stats.no_terrain += int((~terrain).sum())
        stats.outside += int((terrain & ~inside).sum())
        stats.seen += int((inside & sample).sum())
        if not sample.any():
            block[...] = fill
            continue
        mapx = np.where(sample, sc - x0, _OUTSIDE).astype(np.float32)
        mapy = np.where(sample, sr - y0, _OUTSIDE).astype(np.float32)
        map1, map2 = cv2.convertMaps(mapx, mapy, cv2.CV_16SC2,
                                     nninterpolation=interp == "nearest")
        res = cv2.remap(work[y0:y1, x0:x1], map1, map2, flags, dst=block,
                        borderMode=cv2.BORDER_REPLICATE)
        if res is not block:  # OpenCV reallocated: copy the tile in
            block[...] = res.reshape(block.shape)
        block[~sample] = fill
    if has_alpha:
        out = unpremultiply(out, dtype=src.dtype)
    return out, stats


def plan_dem_grid(
    dem: Dem,
    mapping: ProjectiveMapping,
    object_points: Any,
    *,
    extent: Any = None,
    resolution: float | None = None,
    size: tuple[int, int | None] | None = None,
    image_size: tuple[int, int] | None = None,
) -> OutputGrid:
    """The orthophoto grid, in the object's (x, y).

    Parameters
    ----------
    extent : None, "dem", "points", "image" or (xmin, ymin, xmax, ymax)
        ``None``/``"dem"``: the DEM's own grid, one pixel per post (:meth:`Dem.grid`), or
        its extent at the given resolution or size. ``"points"``: the box of the control
        points' (x, y). ``"image"``: the box of the posts the camera sees inside the image
        (on a lattice of at most 257 x 257 posts), grown by a post. Numbers: pixel edges.
    resolution, size
        Object units per pixel or ``(width, height | None)``; default the DEM's spacing.
    """
    if resolution is not None and size is not None:
        raise InputError("give either a resolution or a size, not both")
    if extent is None or (isinstance(extent, str) and extent == "dem"):
        if resolution is None and size is None:
            return dem.grid()
        ext = dem.extent()
    elif isinstance(extent, str) and extent == "points":
        obj = _points3(object_points, "object points")
        ext = _box(obj[:, :2])
        if not (ext[2] > ext[0] and ext[3] > ext[1]):
            raise DegenerateError("the control points span no area in (x, y); give --extent")
    elif isinstance(extent, str) and extent == "image":
        if image_size is None:
            raise InputError("extent 'image' needs the image size")
        ext = _dem_footprint(dem, mapping, image_size)
    elif isinstance(extent, str):
        raise InputError(f"extent: expected 'dem', 'points', 'image' or 4 numbers, got "
                         f"{extent!r}")
    else:
        ext = tuple(float(v) for v in extent)
    if size is not None:
        return OutputGrid.from_size(ext, size[0], size[1])
    return OutputGrid.from_resolution(ext, dem.spacing if resolution is None else resolution)


def _dem_footprint(dem: Dem, mapping: ProjectiveMapping, image_size) -> tuple:
    h, w = dem.shape
    cols = np.unique(np.linspace(0, w - 1, min(w, 257)).round())
    rows = np.unique(np.linspace(0, h - 1, min(h, 257)).round())
    cc, rr = np.meshgrid(cols, rows)
    z = dem.elevation[rr.astype(np.intp), cc.astype(np.intp)].astype(np.float64)
    x, y = dem.object_from_post(cc, rr)
    ok = np.isfinite(z)
    X = np.column_stack([x[ok], y[ok], z[ok]])
    fh = mapping(X)
    width, height = image_size
    seen = ((fh[:, 0] >= -0.5) & (fh[:, 0] <= width - 0.5)
            & (fh[:, 1] >= -0.5) & (fh[:, 1] <= height - 0.5))
    if not seen.any():
        raise DegenerateError("the DEM lies outside what the camera saw: no post is in the image")
    pad = dem.spacing
    lo, hi = X[seen, :2].min(axis=0) - pad, X[seen, :2].max(axis=0) + pad
    e = dem.extent()
    return (max(lo[0], e[0]), max(lo[1], e[1]), min(hi[0], e[2]), min(hi[1], e[3]))


def dem_reduction(mapping: ProjectiveMapping, dem: Dem, grid: OutputGrid) -> int:
    """Power-of-two source reduction for an orthophoto much coarser than the image.

    The rule of :func:`rectify.warp.reduction_factor`: the smallest local scale ``√|det J|``
    (image pixels per output pixel, J the Jacobian by one-pixel differences over the
    terrain) on a 9 x 9 lattice of output pixels; the factor is the largest power of two
    ``<= min(8, s_min / 1.5)``.
    """
    jj, ii = np.meshgrid(np.linspace(0, max(grid.width - 2, 0), 9),
                         np.linspace(0, max(grid.height - 2, 0), 9))
    j, i = jj.ravel(), ii.ravel()

    def image_of(dj: float, di: float) -> np.ndarray:
        x = grid.xmin + (j + dj + 0.5) * grid.res
        y = grid.ymax - (i + di + 0.5) * grid.res
        return mapping(np.column_stack([x, y, dem.sample(x, y)]))

    p0, pj, pi = image_of(0, 0), image_of(1, 0), image_of(0, 1)
    a, b = pj - p0, pi - p0
    s = np.sqrt(np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
    s = s[np.isfinite(s)]
    if s.size == 0:
        return 1
    s_min = float(s.min())
    factor = 1
    while factor * 2 <= min(8, s_min / 1.5):
        factor *= 2
    return factor


def check_dem_seen(dem: Dem, mapping: ProjectiveMapping, grid: OutputGrid, image_size):
    """Refuse, before allocating, an orthophoto grid that surely sees nothing of the image.

    Neither a 65 x 65 lattice of the grid's pixel centres, lifted onto the terrain, maps
    into the image, nor does the box of the DEM posts seen in the image (a lattice of at
    most 257 x 257 posts, grown by the lattice step so no post between is missed) meet
    the grid. Otherwise the orthophoto is computed and refused if no pixel was seen.
    """
    width, height = image_size
    jj, ii = np.meshgrid(np.linspace(0, grid.width - 1, 65), np.linspace(0, grid.height - 1, 65))
    x = grid.xmin + (jj.ravel() + 0.5) * grid.res
    y = grid.ymax - (ii.ravel() + 0.5) * grid.res
    z = dem.sample(x, y)
    ok = np.isfinite(z)
    fh = mapping(np.column_stack([x[ok], y[ok], z[ok]]))
    if np.any((fh[:, 0] >= -0.5) & (fh[:, 0] <= width - 0.5)
              & (fh[:, 1] >= -0.5) & (fh[:, 1] <= height - 0.5)):
        return
    rows, cols = dem.shape
    step = max(1.0, (max(rows, cols) - 1) / 256)
    try:
        seen = _dem_footprint(dem, mapping, image_size)
    except DegenerateError:
        seen = None
    if seen is not None:
        pad = step * dem.spacing
        if (seen[0] - pad < grid.xmax and seen[2] + pad > grid.xmin
                and seen[1] - pad < grid.ymax and seen[3] + pad > grid.ymin):
            return
    x0, y0, x1, y1 = grid.extent
    raise DegenerateError(
        f"the orthophoto (x {x0:.6g} to {x1:.6g}, y {y0:.6g} to {y1:.6g}) lies outside what "
        "the camera saw: no part of it is in the image, the output would be background only")


def __getattr__(name):  # temporary, while callers move to rectify.jobs
    if name in ('rectify_plane', 'orthorectify'):
        from rectify import jobs
        return getattr(jobs, name)
    raise AttributeError("module {__name__!r} has no attribute {name!r}")
