"""The paper's camera: look-at angles, central and parallel projection, the tilted
viewplane, and the pixel frame that ties the viewplane to an image.

Conventions
-----------
Vectors are column vectors, a matrix applies on the left, frames are right-handed;
rotations are passive, ``x2 = R21 @ x1`` (:mod:`rectify.rotation`).

- **Object frame 1**: x right or east, y north, z up.
- **Camera frame 4**: ``u = (u, v, w) = C41 (x - a)`` for a camera at ``a``,
  ``C41 = Y(β) X(α) Z(γ)``: u right, v along the optical axis (forward), w up; the camera
  looks along row 2 of C41, ``(-cos α sin γ, cos α cos γ, sin α)``. Azimuth γ turns
  counter-clockwise seen from above (γ = 0 looks north, π/2 west); elevation α is
  positive looking up; roll β turns the camera clockwise seen from behind, so the scene
  turns counter-clockwise on the viewplane.
- **Viewplane** ``(r, t)``: the plane ``v = d``; r right (along u), t up (along w), origin at
  the viewpoint ``a + d · (row 2 of C41)``.
- **Tilted viewplane** ``(f, h)``: through the viewpoint, axes the rows of
  ``T41 = Z(ε) X(δ)`` in the camera frame, the plane ``g = 0``.
- **Pixel frame** ``(col, row) = (x, y)``: pixel centres, origin at the top-left pixel's
  centre, x right, y down (OpenCV and scikit-image).

The chain is ``x --Camera.project--> (r, t) --TiltedViewplane.forward--> (f, h)`` and
``(col, row) --PixelFrame.to_viewplane--> (r, t)``. Mappings take (N, 2) (objects (N, 3))
or one point (2,) ((3,)) and return as many dimensions; what they cannot map (behind the
camera, beyond a horizon) is NaN, and a NaN given to a 2D mapping stays NaN.

Reference: the paper, sections *Camera Angles*, *Tilted Image Angles*, *Orthogonal
Projection*, *Non-Orthogonal Projection*; derivations in ``docs/viewplane.md``.

>>> import numpy as np
>>> cam = Camera.look_at((0.0, -10.0, 0.0), (0.0, 0.0, 0.0))
>>> np.allclose(cam.project([[1.0, 0.0, 2.0]]), [[1.0, 2.0]])
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rectify import rotation
from rectify.checks import below_right_angle, number, positive
from rectify.errors import DegenerateError, InputError

__all__ = ["Camera", "TiltedViewplane", "PixelFrame", "implicit_matrix", "unroll_matrix",
           "DIAGONAL_35MM"]

#: Diagonal of the 36 mm x 24 mm frame (43.27 mm), to which 35 mm-equivalent focal lengths
#: refer.
DIAGONAL_35MM = math.hypot(36.0, 24.0)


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


@dataclass(frozen=True)
class Camera:
    """The paper's camera (*Orthogonal Projection*): centre ``position`` = ``a``, rotated by
    ``C41 = Y(β) X(α) Z(γ)`` (elevation ``alpha``, roll ``beta``, azimuth ``gamma``,
    radians), viewplane at distance ``d`` > 0 (the focal length in pixels gives a viewplane
    in pixels, :class:`PixelFrame`). Objects near the viewplane map with scale one."""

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
        """The camera at ``position`` = ``a`` aimed at ``viewpoint`` = ``a_v`` (the paper,
        *Orthogonal Projection*)::

            γ = atan2(a - a_v, -(b - b_v)),   α = atan2(-(c - c_v), √((a - a_v)² + (b - b_v)²)),
            d = |a - a_v|

        Straight up or down γ = 0 (looking down: u east, w north) and ``roll`` carries the
        turn. Coincident points raise :class:`~rectify.errors.DegenerateError`.
        """
        a = _vector(position, 3, "position")
        a_v = _vector(viewpoint, 3, "viewpoint")
        diff = a - a_v
        d = float(np.linalg.norm(diff))
        if d == 0.0:
            raise DegenerateError(f"camera position and viewpoint coincide at {a.tolist()}; "
                                  "expected two distinct points to define the viewline")
        horizontal = float(np.hypot(diff[0], diff[1]))
        gamma = float(np.arctan2(diff[0], -diff[1])) if horizontal > 0.0 else 0.0
        alpha = float(np.arctan2(-diff[2], horizontal))
        return cls(tuple(a), alpha, number(roll, "roll"), gamma, d)

    @property
    def matrix(self) -> np.ndarray:
        """``C41``: ``u = C41 (x - a)``; rows u (right), v (optical axis), w (up)."""
        return rotation.camera_matrix(self.alpha, self.beta, self.gamma)

    @property
    def viewpoint(self) -> np.ndarray:
        """The viewpoint ``a_v = a + d · v_axis``: the centre of the viewplane."""
        return np.asarray(self.position) + self.d * self.matrix[1]

    def to_camera(self, points) -> np.ndarray:
        """Camera coordinates ``u = C (x - a)`` of finite object points, (N, 3) or (3,)."""
        pts, single = _points(points, 3, "points", allow_nan=False)
        u = (pts - np.asarray(self.position)) @ self.matrix.T
        return u[0] if single else u

    def project(self, points, parallel: bool = False) -> np.ndarray:
        """Viewplane ``(r, t)`` of finite object points (the paper, *Orthogonal Projection*):
        ``u = C (x - a)``, ``r = d u / v``, ``t = d w / v``, NaN for ``v <= 0``; with
        ``parallel``, ``r = u``, ``t = w``."""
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
    """The paper's linear implicit form of the central projection (*Orthogonal
    Projection*), (N, 2, 3) or (2, 3) for viewplane points (N, 2) or (2,)::

        A = [[-1, r/d,  0],
             [ 0, t/d, -1]],      A u = 0 for u = C (x - a)

    linear in ``[C | -C a]``: a resection stacks ``kron(A_i, [x_iᵀ, 1])`` against
    ``vec([C | -C a])`` (row-major).
    """
    pts, single = _points(rt, 2, "rt", allow_nan=False)
    d = positive(d, "d")
    A = np.zeros((len(pts), 2, 3))
    A[:, [0, 1], [0, 2]] = -1.0
    A[:, :, 1] = pts / d
    return A[0] if single else A


def unroll_matrix(beta: float) -> np.ndarray:
    """Homography viewplane of roll β → viewplane of roll 0, ``[r0, t0, 1] = H [r, t, 1]``,
    ``H = Z21(β) = [[cos β, sin β, 0], [-sin β, cos β, 0], [0, 0, 1]]`` (``C41 = Y(β) D41``):
    what lets :class:`TiltedViewplane` use δ = -α for a rolled camera."""
    return rotation.z(number(beta, "beta"))


@dataclass(frozen=True)
class TiltedViewplane:
    """The paper's tilted viewplane (*Tilted Image Angles*, *Non-Orthogonal Projection*):
    the viewplane projected centrally onto the plane through the viewpoint turned by
    ``T41 = Z(ε) X(δ)``, |δ|, |ε| < π/2, at distance ``d`` > 0::

        D = 1 - (r/d) tan ε / cos δ + (t/d) tan δ,   f = [r / cos ε] / D,
                                                     h = [t / cos δ - r tan ε tan δ] / D
        E = 1 + (f/d) cos δ sin ε - (h/d) sin δ,     r = [f cos ε] / E,
                                                     t = [h cos δ + f sin ε sin δ] / E

    NaN where ``D <= 0`` or ``E <= 0`` (beyond the horizons). δ = -α makes an elevated
    camera's verticals parallel, with also ε = -γ a front view of a façade ``y = const``
    (derivations in ``docs/viewplane.md``).

    >>> tv = TiltedViewplane(-0.3, 0.1, 1000.0)
    >>> np.allclose(tv.inverse(tv.forward([120.0, -40.0])), [120.0, -40.0])
    True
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
        """``[f, h, 1] ∝ matrix @ [r, t, 1]``."""
        de, ep, d = self.delta, self.epsilon, self.d
        return np.array([[1.0 / math.cos(ep), 0.0, 0.0],
                         [-math.tan(ep) * math.tan(de), 1.0 / math.cos(de), 0.0],
                         [-math.tan(ep) / (d * math.cos(de)), math.tan(de) / d, 1.0]])

    @property
    def inverse_matrix(self) -> np.ndarray:
        """``[r, t, 1] ∝ inverse_matrix @ [f, h, 1]``."""
        de, ep, d = self.delta, self.epsilon, self.d
        return np.array([[math.cos(ep), 0.0, 0.0],
                         [math.sin(ep) * math.sin(de), math.cos(de), 0.0],
                         [math.cos(de) * math.sin(ep) / d, -math.sin(de) / d, 1.0]])

    def forward(self, rt) -> np.ndarray:
        """Viewplane ``(r, t)`` → tilted plane ``(f, h)`` (the D formula, :attr:`matrix`)."""
        return _homography(self.matrix, rt, "rt")

    def inverse(self, fh) -> np.ndarray:
        """Tilted plane ``(f, h)`` → viewplane ``(r, t)`` (the E formula)."""
        return _homography(self.inverse_matrix, fh, "fh")


