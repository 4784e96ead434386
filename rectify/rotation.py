"""Coordinate rotations, Euler sequences, single-axis rotation and angle helpers.

Reference: G. Hoffmann, *Euler Angles and Projections*, sections *Coordinate Rotations*
through *Angle between two Vectors* (the seed).

Conventions
-----------
- Vectors are column vectors; a matrix applies on the left; frames are right-handed.
- Rotations are **coordinate transformations** (passive): ``x2 = R21 @ x1`` expresses in
  frame 2 the vector given by its frame-1 coordinates ``x1``. Swapping the indices is
  transposing: ``R12 = R21.T``. The rows of ``R21`` are frame 2's axes written in frame 1.
- Positive angles turn the frame in the right-screw direction about the axis.
- The elementary rotations are the seed's::

      X21(a) = [[1, 0, 0], [0, cos a, sin a], [0, -sin a, cos a]]
      Y21(b) = [[cos b, 0, -sin b], [0, 1, 0], [sin b, 0, cos b]]
      Z21(c) = [[cos c, sin c, 0], [-sin c, cos c, 0], [0, 0, 1]]

- A sequence is named by its axes **in the order they are applied**, and its angles are
  given in the same order: ``matrix("zxy", (g, a, b)) == y(b) @ x(a) @ z(g)``.
  The seed's sequences:

  ==========  ========  ===================================  ======================
  name        sequence  angles (in order)                    matrix
  ==========  ========  ===================================  ======================
  camera      ``zxy``   azimuth γ, elevation α, roll β       C41 (D41 for β = 0)
  tilted      ``xz``    δ, ε                                 T41
  aircraft A  ``zyx``   yaw ψ, pitch θ, roll φ               A41
  aircraft B  ``zxy``   yaw ψ, roll Φ, pitch θ               B41
  gyro        ``xyz``   α, β, flywheel γ                     G41
  ==========  ========  ===================================  ======================

- Relation to active rotations (SciPy, most robotics code): the passive ``X21(a)`` is the
  transpose of the active rotation by ``a`` about x. Hence
  ``matrix(seq, angles) == Rotation.from_euler(seq.upper(), angles).as_matrix().T``
  (intrinsic, upper-case axes in SciPy).

Seed misprint
-------------
The printed gyro matrix G41 has the wrong sign in row 2, column 1: it prints
``cos(β) sin(γ)``, but ``Z(γ) Y(β) X(α)`` gives ``-cos(β) sin(γ)``. The closed forms
C41, D41, T41, A41 and the object-rotation matrices of ``MatObj3Da``/``MatObj3Db``
agree with the products of their elementary rotations. :func:`gyro` uses the product.

Angles are radians.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rectify.errors import InputError

__all__ = [
    "x",
    "y",
    "z",
    "matrix",
    "angles",
    "camera_matrix",
    "tilted_matrix",
    "aircraft_a",
    "aircraft_b",
    "gyro",
    "linearized",
    "axis_angle",
    "from_axis_angle",
    "rotate_about_axis",
    "align_axis",
    "angle_between",
    "atangens",
    "acosinus",
    "atan3",
    "CAMERA",
    "TILTED",
    "AIRCRAFT_A",
    "AIRCRAFT_B",
    "GYRO",
]

CAMERA = "zxy"
"""Camera sequence C41: azimuth γ about z, elevation α about x, roll β about y."""
TILTED = "xz"
"""Tilted-image sequence T41 (with Y43 = I): δ about x, then ε about z."""
AIRCRAFT_A = "zyx"
"""Aircraft A41: yaw ψ about z, pitch θ about y, roll φ about x (gimbal lock at cos θ = 0)."""
AIRCRAFT_B = "zxy"
"""Aircraft B41: yaw ψ about z, roll Φ about x, pitch θ about y (gimbal lock at cos Φ = 0)."""
GYRO = "xyz"
"""Gyro G41: α about x, β about y (cardan frames), flywheel γ about z."""

_AXES = {"x": 0, "y": 1, "z": 2}

#: Below this value of cos(middle angle) (Tait-Bryan) or sin(middle angle) (proper Euler)
#: :func:`angles` treats the matrix as gimbal-locked and sets the last angle to zero.
GIMBAL_TOLERANCE = 1e-12


# --------------------------------------------------------------------------- elementary


def _finite(value, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected finite values, got {value!r}")
    return arr


def _elementary(axis: int, angle) -> np.ndarray:
    """Passive elementary rotation about ``axis`` (0, 1, 2) by ``angle``; shape (..., 3, 3).

    For every axis, with ``(i, j, k)`` the cyclic order starting at the axis,
    ``R[j, j] = R[k, k] = cos``, ``R[j, k] = sin``, ``R[k, j] = -sin``. For y this gives
    the seed's "different sign pattern" (``R[0, 2] = -sin``) without a special case.
    """
    a = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    j, k = (axis + 1) % 3, (axis + 2) % 3
    out[..., axis, axis] = 1.0
    out[..., j, j] = c
    out[..., k, k] = c
    out[..., j, k] = s
    out[..., k, j] = -s
    return out


def x(a) -> np.ndarray:
    """The seed's X21(α): coordinate rotation about the x axis. Broadcasts over ``a``."""
    return _elementary(0, _finite(a, "x angle"))


