"""Tests of rectify.attitude: the paper's rigid-body simulation (Aircraft Simulation 1-3)."""

from __future__ import annotations

import csv
import importlib.util
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rectify import attitude, rotation
from rectify.attitude import Simulator
from rectify.errors import DegenerateError, InputError

DEG = math.pi / 180.0
SAMPLE = Path(__file__).resolve().parents[1] / "samples" / "attitude_climb.py"
ANGLES = ["psi_a", "theta_a", "phi_a", "psi_b", "Phi_b", "theta_b"]


def _angle_table(history: np.ndarray) -> np.ndarray:
    return np.stack([history[name] for name in ANGLES], axis=1)


def _skew(w) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


# --------------------------------------------------------------------------- single axis


@pytest.mark.parametrize(
    ("axis", "a_index", "b_index"),
    [(0, 2, 1), (1, 1, 2), (2, 0, 0)],
    ids=["roll-x", "pitch-y", "yaw-z"],
)
def test_torque_pulse_moves_only_its_axis(axis, a_index, b_index):
    """The paper's essential test: a one-step torque about one body axis, from rest and
    without controller, turns the body about that axis only."""
    sim = Simulator()
    torque = np.zeros(3)
    torque[axis] = 2.0
    sim.step(torque)
    history = sim.run(30)
    rates = np.stack([history["wx"], history["wy"], history["wz"]], axis=1)
    others = [i for i in range(3) if i != axis]
    assert np.all(rates[:, others] == 0.0)
    # Rates: the pulse dt·τ/J, then the damper alone, w ← w (1 - dt·d/J).
    J = (0.6, 1.0, 1.5)[axis]
    damp = (2.0, 3.0, 2.0)[axis]
    expected = 0.1 * 2.0 / J * (1.0 - 0.1 * damp / J) ** np.arange(31)
    np.testing.assert_allclose(rates[:, axis], expected, rtol=1e-12)
    # Angles: only the matching angle of each sequence moves, by the integral of the rate
    # (False Euler: the new rate is used at once, so the first step already moves it).
    angles_a = np.stack([history[n] for n in ANGLES[:3]], axis=1)
    angles_b = np.stack([history[n] for n in ANGLES[3:]], axis=1)
    assert np.all(np.delete(angles_a, a_index, axis=1) == 0.0)
    assert np.all(np.delete(angles_b, b_index, axis=1) == 0.0)
    turn = 0.1 * np.cumsum(expected)
    np.testing.assert_allclose(angles_a[:, a_index], turn, rtol=1e-12)
    np.testing.assert_allclose(angles_b[:, b_index], turn, rtol=1e-12)
    assert turn[-1] > 0.05


# --------------------------------------------------------------------------- climb


def _climb(initial_deg, torque, n=80):
    """Fly ``n`` steps under a sustained torque; return history, matrices and rates."""
    sim = Simulator(angles_a=np.radians(initial_deg))
    matrices, rates = [sim.matrix], [sim.rates]
    rows = [sim.state]
    for _ in range(n):
        sim.step(torque)
        matrices.append(sim.matrix)
        rates.append(sim.rates)
        rows.append(sim.state)
    return np.array(rows, dtype=attitude.HISTORY_DTYPE), np.array(matrices), np.array(rates)


CLIMBS = {
    "straight-up": ((30.0, 0.0, 0.0), (0.0, 1.5, 0.0)),
    "banked": ((30.0, 0.0, 10.0), (0.0, 1.5, 0.0)),
    "general": ((30.0, 5.0, -20.0), (0.3, 1.5, 0.2)),
}


