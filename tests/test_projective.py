"""Tests of the projective mapping (the paper's section *Projective Mapping*).

References used as independent implementations: exact rational arithmetic
(``fractions.Fraction``) on the paper's 8x8 system, OpenCV (``getPerspectiveTransform``,
``findHomography``), scikit-image (``ProjectiveTransform.from_estimate``) and a synthetic
pinhole camera ``P = K[R|t]`` for the 11-parameter mapping.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from fractions import Fraction

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from skimage.transform import ProjectiveTransform

from rectify.errors import DegenerateError, HorizonError, InputError, RectifyError
from rectify.projective import (
    BAARDA_CRITICAL,
    SNOOPING_ALPHA,
    AdjustmentReport,
    ProjectiveMapping,
    _Cholesky,
    _critical,
    _evaluate,
    _fit,
    _Labels,
    _SingularError,
    _weights,
)

SQUARE = [(0.0, 0.0), (10.0, 0.0), (10.0, 8.0), (0.0, 8.0)]
PHOTO = [(100.0, 900.0), (1900.0, 950.0), (1800.0, 80.0), (150.0, 60.0)]


# --------------------------------------------------------------------------------------
# Reference solutions
# --------------------------------------------------------------------------------------


def exact_params(object_points, image_points) -> list[Fraction]:
    """The paper's 8x8 system ``M p = q`` for 4 points, solved exactly in rationals.

    Rows ``[x, y, 0, 0, -f x, -f y, 1, 0] p = f`` and ``[0, 0, x, y, -h x, -h y, 0, 1] p = h``
    with ``p = (a1, a2, b1, b2, c1, c2, a0, b0)``; every float converts to a Fraction
    exactly, and Gauss-Jordan elimination with exact pivots is exact.
    """
    rows = []
    for (x, y), (f, h) in zip(object_points, image_points, strict=True):
        x, y, f, h = (Fraction(v) for v in (x, y, f, h))
        rows.append([x, y, 0, 0, -f * x, -f * y, 1, 0, f])
        rows.append([0, 0, x, y, -h * x, -h * y, 0, 1, h])
    n = 8
    for col in range(n):
        pivot = next(r for r in range(col, n) if rows[r][col] != 0)
        rows[col], rows[pivot] = rows[pivot], rows[col]
        rows[col] = [v / rows[col][col] for v in rows[col]]
        for r in range(n):
            if r != col and rows[r][col] != 0:
                factor = rows[r][col]
                rows[r] = [a - factor * b for a, b in zip(rows[r], rows[col], strict=True)]
    return [rows[i][n] for i in range(n)]


def exact_map(params: list[Fraction], points) -> list[tuple[Fraction, Fraction]]:
    a1, a2, b1, b2, c1, c2, a0, b0 = params
    out = []
    for x, y in points:
        x, y = Fraction(float(x)), Fraction(float(y))
        D = 1 + c1 * x + c2 * y
        out.append(((a0 + a1 * x + a2 * y) / D, (b0 + b1 * x + b2 * y) / D))
    return out


def max_error(fitted: np.ndarray, exact: list[tuple[Fraction, Fraction]]) -> float:
    """Largest distance of float image points from exact ones, computed in rationals."""
    worst = Fraction(0)
    for (f, h), (ef, eh) in zip(fitted, exact, strict=True):
        worst = max(worst, (Fraction(float(f)) - ef) ** 2 + (Fraction(float(h)) - eh) ** 2)
    return float(worst) ** 0.5


def quad_grid(quad, n: int = 5) -> np.ndarray:
    """Points of a quadrilateral's bilinear grid (corners and interior)."""
    q = np.asarray(quad, dtype=float)
    s, t = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    s, t = s.reshape(-1, 1), t.reshape(-1, 1)
    return (1 - s) * (1 - t) * q[0] + s * (1 - t) * q[1] + s * t * q[2] + (1 - s) * t * q[3]


def rotation(alpha: float, beta: float, gamma: float) -> np.ndarray:
    """The paper's camera rotation ``Y(β) X(α) Z(γ)`` (coordinate transformations)."""
    ca, sa, cb, sb, cg, sg = (f(v) for v in (alpha, beta, gamma) for f in (np.cos, np.sin))
    X = np.array([[1, 0, 0], [0, ca, sa], [0, -sa, ca]])
    Y = np.array([[cb, 0, -sb], [0, 1, 0], [sb, 0, cb]])
    Z = np.array([[cg, sg, 0], [-sg, cg, 0], [0, 0, 1]])
    return Y @ X @ Z


