"""Tests of rectify.rotation against the paper's printed matrices, SciPy and properties."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy import cos, sin
from scipy.spatial.transform import Rotation

from rectify import rotation
from rectify.errors import InputError, RectifyError

RNG_SEED = 20261214
THREE_AXIS = ["".join(p) for p in itertools.product("xyz", repeat=3) if p[0] != p[1] != p[2]]
TWO_AXIS = ["".join(p) for p in itertools.permutations("xyz", 2)]


def random_angles(n, k, seed=RNG_SEED):
    return np.random.default_rng(seed).uniform(-np.pi, np.pi, size=(n, k))


# --- the paper's closed forms, typed in from the printed text --------------------------


def paper_c41(alpha, beta, gamma):
    return np.array(
        [
            [
                cos(beta) * cos(gamma) - sin(alpha) * sin(beta) * sin(gamma),
                cos(beta) * sin(gamma) + sin(alpha) * sin(beta) * cos(gamma),
                -cos(alpha) * sin(beta),
            ],
            [-cos(alpha) * sin(gamma), cos(alpha) * cos(gamma), sin(alpha)],
            [
                sin(beta) * cos(gamma) + sin(alpha) * cos(beta) * sin(gamma),
                sin(beta) * sin(gamma) - sin(alpha) * cos(beta) * cos(gamma),
                cos(alpha) * cos(beta),
            ],
        ]
    )


def paper_d41(alpha, gamma):
    return np.array(
        [
            [cos(gamma), sin(gamma), 0.0],
            [-cos(alpha) * sin(gamma), cos(alpha) * cos(gamma), sin(alpha)],
            [sin(alpha) * sin(gamma), -sin(alpha) * cos(gamma), cos(alpha)],
        ]
    )


def paper_t41(delta, eps):
    return np.array(
        [
            [cos(eps), cos(delta) * sin(eps), sin(delta) * sin(eps)],
            [-sin(eps), cos(delta) * cos(eps), sin(delta) * cos(eps)],
            [0.0, -sin(delta), cos(delta)],
        ]
    )


def paper_a41(psi, theta, phi):
    return np.array(
        [
            [cos(theta) * cos(psi), cos(theta) * sin(psi), -sin(theta)],
            [
                -cos(phi) * sin(psi) + sin(phi) * sin(theta) * cos(psi),
                cos(phi) * cos(psi) + sin(phi) * sin(theta) * sin(psi),
                sin(phi) * cos(theta),
            ],
            [
                sin(phi) * sin(psi) + cos(phi) * sin(theta) * cos(psi),
                -sin(phi) * cos(psi) + cos(phi) * sin(theta) * sin(psi),
                cos(phi) * cos(theta),
            ],
        ]
    )


def paper_g41_printed(alpha, beta, gamma):
    """G41 exactly as printed, including the misprinted element (2, 1)."""
    return np.array(
        [
            [
                cos(beta) * cos(gamma),
                cos(alpha) * sin(gamma) + sin(alpha) * sin(beta) * cos(gamma),
                sin(alpha) * sin(gamma) - cos(alpha) * sin(beta) * cos(gamma),
            ],
            [
                cos(beta) * sin(gamma),
                cos(alpha) * cos(gamma) - sin(alpha) * sin(beta) * sin(gamma),
                sin(alpha) * cos(gamma) + cos(alpha) * sin(beta) * sin(gamma),
            ],
            [sin(beta), -sin(alpha) * cos(beta), cos(alpha) * cos(beta)],
        ]
    )


def paper_g41_corrected(alpha, beta, gamma):
    g = paper_g41_printed(alpha, beta, gamma)
    g[1, 0] = -cos(beta) * sin(gamma)
    return g


def paper_b41_from_matobj3db(psi, Phi, theta):
    """B41 as the transpose of the paper's MatObj3Db (object rotation, o_ik)."""
    sPh2, cPh2, sTh2, cTh2 = sin(Phi), cos(Phi), sin(theta), cos(theta)
    sPs2, cPs2 = sin(psi), cos(psi)
    o = np.array(
        [
            [cTh2 * cPs2 - sPh2 * sTh2 * sPs2, -cPh2 * sPs2, sTh2 * cPs2 + sPh2 * cTh2 * sPs2],
            [cTh2 * sPs2 + sPh2 * sTh2 * cPs2, cPh2 * cPs2, sTh2 * sPs2 - sPh2 * cTh2 * cPs2],
            [-cPh2 * sTh2, sPh2, cPh2 * cTh2],
        ]
    )
    return o.T


