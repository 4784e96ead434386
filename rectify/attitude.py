"""Rigid-body attitude simulation with two Euler-angle sequences against gimbal lock.

Conventions
-----------
Vectors are column vectors, a matrix applies on the left, frames are right-handed;
rotations are passive (:mod:`rectify.rotation`): ``x4 = R41 @ x1`` expresses in the body
frame 4 a vector of the reference frame 1, the rows of ``R41`` are the body axes in
frame 1, and the paper's object-rotation matrices ``MatObj3Da``/``MatObj3Db`` are
``O = R41ᵀ``. Body axes: x4 nose (roll), y4 pitch, z4 yaw; positive angles and rates turn
in the right-screw sense. Body rates ``ω = (wx, wy, wz)`` are frame 4's angular velocity
relative to frame 1, in frame 4 (principal axes of inertia).

====  ========  ========================  ======================
name  sequence  angles (in this order)    matrix
====  ========  ========================  ======================
A     ``zyx``   yaw ψ, pitch θ, roll φ    A41 = X(φ) Y(θ) Z(ψ)
B     ``zxy``   yaw ψ, roll Φ, pitch θ    B41 = Y(θ) X(Φ) Z(ψ)
====  ========  ========================  ======================

Both describe one attitude, ``A41(angles_a) == B41(angles_b)``. Angles are radians and
**continuous**: never reduced to (-π, π]. One sequence is integrated (:data:`SWITCH_SINE`),
the other's angles follow by ``Atan3`` from their previous values (``docs/attitude.md``).

Reference: the paper, sections *Aircraft Angles* and *Aircraft Simulation (1)* to *(3)*,
procedures ``Integ``, ``MatObj3Da``, ``MatObj3Db`` and ``ATan3``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from rectify import rotation
from rectify.checks import non_negative, number, positive
from rectify.errors import DegenerateError, InputError

__all__ = ["Simulator", "rate_matrix_a", "rate_matrix_b", "body_rate_matrix_a",
           "body_rate_matrix_b", "CONTROLLERS", "SWITCH_SINE", "CONSISTENCY_TOLERANCE",
           "HISTORY_DTYPE"]

#: Controller modes: none, roll and pitch commanded, pitch and heading commanded.
CONTROLLERS = (None, "roll-pitch", "pitch-yaw")
#: The paper's toggle: A is integrated while ``|sin θ| < 0.7``, B otherwise.
SWITCH_SINE = 0.7
#: Largest ``max |A41(angles_a) - B41(angles_b)|`` kept; beyond it the derived angles are
#: the matrix's angle triple nearest their previous values.
CONSISTENCY_TOLERANCE = 1e-9

#: Below this ``|cos|`` of the middle angle the rate matrices raise DegenerateError.
_LOCK_COSINE = 1e-12

#: One simulation state: time (s), mode ("A" or "B"), the A angles (ψ, θ, φ), the B angles
#: (ψ, Φ, θ) in radians, the body rates (rad/s).
HISTORY_DTYPE = np.dtype([("t", "f8"), ("mode", "U1")] + [
    (name, "f8") for name in ("psi_a", "theta_a", "phi_a", "psi_b", "Phi_b", "theta_b",
                              "wx", "wy", "wz")])


def _trig(angles, sequence: str, lock: str | None = None):
    """Sines and cosines of three angles; DegenerateError at the gimbal lock ``lock`` names."""
    arr = _triple(angles, f"{sequence} angles", "angles").tolist()
    sin, cos = tuple(math.sin(v) for v in arr), tuple(math.cos(v) for v in arr)
    if lock is not None and abs(cos[1]) < _LOCK_COSINE:
        raise DegenerateError(f"gimbal lock of sequence {sequence} ({lock}): the Euler-angle rates "
                              f"are undefined (cosine of the middle angle {cos[1]:.3g})")
    return sin, cos


def body_rate_matrix_a(psi: float, theta: float, phi: float) -> np.ndarray:
    """``W_A`` with ``ω = W_A @ (ψ̇, θ̇, φ̇)``; from ``ω = φ̇ e_x + X(φ) θ̇ e_y + X(φ) Y(θ) ψ̇ e_z``::

        W_A = [[-sin θ, 0, 1], [cos θ sin φ, cos φ, 0], [cos θ cos φ, -sin φ, 0]]

    ``det W_A = -cos θ``.
    """
    (_, st, sp), (_, ct, cp) = _trig((psi, theta, phi), "A")
    return np.array([[-st, 0.0, 1.0], [ct * sp, cp, 0.0], [ct * cp, -sp, 0.0]])


def body_rate_matrix_b(psi: float, Phi: float, theta: float) -> np.ndarray:
    """``W_B`` with ``ω = W_B @ (ψ̇, Φ̇, θ̇)``; from ``ω = θ̇ e_y + Y(θ) Φ̇ e_x + Y(θ) X(Φ) ψ̇ e_z``::

        W_B = [[-sin θ cos Φ, cos θ, 0], [sin Φ, 0, 1], [cos θ cos Φ, sin θ, 0]]

    ``det W_B = cos Φ``.
    """
    (_, sP, st), (_, cP, ct) = _trig((psi, Phi, theta), "B")
    return np.array([[-st * cP, ct, 0.0], [sP, 0.0, 1.0], [ct * cP, st, 0.0]])


def rate_matrix_a(psi: float, theta: float, phi: float) -> np.ndarray:
    """``E_A = W_A⁻¹``, ``(ψ̇, θ̇, φ̇) = E_A @ ω`` (the paper's ``Integ``, mode A)::

        ψ̇ = (wy sin φ + wz cos φ) / cos θ
        θ̇ =  wy cos φ - wz sin φ
        φ̇ =  wx + (wy sin φ + wz cos φ) tan θ

    DegenerateError at the gimbal lock ``cos θ = 0``.
    """
    (_, st, sp), (_, ct, cp) = _trig((psi, theta, phi), "A", "cos θ = 0")
    return np.array([[0.0, sp / ct, cp / ct], [0.0, cp, -sp], [1.0, sp * st / ct, cp * st / ct]])


def rate_matrix_b(psi: float, Phi: float, theta: float) -> np.ndarray:
    """``E_B = W_B⁻¹``, ``(ψ̇, Φ̇, θ̇) = E_B @ ω`` (the paper's ``Integ``, mode B)::

        ψ̇ = (-wx sin θ + wz cos θ) / cos Φ
        Φ̇ =   wx cos θ + wz sin θ
        θ̇ =   wy + (wx sin θ - wz cos θ) tan Φ

    DegenerateError at the gimbal lock ``cos Φ = 0``.
    """
    (_, sP, st), (_, cP, ct) = _trig((psi, Phi, theta), "B", "cos Φ = 0")
    return np.array([[-st / cP, 0.0, ct / cP], [ct, 0.0, st],
                     [st * sP / cP, 1.0, -ct * sP / cP]])


def _b_from_o(o: np.ndarray, previous: Sequence[float]) -> tuple[float, float, float]:
    """B angles (ψ, Φ, θ) from ``o = A41ᵀ`` by the paper's ``Atan3`` chain (mode A):
    ``tan θ = -o31 / o33``, ``tan Φ = o32 cos θ / o33``, ``tan ψ = -o12 / o22``."""
    psi0, Phi0, theta0 = previous
    theta = rotation.atan3(-o[2, 0], o[2, 2], theta0)
    Phi = rotation.atan3(o[2, 1] * math.cos(theta), o[2, 2], Phi0)
    psi = rotation.atan3(-o[0, 1], o[1, 1], psi0)
    return psi, Phi, theta


def _a_from_o(o: np.ndarray, previous: Sequence[float]) -> tuple[float, float, float]:
    """A angles (ψ, θ, φ) from ``o = B41ᵀ`` by the paper's ``Atan3`` chain (mode B):
    ``tan φ = o32 / o33``, ``tan θ = -o31 cos φ / o33``, ``tan ψ = o21 / o11``."""
    psi0, theta0, phi0 = previous
    phi = rotation.atan3(o[2, 1], o[2, 2], phi0)
    theta = rotation.atan3(-o[2, 0] * math.cos(phi), o[2, 2], theta0)
    psi = rotation.atan3(o[1, 0], o[0, 0], psi0)
    return psi, theta, phi


def _consistent(
    sequence: str, derived: tuple[float, float, float], previous, R: np.ndarray
) -> tuple[float, float, float]:
    """``derived`` if it reproduces ``R``, else of ``R``'s two angle triples (mod 2π),
    ``(a, b, c)`` and ``(a + π, π - b, c + π)``, the one nearest ``previous``."""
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


def _triple(value, name: str, noun: str = "values", *, positive: bool = False,
            nonnegative: bool = False) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,):
        raise InputError(f"{name}: expected 3 {noun}, got {value!r}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected finite {noun}, got {arr.tolist()}")
    if positive and np.any(arr <= 0):
        raise InputError(f"{name}: expected positive values, got {arr.tolist()}")
    if nonnegative and np.any(arr < 0):
        raise InputError(f"{name}: expected non-negative values, got {arr.tolist()}")
    return arr


class Simulator:
    """The paper's rigid-body attitude simulation (``Integ``), integrated in sequence A or B.

    Parameters
    ----------
    dt : float
        Time step (s); the paper's ``dT = 0.1``.
    inertia : (3,) floats
        Principal moments ``(Jx, Jy, Jz)`` of a rigid body (``Jx + Jy ≥ Jz`` etc.).
    controller : None, "roll-pitch" or "pitch-yaw"
        Rate dampers only; roll and pitch held at commanded angles; pitch and heading held
        (the roll command follows the heading error, the paper's ``CPsi``).
    damping, gains, yaw_rate
        The paper's ``(dampP, dampQ, dampR)``, ``(conPhi, conThe, conPsi)``, ``ratePsi``.

    Notes
    -----
    One :meth:`step` is ``Integ``: choose A if ``|sin θ_A| < SWITCH_SINE``, else B; the
    torque ``T = -D ω + T_applied``, with a controller also (on the active sequence's ψ,
    roll, θ and the commands ψc, φc, θc)::

        φc  = conPsi sin(ψ - ψc)          (pitch-yaw only)
        Tx -= conPhi sin(φ - φc),   Ty -= conThe sin(θ - θc),   Tz -= ratePsi sin φ cos θ

    Euler's equations, one explicit step, ``ωx ← ωx + dt ((Jy - Jz) ωy ωz + Tx) / Jx`` and
    cyclically; the **new** rates at once for the active angles, ``q ← q + dt E(q) ω``
    ("false Euler"); the other angles from ``o = R41ᵀ`` by ``Atan3`` (mode A: θ_B, Φ_B,
    ψ_B; mode B: φ, θ_A, ψ_A), then the consistency check.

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
                raise InputError("inertia: principal moments of a rigid body satisfy Jx + Jy ≥ Jz "
                                 f"and its permutations, got {J.tolist()}")
        self._inertia = J
        if controller not in CONTROLLERS:
            raise InputError("controller: expected None, 'roll-pitch' or 'pitch-yaw', got "
                             f"{controller!r}")
        self._controller = controller
        self._damping = _triple(damping, "damping", nonnegative=True)
        self._gains = _triple(gains, "gains", nonnegative=True)
        self._yaw_rate = non_negative(yaw_rate, "yaw_rate")
        self._w = _triple(rates, "rates").copy()
        self._a = a = tuple(_triple(angles_a, "angles_a", "angles").tolist())
        self._b = rotation.angles(rotation.AIRCRAFT_B, rotation.aircraft_a(*a))
        self._mode = "A" if abs(math.sin(a[1])) < SWITCH_SINE else "B"
        self._steps = 0
        self._roll_c = self._pitch_c = self._yaw_c = 0.0

    @property
    def dt(self) -> float:
        return self._dt

    @property
    def controller(self) -> str | None:
        return self._controller

    @property
    def time(self) -> float:
        """Simulated time (s)."""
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
        """Sequence integrated in the last step (before it: in the first), "A" or "B"."""
        return self._mode

    @property
    def matrix(self) -> np.ndarray:
        """Attitude ``R41``: A41(angles_a) in mode A, B41(angles_b) in mode B."""
        if self._mode == "A":
            return rotation.aircraft_a(*self._a)
        return rotation.aircraft_b(*self._b)

    @property
    def commanded(self) -> tuple[float, float, float]:
        """Commanded (roll, pitch, yaw), radians (pitch-yaw: roll from the last step)."""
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

    def command(
        self, *, roll: float | None = None, pitch: float | None = None, yaw: float | None = None
    ) -> None:
        """Set commanded angles (radians; None: unchanged): ``pitch`` for both controllers,
        ``roll`` for "roll-pitch", ``yaw`` (heading) for "pitch-yaw"; others raise."""
        if self._controller is None:
            raise InputError("command: this Simulator has no controller (controller=None)")
        if roll is not None and self._controller == "pitch-yaw":
            raise InputError("command: the pitch-yaw controller derives the roll from the heading "
                             "error; command yaw instead of roll")
        if yaw is not None and self._controller == "roll-pitch":
            raise InputError("command: the roll-pitch controller does not hold a heading; "
                             "use controller='pitch-yaw' to command yaw")
        for name, value in (("roll", roll), ("pitch", pitch), ("yaw", yaw)):
            if value is not None:
                setattr(self, f"_{name}_c", number(value, f"command {name}"))

    def step(self, torque: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        """Advance by ``dt`` (the paper's ``Integ``, see the class notes) with the applied
        body torque ``(tx, ty, tz)``; DegenerateError, the state unchanged, if it diverges."""
        tau = _triple(torque, "torque")
        mode_a = abs(math.sin(self._a[1])) < SWITCH_SINE
        w_new, integrated = self._integrate(self._torque(tau, mode_a), mode_a)
        if not (np.all(np.isfinite(w_new)) and np.all(np.isfinite(integrated))):
            raise DegenerateError(f"the integration diverged at t = {self.time + self._dt:.6g} s "
                                  f"(dt = {self._dt}, torque = {tau.tolist()}); reduce dt or the "
                                  "torques")
        if mode_a:
            R41 = rotation.aircraft_a(*integrated)  # MatObj3Da is its transpose
            a_new = integrated
            b_new = _consistent(rotation.AIRCRAFT_B, _b_from_o(R41.T, self._b), self._b, R41)
        else:
            R41 = rotation.aircraft_b(*integrated)  # MatObj3Db is its transpose
            b_new = integrated
            a_new = _consistent(rotation.AIRCRAFT_A, _a_from_o(R41.T, self._a), self._a, R41)
        self._w = w_new
        self._a = tuple(float(v) for v in a_new)
        self._b = tuple(float(v) for v in b_new)
        self._mode = "A" if mode_a else "B"
        self._steps += 1

    def _torque(self, tau: np.ndarray, mode_a: bool) -> np.ndarray:
        T = -self._damping * self._w + tau
        if self._controller is not None:
            con_phi, con_theta, con_psi = self._gains
            psi_a, theta_a, phi_a = self._a
            psi, roll, pitch = (psi_a, phi_a, theta_a) if mode_a else self._b
            if self._controller == "pitch-yaw":
                self._roll_c = con_psi * math.sin(psi - self._yaw_c)
            T[0] -= con_phi * math.sin(roll - self._roll_c)
            T[1] -= con_theta * math.sin(pitch - self._pitch_c)
            T[2] -= self._yaw_rate * math.sin(roll) * math.cos(pitch)
        return T

    def _integrate(self, T: np.ndarray, mode_a: bool) -> tuple[np.ndarray, np.ndarray]:
        jx, jy, jz = self._inertia
        w = self._w
        wx, wy, wz = (float(v) for v in w)
        with np.errstate(over="ignore", invalid="ignore"):
            gyroscopic = np.array([(jy - jz) * wy * wz, (jz - jx) * wz * wx, (jx - jy) * wx * wy])
            w_new = w + self._dt * (gyroscopic + T) / self._inertia
            if mode_a:
                return w_new, np.asarray(self._a) + self._dt * (rate_matrix_a(*self._a) @ w_new)
            return w_new, np.asarray(self._b) + self._dt * (rate_matrix_b(*self._b) @ w_new)

    def run(self, n: int, torque=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Take ``n`` steps with a torque (3,) or one per step (n, 3); the history, (n + 1,)
        of :data:`HISTORY_DTYPE`: row 0 before the first step, row k after step k (its
        ``mode`` the sequence step k integrated)."""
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
        return (f"Simulator(t={self.time:.3f}, mode={self._mode!r}, "
                f"angles_a_deg={np.round(deg(self._a), 3).tolist()}, "
                f"angles_b_deg={np.round(deg(self._b), 3).tolist()}, "
                f"rates={np.round(self._w, 4).tolist()}, controller={self._controller!r})")