def camera(centre, target, angles=(0.0, 0.0, 0.0)) -> np.ndarray:
    """``P = K[R|t]`` of a 6000 x 4000 px camera at ``centre`` looking towards ``target``.

    The camera frame has z along the viewing direction, x right, y down (image rows), so
    that ``P @ [X, 1]`` has a positive third component in front of the camera.
    """
    K = np.array([[4500.0, 0.0, 2999.5], [0.0, 4500.0, 1999.5], [0.0, 0.0, 1.0]])
    z = np.asarray(target, float) - np.asarray(centre, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = rotation(*angles) @ np.vstack([x, y, z])
    t = -R @ np.asarray(centre, float)
    return K @ np.hstack([R, t[:, None]])


def project(P: np.ndarray, X: np.ndarray) -> np.ndarray:
    h = np.c_[X, np.ones(len(X))] @ P.T
    assert np.all(h[:, 2] > 0), "test scene: points behind the camera"
    f = h[:, :2] / h[:, 2:]
    assert np.all((f >= -0.5) & (f <= [5999.5, 3999.5])), "test scene: points outside the image"
    return f


def homography(H: np.ndarray, x: np.ndarray) -> np.ndarray:
    h = np.c_[x, np.ones(len(x))] @ H.T
    return h[:, :2] / h[:, 2:]


# --------------------------------------------------------------------------------------
# Accuracy against the exact rational solution, and OpenCV's float32 products
# --------------------------------------------------------------------------------------


def _near_line_quad(offset: float) -> list[tuple[float, float]]:
    """An 8000 px quad whose last corner is ``offset`` px off the line through corners 0, 2."""
    a, c = np.array([100.0, 7900.0]), np.array([7800.0, 100.0])
    normal = np.array([(c - a)[1], -(c - a)[0]]) / np.linalg.norm(c - a)
    d = a + 0.6 * (c - a) + offset * normal
    return [tuple(a), (7900.0, 7850.0), tuple(c), tuple(d)]


AWKWARD = {
    "8000 px image onto 8000 px": (
        [(3.5, 7.25), (7990.5, 12.0), (7960.25, 7995.5), (20.0, 7980.0)],
        [(12.3, 40.1), (7990.5, 3.2), (7950.7, 7980.4), (30.2, 7900.8)],
    ),
    "50 px quad near (8000, 8000)": (
        SQUARE,
        [(7998.4, 8002.2), (8047.1, 8000.3), (8050.2, 8047.5), (8000.0, 8049.0)],
    ),
    "corner 0.01 px off a line": ([(0, 0), (8000, 0), (8000, 8000), (0, 8000)],
                                  _near_line_quad(0.01)),
    "UTM map coordinates": (
        [(500123.4, 5000456.7), (501123.9, 5000401.2), (501180.3, 5001390.8),
         (500090.1, 5001420.6)],
        [(103.5, 7890.2), (7900.1, 7702.6), (7700.3, 150.9), (210.8, 60.4)],
    ),
}  # fmt: skip
AWKWARD_CASES = [
    pytest.param(obj, img, id=f"{name}, {direction}")
    for name, (o, i) in AWKWARD.items()
    for direction, (obj, img) in (("object to image", (o, i)), ("image to object", (i, o)))
]


@pytest.mark.parametrize(("object_points", "image_points"), AWKWARD_CASES)
def test_four_points_match_the_exact_rational_solution(object_points, image_points):
    """At most 1e-6 px from the exact solution, at the corners and inside the quad."""
    exact = exact_params(object_points, image_points)
    m = ProjectiveMapping.fit(object_points, image_points)
    grid = quad_grid(object_points)
    assert max_error(m(np.array(object_points)), exact_map(exact, object_points)) <= 1e-6
    assert max_error(m(grid), exact_map(exact, grid)) <= 1e-6


@pytest.mark.parametrize(("object_points", "image_points"), AWKWARD_CASES)
def test_opencv_get_perspective_transform_is_far_off_on_awkward_quads(
    object_points, image_points, record_property
):
    """OpenCV's error on the awkward quads, measured against the exact solution.

    ``cv2.getPerspectiveTransform`` takes float32 points and forms the products ``x·f`` of
    its 8x8 system in float32 before solving it in float64, so coordinates of 8000 px
    (float32 spacing 0.0005) or of UTM magnitude (spacing 0.5 m at 5e6) lose digits before
    the solve, and a nearly degenerate quad amplifies the loss: on these quads OpenCV is
    itself far from the exact answer. Measured with OpenCV 5.1 (largest corner error, in
    the target's units): 242 px with the near-line quad as the source of an 8000 px
    output, 2.07 px from UTM coordinates, 0.22 m onto them, about 2e-4 px elsewhere. The
    fitted mapping stays within 1e-6. Each run prints and records the errors it measures
    (test properties ``opencv_corner_error`` and ``corner_error``).
    """
    exact = exact_params(object_points, image_points)
    at_corners = exact_map(exact, object_points)
    H = cv2.getPerspectiveTransform(
        np.array(object_points, np.float32), np.array(image_points, np.float32)
    )
    opencv = cv2.perspectiveTransform(np.array(object_points, np.float64)[None], H)[0]
    opencv_error = max_error(opencv, at_corners)
    ours = max_error(ProjectiveMapping.fit(object_points, image_points)(object_points), at_corners)
    record_property("opencv_corner_error", opencv_error)
    record_property("corner_error", ours)
    print(f"corner error vs exact: opencv {opencv_error:.3g}, ours {ours:.3g}")
    assert ours <= 1e-6
    assert ours <= opencv_error


def test_agrees_with_get_perspective_transform_on_well_conditioned_quads():
    """Where OpenCV is exact: quarter-pixel coordinates below 512 make every product of its
    float32 system exact (at most 22 significant bits), so it agrees to rounding."""
    rng = np.random.default_rng(11)
    base = np.array([[64.0, 64.0], [448.0, 64.0], [448.0, 448.0], [64.0, 448.0]])
    for _ in range(20):
        src = base + np.round(rng.uniform(-40, 40, (4, 2)) * 4) / 4
        dst = base + np.round(rng.uniform(-40, 40, (4, 2)) * 4) / 4
        H = cv2.getPerspectiveTransform(src.astype(np.float32), dst.astype(np.float32))
        m = ProjectiveMapping.fit(src, dst)
        np.testing.assert_allclose(m.matrix, H / H[2, 2], rtol=1e-9, atol=1e-12)
        grid = quad_grid(src)
        np.testing.assert_allclose(m(grid), homography(H, grid), atol=1e-9)


# --------------------------------------------------------------------------------------
# Least squares against OpenCV and scikit-image
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_least_squares_matches_opencv_and_scikit_image(seed):
    """100 noisy points: linear RMS within 2 % of both; refined RMS not above OpenCV's,
    which also refines (Levenberg-Marquardt) after its linear step."""
    rng = np.random.default_rng(seed)
    H = np.array([[1.2, 0.15, 300.0], [-0.05, 0.9, 200.0], [2e-4, -1e-4, 1.0]])
    x = rng.uniform(0, 4000, (100, 2))
    f = homography(H, x) + rng.normal(0, 1.0, (100, 2))

    def rms(matrix):
        return float(np.sqrt(((f - homography(matrix, x)) ** 2).sum(axis=1).mean()))

    opencv, _ = cv2.findHomography(x, f, method=0)
    skimage = ProjectiveTransform.from_estimate(x, f).params
    linear = ProjectiveMapping.fit(x, f)
    refined = ProjectiveMapping.fit(x, f, refine=True)
    assert linear.rms == pytest.approx(rms(linear.matrix), rel=1e-12)
    assert linear.rms == pytest.approx(rms(opencv), rel=0.02)
    assert linear.rms == pytest.approx(rms(skimage), rel=0.02)
    assert refined.rms <= rms(opencv) * (1 + 1e-9)
    assert refined.rms <= linear.rms
    assert refined.report.refined and not linear.report.refined


def test_refinement_keeps_an_exact_fit_exact():
    rng = np.random.default_rng(4)
    H = np.array([[0.8, -0.1, 50.0], [0.2, 1.1, -20.0], [1e-4, 3e-4, 1.0]])
    x = rng.uniform(0, 1000, (12, 2))
    m = ProjectiveMapping.fit(x, homography(H, x), refine=True)
    np.testing.assert_allclose(m.matrix, H, rtol=1e-10, atol=1e-13)


# --------------------------------------------------------------------------------------
# 11 parameters from a synthetic camera
# --------------------------------------------------------------------------------------

OFFSETS = {"local": np.zeros(3), "UTM": np.array([500_000.0, 5_000_000.0, 300.0])}


@pytest.mark.parametrize("offset", OFFSETS.values(), ids=OFFSETS.keys())
def test_eleven_parameters_reproduce_a_camera(offset):
    """Noise-free points in a 20 m box reproduce ``P = K[R|t]``'s projections to 1e-5 px."""
    rng = np.random.default_rng(7)
    for _ in range(10):
        box = offset + rng.uniform(-5, 5, 3)
        centre = box + np.array([10.0, -40.0, 8.0]) + rng.uniform(-5, 5, 3)
        P = camera(centre, box + 10.0, angles=rng.uniform(-0.1, 0.1, 3))
        X = box + rng.uniform(0, 20, (12, 3))
        m = ProjectiveMapping.fit(X, project(P, X))
        test = box + rng.uniform(0, 20, (200, 3))
        assert np.abs(m(test) - project(P, test)).max() <= 1e-5
        assert m.front_sign == np.sign(P[2, 3])


def test_eleven_parameters_with_the_object_origin_behind_the_camera():
    """The origin beyond the horizon: ``front_sign`` is -1 and the control points map."""
    P = camera(centre=[0.0, -100.0, 0.0], target=[0.0, -200.0, 0.0])
    X = np.array([0.0, -140.0, 0.0]) + np.random.default_rng(3).uniform(-10, 10, (10, 3))
    m = ProjectiveMapping.fit(X, project(P, X))
    assert P[2, 3] < 0 and m.front_sign == -1
    assert not m.beyond_horizon(X).any()
    assert np.abs(m(X) - project(P, X)).max() <= 1e-6
    assert np.isnan(m([[0.0, 0.0, 0.0]])).all()


def test_sigma0_estimates_the_image_noise():
    """sigma = 0.5 px on 200 points: sigma0 within 12 % of 0.5, redundancy 400 - 11."""
    rng = np.random.default_rng(12)
    P = camera(centre=[10.0, -40.0, 12.0], target=[10.0, 10.0, 8.0])
    X = rng.uniform(0, 20, (200, 3))
    m = ProjectiveMapping.fit(X, project(P, X) + rng.normal(0, 0.5, (200, 2)))
    assert m.redundancy == 389
    assert m.sigma0 == pytest.approx(0.5, rel=0.12)
    assert np.sum(m.report.redundancy_numbers) == pytest.approx(389, rel=1e-9)


# --------------------------------------------------------------------------------------
# Properties
# --------------------------------------------------------------------------------------


def _random_mapping(seed: int, offset: float, perspective: float):
    """A mapping of a box of object points (size 1 to 2000 units, centred near
    ``(offset, 10·offset)``) to an image of a few thousand pixels, with a horizon at
    ``1/perspective`` box sizes from the box centre; and a seeded generator."""
    rng = np.random.default_rng(seed)
    size = rng.uniform(1, 2000)
    centre = np.array([offset, 10 * offset]) + rng.uniform(-1, 1, 2) * size
    angle = rng.uniform(-np.pi, np.pi)
    linear = (
        rng.uniform(0.2, 5)
        * 1000
        / size
        * np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        @ np.array(
            [[1.0, rng.uniform(-0.5, 0.5)], [0.0, rng.choice([-1, 1]) * rng.uniform(0.5, 2)]]
        )
    )
    direction = rng.normal(size=2)
    H = np.eye(3)
    H[:2, :2] = linear
    H[:2, 2] = rng.uniform(0, 6000, 2)
    H[2, :2] = perspective * direction / np.linalg.norm(direction) / size
    shift = np.eye(3)
    shift[:2, 2] = -centre
    return ProjectiveMapping.from_matrix(H @ shift), centre, size, rng


def _spread_points(rng, centre, size, n):
    """n points spread over the box: its jittered corners and random interior points."""
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * (1 - rng.uniform(0, 0.2, (4, 2)))
    inner = rng.uniform(-1, 1, (n - 4, 2))
    return centre + np.vstack([corners, inner]) * size / 2


def _floor(m: ProjectiveMapping, x: np.ndarray) -> float:
    """The rounding floor of evaluating ``m`` at ``x``: ε (‖∂f/∂x‖ ‖x‖ + ‖f‖)."""
    H, f = m.matrix, m(x)
    D = x @ H[2, :2] + 1.0
    jac = np.abs(H[:2, :2] - f[:, :, None] * H[2, :2]) / np.abs(D)[:, None, None]
    return float(np.finfo(float).eps * (jac.max() * np.abs(x).max() + np.abs(f).max()))


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    seed=st.integers(0, 2**32 - 1),
    offset=st.sampled_from([0.0, 1e3, 5e5]),
    perspective=st.floats(0.0, 0.6),
    n=st.integers(4, 30),
)
def test_fit_reproduces_the_mapping_it_was_given(seed, offset, perspective, n):
    m, centre, size, rng = _random_mapping(seed, offset, perspective)
    x = _spread_points(rng, centre, size, n)
    fitted = ProjectiveMapping.fit(x, m(x))
    test = centre + rng.uniform(-0.5, 0.5, (50, 2)) * size
    assert np.abs(fitted(test) - m(test)).max() <= 1e3 * _floor(m, test)
    assert fitted.rms <= 1e3 * _floor(m, x)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    seed=st.integers(0, 2**32 - 1),
    offset=st.sampled_from([0.0, 1e3, 5e5]),
    perspective=st.floats(0.0, 0.9),
)
def test_inverse_undoes_the_mapping(seed, offset, perspective):
    m, centre, size, rng = _random_mapping(seed, offset, perspective)
    x = centre + rng.uniform(-0.5, 0.5, (50, 2)) * size
    eps = np.finfo(float).eps
    assert np.abs(m.inverse(m(x)) - x).max() <= 1e3 * eps * (np.abs(centre).max() + size)


