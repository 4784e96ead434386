"""Coordinate rotations, Euler sequences, single-axis rotation and angle helpers.

Conventions
-----------
Vectors are column vectors, a matrix applies on the left, frames are right-handed.
Rotations are **coordinate transformations** (passive): ``x2 = R21 @ x1`` expresses in
frame 2 the vector whose frame-1 coordinates are ``x1``; the rows of ``R21`` are frame 2's
axes in frame 1 and ``R12 = R21.T``. Positive angles turn the frame in the right-screw
sense. The elementary rotations are the paper's::

    X21(a) = [[1, 0, 0], [0, cos a, sin a], [0, -sin a, cos a]]
    Y21(b) = [[cos b, 0, -sin b], [0, 1, 0], [sin b, 0, cos b]]
    Z21(c) = [[cos c, sin c, 0], [-sin c, cos c, 0], [0, 0, 1]]

A sequence is named by its axes **in the order applied**, angles in the same order, so
the first axis stands rightmost: ``matrix("zxy", (g, a, b)) == y(b) @ x(a) @ z(g)``.

==========  ========  ===============================  =====================
name        sequence  angles (in order)                matrix
==========  ========  ===============================  =====================
camera      ``zxy``   azimuth γ, elevation α, roll β   C41 (D41 for β = 0)
tilted      ``xz``    δ, ε                             T41
aircraft A  ``zyx``   yaw ψ, pitch θ, roll φ           A41
aircraft B  ``zxy``   yaw ψ, roll Φ, pitch θ           B41
gyro        ``xyz``   α, β, flywheel γ                 G41
==========  ========  ===============================  =====================

SciPy's active rotations are the transposes:
``matrix(seq, angles) == Rotation.from_euler(seq.upper(), angles).as_matrix().T``.
Angles are radians. The paper's printed G41 has the wrong sign in element (2, 1);
:func:`gyro` uses the product of its elementary rotations (``docs/rotations.md``).

Reference: the paper, sections *Coordinate Rotations* to *Angle between two Vectors*.

>>> import numpy as np
>>> g, a, b = 0.3, -0.2, 0.1
>>> np.allclose(matrix("zxy", (g, a, b)), y(b) @ x(a) @ z(g))
True
>>> np.allclose(angles("zxy", matrix("zxy", (g, a, b))), (g, a, b))
True
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rectify.errors import InputError

__all__ = [
    "x", "y", "z", "matrix", "angles", "camera_matrix", "tilted_matrix", "aircraft_a",
    "aircraft_b", "gyro", "linearized", "axis_angle", "from_axis_angle", "rotate_about_axis",
    "align_axis", "angle_between", "atangens", "acosinus", "atan3",
    "CAMERA", "TILTED", "AIRCRAFT_A", "AIRCRAFT_B", "GYRO",
]

# The paper's sequences (see the table above); A locks at cos θ = 0, B at cos Φ = 0.
CAMERA, TILTED, AIRCRAFT_A, AIRCRAFT_B, GYRO = "zxy", "xz", "zyx", "zxy", "xyz"

_AXES = {"x": 0, "y": 1, "z": 2}

#: cos (Tait-Bryan) or sin (proper Euler) of the middle angle below which :func:`angles`
#: sets the last angle to zero.
GIMBAL_TOLERANCE = 1e-12


def _finite(value, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected finite values, got {value!r}")
    return arr


def _elementary(axis: int, angle) -> np.ndarray:
    """Passive rotation about ``axis``, (..., 3, 3); ``(axis, j, k)`` cyclic gives y's signs."""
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
    """The paper's X21(α) about the x axis; broadcasts over ``a``.

    >>> np.allclose(x(0.5) @ [0, 1, 0], [0, np.cos(0.5), -np.sin(0.5)])
    True
    """
    return _elementary(0, _finite(a, "x angle"))


def y(b) -> np.ndarray:
    """The paper's Y21(β) about the y axis; broadcasts over ``b``."""
    return _elementary(1, _finite(b, "y angle"))


def z(c) -> np.ndarray:
    """The paper's Z21(γ) about the z axis; broadcasts over ``c``."""
    return _elementary(2, _finite(c, "z angle"))


def _parse(sequence: str, max_len: int | None = None) -> list[int]:
    if not isinstance(sequence, str) or not sequence:
        raise InputError(f"expected a sequence of axis letters such as 'zxy', got {sequence!r}")
    for letter in sequence:
        if letter not in _AXES:
            raise InputError(f"unknown axis {letter!r} in sequence {sequence!r}; expected the "
                             "letters x, y, z")
    axes = [_AXES[letter] for letter in sequence]
    if any(first == second for first, second in zip(axes, axes[1:])):
        raise InputError(f"sequence {sequence!r} turns twice in a row about the same axis; "
                         "merge the two angles")
    if max_len is not None and len(axes) > max_len:
        raise InputError(f"sequence {sequence!r} has {len(axes)} axes; angles() handles at "
                         f"most {max_len}")
    return axes