def test_elementary_matrices_are_the_papers():
    a = 0.3
    c, s = cos(a), sin(a)
    np.testing.assert_array_equal(rotation.x(a), [[1, 0, 0], [0, c, s], [0, -s, c]])
    np.testing.assert_array_equal(rotation.y(a), [[c, 0, -s], [0, 1, 0], [s, 0, c]])
    np.testing.assert_array_equal(rotation.z(a), [[c, s, 0], [-s, c, 0], [0, 0, 1]])


def test_passive_rotation_direction():
    """A frame turned by +90° about z sees the old x axis along its own -y axis."""
    np.testing.assert_allclose(rotation.z(np.pi / 2) @ [1.0, 0, 0], [0, -1, 0], atol=1e-15)
    np.testing.assert_allclose(rotation.x(np.pi / 2) @ [0, 1.0, 0], [0, 0, -1], atol=1e-15)
    np.testing.assert_allclose(rotation.y(np.pi / 2) @ [0, 0, 1.0], [-1, 0, 0], atol=1e-15)


def test_sequence_order_is_order_of_application():
    g, a, b = 0.4, -0.2, 0.7
    expected = rotation.y(b) @ rotation.x(a) @ rotation.z(g)
    np.testing.assert_array_equal(rotation.matrix("zxy", (g, a, b)), expected)
    assert not np.allclose(rotation.matrix("yxz", (g, a, b)), expected)


@pytest.mark.parametrize("k", range(50))
def test_printed_closed_forms_equal_products(k):
    a, b, c = random_angles(50, 3)[k]
    np.testing.assert_allclose(rotation.camera_matrix(a, b, c), paper_c41(a, b, c), atol=1e-14)
    np.testing.assert_allclose(rotation.camera_matrix(a, 0.0, c), paper_d41(a, c), atol=1e-14)
    np.testing.assert_allclose(rotation.tilted_matrix(a, b), paper_t41(a, b), atol=1e-14)
    np.testing.assert_allclose(rotation.aircraft_a(a, b, c), paper_a41(a, b, c), atol=1e-14)
    np.testing.assert_allclose(rotation.gyro(a, b, c), paper_g41_corrected(a, b, c), atol=1e-14)
    np.testing.assert_allclose(
        rotation.aircraft_b(a, b, c), paper_b41_from_matobj3db(a, b, c), atol=1e-14
    )


def test_paper_gyro_matrix_misprint_is_element_2_1():
    """The printed G41 differs from Z(γ) Y(β) X(α) in element (2, 1) only, by its sign."""
    a, b, c = 0.3, -0.7, 1.1
    diff = paper_g41_printed(a, b, c) - rotation.gyro(a, b, c)
    wrong = np.abs(diff) > 1e-12
    assert wrong.sum() == 1 and wrong[1, 0]
    assert diff[1, 0] == pytest.approx(2 * cos(b) * sin(c))


@pytest.mark.parametrize("seq", THREE_AXIS)
def test_against_scipy(seq):
    """SciPy's ``Rotation`` is active: ``from_euler("ZXY", (g, a, b))`` (upper case:
    intrinsic) is ``Rz(g) Rx(a) Ry(b)`` with active matrices ``R = Eᵀ``; its transpose
    ``Ry(b)ᵀ Rx(a)ᵀ Rz(g)ᵀ = Y(b) X(a) Z(g)`` is our passive ``matrix("zxy", (g, a, b))``.
    Equivalently the passive matrix is SciPy's *extrinsic* lower-case sequence of the
    negated angles in the same order: ``from_euler("zxy", -angles)``."""
    for ang in random_angles(20, 3, seed=sum(map(ord, seq))):
        ours = rotation.matrix(seq, ang)
        intrinsic = Rotation.from_euler(seq.upper(), ang).as_matrix().T
        extrinsic = Rotation.from_euler(seq, -ang).as_matrix()
        np.testing.assert_allclose(ours, intrinsic, atol=1e-14)
        np.testing.assert_allclose(ours, extrinsic, atol=1e-14)