@pytest.mark.parametrize("case", CLIMBS, ids=list(CLIMBS))
def test_sustained_pitch_torque_through_the_vertical(case, monkeypatch):
    initial, torque = CLIMBS[case]
    repaired = []
    check = attitude._consistent

    def recording(sequence, derived, previous, R):
        result = check(sequence, derived, previous, R)
        repaired.append(result != derived)
        return result

    monkeypatch.setattr(attitude, "_consistent", recording)
    history, R, w = _climb(initial, torque)

    modes = "".join(history["mode"])
    assert "AB" in modes and "BA" in modes[modes.index("AB") :], modes
    # The nose passes the vertical: 90° of B pitch, or beside it by at most the bank.
    assert np.degrees(history["theta_b"].max()) > 135.0
    # Orthonormal, proper, continuous: ‖R(k+1) - R(k)‖₂ ≈ |ω| dt for a turn by |ω| dt.
    assert np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)).max() < 1e-9
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    step = np.linalg.norm(np.diff(R, axis=0), ord=2, axis=(1, 2))
    assert np.all(step <= 1.05 * np.linalg.norm(w[1:], axis=1) * 0.1 + 1e-12)
    # Both angle sets describe the attitude at every step ...
    A41 = rotation.aircraft_a(history["psi_a"], history["theta_a"], history["phi_a"])
    B41 = rotation.aircraft_b(history["psi_b"], history["Phi_b"], history["theta_b"])
    assert np.abs(A41 - B41).max() < 1e-6
    assert np.abs(np.where((history["mode"] == "A")[:, None, None], A41, B41) - R).max() == 0.0
    # ... by the paper's Atan3 chain alone: the consistency check never had to intervene.
    assert len(repaired) == len(history) - 1 and not any(repaired)


def test_atan3_carries_the_a_angles_over_the_vertical():
    """Straight up at heading 30°: with Atan3, θ_A runs on past 90° and ψ_A, φ_A stay;
    atan2 (rotation.angles) would flip ψ and φ by π at the top instead."""
    history, R, _ = _climb((30.0, 0.0, 0.0), (0.0, 1.5, 0.0), n=60)
    assert np.degrees(history["theta_a"].max()) > 150.0
    np.testing.assert_allclose(history["psi_a"], 30.0 * DEG, atol=1e-12)
    np.testing.assert_allclose(history["phi_a"], 0.0, atol=1e-12)
    np.testing.assert_allclose(history["theta_a"], history["theta_b"], atol=1e-12)
    psi_atan2 = np.array([rotation.angles("zyx", m)[0] for m in R])
    assert np.abs(np.diff(psi_atan2)).max() > 3.0


@pytest.mark.parametrize("case", CLIMBS, ids=list(CLIMBS))
def test_no_jump_when_the_sequence_changes(case):
    initial, torque = CLIMBS[case]
    sim = Simulator(angles_a=np.radians(initial))
    up = np.tile(torque, (60, 1))
    history = sim.run(150, torque=np.vstack([up, -up, np.zeros((30, 3))]))
    change = np.abs(np.diff(_angle_table(history), axis=0))  # change[k]: step k + 1
    modes = history["mode"]
    switches = np.flatnonzero(modes[1:] != modes[:-1]) + 1  # step k integrated anew
    assert len(switches) == 4, "".join(modes)
    for k in switches:
        before = change[k - 4 : k - 1].max()
        at = change[k - 1]
        assert at.max() <= 1.25 * before, (k, at, change[k - 4 : k - 1])


def test_start_in_b_and_consistency_after_each_step():
    sim = Simulator(angles_a=(0.3, 1.2, -0.4), rates=(0.2, -0.3, 0.1))
    assert sim.mode == "B"
    np.testing.assert_allclose(
        rotation.aircraft_b(*sim.angles_b), rotation.aircraft_a(*sim.angles_a), atol=1e-14
    )
    history = sim.run(40, torque=(0.5, -0.5, 1.0))
    assert history["mode"][1] == "B"
    A41 = rotation.aircraft_a(history["psi_a"], history["theta_a"], history["phi_a"])
    B41 = rotation.aircraft_b(history["psi_b"], history["Phi_b"], history["theta_b"])
    assert np.abs(A41 - B41).max() < 1e-9
    np.testing.assert_allclose(history["t"], 0.1 * np.arange(41), atol=1e-12)
    assert sim.time == pytest.approx(4.0)