# --------------------------------------------------------------------------------------
# Conventions
# --------------------------------------------------------------------------------------


def test_parameters_are_in_the_paper_order_and_the_matrix_acts_on_columns():
    """An asymmetric mapping: swapping x and y, or a and b, or col and row, would fail.

    ``f = (3 + 2x + 0.5y) / D``, ``h = (-7 + 0.25x + 5y) / D``, ``D = 1 + 0.01x + 0.002y``.
    """
    p = [2.0, 0.5, 0.25, 5.0, 0.01, 0.002, 3.0, -7.0]

    def truth(x, y):
        D = 1 + 0.01 * x + 0.002 * y
        return ((3 + 2 * x + 0.5 * y) / D, (-7 + 0.25 * x + 5 * y) / D)

    obj = [(0.0, 0.0), (40.0, 0.0), (40.0, 25.0), (0.0, 25.0), (17.0, 9.0)]
    m = ProjectiveMapping.fit(obj, [truth(*pt) for pt in obj])
    np.testing.assert_allclose(m.params, p, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(
        m.matrix, [[2.0, 0.5, 3.0], [0.25, 5.0, -7.0], [0.01, 0.002, 1.0]], rtol=1e-12
    )
    assert m.matrix[2, -1] == 1.0
    col, row = m([30.0, 1.0])
    assert (col, row) == pytest.approx(truth(30.0, 1.0), rel=1e-12)
    assert col > row  # (col, row) = (f, h); swapped, row would be the larger
    homogeneous = m.matrix @ np.array([30.0, 1.0, 1.0])
    assert homogeneous[:2] / homogeneous[2] == pytest.approx([col, row], rel=1e-12)
    np.testing.assert_allclose(ProjectiveMapping.from_params(p).matrix, m.matrix, rtol=1e-12)


def test_eleven_parameters_are_in_the_paper_order():
    """``p = (a1, a2, a3, b1, b2, b3, c1, c2, c3, a0, b0)``, matrix (3, 4)."""
    p = np.array([2.0, 0.5, -0.3, 0.25, 5.0, 0.7, 0.01, 0.002, 0.004, 3.0, -7.0])
    truth = ProjectiveMapping.from_params(p)
    X = np.random.default_rng(2).uniform(0, 10, (8, 3))
    m = ProjectiveMapping.fit(X, truth(X))
    np.testing.assert_allclose(m.params, p, rtol=1e-10)
    assert m.matrix.shape == (3, 4) and m.ndim == 3
    x, y, z = X[0]
    D = 1 + 0.01 * x + 0.002 * y + 0.004 * z
    assert m(X[0]) == pytest.approx(
        [(3 + 2 * x + 0.5 * y - 0.3 * z) / D, (-7 + 0.25 * x + 5 * y + 0.7 * z) / D]
    )


def test_evaluation_keeps_leading_dimensions():
    m = ProjectiveMapping.fit(SQUARE, PHOTO)
    grid = np.stack(np.meshgrid(np.arange(4.0), np.arange(3.0)), axis=-1)
    assert m(grid).shape == (3, 4, 2)
    np.testing.assert_allclose(m(grid)[1, 2], m([[2.0, 1.0]])[0])
    assert m(np.array(SQUARE[1])) == pytest.approx(PHOTO[1])


# --------------------------------------------------------------------------------------
# Horizon
# --------------------------------------------------------------------------------------


def test_points_beyond_the_horizon_map_to_nan():
    """The horizon of ``D = 1 + 0.01 x``: x = -100. Beyond it, NaN, not a mirrored point."""
    m = ProjectiveMapping.from_params([1.0, 0.0, 0.0, 1.0, 0.01, 0.0, 0.0, 0.0])
    pts = np.array([[-99.0, 5.0], [-100.0, 5.0], [-101.0, 5.0], [50.0, 5.0]])
    np.testing.assert_array_equal(m.beyond_horizon(pts), [False, True, True, False])
    out = m(pts)
    assert np.all(np.isfinite(out[[0, 3]])) and np.all(np.isnan(out[[1, 2]]))
    assert out[0, 0] == pytest.approx(-99.0 / 0.01)
    # image points whose object point would lie beyond the horizon have no inverse
    mirrored = homography(m.matrix, pts[2:3])  # (-101, 5) through the bare matrix
    assert np.isnan(m.inverse(mirrored)).all()
    np.testing.assert_allclose(m.inverse(out[[0, 3]]), pts[[0, 3]], rtol=1e-12)


def test_front_sign_follows_the_given_matrix():
    H = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.01, 0.0, 1.0]])
    assert ProjectiveMapping.from_matrix(H).front_sign == 1
    flipped = ProjectiveMapping.from_matrix(-H)
    assert flipped.front_sign == -1
    np.testing.assert_array_equal(flipped.matrix, H)
    assert np.isnan(flipped([[0.0, 0.0]])).all()
    np.testing.assert_allclose(flipped([[-200.0, 3.0]]), [[-200.0 / -1.0, 3.0 / -1.0]])


