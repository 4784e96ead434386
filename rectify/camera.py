"""The seed's camera: look-at angles, central and parallel projection, the tilted viewplane,
and the pixel frame that ties the viewplane to an image.

Reference: G. Hoffmann, *Euler Angles and Projections*, sections *Camera Angles*, *Tilted
Image Angles*, *Orthogonal Projection* and *Non-Orthogonal Projection* (the seed).

Conventions
-----------
- Vectors are column vectors; a matrix applies on the left; frames are right-handed.
- Rotations are passive coordinate transformations, ``x2 = R21 @ x1``
  (see :mod:`rectify.rotation`); the rows of ``R21`` are frame 2's axes written in frame 1.
- **Object frame 1**: x right or east, y north, z up.
- **Camera frame 4**, coordinates ``u = (u, v, w)``: ``u = C41 (x - a)`` for a camera at
  ``a`` with ``C41 = Y(β) X(α) Z(γ)`` (:func:`rectify.rotation.camera_matrix`). Its axes
  are u to the right, v along the optical axis (forward, the direction the camera looks)
  and w up: the image appears in the z, x plane of the camera, as in the seed. The camera
  looks along row 2 of ``C41``, ``(-cos α sin γ, cos α cos γ, sin α)`` in the object frame:

  - azimuth γ turns about z, counter-clockwise seen from above; γ = 0 looks north (+y),
    γ = π/2 looks west (-x);
  - elevation α is positive looking up, in [-π/2, π/2];
  - roll β turns about the optical axis in the right-screw sense: the camera turns
    clockwise as seen from behind it (its right side goes down), so the scene appears
    turned counter-clockwise on the viewplane.

- **Viewplane** ``(r, t)``: the plane ``v = d`` through the viewpoint, orthogonal to the
  optical axis; ``r`` to the right (along u), ``t`` up (along w), origin at the viewpoint.
- **Tilted viewplane** ``(f, h)``: the plane through the viewpoint whose frame is
  ``T41 = Z(ε) X(δ)`` relative to the camera frame (:func:`rectify.rotation.tilted_matrix`),
  ``f`` along its first axis, ``h`` along its third, ``g = 0`` on the plane.
- **Pixel frame** ``(col, row)``: x right, y down, **pixel centres at integer coordinates**,
  origin at the centre of the top-left pixel (OpenCV and scikit-image).

The chain from the object to the image is::

    x  --Camera.project-->  (r, t)  --TiltedViewplane.forward-->  (f, h)
    (col, row)  --PixelFrame.to_viewplane-->  (r, t)   (and back with to_pixels)

Mapping functions take ``(N, 2)`` (or ``(N, 3)`` object) arrays, or a single point of
shape ``(2,)`` (``(3,)``), and return the same number of dimensions. Points they cannot
map (behind the camera, beyond a horizon) come back as NaN, never as a silent value; a
NaN given to a 2D mapping stays NaN, so invalid points can be carried through a chain.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rectify import rotation
from rectify.checks import below_right_angle, number, positive
from rectify.errors import DegenerateError, InputError

__all__ = [
    "Camera",
    "TiltedViewplane",
    "PixelFrame",
    "implicit_matrix",
    "unroll_matrix",
    "DIAGONAL_35MM",
]

DIAGONAL_35MM = math.hypot(36.0, 24.0)
"""Diagonal of the 36 mm x 24 mm frame in mm (43.2666…), to which 35 mm-equivalent focal
lengths refer; the one value of rectify (:meth:`rectify.raster.Exif.focal_length_px`
uses it too)."""


# --------------------------------------------------------------------------- validation


def _vector(value, size: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (size,):
        raise InputError(f"{name}: expected a {size}-vector, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected finite values, got {arr.tolist()}")
    return arr


def _points(value, dim: int, name: str, allow_nan: bool) -> tuple[np.ndarray, bool]:
    """``(N, dim)`` float64 copy of ``value`` and whether it was a single ``(dim,)`` point."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected numbers, got {value!r}") from None
    single = arr.ndim == 1
    if single:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise InputError(f"{name}: expected shape ({dim},) or (N, {dim}), got {np.shape(value)}")
    bad = np.isinf(arr) if allow_nan else ~np.isfinite(arr)
    if np.any(bad):
        i = int(np.argwhere(bad)[0, 0])
        what = "no infinite values" if allow_nan else "finite values"
        raise InputError(f"{name}: expected {what}, got {arr[i].tolist()} at index {i}")
    return arr, single