def _parse_with_angles(sequence: str, angles) -> list[int]:
    axes = _parse(sequence)
    try:
        n_angles = len(angles)
    except TypeError:
        raise InputError(f"expected {len(axes)} angles for {sequence!r}, got {angles!r}") from None
    if n_angles != len(axes):
        raise InputError(f"sequence {sequence!r} needs {len(axes)} angles, got {n_angles}: "
                         f"{angles!r}")
    return axes


def matrix(sequence: str, angles: Sequence[float]) -> np.ndarray:
    """Rotation of an axis sequence (``"zxy"``, any length, no axis twice in a row), one
    angle per axis in the order applied: ``matrix("zxy", (g, a, b)) = Y(b) X(a) Z(g)``.
    Angles of one common shape give (..., 3, 3)."""
    axes = _parse_with_angles(sequence, angles)
    result = None
    for axis, angle in zip(axes, angles):
        e = _elementary(axis, _finite(angle, f"angle for {sequence!r}"))
        result = e if result is None else e @ result
    return result


def camera_matrix(alpha: float, beta: float, gamma: float) -> np.ndarray:
    """Camera C41 = Y(β) X(α) Z(γ), D41 for β = 0."""
    return matrix(CAMERA, (gamma, alpha, beta))


def tilted_matrix(delta: float, epsilon: float) -> np.ndarray:
    """Tilted image T41 = Z(ε) X(δ) (the paper sets Y43 = I)."""
    return matrix(TILTED, (delta, epsilon))


def aircraft_a(psi: float, theta: float, phi: float) -> np.ndarray:
    """Aircraft A41 = X(φ) Y(θ) Z(ψ): yaw ψ, pitch θ, roll φ."""
    return matrix(AIRCRAFT_A, (psi, theta, phi))


def aircraft_b(psi: float, Phi: float, theta: float) -> np.ndarray:
    """Aircraft B41 = Y(θ) X(Φ) Z(ψ): yaw ψ, roll Φ, pitch θ."""
    return matrix(AIRCRAFT_B, (psi, Phi, theta))


def gyro(alpha: float, beta: float, gamma: float) -> np.ndarray:
    """Gyro G41 = Z(γ) Y(β) X(α) (the paper's printed element (2, 1) has the wrong sign)."""
    return matrix(GYRO, (alpha, beta, gamma))


def _check_rotation(R, name: str = "R") -> np.ndarray:
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3):
        raise InputError(f"{name}: expected a (3, 3) rotation matrix, got shape {R.shape}")
    if not np.all(np.isfinite(R)):
        raise InputError(f"{name}: expected finite values, got {R.tolist()}")
    err = np.abs(R @ R.T - np.eye(3)).max()
    if err > 1e-6 or np.linalg.det(R) < 0:
        raise InputError(f"{name}: expected an orthonormal matrix with determinant +1, got "
                         f"|R Rᵀ - I| = {err:.3g}, det = {np.linalg.det(R):.6g}")
    return R


def _active_angle(Q: np.ndarray, axis: int) -> float:
    """Angle of an active rotation ``Q`` about ``axis``."""
    j, k = (axis + 1) % 3, (axis + 2) % 3
    return float(np.arctan2(Q[k, j] - Q[j, k], Q[j, j] + Q[k, k]))


def angles(sequence: str, R) -> tuple[float, ...]:
    """Angles of ``R`` in a sequence of one to three axes, the inverse of :func:`matrix`.

    Middle angle in [-π/2, π/2] (Tait-Bryan) or [0, π] (proper Euler), the others in
    (-π, π]. At gimbal lock (cos, resp. sin, of the middle angle below
    :data:`GIMBAL_TOLERANCE`) the **last angle is 0** and the first carries the turn. The
    last angle comes from the residual rotation, so ``matrix`` reproduces ``R`` to rounding
    also near the lock; a matrix of no such form raises :class:`~rectify.errors.InputError`.
    """
    axes = _parse(sequence, max_len=3)
    R = _check_rotation(R)
    # the polar factor: a matrix accepted with a small orthonormality error still has angles
    U, _, Vt = np.linalg.svd(R)
    R = U @ Vt
    M = R.T  # active form: M = Rot_1(a1) @ Rot_2(a2) @ Rot_3(a3)
    if len(axes) == 1:
        result: tuple[float, ...] = (_active_angle(M, axes[0]),)
    elif len(axes) == 2:
        i, j = axes
        # M = Rot_i(a) Rot_j(b): column j of M is e_j turned about e_i by a
        col = M[:, j]
        a = float(np.arctan2(np.cross(np.eye(3)[j], col)[i], col[j]))
        b = _active_angle(_elementary(i, a) @ M, j)
        result = (a, b)
    else:
        result = _three_axis_angles(M, *axes)
    back = matrix(sequence, result)
    dev = np.abs(back - R).max()
    if dev > 1e-8:
        raise InputError(f"the matrix is not a rotation of the form {sequence!r} (closest "
                         f"angles leave a deviation of {dev:.3g})")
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
        a = _active_angle(M @ _elementary(j, b), i)
    else:
        c = _active_angle(_elementary(j, b) @ _elementary(i, a) @ M, last)
    return float(a), float(b), float(c)