def test_map_whose_origin_is_beyond_the_horizon():
    """UTM coordinates and a tilted photograph: 1 + cᵀx < 0 at the control points."""
    rng = np.random.default_rng(9)
    centre = np.array([5e5, 5e6])
    H = np.array([[8.0, 0.3, 0.0], [0.2, -8.0, 0.0], [1e-8, -3e-7, 1.0]])
    D0 = H[2, :2] @ centre + 1
    H[:2, 2] = 4000 * D0 - H[:2, :2] @ centre
    x = centre + rng.uniform(-500, 500, (20, 2))
    f = homography(H, x)
    m = ProjectiveMapping.fit(x, f)
    assert D0 < 0 and m.front_sign == -1
    assert not m.beyond_horizon(x).any()
    assert np.abs(m(x) - f).max() <= 1e-6
    assert np.abs(m.inverse(f) - x).max() <= 1e-6


def test_control_points_on_both_sides_of_the_horizon():
    """A bow-tie: the image corners in the wrong order fold the mapping."""
    bow_tie = [PHOTO[0], PHOTO[1], PHOTO[3], PHOTO[2]]
    with pytest.raises(HorizonError, match=r"points 0, 1 lie on the other side of the horizon"):
        ProjectiveMapping.fit(SQUARE, bow_tie)
    with pytest.raises(HorizonError, match=r"points SW, SE lie .* from points NE, NW"):
        ProjectiveMapping.fit(SQUARE, bow_tie, names=["SW", "SE", "NE", "NW"])


# --------------------------------------------------------------------------------------
# Degenerate and bad input
# --------------------------------------------------------------------------------------

rng_bad = np.random.default_rng(21)
X3 = rng_bad.uniform(0, 10, (8, 3))
F3 = rng_bad.uniform(0, 1000, (8, 2))


def _plane(z):
    out = X3.copy()
    out[:, 2] = z
    return out


BAD_INPUT = {
    "three points": (SQUARE[:3], PHOTO[:3], {}, DegenerateError, r"at least 4 control points"),
    "five 3D points": (X3[:5], F3[:5], {}, DegenerateError, r"at least 6 control points"),
    "3 of 4 object collinear": (
        [(0, 0), (10, 0), (5, 0), (0, 8)], PHOTO, {}, DegenerateError,
        r"object points 0, 1, 2 are collinear",
    ),
    "3 of 4 image collinear, named": (
        SQUARE, [(100, 900), (1900, 950), (1000, 925), (150, 60)], {"names": "ABCD"},
        DegenerateError, r"image points A, B, C are collinear",
    ),
    "all collinear": (
        [(i, 2 * i) for i in range(6)], [(3 * i + 1, 5 * i + i * i / 2) for i in range(6)], {},
        DegenerateError, r"object points are all collinear",
    ),
    "all image points collinear": (
        [(0, 0), (1, 0), (2, 1), (0, 3), (4, 4), (1, 5)], [(10 * i, 3 + 2 * i) for i in range(6)],
        {}, DegenerateError, r"image points are all collinear",
    ),
    "all but one collinear": (
        [(i, 0) for i in range(5)] + [(2, 5)], [(10 * i, 3 + i * i / 10) for i in range(5)]
        + [(20, 60)], {}, DegenerateError,
        r"object points 0, 1, 2, 3, 4 are collinear and only point 5 lies off their line",
    ),
    "coplanar 3D": (
        _plane(0.0), F3, {}, DegenerateError,
        r"coplanar.*use the 8-parameter mapping \(`rectify warp` with 2D points",
    ),
    "coplanar tilted plane at UTM offset": (
        _plane(0.3 * X3[:, 0] - 0.7 * X3[:, 1] + 2) + [5e5, 5e6, 0], F3, {}, DegenerateError,
        r"all coplanar",
    ),
    "3D all but one coplanar": (
        np.vstack([_plane(0.0)[:7], [[5.0, 5.0, 4.0]]]), F3, {}, DegenerateError,
        r"points 0, 1, 2, 3, 4, 5, 6 are coplanar and only point 7 lies off their plane",
    ),
    "duplicate object point": (
        SQUARE + [(10, 0)], PHOTO + [(5, 5)], {}, InputError,
        r"object points 1, 4 are duplicates",
    ),
    "duplicate with a signed zero": (
        SQUARE + [(-0.0, 0.0)], PHOTO + [(5, 5)], {}, InputError,
        r"object points 0, 4 are duplicates",
    ),
    "duplicate image point": (
        SQUARE + [(3, 3)], PHOTO + [PHOTO[1]], {"names": ["a", "b", "c", "d", "e"]}, InputError,
        r"image points b, e are duplicates",
    ),
    "NaN": (
        SQUARE, [PHOTO[0], (np.nan, 950), *PHOTO[2:]], {"names": "PQRS"}, InputError,
        r"image point Q: coordinates are not finite",
    ),
    "inf": (
        [*SQUARE[:3], (np.inf, 8)], PHOTO, {}, InputError,
        r"object point 3: coordinates are not finite",
    ),
    "image points with 3 columns": (
        SQUARE, [(1, 2, 3)] * 4, {}, InputError,
        r"expected \(N, 2\) image points, got shape \(4, 3\)",
    ),
    "object points with 4 columns": (
        [(1, 2, 3, 4)] * 6, PHOTO * 2, {}, InputError,
        r"expected \(N, 2\) or \(N, 3\) object points, got shape \(6, 4\)",
    ),
    "flat list": ([1, 2, 3, 4], PHOTO, {}, InputError, r"got shape \(4,\)"),
    "text": (SQUARE, [("a", "b")] * 4, {}, InputError, r"image points as numbers"),
    "different numbers of points": (
        SQUARE, PHOTO[:3], {}, InputError, r"got 4 object points but 3 image points",
    ),
    "names": (SQUARE, PHOTO, {"names": ["a"]}, InputError, r"got 1 names for 4 points"),
    "zero weight": (
        SQUARE, PHOTO, {"weights": [1, 1, 0, 1]}, InputError,
        r"weights of point 2 are not positive",
    ),
    "weights shape": (
        SQUARE, PHOTO, {"weights": [1, 1]}, InputError, r"expected \(4,\) or \(4, 2\) weights",
    ),
    "robust method": (
        SQUARE, PHOTO, {"robust": "lmeds"}, InputError, r"robust must be None, 'snooping'",
    ),
    "threshold": (
        SQUARE, PHOTO, {"robust": "ransac", "threshold": 0}, InputError,
        r"threshold: expected a positive number, got 0$",
    ),
}  # fmt: skip


@pytest.mark.parametrize(
    ("object_points", "image_points", "kwargs", "error", "message"),
    BAD_INPUT.values(),
    ids=BAD_INPUT.keys(),
)
def test_bad_input_raises_a_named_error(object_points, image_points, kwargs, error, message):
    with pytest.raises(error, match=message):
        ProjectiveMapping.fit(object_points, image_points, **kwargs)