def test_torque_free_body_keeps_its_angular_momentum_in_space():
    """Euler's equations and the angle kinematics together: without dampers and torques
    the angular momentum ``A41ᵀ J ω`` is constant in frame 1 (to the O(dt) error of the
    explicit steps), also while the integration alternates between A and B."""
    J = np.array([0.6, 1.0, 1.5])
    sim = Simulator(
        dt=0.002, damping=(0, 0, 0), angles_a=np.radians((10, 20, 30)), rates=(0.3, 1.0, 0.4)
    )
    h0 = sim.matrix.T @ (J * sim.rates)
    history = sim.run(5000)
    h1 = sim.matrix.T @ (J * sim.rates)
    assert set(history["mode"]) == {"A", "B"}
    assert np.linalg.norm(h1 - h0) < 0.01 * np.linalg.norm(h0)
    assert np.abs(np.array(sim.rates) - (0.3, 1.0, 0.4)).max() > 0.1  # the rates did change


# --------------------------------------------------------------------------- controllers


def test_roll_pitch_controller_holds_30_degrees_of_pitch():
    sim = Simulator(controller="roll-pitch", angles_a=(0.4, -0.2, 0.3), rates=(0.3, -0.2, 0.2))
    sim.command(roll=0.0, pitch=30.0 * DEG)
    history = sim.run(300)
    settled = history[-100:]
    assert np.abs(settled["theta_a"] / DEG - 30.0).max() < 0.5
    assert np.abs(settled["phi_a"] / DEG).max() < 0.5
    assert np.abs(history["theta_a"][:20] / DEG - 30.0).max() > 20.0  # it had to get there


def test_roll_pitch_controller_banks_and_the_bank_turns_the_heading():
    """The paper's yaw coupling Tz = -ratePsi sin φ cos θ: a positive bank turns to
    negative yaw rates (z4 up, right-screw angles)."""
    sim = Simulator(controller="roll-pitch")
    sim.command(roll=20.0 * DEG, pitch=0.0)
    history = sim.run(300)
    assert np.abs(history["phi_a"][-100:] / DEG - 20.0).max() < 0.5
    assert np.all(np.diff(history["psi_a"][-100:]) < 0.0)


@pytest.mark.parametrize("heading_deg", [60.0, -120.0])
def test_pitch_yaw_controller_turns_to_the_commanded_heading(heading_deg):
    sim = Simulator(controller="pitch-yaw")
    sim.command(pitch=10.0 * DEG, yaw=heading_deg * DEG)
    sim.step()
    # The roll command follows the heading error: φc = conPsi sin(ψ - ψc), ψ = 0 here.
    assert sim.commanded[0] == pytest.approx(math.sin(-heading_deg * DEG))
    history = sim.run(300)
    bank = history["phi_a"] / DEG
    assert (bank.min() < -20.0) if heading_deg > 0 else (bank.max() > 20.0)
    settled = history[-50:]
    assert np.abs(settled["psi_a"] / DEG - heading_deg).max() < 0.5
    assert np.abs(settled["theta_a"] / DEG - 10.0).max() < 0.5
    assert np.abs(settled["phi_a"] / DEG).max() < 0.5


# --------------------------------------------------------------------------- kinematics


def test_euler_rate_matrices_against_finite_differences():
    """``q̇ = E(q) ω`` must move the attitude matrix as a body turning at ω does:
    ``d/dt R41 = -[ω]× R41`` (body rates in body axes, passive matrices)."""
    rng = np.random.default_rng(8)
    h = 1e-6
    for _ in range(25):
        w = rng.normal(size=3)
        for seq, rate, body in (
            ("zyx", attitude.rate_matrix_a, attitude.body_rate_matrix_a),
            ("zxy", attitude.rate_matrix_b, attitude.body_rate_matrix_b),
        ):
            q = rng.uniform(-math.pi, math.pi, size=3)
            q[1] = rng.uniform(-1.3, 1.3)  # away from the middle angle's lock
            qdot = rate(*q) @ w
            numeric = rotation.matrix(seq, q + h * qdot) - rotation.matrix(seq, q - h * qdot)
            numeric /= 2 * h
            np.testing.assert_allclose(numeric, -_skew(w) @ rotation.matrix(seq, q), atol=1e-8)
            np.testing.assert_allclose(body(*q) @ rate(*q), np.eye(3), atol=1e-12)