def _size(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
        raise InputError(f"{name}: expected a positive integer, got {value!r}")
    return int(value)


# --------------------------------------------------------------------------- camera


@dataclass(frozen=True)
class Camera:
    """A camera of the seed: position ``a``, angles α, β, γ of the C sequence, distance d.

    Seed, *Orthogonal Projection*: the camera at ``a = (a, b, c)`` is rotated by
    ``C = C41 = Y(β) X(α) Z(γ)``; the viewplane is centred in the viewpoint
    ``a_v = a + d · (row 2 of C)`` and orthogonal to the viewline, so objects near the
    viewplane are mapped with scale one.

    Parameters
    ----------
    position : (3,) array_like
        The centre of projection ``a`` in object coordinates (stored as a tuple).
    alpha : float
        Elevation α, radians, positive looking up.
    beta : float
        Roll β about the optical axis, radians (see the module conventions).
    gamma : float
        Azimuth γ, radians, counter-clockwise from north seen from above.
    d : float
        Distance of the viewpoint, and so of the viewplane, from the centre of projection.
        With ``d`` equal to the focal length in pixels the viewplane is measured in pixels
        (:class:`PixelFrame`).

    Raises
    ------
    InputError
        A non-finite value, a position that is not a 3-vector, or ``d <= 0``.
    """

    position: tuple[float, float, float]
    alpha: float
    beta: float
    gamma: float
    d: float

    def __post_init__(self) -> None:
        pos = _vector(self.position, 3, "position")
        object.__setattr__(self, "position", tuple(float(v) for v in pos))
        for name in ("alpha", "beta", "gamma"):
            object.__setattr__(self, name, number(getattr(self, name), name))
        object.__setattr__(self, "d", positive(self.d, "d"))

    @classmethod
    def look_at(cls, position, viewpoint, roll: float = 0.0) -> Camera:
        """The camera at ``position`` aimed at ``viewpoint``, at distance ``d`` from it.

        Seed, *Orthogonal Projection*::

            tan γ = (a - a_v) / (-(b - b_v))
            tan α = -(c - c_v) / √((a - a_v)² + (b - b_v)²)
            d     = √((a - a_v)² + (b - b_v)² + (c - c_v)²)

        read literally as ``γ = atan2(a - a_v, -(b - b_v))`` and
        ``α = atan2(-(c - c_v), √((a - a_v)² + (b - b_v)²))``. The printed signs are right
        in this reading: with ``cos α >= 0`` row 2 of C41,
        ``(-cos α sin γ, cos α cos γ, sin α)``, is then exactly ``(a_v - a) / d``, the unit
        vector from the camera to the viewpoint.

        Looking straight up or down (``a - a_v = b - b_v = 0``) the azimuth and the roll
        turn about the same axis and only their sum is determined: γ is set to 0, so that
        looking down (α = -π/2) has u east and w north, and ``roll`` carries any turn.

        Parameters
        ----------
        position, viewpoint : (3,) array_like
            The centre of projection ``a`` and the viewpoint ``a_v``, object coordinates.
        roll : float
            Roll β, radians.

        Raises
        ------
        DegenerateError
            ``position`` and ``viewpoint`` coincide: no direction of view.
        InputError
            A non-finite value or a shape other than (3,).
        """
        a = _vector(position, 3, "position")
        a_v = _vector(viewpoint, 3, "viewpoint")
        diff = a - a_v
        d = float(np.linalg.norm(diff))
        if d == 0.0:
            raise DegenerateError(
                f"camera position and viewpoint coincide at {a.tolist()}; "
                "expected two distinct points to define the viewline"
            )
        horizontal = float(np.hypot(diff[0], diff[1]))
        gamma = float(np.arctan2(diff[0], -diff[1])) if horizontal > 0.0 else 0.0
        alpha = float(np.arctan2(-diff[2], horizontal))
        return cls(tuple(a), alpha, number(roll, "roll"), gamma, d)

    @property
    def matrix(self) -> np.ndarray:
        """``C41 = Y(β) X(α) Z(γ)``, (3, 3): camera coordinates ``u = C41 (x - a)``.

        Its rows are the camera axes u (right), v (optical axis), w (up) in object
        coordinates.
        """
        return rotation.camera_matrix(self.alpha, self.beta, self.gamma)

    @property
    def viewpoint(self) -> np.ndarray:
        """The viewpoint ``a_v = a + d · v_axis``, (3,): the centre of the viewplane."""
        return np.asarray(self.position) + self.d * self.matrix[1]

    def to_camera(self, points) -> np.ndarray:
        """Camera coordinates ``u = C (x - a)`` of object points, (N, 3) or (3,).

        Raises
        ------
        InputError
            Points not of shape (3,) or (N, 3), or not finite.
        """
        pts, single = _points(points, 3, "points", allow_nan=False)
        u = (pts - np.asarray(self.position)) @ self.matrix.T
        return u[0] if single else u

    def project(self, points, parallel: bool = False) -> np.ndarray:
        """Project object points onto the viewplane (seed, *Orthogonal Projection*).

        Central projection::

            u = C (x - a),   r = d u / v,   t = d w / v

        and for ``parallel=True`` the parallel projection along the optical axis,
        ``r = u``, ``t = w``. At the viewpoint ``v = d``, so points in the viewplane through
        the viewpoint are mapped with scale one by both.

        Parameters
        ----------
        points : (N, 3) or (3,) array_like
            Object points, finite.
        parallel : bool
            Parallel instead of central projection.

        Returns
        -------
        (N, 2) or (2,) ndarray
            ``(r, t)``. In a central projection a point on or behind the camera's plane
            (``v <= 0``) has no image in front of the camera and gets ``(nan, nan)``. A
            parallel projection maps every point.

        Raises
        ------
        InputError
            Points not of shape (3,) or (N, 3), or not finite.
        """
        pts, single = _points(points, 3, "points", allow_nan=False)
        u = (pts - np.asarray(self.position)) @ self.matrix.T
        if parallel:
            rt = u[:, [0, 2]]
        else:
            v = u[:, 1]
            ok = v > 0.0
            rt = np.full((len(u), 2), np.nan)
            rt[ok] = self.d * u[ok][:, [0, 2]] / v[ok, None]
        return rt[0] if single else rt


def implicit_matrix(rt, d: float) -> np.ndarray:
    """The seed's completely linear implicit form of the central projection.

    Seed, *Orthogonal Projection*: for a viewplane point ``(r, t)`` at distance ``d``::

        A = [[-1, r/d,  0],
             [ 0, t/d, -1]],      u = C (x - a),      A u = 0

    ``A u = 0`` is ``r = d u / v`` and ``t = d w / v`` with the denominators multiplied
    out. It is linear in ``u``, hence in the elements of ``[C | -C a]`` once ``x`` is
    known: ``A (C x - C a) = 0`` gives two homogeneous linear equations per control point
    ``(x, r, t)`` in the twelve unknowns of ``[C | -C a]``. A resection stacks these two
    rows per point (``kron(A_i, [x_iᵀ, 1])`` against ``vec([C | -C a])``, row-major) into
    one system and solves it.

    Parameters
    ----------
    rt : (N, 2) or (2,) array_like
        Viewplane points, finite.
    d : float
        Viewplane distance, > 0.

    Returns
    -------
    (N, 2, 3) or (2, 3) ndarray
        One matrix ``A`` per point.

    Raises
    ------
    InputError
        Wrong shape, non-finite values or ``d <= 0``.
    """
    pts, single = _points(rt, 2, "rt", allow_nan=False)
    d = positive(d, "d")
    A = np.zeros((len(pts), 2, 3))
    A[:, 0, 0] = -1.0
    A[:, 0, 1] = pts[:, 0] / d
    A[:, 1, 1] = pts[:, 1] / d
    A[:, 1, 2] = -1.0
    return A[0] if single else A


def unroll_matrix(beta: float) -> np.ndarray:
    """Homography from the viewplane of a camera with roll β to that of the same camera with
    roll 0, (3, 3): ``[r0, t0, 1] = H @ [r, t, 1]``.

    ``C41 = Y(β) D41``, so ``u = Y(β) u0`` and, the optical axis being unchanged,
    ``r = r0 cos β - t0 sin β`` and ``t = r0 sin β + t0 cos β``; the inverse turns the
    viewplane back by β::

        H = [[ cos β, sin β, 0],
             [-sin β, cos β, 0],
             [     0,     0, 1]]

    Removing the roll first is what lets :class:`TiltedViewplane` use δ = -α for a
    rolled camera (the seed: the third rotation Y43 of T41 "can be replaced later by β in
    C41").
    """
    beta = number(beta, "beta")
    c, s = math.cos(beta), math.sin(beta)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


# --------------------------------------------------------------------------- tilted viewplane


@dataclass(frozen=True)
class TiltedViewplane:
    """The seed's tilted viewplane: the viewplane projected centrally onto a plane through
    the viewpoint turned by ``T41 = Z(ε) X(δ)``, like the tilted film plane of a studio
    camera (seed, *Tilted Image Angles* and *Non-Orthogonal Projection*).

    Parameters
    ----------
    delta : float
        δ, radians, the turn about the camera's u axis; |δ| < π/2.
    epsilon : float
        ε, radians, the turn about the plane's normal that follows δ; |ε| < π/2.
    d : float
        Distance of the viewplane from the centre of projection, > 0.

    Raises
    ------
    InputError
        A non-finite value, |δ| or |ε| >= π/2, or ``d <= 0``.

    Notes
    -----
    **The mapping.** In camera coordinates the centre of projection is the origin, the
    viewpoint is ``p_v = (0, d, 0)`` and the viewplane point ``(r, t)`` is ``(r, d, t)``.
    The rows of ``T = T41`` are the tilted plane's axes (f, g, h) and the plane is
    ``g = 0``: ``T[1] · (p - p_v) = 0``. The ray ``p = λ (r, d, t)`` meets it at
    ``λ = T[1]·p_v / T[1]·(r, d, t) = 1 / D``, and ``f = T[0]·(p - p_v)``,
    ``h = T[2]·(p - p_v)``. Worked out, these are the seed's formulas::

        D = 1 - (r/d) tan ε / cos δ + (t/d) tan δ
        f = [r / cos ε] / D
        h = [t / cos δ - r tan ε tan δ] / D

    and back, ``p = p_v + Tᵀ (f, 0, h)`` projected onto ``v = d``::

        E = 1 + (f/d) cos δ sin ε - (h/d) sin δ
        r = [f cos ε] / E
        t = [h cos δ + f sin ε sin δ] / E

    The derivation confirms every term of the printed formulas. As homographies,
    ``[f, h, 1] ∝ matrix @ [r, t, 1]`` and ``[r, t, 1] ∝ inverse_matrix @ [f, h, 1]``::

        matrix = [[1/cos ε,           0,        0],
                  [-tan ε tan δ,      1/cos δ,  0],
                  [-tan ε/(d cos δ),  tan δ/d,  1]]

        inverse_matrix = [[cos ε,             0,         0],
                          [sin ε sin δ,       cos δ,     0],
                          [cos δ sin ε / d,  -sin δ / d, 1]]

    Their last rows are the horizons: where ``D <= 0`` the ray does not reach the tilted
    plane in front of the camera, where ``E <= 0`` the tilted-plane point lies on or
    behind the camera's plane ``v = 0``. Such points map to NaN. The viewpoint maps to
    itself, ``(0, 0)``; objects near the tilted plane through it keep scale one, while the
    viewplane near its centre is stretched by ``1/cos ε`` in f and ``1/cos δ`` in h.

    **Why δ = -α makes verticals parallel.** A central projection onto a plane maps a
    family of parallel lines to parallel lines exactly when the plane contains their
    direction (their vanishing point is then at infinity). For a camera of elevation α
    and roll 0, ``C41 = X(α) Z(γ)``, and the object's vertical ``z1 = (0, 0, 1)`` has the
    camera coordinates ``C41 z1 = (0, sin α, cos α)``. The tilted plane's normal
    ``T[1]`` is ``(0, cos δ, sin δ)`` for ε = 0; its dot product with the vertical is
    ``cos δ sin α + sin δ cos α = sin(α + δ)``, zero for δ = -α. In the object frame the
    tilted plane's axes are the rows of ``T41 C41 = Z(ε) X(δ) X(α) Z(γ) = Z(ε + γ)`` for
    δ = -α: the normal ``(-sin(ε + γ), cos(ε + γ), 0)`` is horizontal, the plane is
    vertical, and ``h`` runs along z1, so verticals become lines of constant ``f``. With
    also ε = -γ the tilted plane is parallel to a façade ``y = const`` and shows it as a
    similarity (a front view). A rolled camera is first unrolled with
    :func:`unroll_matrix`.
    """

    delta: float
    epsilon: float
    d: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "delta", below_right_angle(self.delta, "delta"))
        object.__setattr__(self, "epsilon", below_right_angle(self.epsilon, "epsilon"))
        object.__setattr__(self, "d", positive(self.d, "d"))

    @property
    def matrix(self) -> np.ndarray:
        """Homography viewplane → tilted plane, (3, 3): ``[f, h, 1] ∝ matrix @ [r, t, 1]``."""
        de, ep, d = self.delta, self.epsilon, self.d
        return np.array(
            [
                [1.0 / math.cos(ep), 0.0, 0.0],
                [-math.tan(ep) * math.tan(de), 1.0 / math.cos(de), 0.0],
                [-math.tan(ep) / (d * math.cos(de)), math.tan(de) / d, 1.0],
            ]
        )

    @property
    def inverse_matrix(self) -> np.ndarray:
        """Homography tilted plane → viewplane, (3, 3):
        ``[r, t, 1] ∝ inverse_matrix @ [f, h, 1]``."""
        de, ep, d = self.delta, self.epsilon, self.d
        return np.array(
            [
                [math.cos(ep), 0.0, 0.0],
                [math.sin(ep) * math.sin(de), math.cos(de), 0.0],
                [math.cos(de) * math.sin(ep) / d, -math.sin(de) / d, 1.0],
            ]
        )

    def forward(self, rt) -> np.ndarray:
        """Viewplane ``(r, t)`` → tilted plane ``(f, h)`` with the seed's D formula.

        Parameters
        ----------
        rt : (N, 2) or (2,) array_like
            Viewplane points; NaN entries stay NaN.

        Returns
        -------
        (N, 2) or (2,) ndarray
            ``(f, h)``; NaN where ``D <= 0`` (beyond the horizon).

        Raises
        ------
        InputError
            Wrong shape or infinite values.
        """
        pts, single = _points(rt, 2, "rt", allow_nan=True)
        de, ep, d = self.delta, self.epsilon, self.d
        r, t = pts[:, 0], pts[:, 1]
        D = 1.0 - (r / d) * math.tan(ep) / math.cos(de) + (t / d) * math.tan(de)
        ok = D > 0.0
        fh = np.full_like(pts, np.nan)
        fh[ok, 0] = (r[ok] / math.cos(ep)) / D[ok]
        fh[ok, 1] = (t[ok] / math.cos(de) - r[ok] * math.tan(ep) * math.tan(de)) / D[ok]
        return fh[0] if single else fh

    def inverse(self, fh) -> np.ndarray:
        """Tilted plane ``(f, h)`` → viewplane ``(r, t)`` with the seed's E formula.

        Parameters
        ----------
        fh : (N, 2) or (2,) array_like
            Tilted-plane points; NaN entries stay NaN.

        Returns
        -------
        (N, 2) or (2,) ndarray
            ``(r, t)``; NaN where ``E <= 0`` (no image in front of the camera).

        Raises
        ------
        InputError
            Wrong shape or infinite values.
        """
        pts, single = _points(fh, 2, "fh", allow_nan=True)
        de, ep, d = self.delta, self.epsilon, self.d
        f, h = pts[:, 0], pts[:, 1]
        E = 1.0 + (f / d) * math.cos(de) * math.sin(ep) - (h / d) * math.sin(de)
        ok = E > 0.0
        rt = np.full_like(pts, np.nan)
        rt[ok, 0] = (f[ok] * math.cos(ep)) / E[ok]
        rt[ok, 1] = (h[ok] * math.cos(de) + f[ok] * math.sin(ep) * math.sin(de)) / E[ok]
        return rt[0] if single else rt