def _homography(H: np.ndarray, points, name: str) -> np.ndarray:
    """``H @ [p, 1]`` divided by its last element where that is > 0, NaN elsewhere."""
    pts, single = _points(points, 2, name, allow_nan=True)
    p = pts @ H[:, :2].T + H[:, 2]
    ok = p[:, 2] > 0.0
    out = np.full((len(pts), 2), np.nan)
    out[ok] = p[ok, :2] / p[ok, 2:]
    return out[0] if single else out


@dataclass(frozen=True)
class PixelFrame:
    """An image of ``width`` x ``height`` pixels on the viewplane at ``d = focal_px``
    (square pixels), principal point ``(cx, cy)`` (default the centre of the pixel grid,
    ``((width - 1) / 2, (height - 1) / 2)``) at the viewplane's origin::

        r = col - cx,   t = cy - row

    so a :class:`Camera` with ``d = focal_px`` projects straight into this frame. In
    OpenCV's terms ``K = [[f, 0, cx], [0, f, cy], [0, 0, 1]]`` for the axes (u, -w, v).

    >>> frame = PixelFrame(640, 480, 500.0)
    >>> frame.principal_point, frame.to_viewplane([319.5, 0.0]).tolist()
    ((319.5, 239.5), [0.0, 239.5])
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
    def from_focal_mm(cls, width: int, height: int, focal_mm: float, sensor_width_mm: float,
                      principal_point=None) -> PixelFrame:
        """``focal_px = focal_mm · width / sensor_width_mm``."""
        focal_mm = positive(focal_mm, "focal_mm")
        sensor = positive(sensor_width_mm, "sensor_width_mm")
        width = _size(width, "width")
        return cls(width, height, focal_mm * width / sensor, principal_point)

    @classmethod
    def from_focal_35mm(cls, width: int, height: int, focal_35mm: float,
                        principal_point=None) -> PixelFrame:
        """``focal_px = focal_35mm · √(width² + height²) / DIAGONAL_35MM`` (EXIF
        ``FocalLengthIn35mmFilm`` refers to the diagonal)."""
        focal_35mm = positive(focal_35mm, "focal_35mm")
        width, height = _size(width, "width"), _size(height, "height")
        return cls(width, height, focal_35mm * math.hypot(width, height) / DIAGONAL_35MM,
                   principal_point)

    @property
    def d(self) -> float:
        """Viewplane distance in pixels: the focal length."""
        return self.focal_px

    @property
    def matrix(self) -> np.ndarray:
        """``[r, t, 1] = matrix @ [col, row, 1]``."""
        cx, cy = self.principal_point
        return np.array([[1.0, 0.0, -cx], [0.0, -1.0, cy], [0.0, 0.0, 1.0]])

    @property
    def inverse_matrix(self) -> np.ndarray:
        """``[col, row, 1] = inverse_matrix @ [r, t, 1]``."""
        cx, cy = self.principal_point
        return np.array([[1.0, 0.0, cx], [0.0, -1.0, cy], [0.0, 0.0, 1.0]])

    def to_viewplane(self, colrow) -> np.ndarray:
        """Pixel ``(col, row)`` → viewplane ``(r, t) = (col - cx, cy - row)``."""
        pts, single = _points(colrow, 2, "colrow", allow_nan=True)
        cx, cy = self.principal_point
        rt = np.column_stack([pts[:, 0] - cx, cy - pts[:, 1]])
        return rt[0] if single else rt

    def to_pixels(self, rt) -> np.ndarray:
        """Viewplane ``(r, t)`` → pixel ``(col, row) = (cx + r, cy - t)``."""
        pts, single = _points(rt, 2, "rt", allow_nan=True)
        cx, cy = self.principal_point
        colrow = np.column_stack([cx + pts[:, 0], cy - pts[:, 1]])
        return colrow[0] if single else colrow