def y(b) -> np.ndarray:
    """The seed's Y21(β): coordinate rotation about the y axis. Broadcasts over ``b``."""
    return _elementary(1, _finite(b, "y angle"))


def z(c) -> np.ndarray:
    """The seed's Z21(γ): coordinate rotation about the z axis. Broadcasts over ``c``."""
    return _elementary(2, _finite(c, "z angle"))


# --------------------------------------------------------------------------- sequences


def _parse(sequence: str, max_len: int | None = None) -> list[int]:
    if not isinstance(sequence, str) or not sequence:
        raise InputError(f"expected a sequence of axis letters such as 'zxy', got {sequence!r}")
    axes = []
    for letter in sequence:
        if letter not in _AXES:
            raise InputError(
                f"unknown axis {letter!r} in sequence {sequence!r}; expected the letters x, y, z"
            )
        axes.append(_AXES[letter])
    for first, second in zip(axes, axes[1:]):
        if first == second:
            raise InputError(
                f"sequence {sequence!r} turns twice in a row about the same axis; "
                "merge the two angles"
            )
    if max_len is not None and len(axes) > max_len:
        raise InputError(
            f"sequence {sequence!r} has {len(axes)} axes; angles() handles at most {max_len}"
        )
    return axes


def _parse_with_angles(sequence: str, angles) -> list[int]:
    """The axes of ``sequence``, checking that ``angles`` has one angle per axis."""
    axes = _parse(sequence)
    try:
        n_angles = len(angles)
    except TypeError:
        raise InputError(f"expected {len(axes)} angles for {sequence!r}, got {angles!r}") from None
    if n_angles != len(axes):
        raise InputError(
            f"sequence {sequence!r} needs {len(axes)} angles, got {n_angles}: {angles!r}"
        )
    return axes


def matrix(sequence: str, angles: Sequence[float]) -> np.ndarray:
    """Rotation matrix of an axis sequence, axes and angles in the order applied.

    ``matrix("zxy", (g, a, b)) = Y(b) @ X(a) @ Z(g)``: the first axis is applied first,
    so its matrix stands rightmost. Any number of axes is accepted (no axis twice in a
    row). Angles may be arrays of one common shape; the result then has shape (..., 3, 3).

    Parameters
    ----------
    sequence : str
        Axis letters, e.g. ``"zxy"`` (camera C41), ``"xz"`` (tilted T41).
    angles : sequence of float or arrays
        One angle (radians) per axis, in the same order.
    """
    axes = _parse_with_angles(sequence, angles)
    result = None
    for axis, angle in zip(axes, angles):
        e = _elementary(axis, _finite(angle, f"angle for {sequence!r}"))
        result = e if result is None else e @ result
    return result


def camera_matrix(alpha: float, beta: float, gamma: float) -> np.ndarray:
    """Camera C41 = Y(β) X(α) Z(γ): elevation α, roll β, azimuth γ (D41 when β = 0)."""
    return matrix(CAMERA, (gamma, alpha, beta))