@pytest.mark.parametrize("seq", THREE_AXIS + TWO_AXIS + ["x", "y", "z"])
def test_round_trip(seq):
    for ang in random_angles(200, len(seq), seed=len(seq) * 7 + sum(map(ord, seq))):
        R = rotation.matrix(seq, ang)
        back = rotation.angles(seq, R)
        np.testing.assert_allclose(rotation.matrix(seq, back), R, atol=1e-13)
        np.testing.assert_allclose(rotation.angles(seq, rotation.matrix(seq, back)), back,
                                   atol=1e-9)


@pytest.mark.parametrize("seq", THREE_AXIS)
@pytest.mark.parametrize("offset", [0.0, 1e-15, 1e-13, 1e-11, 1e-9, 1e-7, 1e-4])
def test_round_trip_at_and_near_gimbal_lock(seq, offset):
    rng = np.random.default_rng(len(seq) + int(offset * 1e16) % 1000)
    locks = [0.0, np.pi] if seq[0] == seq[2] else [np.pi / 2, -np.pi / 2]
    for lock in locks:
        for _ in range(20):
            ang = rng.uniform(-np.pi, np.pi, 3)
            ang[1] = lock + offset if lock <= 0 else lock - offset
            R = rotation.matrix(seq, ang)
            back = rotation.angles(seq, R)
            np.testing.assert_allclose(rotation.matrix(seq, back), R, atol=1e-10)


def test_gimbal_lock_sets_last_angle_to_zero():
    R = rotation.aircraft_a(0.3, np.pi / 2, 0.5)
    psi, theta, phi = rotation.angles("zyx", R)
    assert phi == 0.0 and theta == pytest.approx(np.pi / 2)
    np.testing.assert_allclose(rotation.aircraft_a(psi, theta, phi), R, atol=1e-14)


def test_angle_ranges():
    for ang in random_angles(100, 3):
        b = rotation.angles("zxy", rotation.matrix("zxy", ang))[1]
        assert -np.pi / 2 <= b <= np.pi / 2
        b = rotation.angles("zxz", rotation.matrix("zxz", ang))[1]
        assert 0 <= b <= np.pi


def test_two_axis_form_is_checked():
    with pytest.raises(InputError, match="not a rotation of the form 'xz'"):
        rotation.angles("xz", rotation.matrix("zxy", (0.3, 0.2, 0.4)))


@given(
    st.floats(-3.14, 3.14), st.floats(-1.5, 1.5), st.floats(-3.14, 3.14),
    st.sampled_from(["zyx", "zxy", "xyz", "yzx"]),
)
@settings(max_examples=200, deadline=None, derandomize=True)
def test_property_angles_inverse_of_matrix(a, b, c, seq):
    back = rotation.angles(seq, rotation.matrix(seq, (a, b, c)))
    np.testing.assert_allclose(back, (a, b, c), atol=1e-8)


# --- single-axis rotation ------------------------------------------------------------


@pytest.mark.parametrize("eta", [1e-12, 1e-6, 0.5, 2.0, np.pi - 1e-7, np.pi])
def test_axis_angle_round_trip(eta):
    rng = np.random.default_rng(int(eta * 1e6) + 3)
    for _ in range(20):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        n_back, eta_back = rotation.axis_angle(rotation.from_axis_angle(n, eta))
        assert eta_back == pytest.approx(eta, rel=1e-12, abs=1e-15)
        if eta == np.pi:  # ±n describe the same rotation
            n_back = n_back * np.sign(n_back @ n)
        np.testing.assert_allclose(n_back, n, atol=1e-9)