def test_rate_matrices_are_singular_at_their_gimbal_lock():
    with pytest.raises(DegenerateError, match=r"sequence A \(cos θ = 0\)"):
        attitude.rate_matrix_a(0.1, math.pi / 2, 0.2)
    with pytest.raises(DegenerateError, match=r"sequence B \(cos Φ = 0\)"):
        attitude.rate_matrix_b(0.1, -math.pi / 2, 0.2)
    assert np.linalg.det(attitude.body_rate_matrix_a(0.1, math.pi / 2, 0.2)) == pytest.approx(
        0.0, abs=1e-15
    )


def test_atan3_chains_recover_the_other_sequence():
    """The paper's Atan3 argument choices (MatObj3Da/b), from previous values up to 0.5 rad
    off, recover the other sequence's angles exactly."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        a = (rng.uniform(-3, 3), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3))
        R41 = rotation.aircraft_a(*a)
        b = rotation.angles("zxy", R41)
        if abs(math.cos(b[1])) < 0.3:
            continue
        off = rng.uniform(-0.5, 0.5, size=3)
        np.testing.assert_allclose(attitude._b_from_o(R41.T, np.add(b, off)), b, atol=1e-12)
        np.testing.assert_allclose(
            attitude._a_from_o(rotation.aircraft_b(*b).T, np.add(a, off)), a, atol=1e-12
        )


def test_consistency_check_picks_the_nearest_angle_triple():
    a = (0.4, 0.3, -0.2)
    R41 = rotation.aircraft_a(*a)
    # Branches that do not belong together (ψ off by π alone) are replaced ...
    other = (a[0] + math.pi + 2 * math.pi, math.pi - a[1] + 2 * math.pi, a[2] + math.pi)
    near_other = (other[0] + 0.1, other[1] - 0.1, other[2] + 0.1)
    fixed = attitude._consistent("zyx", (a[0] + math.pi, a[1], a[2]), near_other, R41)
    np.testing.assert_allclose(fixed, other, atol=1e-12)
    fixed = attitude._consistent("zyx", (a[0] + math.pi, a[1], a[2]), a, R41)
    np.testing.assert_allclose(fixed, a, atol=1e-12)
    # ... consistent ones are kept as they are.
    assert attitude._consistent("zyx", other, a, R41) == other


# --------------------------------------------------------------------------- interface


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"dt": 0.0}, "dt: expected a positive number, got 0$"),
        ({"dt": float("nan")}, "dt: expected a finite number, got nan$"),
        ({"dt": "fast"}, "dt: expected a number"),
        ({"inertia": (1.0, 1.0)}, "inertia: expected 3 values"),
        ({"inertia": (1.0, -1.0, 1.0)}, "inertia: expected positive values"),
        ({"inertia": (0.5, 0.5, 2.0)}, "Jx \\+ Jy ≥ Jz"),
        ({"controller": "yaw"}, "controller: expected None, 'roll-pitch' or 'pitch-yaw'"),
        ({"damping": (1.0, -1.0, 1.0)}, "damping: expected non-negative values"),
        ({"gains": (1.0, np.inf, 1.0)}, "gains: expected finite values"),
        ({"yaw_rate": -1.0}, "yaw_rate: expected a non-negative number, got -1$"),
        ({"angles_a": (0.0, 0.0)}, "angles_a: expected 3 angles"),
        ({"rates": (0.0, np.nan, 0.0)}, "rates: expected finite values"),
    ],
)
def test_bad_parameters_raise_input_error(kwargs, message):
    with pytest.raises(InputError, match=message):
        Simulator(**kwargs)


def test_bad_torques_and_commands_raise_input_error():
    sim = Simulator()
    with pytest.raises(InputError, match=r"torque: expected 3 values"):
        sim.step((1.0, 2.0))
    with pytest.raises(InputError, match=r"torque: expected finite values"):
        sim.step((0.0, np.inf, 0.0))
    with pytest.raises(InputError, match="no controller"):
        sim.command(pitch=0.1)
    with pytest.raises(InputError, match=r"run: expected a non-negative integer"):
        sim.run(-1)
    with pytest.raises(InputError, match=r"run: expected a torque of shape \(3,\) or \(4, 3\)"):
        sim.run(4, torque=np.zeros((5, 3)))
    with pytest.raises(InputError, match="derives the roll from the heading error"):
        Simulator(controller="pitch-yaw").command(roll=0.1)
    with pytest.raises(InputError, match="does not hold a heading"):
        Simulator(controller="roll-pitch").command(yaw=0.1)
    with pytest.raises(InputError, match="command pitch: expected a finite number, got inf"):
        Simulator(controller="roll-pitch").command(pitch=float("inf"))
    assert sim.time == 0.0 and sim.rates == (0.0, 0.0, 0.0)


def test_divergence_raises_and_leaves_the_state_unchanged():
    sim = Simulator()
    with pytest.raises(DegenerateError, match="diverged"):
        for _ in range(5):
            before = (sim.time, sim.rates, sim.angles_a, sim.angles_b)
            sim.step((1e306, 1e306, 1e306))
    assert (sim.time, sim.rates, sim.angles_a, sim.angles_b) == before


def test_state_is_read_only():
    sim = Simulator()
    for name in ("rates", "angles_a", "angles_b", "mode", "matrix", "time", "controller"):
        with pytest.raises(AttributeError):
            setattr(sim, name, None)
    m = sim.matrix
    m[0, 0] = 5.0
    assert sim.matrix[0, 0] == 1.0


# --------------------------------------------------------------------------- sample


def _check_csv(path: Path) -> None:
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == [
        "time_s", "mode", "psi_a_deg", "theta_a_deg", "phi_a_deg",
        "psi_b_deg", "Phi_b_deg", "theta_b_deg", "wx_rad_s", "wy_rad_s", "wz_rad_s",
    ]  # fmt: skip
    assert len(rows) == 151
    t = np.array([float(r["time_s"]) for r in rows])
    np.testing.assert_allclose(np.diff(t), 0.1, atol=1e-9)
    modes = "".join(r["mode"] for r in rows)
    assert set(modes) == {"A", "B"} and modes[0] == "A" and modes[-1] == "A"
    ang = np.radians([[float(r[f"{n}_deg"]) for n in ANGLES] for r in rows])
    A41 = rotation.aircraft_a(ang[:, 0], ang[:, 1], ang[:, 2])
    B41 = rotation.aircraft_b(ang[:, 3], ang[:, 4], ang[:, 5])
    assert np.abs(A41 - B41).max() < 1e-6
    assert np.degrees(ang[:, 5].max()) > 150.0  # over the top in B's pitch
    assert 70.0 < np.degrees(ang[:, 1].max()) < 90.0  # beside the zenith in A's
    assert np.abs(np.diff(ang, axis=0)).max() < 0.5  # continuous
    np.testing.assert_allclose(np.degrees(ang[-1, [0, 1, 3, 5]]), [30, 0, 30, 0], atol=2.0)


def test_sample_writes_csv_and_plot(tmp_path):
    """The sample always writes the CSV; the PNG is checked exactly when matplotlib is
    importable in this environment (an optional extra), and its absence otherwise."""
    out = tmp_path / "out"
    done = subprocess.run(
        [sys.executable, str(SAMPLE), str(out)], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    _check_csv(out / "attitude_climb.csv")
    png = out / "attitude_climb.png"
    if importlib.util.find_spec("matplotlib") is not None:
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert "wrote" in done.stdout and str(png) in done.stdout
    else:
        assert not png.exists()
        assert "matplotlib is not installed" in done.stderr


def test_sample_without_matplotlib_still_writes_the_csv(tmp_path):
    block = (
        "import runpy, sys; sys.modules['matplotlib'] = None; "
        f"sys.argv = ['attitude_climb.py', {str(tmp_path)!r}]; "
        f"runpy.run_path({str(SAMPLE)!r}, run_name='__main__')"
    )
    done = subprocess.run([sys.executable, "-c", block], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "matplotlib is not installed" in done.stderr
    assert not (tmp_path / "attitude_climb.png").exists()
    _check_csv(tmp_path / "attitude_climb.csv")