def tilted_matrix(delta: float, epsilon: float) -> np.ndarray:
    """Tilted image T41 = Z(ε) X(δ) (the seed sets Y43 = I)."""
    return matrix(TILTED, (delta, epsilon))


def aircraft_a(psi: float, theta: float, phi: float) -> np.ndarray:
    """Aircraft A41 = X(φ) Y(θ) Z(ψ): yaw ψ, pitch θ, roll φ."""
    return matrix(AIRCRAFT_A, (psi, theta, phi))


def aircraft_b(psi: float, Phi: float, theta: float) -> np.ndarray:
    """Aircraft B41 = Y(θ) X(Φ) Z(ψ): yaw ψ, roll Φ, pitch θ."""
    return matrix(AIRCRAFT_B, (psi, Phi, theta))


def gyro(alpha: float, beta: float, gamma: float) -> np.ndarray:
    """Gyro G41 = Z(γ) Y(β) X(α). The seed's printed element (2, 1) has the wrong sign."""
    return matrix(GYRO, (alpha, beta, gamma))


def _check_rotation(R, name: str = "R") -> np.ndarray:
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3):
        raise InputError(f"{name}: expected a (3, 3) rotation matrix, got shape {R.shape}")
    if not np.all(np.isfinite(R)):
        raise InputError(f"{name}: expected finite values, got {R.tolist()}")
    err = np.abs(R @ R.T - np.eye(3)).max()
    if err > 1e-6 or np.linalg.det(R) < 0:
        raise InputError(
            f"{name}: expected an orthonormal matrix with determinant +1, got "
            f"|R Rᵀ - I| = {err:.3g}, det = {np.linalg.det(R):.6g}"
        )
    return R


def _active_angle(Q: np.ndarray, axis: int) -> float:
    """Angle of an active rotation ``Q`` about ``axis``, read from its skew and trace parts."""
    j, k = (axis + 1) % 3, (axis + 2) % 3
    return float(np.arctan2(Q[k, j] - Q[j, k], Q[j, j] + Q[k, k]))


def _active(axis: int, angle: float) -> np.ndarray:
    return _elementary(axis, angle).T


def angles(sequence: str, R) -> tuple[float, ...]:
    """Angles of a rotation matrix in a sequence of one, two or three axes; inverse of
    :func:`matrix`, angles in the same order as the axes.

    Uses atan2 throughout. Ranges: for a Tait-Bryan sequence (three different axes) the
    middle angle is in [-π/2, π/2], for a proper Euler sequence (first axis = last) in
    [0, π]; the others in (-π, π].

    At gimbal lock (cos of the Tait-Bryan middle angle, or sin of the proper-Euler middle
    angle, below :data:`GIMBAL_TOLERANCE`) only the sum or difference of the first and
    last angles is determined: the **last angle is set to 0** and the first carries the
    whole turn. Elsewhere the last angle is computed from the residual rotation
    ``R_j(b)ᵀ R_i(a)ᵀ Rᵀ`` rather than from matrix elements of its own, so that
    ``matrix(seq, angles(seq, R))`` reproduces ``R`` to rounding also close to the lock.

    For one- and two-axis sequences ``R`` must be of that form; otherwise
    :class:`~rectify.errors.InputError` states the deviation.
    """
    axes = _parse(sequence, max_len=3)
    R = _check_rotation(R)
    # the nearest orthonormal matrix (polar factor): a matrix accepted with a small
    # orthonormality error is still a rotation of any three-axis form
    U, _, Vt = np.linalg.svd(R)
    R = U @ Vt
    M = R.T  # active form: M = Rot_1(a1) @ Rot_2(a2) @ Rot_3(a3)
    if len(axes) == 1:
        result: tuple[float, ...] = (_active_angle(M, axes[0]),)
    elif len(axes) == 2:
        i, j = axes
        # M = Rot_i(a) Rot_j(b), so column j of M is e_j turned about e_i by a.
        col = M[:, j]
        a = float(np.arctan2(np.cross(np.eye(3)[j], col)[i], col[j]))
        b = _active_angle(_active(i, a).T @ M, j)
        result = (a, b)
    else:
        result = _three_axis_angles(M, *axes)
    back = matrix(sequence, result)
    dev = np.abs(back - R).max()
    if dev > 1e-8:
        raise InputError(
            f"the matrix is not a rotation of the form {sequence!r} (closest angles leave a "
            f"deviation of {dev:.3g})"
        )
    return tuple(float(v) for v in result)