def test_axis_angle_of_identity_and_scipy():
    n, eta = rotation.axis_angle(np.eye(3))
    assert eta == 0.0 and np.linalg.norm(n) == 1.0
    rng = np.random.default_rng(5)
    for _ in range(20):
        rv = rng.normal(size=3)
        active = Rotation.from_rotvec(rv).as_matrix()
        n, eta = rotation.axis_angle(active.T)  # the passive form of the same turn
        np.testing.assert_allclose(n * eta, rv, atol=1e-12)


def test_axis_angle_is_passive_like_the_elementary_rotations():
    """x(a) turns the frame by +a about +x: the axis is +x, not -x (the paper's formula is
    for the transposed, object-rotation matrix)."""
    n, eta = rotation.axis_angle(rotation.x(0.3))
    np.testing.assert_allclose(n, [1, 0, 0], atol=1e-15)
    assert eta == pytest.approx(0.3)
    np.testing.assert_allclose(rotation.from_axis_angle([0, 1, 0], -0.4), rotation.y(-0.4),
                               atol=1e-15)


def test_rotation_axis_is_eigenvector():
    R = rotation.matrix("zxy", (0.4, -1.0, 2.2))
    n, _ = rotation.axis_angle(R)
    np.testing.assert_allclose(R @ n, n, atol=1e-14)


def test_rotate_about_axis_is_active_and_vectorised():
    rng = np.random.default_rng(11)
    pts = rng.normal(size=(10, 3))
    n = np.array([0.3, -0.4, 0.8])
    R = rotation.from_axis_angle(n, 0.7)
    np.testing.assert_allclose(rotation.rotate_about_axis(pts, np.zeros(3), n, 0.7), pts @ R,
                               atol=1e-14)
    # an axis through p: points on it stay, others keep their distance to it
    p = np.array([1.0, 2.0, 3.0])
    on_axis = p + 2.5 * n
    np.testing.assert_allclose(rotation.rotate_about_axis(on_axis, p, n, 1.1), on_axis,
                               atol=1e-14)
    # right screw: +90° about +z through (1, 0, 0) takes (2, 0, 0) to (1, 1, 0)
    np.testing.assert_allclose(
        rotation.rotate_about_axis([2.0, 0, 0], [1.0, 0, 0], [0, 0, 1.0], np.pi / 2),
        [1.0, 1.0, 0.0], atol=1e-15,
    )


def test_align_axis():
    rng = np.random.default_rng(8)
    normals = list(rng.normal(size=(20, 3))) + [np.array([0, 0, -2.0]), np.array([0, 0, 1.0])]
    for n in normals:
        psi, theta = rotation.align_axis(n)
        z4 = rotation.aircraft_a(psi, theta, 0.0)[2]
        np.testing.assert_allclose(z4, n / np.linalg.norm(n), atol=1e-14)
    assert rotation.align_axis([0, 0, -1.0]) == (0.0, np.pi)


def test_angle_between_accuracy():
    a = np.array([1.0, 0, 0])
    tiny = 1e-10
    assert rotation.angle_between(a, [cos(tiny), sin(tiny), 0]) == pytest.approx(tiny, rel=1e-9)
    near_pi = np.pi - 1e-9
    assert rotation.angle_between(a, [cos(near_pi), sin(near_pi), 0]) == pytest.approx(
        near_pi, abs=1e-15)
    got = rotation.angle_between(np.eye(3), np.array([[0, 1.0, 0]] * 3))
    np.testing.assert_allclose(got, [np.pi / 2, 0, np.pi / 2])


def test_linearized_is_first_order_and_commutes():
    eps = 1e-4
    ang = np.array([0.7, -0.4, 0.9]) * eps
    full = rotation.matrix("xyz", ang)
    lin = rotation.linearized("xyz", ang)
    assert np.abs(full - lin).max() < eps**2
    assert np.abs(full - np.eye(3)).max() > 0.3 * eps  # the first-order part is really there
    for perm in itertools.permutations(range(3)):
        seq = "".join("xyz"[i] for i in perm)
        np.testing.assert_array_equal(rotation.linearized(seq, ang[list(perm)]), lin)
    lx, ly = rotation.linearized("x", [ang[0]]), rotation.linearized("y", [ang[1]])
    assert np.abs(lx @ ly - ly @ lx).max() <= 2 * eps**2
    assert np.abs(lx @ ly - ly @ lx).max() > 0  # but products of them only to first order