# --------------------------------------------------------------------------- pixel frame


@dataclass(frozen=True)
class PixelFrame:
    """An image of ``width`` x ``height`` pixels on the viewplane at distance ``focal_px``.

    Pixel coordinates are ``(col, row)``, x right, y down, pixel centres at integers,
    origin at the centre of the top-left pixel. The viewplane is measured in pixels and
    lies at ``d = focal_px`` from the centre of projection, so that a :class:`Camera` with
    ``d = focal_px`` projects straight into this frame. With the principal point
    ``(cx, cy)`` at the viewplane's origin::

        r = col - cx        (r to the right)
        t = cy - row        (t up)

    or, as homographies, ``[r, t, 1] = matrix @ [col, row, 1]`` and
    ``[col, row, 1] = inverse_matrix @ [r, t, 1]``::

        matrix = [[1,  0, -cx],        inverse_matrix = [[1,  0, cx],
                  [0, -1,  cy],                          [0, -1, cy],
                  [0,  0,   1]]                          [0,  0,  1]]

    In OpenCV's terms the intrinsic matrix is ``K = [[f, 0, cx], [0, f, cy], [0, 0, 1]]``
    for the camera axes (u, -w, v).

    Parameters
    ----------
    width, height : int
        Image size in pixels, > 0.
    focal_px : float
        Focal length in pixels (square pixels), > 0.
    principal_point : (2,) array_like or None
        ``(cx, cy)`` in pixel coordinates; by default the image centre
        ``((width - 1) / 2, (height - 1) / 2)``. Stored as a tuple.

    Raises
    ------
    InputError
        A size that is not a positive integer, a non-positive or non-finite focal length,
        or a principal point that is not a finite 2-vector.
    """

    width: int
    height: int
    focal_px: float
    principal_point: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            object.__setattr__(self, name, _size(getattr(self, name), name))
        object.__setattr__(self, "focal_px", positive(self.focal_px, "focal_px"))
        if self.principal_point is None:
            pp = ((self.width - 1) / 2.0, (self.height - 1) / 2.0)
        else:
            pp = tuple(float(v) for v in _vector(self.principal_point, 2, "principal_point"))
        object.__setattr__(self, "principal_point", pp)

    @classmethod
    def from_focal_mm(
        cls,
        width: int,
        height: int,
        focal_mm: float,
        sensor_width_mm: float,
        principal_point=None,
    ) -> PixelFrame:
        """Frame from a focal length and the sensor width along the image width, both in mm:
        ``focal_px = focal_mm · width / sensor_width_mm``."""
        focal_mm = positive(focal_mm, "focal_mm")
        sensor = positive(sensor_width_mm, "sensor_width_mm")
        width = _size(width, "width")
        return cls(width, height, focal_mm * width / sensor, principal_point)

    @classmethod
    def from_focal_35mm(
        cls, width: int, height: int, focal_35mm: float, principal_point=None
    ) -> PixelFrame:
        """Frame from a 35 mm-equivalent focal length (EXIF ``FocalLengthIn35mmFilm``).

        The equivalence refers to the diagonal, √(36² + 24²) = 43.27 mm for the
        36 mm x 24 mm frame (:data:`DIAGONAL_35MM`):
        ``focal_px = focal_35mm · √(width² + height²) / DIAGONAL_35MM``.
        """
        focal_35mm = positive(focal_35mm, "focal_35mm")
        width, height = _size(width, "width"), _size(height, "height")
        diagonal_px = math.hypot(width, height)
        return cls(width, height, focal_35mm * diagonal_px / DIAGONAL_35MM, principal_point)

    @property
    def d(self) -> float:
        """Viewplane distance in pixels: the focal length."""
        return self.focal_px

    @property
    def matrix(self) -> np.ndarray:
        """Homography pixels → viewplane, (3, 3): ``[r, t, 1] = matrix @ [col, row, 1]``."""
        cx, cy = self.principal_point
        return np.array([[1.0, 0.0, -cx], [0.0, -1.0, cy], [0.0, 0.0, 1.0]])

    @property
    def inverse_matrix(self) -> np.ndarray:
        """Homography viewplane → pixels, (3, 3): ``[col, row, 1] = inverse_matrix @ [r, t, 1]``."""
        cx, cy = self.principal_point
        return np.array([[1.0, 0.0, cx], [0.0, -1.0, cy], [0.0, 0.0, 1.0]])

    def to_viewplane(self, colrow) -> np.ndarray:
        """Pixel ``(col, row)`` → viewplane ``(r, t) = (col - cx, cy - row)``.

        Accepts (N, 2) or (2,); NaN entries stay NaN; raises
        :class:`~rectify.errors.InputError` for other shapes or infinite values.
        """
        pts, single = _points(colrow, 2, "colrow", allow_nan=True)
        cx, cy = self.principal_point
        rt = np.column_stack([pts[:, 0] - cx, cy - pts[:, 1]])
        return rt[0] if single else rt

    def to_pixels(self, rt) -> np.ndarray:
        """Viewplane ``(r, t)`` → pixel ``(col, row) = (cx + r, cy - t)``.

        Accepts (N, 2) or (2,); NaN entries stay NaN; raises
        :class:`~rectify.errors.InputError` for other shapes or infinite values.
        """
        pts, single = _points(rt, 2, "rt", allow_nan=True)
        cx, cy = self.principal_point
        colrow = np.column_stack([cx + pts[:, 0], cy - pts[:, 1]])
        return colrow[0] if single else colrow
