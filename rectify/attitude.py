"""Rigid-body attitude simulation with two Euler-angle sequences against gimbal lock.

Reference: G. Hoffmann, *Euler Angles and Projections* (the seed), sections *Aircraft
Angles* and *Aircraft Simulation (1)* to *(3)*, whose Pascal procedures ``Integ``,
``MatObj3Da``, ``MatObj3Db`` and ``ATan3`` this module follows.

Conventions
-----------
- Vectors are column vectors; a matrix applies on the left; frames are right-handed.
- Rotations are **coordinate transformations** (passive), as in :mod:`rectify.rotation`:
  ``x4 = R41 @ x1`` expresses in the body frame 4 a vector given in the reference frame 1.
  The rows of ``R41`` are the body axes written in frame 1. The seed's object-rotation
  matrices (``MatObj3Da``, ``MatObj3Db``) are the transposes ``O = R41ᵀ``; their columns
  are the body axes in frame 1.
- Body axes: x4 is the nose (roll axis), y4 the pitch axis, z4 the yaw axis. The seed
  notes that the same matrices serve both the flight-mechanics frame (y right wing, z down)
  and the general one (y left wing, z up, nose down is then a positive pitch), provided
  frames 1 and 4 have the same handedness. Positive angles and rates turn in the right
  screw direction about their axes.
- The body rates ``ω = (wx, wy, wz)`` are the angular velocity of frame 4 relative to
  frame 1, written in frame 4 (principal axes of inertia).
- The two sequences, axes and angles in the order applied:

  ====  ========  ============================  =================================
  name  sequence  angles (in this order)        matrix
  ====  ========  ============================  =================================
  A     ``zyx``   yaw ψ, pitch θ, roll φ        A41 = X(φ) Y(θ) Z(ψ)
  B     ``zxy``   yaw ψ, roll Φ, pitch θ        B41 = Y(θ) X(Φ) Z(ψ)
  ====  ========  ============================  =================================

  Both describe the same attitude: ``A41(angles_a) == B41(angles_b)``, although all three
  angles differ between the sets (even the yaw).
- Angles are radians and are **continuous**: they are not reduced to (-π, π] and may grow
  without bound during loops and rolls.

Why two sequences
-----------------
Integrating Euler angles needs their rates as functions of the body rates. For A,

.. math::

    \\dot\\psi = (w_y \\sin\\phi + w_z \\cos\\phi) / \\cos\\theta,\\quad
    \\dot\\theta = w_y \\cos\\phi - w_z \\sin\\phi,\\quad
    \\dot\\phi = w_x + (w_y \\sin\\phi + w_z \\cos\\phi) \\tan\\theta

which is singular at ``cos θ = 0`` (gimbal lock: nose straight up or down), and ill
conditioned near it. For B (:func:`rate_matrix_b`) the singularity is at ``cos Φ = 0``
(a wing straight up or down). The seed integrates A while ``|sin θ| < 0.7`` and B
otherwise. Since the B roll satisfies ``sin Φ = sin φ cos θ`` (element ``o32`` of both
matrices), ``|sin θ| ≥ 0.7`` gives ``|sin Φ| ≤ |cos θ| ≤ 0.714``, so ``|cos Φ| ≥ 0.7``:
whichever sequence is integrated, the cosine it divides by is at least 0.7, and a
vertical climb passes through A's singularity while the integration runs in B.

How the angles stay continuous
------------------------------
After each step the other sequence's angles are computed from the attitude matrix. With
``atan2`` they would jump: by 2π when an angle passes ±π, and by π in two angles at once
when the body passes over the vertical (``A41(ψ, θ, φ) = A41(ψ + π, π - θ, φ + π)``).
The seed instead solves ``tan a = n / d`` by Newton's iteration started at the angle's
previous value (:func:`rectify.rotation.atan3`). The solutions ``atan2(n, d) + kπ`` are
spaced by π, and Newton from the previous value, one time step away, converges to the
one nearest to it (from within about 66° of a root it always does), so
each angle moves on from where it was: no 2π and no π jumps, only the small change of
one time step. The roots are taken one after the other, and each uses the cosine of the
one before, which selects matching branches (see :class:`Simulator`).

The seed's procedures check out against the matrices: ``MatObj3Da`` and ``MatObj3Db`` are
``A41ᵀ`` and ``B41ᵀ`` (here ``rotation.aircraft_a(...).T`` and ``aircraft_b(...).T``), the
rate equations of ``Integ`` are :func:`rate_matrix_a` and :func:`rate_matrix_b`, and every
``Atan3`` call's arguments give the angle assigned (see ``_b_from_o`` and ``_a_from_o``).

Near the *derived* sequence's own singularity (a 90° bank in level flight for B, the
vertical for A) its first and last angles turn by up to π within a few steps, and the
three independent branch choices can stop belonging together. Each step therefore checks
that the derived angles reproduce the attitude matrix and, if they do not (deviation above
:data:`CONSISTENCY_TOLERANCE`), replaces them by whichever of the matrix's two angle
triples lies nearest the previous values. Away from both singularities the check never
triggers and the result is the seed's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from rectify import rotation
from rectify.checks import non_negative, number, positive
from rectify.errors import DegenerateError, InputError

__all__ = [
    "Simulator",
    "rate_matrix_a",
    "rate_matrix_b",
    "body_rate_matrix_a",
    "body_rate_matrix_b",
    "CONTROLLERS",
    "SWITCH_SINE",
    "CONSISTENCY_TOLERANCE",
    "HISTORY_DTYPE",
]

CONTROLLERS = (None, "roll-pitch", "pitch-yaw")
"""Attitude-controller modes: none, roll and pitch commanded, pitch and heading commanded."""

SWITCH_SINE = 0.7
"""The seed's toggle: sequence A is integrated while ``|sin θ| < 0.7``, B otherwise."""