# --- atan helpers --------------------------------------------------------------------


def test_atangens_and_acosinus():
    assert rotation.atangens(1.0, -1.0) == pytest.approx(3 * np.pi / 4)
    np.testing.assert_allclose(rotation.atangens([0, 1.0], [1.0, 0]), [0, np.pi / 2])
    with pytest.raises(InputError, match="both arguments are zero"):
        rotation.atangens(0.0, 0.0)
    with pytest.raises(InputError, match=r"at index \(1,\)"):
        rotation.atangens([1.0, 0.0], [0.0, 0.0])
    assert rotation.acosinus(-1.0) == pytest.approx(np.pi)
    np.testing.assert_allclose(rotation.acosinus([0.5, 1.0]), [np.pi / 3, 0.0])
    with pytest.raises(InputError, match=r"expected a cosine in \[-1, 1\], got 1.5"):
        rotation.acosinus([0.2, 1.5])


def test_atan3_follows_previous_branch():
    # a slowly turning direction, followed through ±π and beyond without a 2π jump
    t = np.linspace(0, 3 * np.pi, 400)
    prev = 0.0
    out = []
    for angle in t:
        prev = rotation.atan3(np.sin(angle), np.cos(angle), prev)
        out.append(prev)
    np.testing.assert_allclose(out, t, atol=1e-12)
    # tan(a) = n/d has the solutions atan2 + kπ: from near π + 0.3 it stays on that branch
    assert rotation.atan3(0.3, 1.0, np.pi + 0.2) == pytest.approx(np.pi + np.arctan(0.3))
    assert rotation.atan3(0.0, 0.0, 1.25) == 1.25


# --- bad input -----------------------------------------------------------------------


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: rotation.matrix("xwz", (0, 0, 0)), "unknown axis 'w'"),
        (lambda: rotation.matrix("xxz", (0, 0, 0)), "twice in a row"),
        (lambda: rotation.matrix("zxy", (0, 0)), "needs 3 angles, got 2"),
        (lambda: rotation.matrix("", ()), "sequence of axis letters"),
        (lambda: rotation.matrix("zxy", (0, np.nan, 0)), "finite"),
        (lambda: rotation.x(np.inf), "finite"),
        (lambda: rotation.angles("zxy", np.eye(2)), r"expected a \(3, 3\) rotation matrix"),
        (lambda: rotation.angles("zxy", 2 * np.eye(3)), "orthonormal"),
        (lambda: rotation.angles("zxy", -np.eye(3)), "determinant"),
        (lambda: rotation.angles("zxyz", np.eye(3)), "at most 3"),
        (lambda: rotation.from_axis_angle([0, 0, 0], 1.0), "non-zero vector"),
        (lambda: rotation.from_axis_angle([0, 1], 1.0), "3-vector"),
        (lambda: rotation.rotate_about_axis(np.zeros((4, 2)), np.zeros(3), [0, 0, 1], 1.0),
         r"\(N, 3\)"),
        (lambda: rotation.angle_between([0, 0, 0], [1, 0, 0]), "zero vector"),
        (lambda: rotation.align_axis([np.nan, 0, 1]), "finite"),
    ],
)
def test_bad_input(call, match):
    with pytest.raises(RectifyError, match=match):
        call()


def test_errors_are_value_errors():
    with pytest.raises(ValueError):
        rotation.matrix("q", (0,))


def test_angles_of_a_nearly_orthonormal_matrix():
    """A matrix accepted with a small orthonormality error is read as the nearest
    rotation, in any three-axis form."""
    R = rotation.matrix("zxy", (0.3, 0.2, 0.4))
    P = R.copy()
    P[0, 0] += 5e-7
    np.testing.assert_allclose(rotation.angles("zxy", P), (0.3, 0.2, 0.4), atol=1e-6)
    np.testing.assert_allclose(rotation.matrix("xyz", rotation.angles("xyz", P)), R, atol=1e-6)