def linearized(sequence: str, angles: Sequence[float]) -> np.ndarray:
    """Small-angle form of :func:`matrix` (the paper, *Matrix Features*):
    ``L = I - [w]×`` with ``w = Σ angle_k e_(axis k)``; the order no longer matters."""
    axes = _parse_with_angles(sequence, angles)
    w = np.zeros(3)
    for axis, angle in zip(axes, angles):
        w[axis] += float(_finite(angle, "angle"))
    return np.eye(3) - _skew(w)


def _skew(v: np.ndarray) -> np.ndarray:  # _skew(v) @ u == np.cross(v, u)
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def axis_angle(R) -> tuple[np.ndarray, float]:
    """Single-axis form ``(n, eta)``, ``eta`` in [0, π]: ``R == from_axis_angle(n, eta)``.

    ``v = (a23 - a32, a31 - a13, a12 - a21) = 2 sin(eta) n`` and
    ``eta = atan2(|v| / 2, (trace - 1) / 2)``, accurate where the paper's arccos is not;
    beyond 2π/3 ``n`` is the largest column of ``(R + Rᵀ)/2 - cos(eta) I`` with the sign of
    ``v`` (at π: largest component positive). At ``eta = 0``, ``n = (0, 0, 1)``.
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
    """``R = cos(eta) I + (1 - cos eta) n nᵀ - sin(eta) [n]×``: the frame turned by ``eta``
    about ``n`` (right screw), the transpose of Rodrigues' active rotation.

    >>> np.allclose(from_axis_angle((1, 0, 0), 0.4), x(0.4))
    True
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
    """Points (3,) or (N, 3) turned by ``eta`` about the axis through ``p`` along ``n`` (the
    paper, *Body Rotation about an Axis*): with ``r = x1 - p``, ``u = (rᵀn) n``, ``a = r - u``,
    ``x2 = p + u + a cos(eta) + (n × a) sin(eta)`` (active: ``from_axis_angle(n, eta).T``)."""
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
    """Yaw ψ and pitch θ of the A sequence putting body z4 along ``n`` (the paper,
    *Aligning a Body Axis*; roll 0): ``ψ = atan2(n_y, n_x)``, ``θ = atan2(√(n_x² + n_y²),
    n_z)``, ψ = 0 along ±z. Row 3 of ``aircraft_a(ψ, θ, 0)`` is then ``n / |n|``."""
    n = _unit(n, "normal n")
    r = float(np.hypot(n[0], n[1]))
    if r > 1e-16:
        return float(np.arctan2(n[1], n[0])), float(np.arctan2(r, n[2]))
    return 0.0, (np.pi if n[2] < 0 else 0.0)


def angle_between(a, b) -> np.ndarray | float:
    """``atan2(|a × b|, a · b)`` in [0, π] (the paper's ``Angle2``), accurate also where
    arccos is not; broadcasts over (..., 3).

    >>> round(angle_between((1, 0, 0), (1, 1, 0)) * 4 / np.pi, 12)
    1.0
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


def atangens(n, d):
    """The paper's ``Atangens``: ``atan2(n, d)``; InputError where it sets ``flag = 1``
    (``|n|, |d| <= 1e-16``)."""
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
    """The paper's ``Acosinus``: ``atan2(sqrt(1 - x²), x)``; InputError for ``x² > 1``."""
    v = _finite(value, "cosine")
    bad = v * v > 1.0
    if np.any(bad):
        first = float(v[bad].flat[0]) if v.ndim else float(v)
        raise InputError(f"acosinus: expected a cosine in [-1, 1], got {first!r}")
    out = np.arctan2(np.sqrt(1.0 - v * v), v)
    return float(out) if out.ndim == 0 else out


def atan3(n: float, d: float, previous: float) -> float:
    """The paper's ``Atan3`` (*Aircraft Simulation*): the root of ``tan a = n / d`` nearest
    ``previous``, by Newton ``a ← a - (d sin a - n cos a) / (d cos a + n sin a)`` (at most 8
    steps), else the branch ``atan2(n, d) + kπ`` nearest it; ``previous`` for ``n = d = 0``
    (``docs/attitude.md``).

    >>> round(atan3(0.0, -1.0, 3.0), 6), round(atan3(0.0, -1.0, -3.0), 6)
    (3.141593, -3.141593)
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