CONSISTENCY_TOLERANCE = 1e-9
"""Largest accepted ``max |A41(angles_a) - B41(angles_b)|`` before the derived angles are
replaced by the matrix's angle triple nearest their previous values."""

#: Below this ``|cos|`` of the middle angle the rate matrices raise DegenerateError.
_LOCK_COSINE = 1e-12

HISTORY_DTYPE = np.dtype(
    [
        ("t", "f8"),
        ("mode", "U1"),
        ("psi_a", "f8"),
        ("theta_a", "f8"),
        ("phi_a", "f8"),
        ("psi_b", "f8"),
        ("Phi_b", "f8"),
        ("theta_b", "f8"),
        ("wx", "f8"),
        ("wy", "f8"),
        ("wz", "f8"),
    ]
)
"""Record of one simulation state: time (s), mode ("A" or "B"), the A angles (ψ, θ, φ),
the B angles (ψ, Φ, θ) in radians, and the body rates (rad/s)."""


# --------------------------------------------------------------------------- kinematics


def _angles3(angles, name: str) -> tuple[float, float, float]:
    arr = np.asarray(angles, dtype=np.float64)
    if arr.shape != (3,):
        raise InputError(f"{name}: expected 3 angles, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected finite angles, got {arr.tolist()}")
    return float(arr[0]), float(arr[1]), float(arr[2])


def _check_lock(cosine: float, what: str) -> None:
    if abs(cosine) < _LOCK_COSINE:
        raise DegenerateError(
            f"gimbal lock of sequence {what}: the Euler-angle rates are undefined "
            f"(cosine of the middle angle {cosine:.3g})"
        )


def body_rate_matrix_a(psi: float, theta: float, phi: float) -> np.ndarray:
    """Body rates from the A-angle rates: ``ω = W_A @ (ψ̇, θ̇, φ̇)``.

    From ``A41 = X(φ) Y(θ) Z(ψ)``, each angle rate turns about its own axis, carried into
    the body frame by the rotations applied after it::

        ω = φ̇ e_x + X(φ) θ̇ e_y + X(φ) Y(θ) ψ̇ e_z

        W_A = [[-sin θ,          0,      1],
               [ cos θ sin φ,  cos φ,    0],
               [ cos θ cos φ, -sin φ,    0]]

    Columns in the order of the angles (ψ, θ, φ). ``det W_A = -cos θ``.
    """
    psi, theta, phi = _angles3((psi, theta, phi), "A angles")
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(phi), math.cos(phi)
    return np.array([[-st, 0.0, 1.0], [ct * sp, cp, 0.0], [ct * cp, -sp, 0.0]])