def test_the_factorisation_catches_what_the_geometry_checks_would():
    """Without the geometric checks (the internal fit), the Cholesky pivot check finds
    collinear and coplanar points singular rather than returning NaN."""
    labels = _Labels(None)
    line = np.array([(i, 2.0 * i) for i in range(6)])
    with pytest.raises(DegenerateError, match=r"singular to working precision \(Cholesky pivot"):
        _fit(line, np.random.default_rng(1).uniform(0, 100, (6, 2)), np.ones((6, 2)), labels, False)
    with pytest.raises(DegenerateError, match=r"singular to working precision \(Cholesky pivot"):
        _fit(_plane(2.0), F3, np.ones((8, 2)), labels, False)


def test_nearly_degenerate_but_valid_quads_still_fit():
    """0.001 px off the line is a valid quad: a finite, non-identity answer, exact to
    rounding; 1e-5 px off (relative 1e-9 of the quad) counts as collinear."""
    exact = exact_params(SQUARE, _near_line_quad(0.001))
    m = ProjectiveMapping.fit(SQUARE, _near_line_quad(0.001))
    assert max_error(m(np.array(SQUARE)), exact_map(exact, SQUARE)) <= 1e-5
    with pytest.raises(DegenerateError, match=r"image points 0, 2, 3 are collinear"):
        ProjectiveMapping.fit(SQUARE, _near_line_quad(1e-5))


def test_inverse_of_the_eleven_parameter_mapping_is_refused():
    P = camera(centre=[10.0, -40.0, 12.0], target=[10.0, 10.0, 8.0])
    X = np.random.default_rng(5).uniform(0, 20, (8, 3))
    m = ProjectiveMapping.fit(X, project(P, X))
    with pytest.raises(DegenerateError, match=r"11-parameter mapping has no inverse"):
        m.inverse([[100.0, 200.0]])