def _three_axis_angles(M: np.ndarray, i: int, j: int, last: int) -> tuple[float, float, float]:
    proper = last == i
    k = 3 - i - j  # the axis not named in the first two
    s = 1.0 if (j - i) % 3 == 1 else -1.0  # +1 if (i, j, k) is a cyclic order
    if proper:
        # M = Rot_i(a) Rot_j(b) Rot_i(c); M[i, i] = cos b.
        sin_b = np.hypot(M[i, j], M[i, k])
        b = np.arctan2(sin_b, M[i, i])
        locked = sin_b < GIMBAL_TOLERANCE
        if not locked:
            a = np.arctan2(M[j, i], -s * M[k, i])
    else:
        # M = Rot_i(a) Rot_j(b) Rot_k(c); M[i, k] = s sin b.
        cos_b = np.hypot(M[i, i], M[i, j])
        b = np.arctan2(s * M[i, k], cos_b)
        locked = cos_b < GIMBAL_TOLERANCE
        if not locked:
            a = np.arctan2(-s * M[j, k], M[k, k])
    if locked:
        c = 0.0
        a = _active_angle(M @ _active(j, b).T, i)
    else:
        c = _active_angle(_active(j, b).T @ _active(i, a).T @ M, last)
    return float(a), float(b), float(c)


def linearized(sequence: str, angles: Sequence[float]) -> np.ndarray:
    """Small-angle linearisation of :func:`matrix` (seed, *Matrix Features*).

    With ``sin a ≈ a``, ``cos a ≈ 1`` and products of angles neglected, every elementary
    rotation becomes ``I - [a e_axis]×`` and their product the sum::

        L = I - [w]×,   w = Σ angle_k · e_(axis k)

    so linearised matrices commute: the order of the sequence no longer matters. ``L``
    differs from :func:`matrix` by second-order terms and is orthonormal only to first
    order.
    """
    axes = _parse_with_angles(sequence, angles)
    w = np.zeros(3)
    for axis, angle in zip(axes, angles):
        w[axis] += float(_finite(angle, "angle"))
    return np.eye(3) - _skew(w)


def _skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrix: ``_skew(v) @ u == np.cross(v, u)``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


# --------------------------------------------------------------------------- single axis


def axis_angle(R) -> tuple[np.ndarray, float]:
    """Single-axis form of a coordinate rotation: ``R == from_axis_angle(n, eta)``.

    ``n`` is a unit vector and ``eta`` in [0, π] the angle by which the frame turns about
    ``n`` (right screw). The seed (after Hoschek and Lasser) gives
    ``eta = arccos((trace - 1) / 2)`` and ``n = (a32 - a23, a13 - a31, a21 - a12) / (2 sin
    eta)`` for the object-rotation (active) matrix; a coordinate rotation is its
    transpose, which flips the sign of that vector. Both of the seed's formulas lose all
    precision near 0 and π, so this uses instead::

        v   = (a23 - a32, a31 - a13, a12 - a21)     # = 2 sin(eta) n for R passive
        eta = atan2(|v| / 2, (trace - 1) / 2)

    and, when ``eta`` is close to π where ``v`` vanishes, the symmetric part
    ``(R + Rᵀ)/2 = cos(eta) I + (1 - cos eta) n nᵀ``: ``n`` is its largest column
    normalised, with the sign taken from ``v`` (and, at exactly π, chosen with its largest
    component positive). At ``eta = 0`` the axis is undetermined and ``(0, 0, 1)`` is
    returned.
    """
    R = _check_rotation(R)
    v = np.array([R[1, 2] - R[2, 1], R[2, 0] - R[0, 2], R[0, 1] - R[1, 0]])
    sin2 = np.linalg.norm(v)  # 2 sin(eta)
    cos2 = np.trace(R) - 1.0  # 2 cos(eta)
    eta = float(np.arctan2(sin2, cos2))
    if sin2 == 0.0 and cos2 > 0:
        return np.array([0.0, 0.0, 1.0]), 0.0
    if cos2 > -1.0:  # eta < 2π/3: v carries the axis to full precision
        return v / sin2, eta
    S = 0.5 * (R + R.T) - np.cos(eta) * np.eye(3)  # = (1 - cos eta) n nᵀ
    col = int(np.argmax(np.diag(S)))
    n = S[:, col] / np.sqrt(S[col, col] * (1.0 - np.cos(eta)))
    n /= np.linalg.norm(n)
    ref = v if sin2 > 0 else n * np.sign(n[np.argmax(np.abs(n))])
    if n @ ref < 0:
        n = -n
    return n, eta