def body_rate_matrix_b(psi: float, Phi: float, theta: float) -> np.ndarray:
    """Body rates from the B-angle rates: ``ω = W_B @ (ψ̇, Φ̇, θ̇)``.

    From ``B41 = Y(θ) X(Φ) Z(ψ)``::

        ω = θ̇ e_y + Y(θ) Φ̇ e_x + Y(θ) X(Φ) ψ̇ e_z

        W_B = [[-sin θ cos Φ,  cos θ,  0],
               [ sin Φ,        0,      1],
               [ cos θ cos Φ,  sin θ,  0]]

    Columns in the order of the angles (ψ, Φ, θ). ``det W_B = cos Φ``.
    """
    psi, Phi, theta = _angles3((psi, Phi, theta), "B angles")
    st, ct = math.sin(theta), math.cos(theta)
    sP, cP = math.sin(Phi), math.cos(Phi)
    return np.array([[-st * cP, ct, 0.0], [sP, 0.0, 1.0], [ct * cP, st, 0.0]])


def rate_matrix_a(psi: float, theta: float, phi: float) -> np.ndarray:
    """A-angle rates from the body rates: ``(ψ̇, θ̇, φ̇) = E_A @ ω``, ``E_A = W_A⁻¹``.

    Seed, *Aircraft Simulation (3)* (``Integ``, mode A)::

        ψ̇ = (wy sin φ + wz cos φ) / cos θ
        θ̇ =  wy cos φ - wz sin φ
        φ̇ =  wx + (wy sin φ + wz cos φ) tan θ

    Raises
    ------
    DegenerateError
        At the gimbal lock ``cos θ = 0``.
    """
    psi, theta, phi = _angles3((psi, theta, phi), "A angles")
    ct = math.cos(theta)
    _check_lock(ct, "A (cos θ = 0)")
    st = math.sin(theta)
    sp, cp = math.sin(phi), math.cos(phi)
    return np.array(
        [
            [0.0, sp / ct, cp / ct],
            [0.0, cp, -sp],
            [1.0, sp * st / ct, cp * st / ct],
        ]
    )


def rate_matrix_b(psi: float, Phi: float, theta: float) -> np.ndarray:
    """B-angle rates from the body rates: ``(ψ̇, Φ̇, θ̇) = E_B @ ω``, ``E_B = W_B⁻¹``.

    Seed, *Aircraft Simulation (3)* (``Integ``, mode B)::

        ψ̇ = (-wx sin θ + wz cos θ) / cos Φ
        Φ̇ =   wx cos θ + wz sin θ
        θ̇ =   wy + (wx sin θ - wz cos θ) tan Φ

    Raises
    ------
    DegenerateError
        At the gimbal lock ``cos Φ = 0``.
    """
    psi, Phi, theta = _angles3((psi, Phi, theta), "B angles")
    cP = math.cos(Phi)
    _check_lock(cP, "B (cos Φ = 0)")
    sP = math.sin(Phi)
    st, ct = math.sin(theta), math.cos(theta)
    return np.array(
        [
            [-st / cP, 0.0, ct / cP],
            [ct, 0.0, st],
            [st * sP / cP, 1.0, -ct * sP / cP],
        ]
    )


# --------------------------------------------------------------------------- conversion


def _b_from_o(o: np.ndarray, previous: Sequence[float]) -> tuple[float, float, float]:
    """B angles (ψ, Φ, θ) from ``o = A41ᵀ`` by the seed's ``Atan3`` chain (mode A).

    In B form ``o31 = -sin θ cos Φ``, ``o33 = cos θ cos Φ``, ``o32 = sin Φ``,
    ``o12 = -cos Φ sin ψ``, ``o22 = cos Φ cos ψ``, hence::

        tan θ = -o31 / o33,   tan Φ = o32 cos θ / o33,   tan ψ = -o12 / o22
    """
    psi0, Phi0, theta0 = previous
    theta = rotation.atan3(-o[2, 0], o[2, 2], theta0)
    Phi = rotation.atan3(o[2, 1] * math.cos(theta), o[2, 2], Phi0)
    psi = rotation.atan3(-o[0, 1], o[1, 1], psi0)
    return psi, Phi, theta