def test_from_matrix():
    m = ProjectiveMapping.fit(SQUARE, PHOTO)
    assert ProjectiveMapping.from_matrix(m.matrix) == m
    np.testing.assert_allclose(ProjectiveMapping.from_matrix(3.0 * m.matrix).matrix, m.matrix)
    assert hash(ProjectiveMapping.from_matrix(m.matrix)) == hash(m)
    with pytest.raises(DegenerateError, match=r"matrix\[2, -1\] is 0"):
        ProjectiveMapping.from_matrix([[1, 0, 0], [0, 1, 0], [1, 0, 0]])
    with pytest.raises(DegenerateError, match=r"singular"):
        ProjectiveMapping.from_matrix([[1, 2, 3], [2, 4, 6], [0, 0, 1]])
    with pytest.raises(DegenerateError, match=r"singular"):
        ProjectiveMapping.from_matrix([[1, 2, 3, 4], [2, 4, 6, 8], [0, 0, 0, 1]])
    with pytest.raises(InputError, match=r"\(3, 3\) or \(3, 4\)"):
        ProjectiveMapping.from_matrix(np.eye(4))
    with pytest.raises(InputError, match=r"8 or 11 parameters"):
        ProjectiveMapping.from_params([1, 2, 3])
    # a badly scaled but regular mapping (pixels to UTM metres) is not singular
    utm = np.array([[0.125, 0.0, 500_000.0], [0.0, -0.125, 5_000_000.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(
        ProjectiveMapping.from_matrix(utm).inverse([[500_000.0, 5_000_000.0]]), [[0, 0]], atol=1e-6
    )


def test_value_object():
    m = ProjectiveMapping.fit(SQUARE, PHOTO)
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.matrix = np.eye(3)
    with pytest.raises(ValueError, match="read-only"):
        m.matrix[0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        m.report.residuals[0, 0] = 1.0
    with pytest.raises(InputError, match=r"matrix\[2, -1\] must be 1"):
        ProjectiveMapping(np.eye(3) * 2)
    assert "8 parameters" in repr(m)
    bare = ProjectiveMapping.from_matrix(m.matrix)
    assert bare.report is None
    with pytest.raises(AttributeError, match="not fitted"):
        _ = bare.rms


def test_equal_mappings_hash_equal_also_with_negative_zero():
    plus = ProjectiveMapping(np.array([[2.0, 0.0, 5.0], [0.0, 3.0, 7.0], [0.0, 0.0, 1.0]]))
    minus = ProjectiveMapping(np.array([[2.0, -0.0, 5.0], [-0.0, 3.0, 7.0], [-0.0, 0.0, 1.0]]))
    assert plus == minus
    assert hash(plus) == hash(minus)
    assert len({plus, minus}) == 1
    assert {plus: "a", minus: "b"} == {plus: "b"}


# --------------------------------------------------------------------------------------
# The normal equations' Cholesky solve
# --------------------------------------------------------------------------------------


def test_cholesky_factorises_and_solves():
    rng = np.random.default_rng(8)
    for n in (8, 11):
        B = rng.normal(size=(3 * n, n)) * np.logspace(0, 4, n)  # badly scaled columns
        A = B.T @ B
        chol = _Cholesky(A)
        S = np.diag(1 / chol.scale)
        np.testing.assert_allclose(S @ chol.L @ chol.L.T @ S, A, rtol=1e-12)
        np.testing.assert_allclose(chol.L, np.tril(chol.L))
        b = rng.normal(size=n)
        np.testing.assert_allclose(A @ chol.solve(b), b, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(chol.inverse() @ A, np.eye(n), atol=1e-9)
        assert chol.condition() == pytest.approx(np.linalg.cond(_equilibrate(A), 1), rel=1e-6)


def _equilibrate(A):
    d = 1 / np.sqrt(np.diag(A))
    return A * d[:, None] * d[None, :]


def test_cholesky_pivot_check_detects_a_singular_matrix():
    rng = np.random.default_rng(9)
    B = rng.normal(size=(20, 8))
    B[:, 5] = B[:, 1] - 2 * B[:, 3]  # rank 7
    with pytest.raises(_SingularError) as info:
        _Cholesky(B.T @ B)
    assert info.value.index == 5


# --------------------------------------------------------------------------------------
# Adjustment report
# --------------------------------------------------------------------------------------


def _noisy_scene(n: int, sigma: float, seed: int):
    rng = np.random.default_rng(seed)
    H = np.array([[150.0, 12.0, 400.0], [-8.0, -140.0, 2600.0], [0.004, -0.002, 1.0]])
    x = rng.uniform(0, 15, (n, 2))
    return x, homography(H, x) + rng.normal(0, sigma, (n, 2)), H


def test_report_statistics_follow_their_formulas():
    """Residuals observed − fitted; RMS; r = 2N − u; σ0² = vᵀWv / r; covariance, redundancy
    numbers and (externally) studentized residuals from the geometric model, without each
    point in turn, recomputed here in the paper's own parameters from the equations."""
    x, f, _ = _noisy_scene(15, 0.4, seed=1)
    w = np.random.default_rng(2).uniform(0.5, 2.0, 15)
    m = ProjectiveMapping.fit(x, f, weights=w, refine=True)
    rep = m.report
    v = f - m(x)
    np.testing.assert_allclose(rep.residuals, v, atol=1e-12)
    assert m.residuals is rep.residuals
    assert m.rms == pytest.approx(np.sqrt((v**2).sum(axis=1).mean()))
    assert m.redundancy == 2 * 15 - 8
    W = np.repeat(w, 2)
    sigma0 = np.sqrt(W @ v.reshape(-1) ** 2 / 22)
    assert m.sigma0 == pytest.approx(sigma0, rel=1e-12)

    # J = ∂(f, h)/∂p in the paper's parameters: [xᵀ, 0, −f xᵀ, 1, 0] / D and so on
    fit = m(x)
    D = x @ m.matrix[2, :2] + 1
    J = np.zeros((30, 8))
    J[0::2, 0:2], J[1::2, 2:4] = x, x
    J[0::2, 4:6], J[1::2, 4:6] = -fit[:, :1] * x, -fit[:, 1:] * x
    J[0::2, 6], J[1::2, 7] = 1, 1
    J /= np.repeat(D, 2)[:, None]
    Ninv = np.linalg.inv(J.T @ (W[:, None] * J))
    np.testing.assert_allclose(rep.covariance, sigma0**2 * Ninv, rtol=1e-6, atol=1e-18)
    Q = np.diag(1 / W) - J @ Ninv @ J.T
    Qvv = np.diag(Q)
    np.testing.assert_allclose(rep.redundancy_numbers.reshape(-1), Qvv * W, rtol=1e-6)
    vv = v.reshape(-1)
    # without point i, both coordinates: Ω − v_iᵀ Q_ii⁻¹ v_i over r − 2
    share = [v[i] @ np.linalg.solve(Q[2 * i:2 * i + 2, 2 * i:2 * i + 2], v[i]) for i in range(15)]
    sigma_without = np.repeat(np.sqrt((W @ vv**2 - np.array(share)) / 20), 2)
    np.testing.assert_allclose(
        rep.standardized.reshape(-1), vv / (sigma_without * np.sqrt(Qvv)), rtol=1e-6
    )
    assert rep.critical == pytest.approx(stats_t_critical(20), rel=1e-9)
    assert rep.redundancy_numbers.sum() == pytest.approx(22)


def test_weights_scale_sigma0_but_not_the_fit():
    x, f, _ = _noisy_scene(10, 0.4, seed=3)
    m1 = ProjectiveMapping.fit(x, f)
    m4 = ProjectiveMapping.fit(x, f, weights=np.full(10, 4.0))
    np.testing.assert_allclose(m4.matrix, m1.matrix, rtol=1e-12)
    assert m4.sigma0 == pytest.approx(2 * m1.sigma0, rel=1e-12)
    per_coordinate = ProjectiveMapping.fit(x, f, weights=np.full((10, 2), 4.0))
    np.testing.assert_allclose(per_coordinate.matrix, m4.matrix, rtol=1e-12)


def test_a_down_weighted_blunder_pulls_less():
    x, f, H = _noisy_scene(10, 0.1, seed=4)
    f[3] += [20.0, -10.0]
    even = ProjectiveMapping.fit(x, f)
    light = ProjectiveMapping.fit(x, f, weights=[1, 1, 1, 1e-4, 1, 1, 1, 1, 1, 1])
    truth = homography(H, x)
    others = np.arange(10) != 3
    assert np.abs(light(x) - truth)[others].max() < 0.1 * np.abs(even(x) - truth)[others].max()


def test_the_worst_point_is_flagged_by_data_snooping():
    x, f, _ = _noisy_scene(15, 0.3, seed=5)
    clean = ProjectiveMapping.fit(x, f).report
    assert clean.worst is not None and not clean.worst_exceeds
    f[7] += [3.0, -2.0]
    rep = ProjectiveMapping.fit(x, f, names=[f"P{i}" for i in range(15)]).report
    assert rep.worst == 7 and rep.worst_exceeds
    assert np.abs(rep.standardized[7]).max() > BAARDA_CRITICAL
    data = rep.to_dict()
    assert data["worst"]["name"] == "P7" and data["worst"]["exceeds"] is True


def test_leave_one_out_predicts_each_point_from_the_others():
    """Exact points but one shifted by (3, −4): the others predict its true position."""
    truth = ProjectiveMapping.from_params([150, 12, -8, -140, 0.004, -0.002, 400, 2600])
    x = np.array([(0, 0), (15, 0), (15, 12), (0, 12), (7, 5), (3, 9)], dtype=float)
    f = truth(x)
    f[4] += [3.0, -4.0]
    rep = ProjectiveMapping.fit(x, f).report
    np.testing.assert_allclose(rep.leave_one_out[4], [3.0, -4.0], atol=1e-8)
    for i in (0, 5):
        keep = np.arange(6) != i
        other = ProjectiveMapping.fit(x[keep], f[keep])
        np.testing.assert_allclose(rep.leave_one_out[i], f[i] - other(x[i]), atol=1e-9)
    assert np.abs(rep.leave_one_out).max() > np.abs(rep.residuals).max()


def test_report_of_an_exact_fit_and_its_json():
    m = ProjectiveMapping.fit(SQUARE, PHOTO, names=["SW", "SE", "NE", "NW"])
    rep = m.report
    assert isinstance(rep, AdjustmentReport)
    assert m.redundancy == 0 and m.sigma0 is None and rep.covariance is None
    assert rep.standardized is None and rep.worst is None and not rep.worst_exceeds
    assert np.isnan(rep.leave_one_out).all() and rep.leave_one_out_rms is None
    assert m.rms < 1e-9
    data = json.loads(json.dumps(m.to_dict(), allow_nan=False))
    assert data["params"] == pytest.approx(m.params.tolist())
    assert data["report"]["points"][2]["name"] == "NE"
    assert data["report"]["points"][2]["leave_one_out"] == [None, None]
    assert data["report"]["sigma0"] is None and data["report"]["rejected"] == []


def test_report_json_with_redundancy():
    x, f, _ = _noisy_scene(8, 0.5, seed=6)
    data = ProjectiveMapping.fit(x, f).report.to_dict()
    text = json.dumps(data, allow_nan=False)
    assert json.loads(text)["redundancy"] == 8
    assert len(data["covariance"]) == 8 and len(data["points"]) == 8
    assert data["leave_one_out_rms"] > data["rms"]
    assert all(p["rejected"] is False for p in data["points"])


# --------------------------------------------------------------------------------------
# Robust fitting
# --------------------------------------------------------------------------------------


def test_data_snooping_rejects_the_blunders():
    x, f, H = _noisy_scene(30, 0.3, seed=8)
    assert ProjectiveMapping.fit(x, f, robust="snooping").report.rejected == ()
    f[[4, 19]] += [[8.0, 5.0], [-6.0, 9.0]]
    names = [f"P{i}" for i in range(30)]
    m = ProjectiveMapping.fit(x, f, robust="snooping", names=names)
    assert m.report.rejected == (4, 19)
    assert m.report.to_dict()["rejected"] == ["P4", "P19"]
    assert not m.report.worst_exceeds
    assert m.redundancy == 2 * 28 - 8
    np.testing.assert_allclose(m.residuals[[4, 19]], [[8.0, 5.0], [-6.0, 9.0]], atol=1.5)
    assert np.abs(m(x) - homography(H, x)).max() < 1.0


def test_ransac_rejects_a_quarter_of_gross_blunders():
    x, f, H = _noisy_scene(80, 0.3, seed=8)
    rng = np.random.default_rng(10)
    bad = np.sort(rng.choice(80, 20, replace=False))
    f[bad] += rng.uniform(20, 200, (20, 2)) * rng.choice([-1, 1], (20, 2))
    m = ProjectiveMapping.fit(x, f, robust="ransac", threshold=2.0, refine=True)
    assert m.report.rejected == tuple(bad)
    assert m.report.robust == "ransac"
    assert m.sigma0 == pytest.approx(0.3, rel=0.25)
    assert np.abs(m(x) - homography(H, x)).max() < 1.0
    again = ProjectiveMapping.fit(x, f, robust="ransac", threshold=2.0, refine=True)
    assert again == m  # seeded


def test_ransac_without_consensus():
    rng = np.random.default_rng(11)
    with pytest.raises(DegenerateError, match=r"RANSAC found no consensus"):
        ProjectiveMapping.fit(
            rng.uniform(0, 10, (12, 2)),
            rng.uniform(0, 1000, (12, 2)),
            robust="ransac",
            threshold=1e-3,
        )


# --------------------------------------------------------------------------------------
# Import cost
# --------------------------------------------------------------------------------------


def test_import_does_not_load_scipy_or_scikit_image():
    code = (
        "import sys, rectify.projective; "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('scipy', 'skimage')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_non_finite_matrix_element_is_named():
    H = np.eye(3)
    H[1, 2] = np.nan
    with pytest.raises(InputError, match=r"element \[1, 2\] is nan"):
        ProjectiveMapping.from_matrix(H)
    with pytest.raises(InputError, match=r"element \[1, 2\] is nan"):
        ProjectiveMapping(H)


# --------------------------------------------------------------------------------------
# Blunder detection with few points: the sample façade's eight control points (r = 8)
# --------------------------------------------------------------------------------------


def _facade_points():
    from pathlib import Path

    from rectify import points as points_io

    pts = points_io.read(Path(__file__).parents[1] / "samples" / "facade.csv")
    assert pts.enabled.all()
    return np.array(pts.object), np.array(pts.image), list(pts.names)


def stats_t_critical(df: int) -> float:
    from scipy import stats

    return float(stats.t.ppf(1 - SNOOPING_ALPHA / 2, df))


def test_critical_value_is_students_t():
    for df in [*range(1, 60), 100, 397]:
        assert _critical(df) == pytest.approx(stats_t_critical(df), rel=1e-10), df
    assert _critical(0) == BAARDA_CRITICAL
    assert abs(_critical(100000) - BAARDA_CRITICAL) < 0.001


@pytest.mark.parametrize("refine", [False, True])
def test_a_single_blunder_is_flagged_and_rejected_first(refine):
    """Each of the eight points in turn moved 5 px (along col, then row): without
    refinement too, its standardized residual is finite and the largest, exceeds the
    critical value, and snooping rejects it first; the clean set (noise σ = 0.3 px, G1-BL
    off by 2.4 σ) rejects none, as it did against Baarda's 3.29 (G1-BL: 4.75)."""
    x, f0, names = _facade_points()
    clean = ProjectiveMapping.fit(x, f0, names=names, refine=refine, robust="snooping")
    assert clean.report.rejected == () and not clean.report.worst_exceeds
    for k in range(len(names)):
        for shift in ([5.0, 0.0], [0.0, 5.0]):
            f = f0.copy()
            f[k] += shift
            rep = ProjectiveMapping.fit(x, f, names=names, refine=refine).report
            assert np.all(np.isfinite(rep.standardized)), (names[k], shift)
            assert rep.worst == k and rep.worst_exceeds, (names[k], shift)
            snooped = ProjectiveMapping.fit(x, f, names=names, refine=refine,
                                            robust="snooping").report
            assert k in snooped.rejected, (names[k], shift, snooped.rejected)  # worst first


@pytest.mark.parametrize("refine", [False, True])
def test_snooping_finds_single_blunders_and_keeps_the_good_points(refine):
    """Twelve points spread over the object (a jittered 4 x 3 grid), noise σ = 0.3 px, 20
    seeds: one point in turn off by 4 px (13 σ) in a random direction. Testing each point
    without both of its coordinates against Student's t misses 2 of the 240 blunders and
    rejects 9 good points besides (the earlier test, one coordinate left out against
    Baarda's 3.29, missed 4 and rejected 62; one coordinate left out against t missed 32);
    of the 20 clean sets, one loses a point (6 did)."""
    H = np.array([[150.0, 12.0, 400.0], [-8.0, -140.0, 2600.0], [0.004, -0.002, 1.0]])
    grid = np.array([(i, j) for i in (0.0, 5.0, 10.0, 15.0) for j in (0.0, 6.0, 12.0)])
    missed = wrong = clean = 0
    for seed in range(20):
        rng = np.random.default_rng(200 + seed)
        x = grid + rng.uniform(-1, 1, grid.shape)
        f0 = homography(H, x) + rng.normal(0, 0.3, x.shape)
        angles = rng.uniform(0, 2 * np.pi, len(x))
        clean += len(ProjectiveMapping.fit(x, f0, refine=refine, robust="snooping")
                     .report.rejected)
        for k in range(len(x)):
            f = f0.copy()
            f[k] += 4.0 * np.array([np.cos(angles[k]), np.sin(angles[k])])
            rejected = ProjectiveMapping.fit(x, f, refine=refine, robust="snooping").report.rejected
            missed += k not in rejected
            wrong += len(set(rejected) - {k})
    assert missed <= 5 and wrong <= 18 and clean <= 2, (missed, wrong, clean)


def test_statistics_of_the_linear_fit_are_those_of_the_geometric_adjustment():
    """Unrefined, σ0 and the standardized residuals are those of the least-squares fit
    (reached by refinement) to first order, while the residuals stay the mapping's own."""
    x, f, names = _facade_points()
    f = f.copy()
    f[2] += [0.0, 6.0]
    linear = ProjectiveMapping.fit(x, f, names=names)
    refined = ProjectiveMapping.fit(x, f, names=names, refine=True)
    np.testing.assert_allclose(linear.report.residuals, f - linear(x), atol=1e-9)
    assert linear.sigma0 == pytest.approx(refined.sigma0, rel=1e-3)
    np.testing.assert_allclose(linear.report.standardized, refined.report.standardized,
                               rtol=0.02, atol=0.02)


# --------------------------------------------------------------------------------------
# Leave-one-out residuals in closed form, against refitting without each point
# --------------------------------------------------------------------------------------


def _refit_leave_one_out(x, f, weights, refine):
    """The reference: each point's observed minus its prediction by the mapping fitted
    to the others, refitted point by point (as the report once computed them)."""
    n = len(x)
    w = _weights(weights, n, _Labels(None))
    loo = np.full((n, 2), np.nan)
    for i in range(n):
        keep = np.arange(n) != i
        try:
            other = _fit(x[keep], f[keep], w[keep], _Labels(None), refine)
        except RectifyError:
            continue
        loo[i] = f[i] - _evaluate(other.matrix, other.front_sign, x[i])
    return loo


def _random_scene(seed: int, n: int, dim: int, weighting: str | None):
    """Seeded control points with 0.5 px noise: a tilted plane (2D) or a camera looking at
    a box (3D), and weights per point, per coordinate or none."""
    rng = np.random.default_rng(seed)
    if dim == 2:
        H = np.array([[150.0, 12.0, 400.0], [-8.0, -140.0, 2600.0], [0.004, -0.002, 1.0]])
        x = rng.uniform(0, 15, (n, 2))
        f = homography(H, x)
    else:
        P = camera(centre=[10.0, -40.0, 12.0], target=[10.0, 10.0, 8.0])
        x = rng.uniform(0, 20, (n, 3))
        f = project(P, x)
    f = f + rng.normal(0, 0.5, f.shape)
    weights = {None: None, "point": rng.uniform(0.3, 3.0, n),
               "coordinate": rng.uniform(0.3, 3.0, (n, 2))}[weighting]
    return x, f, weights


@pytest.mark.parametrize("weighting", [None, "point", "coordinate"])
@pytest.mark.parametrize("dim, n", [(2, 5), (2, 9), (2, 40), (3, 7), (3, 12), (3, 40)])
def test_leave_one_out_of_the_linear_fit_is_the_refit_without_each_point(dim, n, weighting):
    """Unrefined: the closed form (rank-two downdate, and the shift of the normalising
    centroid) is the linear solution of the other points, to 1e-9 of the largest
    leave-one-out residual, for 5 seeds each."""
    for seed in range(5):
        x, f, weights = _random_scene(100 * seed + n, n, dim, weighting)
        rep = ProjectiveMapping.fit(x, f, weights=weights).report
        ref = _refit_leave_one_out(x, f, weights, refine=False)
        assert np.isfinite(ref).all()
        np.testing.assert_allclose(rep.leave_one_out, ref, rtol=0,
                                   atol=1e-9 * np.abs(ref).max())


@pytest.mark.parametrize("weighting", [None, "coordinate"])
@pytest.mark.parametrize("dim, tol", [(2, 1e-3), (3, 3e-3)])
def test_leave_one_out_of_the_refined_fit_is_the_linearized_refit(dim, tol, weighting):
    """Refined: ``(I − H_ii)⁻¹ v_i`` is the refit of the geometric model linearized at the
    fit; with 30 points and 0.5 px noise it is within ``tol`` (1e-3 in 2D, 3e-3 in 3D) of
    the largest leave-one-out residual from an actual Levenberg–Marquardt refit (the
    discrepancy, second order in the step, measured up to 4e-4 and 1.2e-3)."""
    for seed in range(5):
        x, f, weights = _random_scene(7 + seed, 30, dim, weighting)
        rep = ProjectiveMapping.fit(x, f, weights=weights, refine=True).report
        ref = _refit_leave_one_out(x, f, weights, refine=True)
        np.testing.assert_allclose(rep.leave_one_out, ref, rtol=0,
                                   atol=tol * np.abs(ref).max())


@pytest.mark.parametrize("refine", [False, True])
def test_leave_one_out_is_nan_where_the_others_do_not_determine_the_mapping(refine):
    """Five points of which three are collinear: without either of the other two, four
    points with three on a line are left, and the refit fails; the others are finite."""
    x = np.array([(0, 0), (5, 0), (10, 0), (10, 8), (0, 8)], dtype=float)
    rng = np.random.default_rng(3)
    f = homography(np.array([[150.0, 12.0, 400.0], [-8.0, -140.0, 2600.0],
                             [0.004, -0.002, 1.0]]), x) + rng.normal(0, 0.5, (5, 2))
    rep = ProjectiveMapping.fit(x, f, refine=refine).report
    ref = _refit_leave_one_out(x, f, None, refine)
    np.testing.assert_array_equal(np.isnan(rep.leave_one_out).any(axis=1),
                                  np.isnan(ref).any(axis=1))
    assert np.isnan(rep.leave_one_out[[3, 4]]).all()
    assert np.isfinite(rep.leave_one_out[:3]).all()
    if not refine:
        np.testing.assert_allclose(rep.leave_one_out[:3], ref[:3], rtol=0, atol=1e-9)


def test_the_report_refits_nothing(monkeypatch):
    """The report and each round of data snooping come from the one fit: ``_fit`` runs
    once per fitted set (the first, and one more per rejected blunder), never per point."""
    import rectify.projective as projective

    calls = []
    real_fit = projective._fit

    def counting(x, *args):
        calls.append(len(x))
        return real_fit(x, *args)

    monkeypatch.setattr(projective, "_fit", counting)
    x, f, _ = _random_scene(1, 60, 2, None)
    rep = ProjectiveMapping.fit(x, f).report
    assert calls == [60] and np.isfinite(rep.leave_one_out).all()
    calls.clear()
    f[[5, 17, 33]] += [[9.0, -7.0], [-8.0, 6.0], [7.0, 9.0]]
    rep = ProjectiveMapping.fit(x, f, robust="snooping").report
    assert rep.rejected == (5, 17, 33)
    assert calls == [60, 59, 58, 57]


# --------------------------------------------------------------------------------------
# The range of coordinates float64 can fit
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("scale", [1e-150, 1e-10, 1e10, 1e150])
def test_fit_does_not_depend_on_the_units(scale):
    """Object or image points scaled by up to 1e±150: the same mapping, σ0, standardized
    and leave-one-out residuals (Hartley's normalisation takes out the units)."""
    x, f, _ = _noisy_scene(12, 0.4, seed=1)
    base = ProjectiveMapping.fit(x, f)
    for obj, img, k in ((x * scale, f, 1.0), (x, f * scale, scale)):
        m = ProjectiveMapping.fit(obj, img)
        np.testing.assert_allclose(m(obj), k * base(x), rtol=1e-9)
        assert m.sigma0 == pytest.approx(k * base.sigma0, rel=1e-9)
        assert m.rms == pytest.approx(k * base.rms, rel=1e-9)
        np.testing.assert_allclose(m.report.standardized, base.report.standardized, rtol=1e-7)
        np.testing.assert_allclose(m.report.leave_one_out, k * base.report.leave_one_out,
                                   rtol=1e-7)


@pytest.mark.parametrize("what, scale, message", [
    ("object", 1e-300, r"^object points span 1\.43e-299 units: too small to fit \(below "
     r"2\.98e-154 the squares of their differences underflow float64\): express them in "
     r"smaller units$"),
    ("object", 1e200, r"^object coordinates of magnitude 1\.47e\+201 overflow float64 in the "
     r"fit \(above 3\.35e\+153 the squares of their differences exceed its range\): "
     r"express them in larger units$"),
    ("image", 1e-300, r"^image points span 1\.92e-297 units: too small to fit"),
    ("image", 1e200, r"^image coordinates of magnitude 2\.4e\+203 overflow float64"),
])
def test_coordinates_beyond_float64_are_refused_with_the_reason(what, scale, message):
    x, f, _ = _noisy_scene(12, 0.4, seed=1)
    obj, img = (x * scale, f) if what == "object" else (x, f * scale)
    with pytest.raises(InputError, match=message):
        ProjectiveMapping.fit(obj, img)


@pytest.mark.parametrize("column, scale, message", [
    ("object", 1e-300, "error: object points span 1.43e-299 units: too small to fit"),
    ("object", 1e200, "error: object coordinates of magnitude 1.47e+201 overflow float64"),
    ("image", 1e-300, "error: image points span 1.92e-297 units: too small to fit"),
])
def test_solve_refuses_coordinates_beyond_float64_in_one_line(tmp_path, column, scale,
                                                               message):
    from conftest import invoke, write_csv
    from typer.testing import CliRunner

    x, f, _ = _noisy_scene(12, 0.4, seed=1)
    obj, img = (x * scale, f) if column == "object" else (x, f * scale)
    pts = write_csv(tmp_path / "p.csv", obj, img)
    r = invoke(CliRunner(), "solve", pts)
    assert r.exit_code == 1, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(message), r.stderr
    assert "Traceback" not in r.stdout + r.stderr


def test_a_report_from_the_jacobian_is_the_refined_fits_own():
    # the report of any adjustment ended at its minimum: given the Jacobian of the
    # 8-parameter model there, it is the one ProjectiveMapping.fit(refine=True) makes
    from rectify.projective import _model_jacobian, report_from_jacobian

    rng = np.random.default_rng(7)
    obj = rng.uniform(0, 10, size=(12, 2))
    true = ProjectiveMapping.from_matrix([[90, -6, 150], [5, -70, 690], [0.01, -0.02, 1]])
    img = true(obj) + rng.normal(0, 0.5, size=(12, 2))
    m = ProjectiveMapping.fit(obj, img, refine=True)
    fitted, _, J = _model_jacobian(m.params, obj)
    rep = report_from_jacobian(obj, img, fitted.reshape(-1, 2), J.reshape(12, 2, 8))
    own = m.report
    assert rep.redundancy == own.redundancy == 16
    assert rep.sigma0 == pytest.approx(own.sigma0, rel=1e-6)
    np.testing.assert_allclose(rep.covariance, own.covariance, rtol=1e-5, atol=1e-12)
    np.testing.assert_allclose(rep.standardized, own.standardized, rtol=1e-5)
    np.testing.assert_allclose(rep.leave_one_out, own.leave_one_out, rtol=1e-5)
    assert rep.worst == own.worst


def test_a_report_from_a_singular_jacobian_is_refused():
    from rectify.projective import report_from_jacobian

    J = np.zeros((5, 2, 3))
    J[:, :, 0] = 1.0
    with pytest.raises(DegenerateError, match="singular .* its 3 parameters"):
        report_from_jacobian(np.zeros((5, 2)), np.zeros((5, 2)), np.zeros((5, 2)), J)