def from_axis_angle(n, eta: float) -> np.ndarray:
    """Coordinate rotation turning the frame by ``eta`` about the axis ``n`` (right screw).

    ``R = cos(eta) I + (1 - cos eta) n nᵀ - sin(eta) [n]×`` (the transpose of Rodrigues'
    active rotation). ``from_axis_angle((1, 0, 0), a) == x(a)``.
    """
    n = _unit(n, "axis n")
    eta = float(_finite(eta, "angle eta"))
    return np.cos(eta) * np.eye(3) + (1.0 - np.cos(eta)) * np.outer(n, n) - np.sin(eta) * _skew(n)


def _unit(v, name: str) -> np.ndarray:
    v = _finite(v, name)
    if v.shape != (3,):
        raise InputError(f"{name}: expected a 3-vector, got shape {v.shape}")
    norm = np.linalg.norm(v)
    if norm == 0.0:
        raise InputError(f"{name}: expected a non-zero vector, got {v.tolist()}")
    return v / norm


def rotate_about_axis(points, p, n, eta: float) -> np.ndarray:
    """Body rotation of object points about the axis through ``p`` along ``n`` (seed,
    *Body Rotation about an Axis*); right-screw positive ``eta``.

    Per point ``x1``: ``r = x1 - p``, ``u = (rᵀn) n``, ``a = r - u``, ``b = n × a``,
    ``x2 = p + u + a cos(eta) + b sin(eta)``. This is an *active* rotation of the points:
    for ``p = 0`` it equals ``from_axis_angle(n, eta).T @ x1``.

    Parameters
    ----------
    points : (3,) or (N, 3) array
    p : (3,) array, a point of the axis
    n : (3,) array, the axis direction (normalised here)
    eta : float, radians
    """
    pts = _finite(points, "points")
    single = pts.ndim == 1
    pts = np.atleast_2d(pts)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"points: expected shape (3,) or (N, 3), got {np.shape(points)}")
    p = _finite(p, "axis point p")
    if p.shape != (3,):
        raise InputError(f"axis point p: expected a 3-vector, got shape {p.shape}")
    n = _unit(n, "axis n")
    eta = float(_finite(eta, "angle eta"))
    r = pts - p
    u = (r @ n)[:, None] * n
    a = r - u
    b = np.cross(n, a)
    out = p + u + a * np.cos(eta) + b * np.sin(eta)
    return out[0] if single else out


def align_axis(n) -> tuple[float, float]:
    """Yaw ψ and pitch θ of the A sequence that put the body z4 axis along ``n`` (seed,
    *Aligning a Body Axis*); the roll φ is free and taken as 0.

    ``ψ = atan2(n_y, n_x)``, ``θ = atan2(√(n_x² + n_y²), n_z)``; for ``n`` along ±z the
    yaw is 0 and θ is 0 (up) or π (straight down). Then row 3 of
    ``aircraft_a(ψ, θ, 0)`` (z4 written in frame 1) equals ``n / |n|``.
    """
    n = _unit(n, "normal n")
    r = float(np.hypot(n[0], n[1]))
    if r > 1e-16:
        return float(np.arctan2(n[1], n[0])), float(np.arctan2(r, n[2]))
    return 0.0, (np.pi if n[2] < 0 else 0.0)