def _a_from_o(o: np.ndarray, previous: Sequence[float]) -> tuple[float, float, float]:
    """A angles (ψ, θ, φ) from ``o = B41ᵀ`` by the seed's ``Atan3`` chain (mode B).

    In A form ``o32 = sin φ cos θ``, ``o33 = cos φ cos θ``, ``o31 = -sin θ``,
    ``o21 = cos θ sin ψ``, ``o11 = cos θ cos ψ``, hence::

        tan φ = o32 / o33,   tan θ = -o31 cos φ / o33,   tan ψ = o21 / o11
    """
    psi0, theta0, phi0 = previous
    phi = rotation.atan3(o[2, 1], o[2, 2], phi0)
    theta = rotation.atan3(-o[2, 0] * math.cos(phi), o[2, 2], theta0)
    psi = rotation.atan3(o[1, 0], o[0, 0], psi0)
    return psi, theta, phi


def _consistent(
    sequence: str, derived: tuple[float, float, float], previous, R: np.ndarray
) -> tuple[float, float, float]:
    """``derived`` if it reproduces ``R``, else the angle triple of ``R`` nearest ``previous``.

    A Tait-Bryan matrix away from gimbal lock has exactly two angle triples modulo 2π,
    ``(a, b, c)`` and ``(a + π, π - b, c + π)``; each is shifted by multiples of 2π to lie
    nearest the previous angles, and the nearer triple is taken.
    """
    if np.abs(rotation.matrix(sequence, derived) - R).max() <= CONSISTENCY_TOLERANCE:
        return derived
    a, b, c = rotation.angles(sequence, R)
    prev = np.asarray(previous, dtype=np.float64)
    best, best_dist = derived, math.inf
    for cand in (np.array([a, b, c]), np.array([a + math.pi, math.pi - b, c + math.pi])):
        cand = cand + 2.0 * math.pi * np.round((prev - cand) / (2.0 * math.pi))
        dist = float(np.abs(cand - prev).sum())
        if dist < best_dist:
            best, best_dist = (float(cand[0]), float(cand[1]), float(cand[2])), dist
    return best


# --------------------------------------------------------------------------- simulator


def _triple(value, name: str, *, positive: bool = False, nonnegative: bool = False):
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,):
        raise InputError(f"{name}: expected 3 values, got {value!r}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected finite values, got {arr.tolist()}")
    if positive and np.any(arr <= 0):
        raise InputError(f"{name}: expected positive values, got {arr.tolist()}")
    if nonnegative and np.any(arr < 0):
        raise InputError(f"{name}: expected non-negative values, got {arr.tolist()}")
    return arr


class Simulator:
    """The seed's rigid-body attitude simulation (``Integ``), integrated in sequence A or B.

    Parameters
    ----------
    dt : float
        Time step (s); the seed's ``dT = 0.1``.
    inertia : (3,) floats
        Principal moments of inertia ``(Jx, Jy, Jz)``; the seed's ``(0.6, 1, 1.5)``. They
        must satisfy the triangle inequalities of a rigid body (``Jx + Jy ≥ Jz`` etc.).
    controller : None, "roll-pitch" or "pitch-yaw"
        ``None``: rate dampers only. ``"roll-pitch"``: roll and pitch held at the
        commanded angles. ``"pitch-yaw"``: pitch and heading held; the roll command follows
        the heading error (the seed's ``CPsi``).
    damping : (3,) floats, keyword-only
        Rate-damper gains ``(dampP, dampQ, dampR) = (2, 3, 2)``.
    gains : (3,) floats, keyword-only
        Controller gains ``(conPhi, conThe, conPsi) = (4, 10, 1)``.
    yaw_rate : float, keyword-only
        ``ratePsi = 1``: yaw torque per unit of ``sin(roll) cos(pitch)``, with a controller.
    angles_a : (3,) floats, keyword-only
        Initial attitude as A angles (ψ, θ, φ); the B angles are computed from it.
    rates : (3,) floats, keyword-only
        Initial body rates (wx, wy, wz).

    Notes
    -----
    One :meth:`step` is the seed's ``Integ``:

    1. Choose the sequence: A if ``|sin θ_A| < 0.7`` (:data:`SWITCH_SINE`), else B.
    2. Torques: rate dampers and the applied torque, ``T = -D ω + T_applied``. With a
       controller, using the active sequence's yaw ψ, roll (φ or Φ) and pitch θ, and the
       commands ``ψc, φc, θc``::

           φc  = conPsi (sin ψ cos ψc - cos ψ sin ψc)          (pitch-yaw only)
           Tx -= conPhi (sin φ cos φc - cos φ sin φc)
           Ty -= conThe (sin θ cos θc - cos θ sin θc)
           Tz -= ratePsi sin φ cos θ

       The controller acts on sines and cosines, ``sin(φ - φc)`` and so on, not on angle
       differences, so it is blind to turns of 2π. Its laws take the active sequence's
       angles by name; since ``Φ ≠ φ`` when the body is banked, the torque changes at a
       switch (the rates stay continuous: torques enter through ``dt``).
    3. Euler's equations in principal axes, one explicit step from the old rates::

           ωx ← ωx + dt ((Jy - Jz) ωy ωz + Tx) / Jx
           ωy ← ωy + dt ((Jz - Jx) ωz ωx + Ty) / Jy
           ωz ← ωz + dt ((Jx - Jy) ωx ωy + Tz) / Jz

    4. "False Euler": the **new** rates are used at once for the angles of the active
       sequence, ``q ← q + dt E(q) ω`` (:func:`rate_matrix_a`, :func:`rate_matrix_b`).
    5. The other sequence's angles from the object-rotation matrix ``o = R41ᵀ``
       (``MatObj3Da`` / ``MatObj3Db``) by ``Atan3`` from their previous values, in the
       seed's order: in mode A ``θ_B, Φ_B, ψ_B``, in mode B ``φ, θ_A, ψ_A`` (each using the
       cosine just found), then the consistency check of the module docstring.

    Attributes are read-only; the state changes only through :meth:`step` and :meth:`run`.

    Examples
    --------
    >>> sim = Simulator(controller="roll-pitch")
    >>> sim.command(pitch=np.radians(30.0))
    >>> history = sim.run(200)
    >>> round(float(np.degrees(history["theta_a"][-1])), 3)
    30.0
    """

    def __init__(
        self,
        dt: float = 0.1,
        inertia: Sequence[float] = (0.6, 1.0, 1.5),
        controller: str | None = None,
        *,
        damping: Sequence[float] = (2.0, 3.0, 2.0),
        gains: Sequence[float] = (4.0, 10.0, 1.0),
        yaw_rate: float = 1.0,
        angles_a: Sequence[float] = (0.0, 0.0, 0.0),
        rates: Sequence[float] = (0.0, 0.0, 0.0),
    ) -> None:
        self._dt = positive(dt, "dt")
        J = _triple(inertia, "inertia", positive=True)
        for i in range(3):
            if J[i] > J[(i + 1) % 3] + J[(i + 2) % 3]:
                raise InputError(
                    f"inertia: principal moments of a rigid body satisfy Jx + Jy ≥ Jz and "
                    f"its permutations, got {J.tolist()}"
                )
        self._inertia = J
        if controller not in CONTROLLERS:
            raise InputError(
                f"controller: expected None, 'roll-pitch' or 'pitch-yaw', got {controller!r}"
            )
        self._controller = controller
        self._damping = _triple(damping, "damping", nonnegative=True)
        self._gains = _triple(gains, "gains", nonnegative=True)
        self._yaw_rate = non_negative(yaw_rate, "yaw_rate")
        self._w = _triple(rates, "rates").copy()
        a = _angles3(angles_a, "angles_a")
        self._a = a
        self._b = rotation.angles(rotation.AIRCRAFT_B, rotation.aircraft_a(*a))
        self._mode = "A" if abs(math.sin(a[1])) < SWITCH_SINE else "B"
        self._steps = 0
        self._roll_c = 0.0
        self._pitch_c = 0.0
        self._yaw_c = 0.0

    # ------------------------------------------------------------------ state

    @property
    def dt(self) -> float:
        """Time step (s)."""
        return self._dt

    @property
    def controller(self) -> str | None:
        """Controller mode: None, "roll-pitch" or "pitch-yaw"."""
        return self._controller

    @property
    def time(self) -> float:
        """Simulated time (s): number of steps times ``dt``."""
        return self._steps * self._dt

    @property
    def rates(self) -> tuple[float, float, float]:
        """Body rates (wx, wy, wz) in rad/s, in body axes."""
        return float(self._w[0]), float(self._w[1]), float(self._w[2])

    @property
    def angles_a(self) -> tuple[float, float, float]:
        """A angles (yaw ψ, pitch θ, roll φ), radians, continuous."""
        return self._a

    @property
    def angles_b(self) -> tuple[float, float, float]:
        """B angles (yaw ψ, roll Φ, pitch θ), radians, continuous."""
        return self._b

    @property
    def mode(self) -> str:
        """Sequence integrated in the last step, "A" or "B"; before the first step, the one
        the first step will integrate. The other sequence's angles are derived."""
        return self._mode

    @property
    def matrix(self) -> np.ndarray:
        """Attitude ``R41`` (a new array): A41(angles_a) in mode A, B41(angles_b) in mode B.
        The two agree to :data:`CONSISTENCY_TOLERANCE`."""
        if self._mode == "A":
            return rotation.aircraft_a(*self._a)
        return rotation.aircraft_b(*self._b)

    @property
    def commanded(self) -> tuple[float, float, float]:
        """Commanded (roll, pitch, yaw), radians. In pitch-yaw mode the roll command is the
        one derived from the heading error at the last step."""
        return self._roll_c, self._pitch_c, self._yaw_c

    @property
    def state(self) -> np.void:
        """The current state as one record of :data:`HISTORY_DTYPE`."""
        rec = np.zeros((), dtype=HISTORY_DTYPE)
        rec["t"] = self.time
        rec["mode"] = self._mode
        rec["psi_a"], rec["theta_a"], rec["phi_a"] = self._a
        rec["psi_b"], rec["Phi_b"], rec["theta_b"] = self._b
        rec["wx"], rec["wy"], rec["wz"] = self._w
        return rec[()]

    # ------------------------------------------------------------------ control

    def command(
        self, *, roll: float | None = None, pitch: float | None = None, yaw: float | None = None
    ) -> None:
        """Set the controller's commanded angles (radians); ``None`` leaves one unchanged.

        ``pitch`` is used by both controllers, ``roll`` by "roll-pitch" and ``yaw`` (the
        heading) by "pitch-yaw". A command the controller does not use raises
        :class:`~rectify.errors.InputError`, as does any command without a controller.
        """
        if self._controller is None:
            raise InputError("command: this Simulator has no controller (controller=None)")
        if roll is not None and self._controller == "pitch-yaw":
            raise InputError(
                "command: the pitch-yaw controller derives the roll from the heading error; "
                "command yaw instead of roll"
            )
        if yaw is not None and self._controller == "roll-pitch":
            raise InputError(
                "command: the roll-pitch controller does not hold a heading; "
                "use controller='pitch-yaw' to command yaw"
            )
        for name, value in (("roll", roll), ("pitch", pitch), ("yaw", yaw)):
            if value is not None:
                setattr(self, f"_{name}_c", number(value, f"command {name}"))

    # ------------------------------------------------------------------ integration

    def step(self, torque: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        """Advance by one time step ``dt`` (the seed's ``Integ``, see the class notes).

        Parameters
        ----------
        torque : (3,) floats
            Applied torque ``(tx, ty, tz)`` in body axes during this step (the seed's
            ``Txc, Tyc, Tzc``; a keystroke gives ±2 for one step).

        Raises
        ------
        InputError
            For a torque that is not three finite numbers.
        DegenerateError
            If the step produces non-finite values (``dt`` or torques far too large); the
            state is then left unchanged.
        """
        tau = _triple(torque, "torque")
        psi_a, theta_a, phi_a = self._a
        mode_a = abs(math.sin(theta_a)) < SWITCH_SINE
        w = self._w
        T = -self._damping * w + tau
        if self._controller is not None:
            con_phi, con_theta, con_psi = self._gains
            if mode_a:
                psi, roll, pitch = psi_a, phi_a, theta_a
            else:
                psi, roll, pitch = self._b
            if self._controller == "pitch-yaw":
                self._roll_c = con_psi * math.sin(psi - self._yaw_c)
            T[0] -= con_phi * math.sin(roll - self._roll_c)
            T[1] -= con_theta * math.sin(pitch - self._pitch_c)
            T[2] -= self._yaw_rate * math.sin(roll) * math.cos(pitch)

        jx, jy, jz = self._inertia
        wx, wy, wz = (float(v) for v in w)
        with np.errstate(over="ignore", invalid="ignore"):
            gyroscopic = np.array([(jy - jz) * wy * wz, (jz - jx) * wz * wx, (jx - jy) * wx * wy])
            w_new = w + self._dt * (gyroscopic + T) / self._inertia
            if mode_a:
                a_new = np.asarray(self._a) + self._dt * (rate_matrix_a(*self._a) @ w_new)
            else:
                b_new = np.asarray(self._b) + self._dt * (rate_matrix_b(*self._b) @ w_new)
        integrated = a_new if mode_a else b_new
        if not (np.all(np.isfinite(w_new)) and np.all(np.isfinite(integrated))):
            raise DegenerateError(
                f"the integration diverged at t = {self.time + self._dt:.6g} s "
                f"(dt = {self._dt}, torque = {tau.tolist()}); reduce dt or the torques"
            )
        if mode_a:
            R41 = rotation.aircraft_a(*a_new)
            o = R41.T  # MatObj3Da
            b_new = _consistent(rotation.AIRCRAFT_B, _b_from_o(o, self._b), self._b, R41)
        else:
            R41 = rotation.aircraft_b(*b_new)
            o = R41.T  # MatObj3Db
            a_new = _consistent(rotation.AIRCRAFT_A, _a_from_o(o, self._a), self._a, R41)

        self._w = w_new
        self._a = tuple(float(v) for v in a_new)
        self._b = tuple(float(v) for v in b_new)
        self._mode = "A" if mode_a else "B"
        self._steps += 1

    def run(self, n: int, torque=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Take ``n`` steps and return the history, the current state included.

        Parameters
        ----------
        n : int
            Number of steps (≥ 0).
        torque : (3,) or (n, 3) floats
            Applied torque, the same at every step or one row per step.

        Returns
        -------
        ndarray of :data:`HISTORY_DTYPE`, shape (n + 1,)
            Row 0 is the state before the first step, row k the state after step k; field
            ``mode`` of row k is the sequence integrated in step k.
        """
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise InputError(f"run: expected a non-negative integer number of steps, got {n!r}")
        tau = np.asarray(torque, dtype=np.float64)
        if tau.shape == (3,):
            tau = np.broadcast_to(tau, (n, 3))
        elif tau.shape != (n, 3):
            raise InputError(f"run: expected a torque of shape (3,) or ({n}, 3), got {tau.shape}")
        history = np.empty(n + 1, dtype=HISTORY_DTYPE)
        history[0] = self.state
        for k in range(n):
            self.step(tau[k])
            history[k + 1] = self.state
        return history

    def __repr__(self) -> str:
        deg = np.degrees
        return (
            f"Simulator(t={self.time:.3f}, mode={self._mode!r}, "
            f"angles_a_deg={np.round(deg(self._a), 3).tolist()}, "
            f"angles_b_deg={np.round(deg(self._b), 3).tolist()}, "
            f"rates={np.round(self._w, 4).tolist()}, controller={self._controller!r})"
        )