def angle_between(a, b) -> np.ndarray | float:
    """Angle in [0, π] between vectors: ``atan2(|a × b|, a · b)`` (seed, ``Angle2``).

    Accurate also for tiny and nearly opposite vectors, where ``arccos`` of the
    normalised dot product is not. Broadcasts over leading axes of (..., 3) arrays.
    """
    a = _finite(a, "vector a")
    b = _finite(b, "vector b")
    if a.shape[-1:] != (3,) or b.shape[-1:] != (3,):
        raise InputError(f"expected 3-vectors, got shapes {a.shape} and {b.shape}")
    for name, v in (("a", a), ("b", b)):
        if np.any(np.linalg.norm(v, axis=-1) == 0.0):
            raise InputError(f"vector {name}: the angle to a zero vector is undefined")
    ang = np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))
    return float(ang) if np.ndim(ang) == 0 else ang


# --------------------------------------------------------------------------- atan helpers


def atangens(n, d):
    """The seed's ``Atangens``: ``atan2(n, d)`` in (-π, π], element-wise.

    Raises :class:`~rectify.errors.InputError` where the seed sets ``flag = 1``:
    both ``|n|`` and ``|d|`` at most 1e-16 (no direction).
    """
    n = _finite(n, "numerator n")
    d = _finite(d, "denominator d")
    bad = (np.abs(n) <= 1e-16) & (np.abs(d) <= 1e-16)
    if np.any(bad):
        idx = np.argwhere(np.broadcast_to(bad, np.broadcast_shapes(n.shape, d.shape)))
        where = f" at index {tuple(int(v) for v in idx[0])}" if n.ndim or d.ndim else ""
        raise InputError(f"atangens: both arguments are zero{where}; no angle is defined")
    out = np.arctan2(n, d)
    return float(out) if out.ndim == 0 else out


def acosinus(value):
    """The seed's ``Acosinus``: ``arccos`` through ``atangens(sqrt(1 - x²), x)``, in [0, π].

    Raises :class:`~rectify.errors.InputError` where the seed sets ``flag = 1``
    (``x² > 1``).
    """
    v = _finite(value, "cosine")
    bad = v * v > 1.0
    if np.any(bad):
        first = float(v[bad].flat[0]) if v.ndim else float(v)
        raise InputError(f"acosinus: expected a cosine in [-1, 1], got {first!r}")
    out = np.arctan2(np.sqrt(1.0 - v * v), v)
    return float(out) if out.ndim == 0 else out


def atan3(n: float, d: float, previous: float) -> float:
    """The seed's ``Atan3``: the solution of ``tan(a) = n / d`` that continues ``previous``.

    Newton's iteration on ``g(a) = d sin a - n cos a`` started at the previous value
    (seed, *Aircraft Simulation*)::

        a ← a - (d sin a - n cos a) / (d cos a + n sin a)

    The zeros of ``g`` are ``atan2(n, d) + kπ``; started within about 66° of one, Newton
    converges to it, so the result moves continuously with ``n`` and ``d`` and never
    jumps by 2π at ±π (it may differ from ``atan2`` by a multiple of π, which is what
    keeps a converted Euler angle continuous). The seed takes three steps; this iterates
    to convergence (at most 8 steps) and, where Newton does not settle on the branch of
    ``atan2(n, d) + kπ`` nearest ``previous`` (a start further away), takes that branch.
    With ``n = d = 0`` there is no information and ``previous`` is returned.
    """
    n, d, a = float(n), float(d), float(previous)
    if not (np.isfinite(n) and np.isfinite(d) and np.isfinite(a)):
        raise InputError(f"atan3: expected finite values, got n={n}, d={d}, previous={a}")
    if n == 0.0 and d == 0.0:
        return a
    base = float(np.arctan2(n, d))
    nearest = base + np.pi * np.round((a - base) / np.pi)
    for _ in range(8):
        s, c = np.sin(a), np.cos(a)
        den = d * c + n * s
        if den == 0.0:
            break
        step = (d * s - n * c) / den
        a -= step
        if abs(step) <= 1e-15 * max(1.0, abs(a)):
            break
    if not abs(a - nearest) < 1e-9:
        return float(nearest)
    return float(a)
