"""Tests of rectify.camera: look-at camera, projections, tilted viewplane, pixel frame.

Independent references: OpenCV's ``projectPoints`` for the pinhole, SciPy's ``Rotation``
for the camera and tilted-plane rotations (passive ``R21`` is the transpose of SciPy's
intrinsic active rotation: ``C41 = Rotation.from_euler("ZXY", (γ, α, β)).as_matrix().T``),
and a ray-plane intersection written out here for the tilted viewplane.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from rectify import camera
from rectify.camera import Camera, PixelFrame, TiltedViewplane, implicit_matrix, unroll_matrix
from rectify.errors import DegenerateError, InputError

SETTINGS = settings(derandomize=True, max_examples=200, deadline=None)


def c41_scipy(alpha, beta, gamma):
    """C41 from SciPy: intrinsic Z(γ), X(α), Y(β), active, transposed to passive."""
    return Rotation.from_euler("ZXY", (gamma, alpha, beta)).as_matrix().T


def homogeneous(H, xy):
    """Apply a 3x3 homography to (N, 2) points."""
    p = np.column_stack([xy, np.ones(len(xy))]) @ H.T
    return p[:, :2] / p[:, 2:]


def random_cameras(rng, n):
    """Look-at cameras with positions and viewpoints spread over all directions."""
    cams = []
    for _ in range(n):
        position = rng.uniform(-50, 50, 3)
        viewpoint = position + rng.normal(size=3) * rng.uniform(1, 30)
        cams.append(Camera.look_at(position, viewpoint, roll=rng.uniform(-0.5, 0.5)))
    return cams


# --------------------------------------------------------------------------- look-at


@pytest.mark.parametrize(
    ("viewpoint", "alpha", "gamma"),
    [
        ((0.0, 10.0, 0.0), 0.0, 0.0),  # north
        ((-10.0, 0.0, 0.0), 0.0, math.pi / 2),  # west: counter-clockwise from north
        ((0.0, -10.0, 0.0), 0.0, math.pi),  # south
        ((10.0, 0.0, 0.0), 0.0, -math.pi / 2),  # east
        ((0.0, 10.0, 10.0), math.pi / 4, 0.0),  # up 45°
        ((-10.0, 0.0, -10.0 / math.sqrt(3.0)), -math.pi / 6, math.pi / 2),  # down 30°, west
    ],
)
def test_look_at_angles_of_known_directions(viewpoint, alpha, gamma):
    cam = Camera.look_at((0.0, 0.0, 0.0), viewpoint)
    assert cam.alpha == pytest.approx(alpha, abs=1e-12)
    assert cam.gamma == pytest.approx(gamma, abs=1e-12)
    assert cam.beta == 0.0
    assert cam.d == pytest.approx(np.linalg.norm(viewpoint), rel=1e-12)


def test_look_at_optical_axis_points_at_viewpoint():
    """Row 2 of C41 (the v axis in object coordinates) is the unit vector to the viewpoint:
    the literal atan2 reading of the paper's tan formulas has the right signs."""
    rng = np.random.default_rng(1)
    for _ in range(200):
        position = rng.uniform(-100, 100, 3)
        viewpoint = rng.uniform(-100, 100, 3)
        cam = Camera.look_at(position, viewpoint, roll=rng.uniform(-np.pi, np.pi))
        d = np.linalg.norm(viewpoint - position)
        np.testing.assert_allclose(cam.matrix[1], (viewpoint - position) / d, atol=1e-12)
        np.testing.assert_allclose(cam.viewpoint, viewpoint, atol=1e-9)
        assert cam.d == pytest.approx(d, rel=1e-12)
        assert -np.pi / 2 <= cam.alpha <= np.pi / 2


def test_look_at_matrix_matches_scipy():
    rng = np.random.default_rng(2)
    for cam in random_cameras(rng, 50):
        np.testing.assert_allclose(
            cam.matrix, c41_scipy(cam.alpha, cam.beta, cam.gamma), atol=1e-12
        )


def test_viewpoint_maps_to_origin_with_scale_one():
    """Points of the viewplane through the viewpoint, orthogonal to the viewline, project
    with scale one: the displacement s·u_axis + q·w_axis lands at (s, q)."""
    rng = np.random.default_rng(3)
    for cam in random_cameras(rng, 50):
        vp = cam.viewpoint
        np.testing.assert_allclose(cam.project(vp), (0.0, 0.0), atol=1e-9)
        sq = rng.uniform(-1, 1, (20, 2)) * cam.d
        pts = vp + sq[:, :1] * cam.matrix[0] + sq[:, 1:] * cam.matrix[2]
        np.testing.assert_allclose(cam.project(pts), sq, atol=1e-9 * cam.d)
        # small displacements: the Jacobian at the viewpoint is the identity
        small = sq * 1e-6
        pts = vp + small[:, :1] * cam.matrix[0] + small[:, 1:] * cam.matrix[2]
        np.testing.assert_allclose(cam.project(pts), small, atol=1e-12 * cam.d)


@pytest.mark.parametrize("gamma_deg", [0.0, 35.0, 90.0, 160.0, -120.0, -45.0])
@pytest.mark.parametrize("alpha_deg", [0.0, 30.0, -50.0])
def test_right_is_positive_r_and_up_is_positive_t(gamma_deg, alpha_deg):
    """Asymmetric: a point to the camera's right has r > 0, a point above has t > 0."""
    gamma, alpha = math.radians(gamma_deg), math.radians(alpha_deg)
    forward = np.array(
        [-math.cos(alpha) * math.sin(gamma), math.cos(alpha) * math.cos(gamma), math.sin(alpha)]
    )
    position = np.array([3.0, -7.0, 2.0])
    viewpoint = position + 20.0 * forward
    cam = Camera.look_at(position, viewpoint)
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    r, t = cam.project(viewpoint + 2.0 * right)
    assert r == pytest.approx(2.0)
    assert abs(t) < 1e-12
    r, t = cam.project(viewpoint + (0.0, 0.0, 1.0))
    assert t > 0.5
    assert abs(r) < 1e-12


def test_right_and_up_for_named_directions():
    cam = Camera.look_at((0.0, 0.0, 0.0), (0.0, 10.0, 0.0))  # looking north
    assert cam.project((1.0, 10.0, 0.0))[0] > 0  # east is to the right
    assert cam.project((0.0, 10.0, 1.0))[1] > 0
    cam = Camera.look_at((0.0, 0.0, 0.0), (-10.0, 0.0, 0.0))  # looking west
    assert cam.project((-10.0, 1.0, 0.0))[0] > 0  # north is to the right


def test_look_at_straight_down_and_up():
    down = Camera.look_at((5.0, 5.0, 10.0), (5.0, 5.0, 0.0))
    assert down.alpha == pytest.approx(-np.pi / 2)
    assert down.gamma == 0.0
    np.testing.assert_allclose(
        down.project([(6.0, 5.0, 0.0), (5.0, 6.0, 0.0)]), [(1.0, 0.0), (0.0, 1.0)], atol=1e-12
    )  # east right, north up
    up = Camera.look_at((0.0, 0.0, 0.0), (0.0, 0.0, 4.0))
    assert up.alpha == pytest.approx(np.pi / 2)
    np.testing.assert_allclose(up.matrix[1], (0.0, 0.0, 1.0), atol=1e-15)


def test_positive_roll_turns_the_scene_counter_clockwise():
    beta = 0.3
    cam = Camera.look_at((0.0, 0.0, 0.0), (0.0, 10.0, 0.0), roll=beta)
    r, t = cam.project((2.0, 10.0, 0.0))  # to the right, at the height of the camera
    assert r == pytest.approx(2.0 * math.cos(beta))
    assert t == pytest.approx(2.0 * math.sin(beta))
    assert t > 0


def test_unroll_matrix_removes_the_roll():
    rng = np.random.default_rng(4)
    for cam in random_cameras(rng, 20):
        flat = Camera(cam.position, cam.alpha, 0.0, cam.gamma, cam.d)
        pts = cam.viewpoint + rng.normal(size=(30, 3)) * cam.d * 0.3
        ok = ~np.isnan(cam.project(pts)[:, 0])
        rt0 = homogeneous(unroll_matrix(cam.beta), cam.project(pts[ok]))
        np.testing.assert_allclose(rt0, flat.project(pts[ok]), atol=1e-9 * cam.d)


def test_look_at_coincident_points_is_degenerate():
    with pytest.raises(DegenerateError, match="coincide"):
        Camera.look_at((1.0, 2.0, 3.0), (1.0, 2.0, 3.0))


# --------------------------------------------------------------------------- projection


def test_project_matches_opencv_pinhole():
    """P = K [R | t] with R from SciPy and OpenCV's axes (x right, y down, z forward) =
    (u, -w, v), then pixels through the PixelFrame."""
    rng = np.random.default_rng(5)
    to_cv = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    for _ in range(20):
        alpha, beta, gamma = rng.uniform(-1.2, 1.2), rng.uniform(-0.5, 0.5), rng.uniform(-3, 3)
        frame = PixelFrame(640, 480, rng.uniform(300, 2000), rng.uniform((200, 150), (440, 330)))
        a = rng.uniform(-10, 10, 3)
        cam = Camera(a, alpha, beta, gamma, frame.focal_px)
        R = to_cv @ c41_scipy(alpha, beta, gamma)
        pts = a + R.T @ np.array([0.0, 0.0, 1.0]) * 20 + rng.normal(size=(50, 3)) * 5
        K = np.array(
            [
                [frame.focal_px, 0, frame.principal_point[0]],
                [0, frame.focal_px, frame.principal_point[1]],
                [0, 0, 1],
            ]
        )
        rvec, _ = cv2.Rodrigues(R)
        expected, _ = cv2.projectPoints(pts, rvec, -R @ a, K, None)
        got = frame.to_pixels(cam.project(pts))
        np.testing.assert_allclose(got, expected[:, 0, :], atol=1e-7)


def test_points_behind_the_camera_are_nan():
    cam = Camera.look_at((0.0, 0.0, 0.0), (0.0, 10.0, 0.0))
    pts = np.array([[1.0, 5.0, 1.0], [1.0, 0.0, 1.0], [1.0, -5.0, 1.0], [0.0, 1e-9, 0.0]])
    rt = cam.project(pts)
    assert np.isnan(rt[1:3]).all()
    assert np.isfinite(rt[[0, 3]]).all()
    np.testing.assert_allclose(rt[0], (2.0, 2.0))
    assert np.isfinite(cam.project(pts, parallel=True)).all()


def test_parallel_projection():
    rng = np.random.default_rng(6)
    for cam in random_cameras(rng, 10):
        pts = cam.viewpoint + rng.normal(size=(20, 3)) * 5
        u = cam.to_camera(pts)
        np.testing.assert_allclose(cam.project(pts, parallel=True), u[:, [0, 2]], atol=1e-12)
        # along the optical axis, a parallel projection does not change, a central one does
        moved = pts + 3.0 * cam.matrix[1]
        np.testing.assert_allclose(
            cam.project(moved, parallel=True), cam.project(pts, parallel=True), atol=1e-9
        )
        central = cam.project(pts)
        moved_central = cam.project(moved)
        ok = ~np.isnan(central[:, 0]) & (np.abs(central).max(axis=1) > 0.1)
        assert np.all(np.abs(moved_central[ok] - central[ok]).max(axis=1) > 1e-6)


def test_to_camera_is_c_times_x_minus_a():
    cam = Camera((1.0, 2.0, 3.0), 0.2, -0.1, 0.7, 5.0)
    x = np.array([4.0, -1.0, 2.5])
    expected = c41_scipy(0.2, -0.1, 0.7) @ (x - (1.0, 2.0, 3.0))
    np.testing.assert_allclose(cam.to_camera(x), expected, atol=1e-14)


# --------------------------------------------------------------------------- implicit form


def test_implicit_form_annihilates_camera_coordinates():
    rng = np.random.default_rng(7)
    for cam in random_cameras(rng, 10):
        pts = cam.viewpoint + rng.normal(size=(30, 3)) * 3
        rt = cam.project(pts)
        ok = ~np.isnan(rt[:, 0])
        A = implicit_matrix(rt[ok], cam.d)
        assert A.shape == (ok.sum(), 2, 3)
        u = cam.to_camera(pts[ok])
        np.testing.assert_allclose(np.einsum("nij,nj->ni", A, u), 0.0, atol=1e-9 * cam.d)
        wrong = implicit_matrix(rt[ok] + (0.5, 0.0), cam.d)
        assert np.all(np.abs(np.einsum("nij,nj->ni", wrong, u)[:, 0]) > 1e-6)


def test_implicit_matrix_entries():
    np.testing.assert_array_equal(
        implicit_matrix((2.0, -3.0), 4.0), [[-1.0, 0.5, 0.0], [0.0, -0.75, -1.0]]
    )


def test_stacked_implicit_rows_resect_the_camera():
    """Two rows kron(A_i, [x_iᵀ, 1]) per point: the null vector is [C | -C a] (row-major)."""
    rng = np.random.default_rng(8)
    cam = Camera((2.0, -30.0, 4.0), 0.15, 0.05, 0.3, 800.0)
    pts = cam.viewpoint + rng.uniform(-20, 20, (12, 3))
    rt = cam.project(pts)
    assert np.isfinite(rt).all()
    A = implicit_matrix(rt, cam.d)
    M = np.concatenate([np.kron(A[i], np.append(pts[i], 1.0)) for i in range(len(pts))])
    assert M.shape == (24, 12)
    C = cam.matrix
    P = np.column_stack([C, -C @ np.asarray(cam.position)]).ravel()
    assert np.abs(M @ P).max() < 1e-9 * np.abs(M).max() * np.abs(P).max()
    null = np.linalg.svd(M)[2][-1]
    null *= np.sign(null @ P) * np.linalg.norm(P)
    np.testing.assert_allclose(null, P, atol=1e-6 * np.abs(P).max())


# --------------------------------------------------------------------------- tilted viewplane


def tilted_by_ray_intersection(delta, epsilon, d, rt):
    """Independent tilted viewplane: intersect the rays through (r, d, t) with the plane
    through (0, d, 0) whose axes are the rows of T41 (from SciPy)."""
    T = Rotation.from_euler("XZ", (delta, epsilon)).as_matrix().T
    p_v = np.array([0.0, d, 0.0])
    rays = np.column_stack([rt[:, 0], np.full(len(rt), d), rt[:, 1]])
    lam = (T[1] @ p_v) / (rays @ T[1])
    on_plane = lam[:, None] * rays - p_v
    fgh = on_plane @ T.T
    assert np.abs(fgh[:, 1]).max() < 1e-9 * max(1.0, np.abs(fgh).max())
    return fgh[:, [0, 2]]


angles80 = st.floats(-1.4, 1.4)
distances = st.floats(0.1, 1000.0)
units = st.floats(-3.0, 3.0)


@SETTINGS
@given(angles80, angles80, distances, units, units)
def test_tilted_round_trip(delta, epsilon, d, rho, tau):
    tv = TiltedViewplane(delta, epsilon, d)
    rt = np.array([rho * d, tau * d])
    D = 1 - rho * math.tan(epsilon) / math.cos(delta) + tau * math.tan(delta)
    assume(D > 0.05)
    fh = tv.forward(rt)
    np.testing.assert_allclose(tv.inverse(fh), rt, atol=1e-9 * d * (1 + np.abs(fh).max() / d))
    assert np.isfinite(fh).all()


@SETTINGS
@given(angles80, angles80, distances, units, units)
def test_tilted_inverse_then_forward(delta, epsilon, d, phi, eta):
    tv = TiltedViewplane(delta, epsilon, d)
    fh = np.array([phi * d, eta * d])
    E = 1 + phi * math.cos(delta) * math.sin(epsilon) - eta * math.sin(delta)
    assume(E > 0.05)
    rt = tv.inverse(fh)
    np.testing.assert_allclose(tv.forward(rt), fh, atol=1e-9 * d * (1 + np.abs(rt).max() / d))


def test_tilted_forward_matches_ray_intersection():
    rng = np.random.default_rng(9)
    for _ in range(50):
        delta, epsilon = rng.uniform(-1.3, 1.3, 2)
        d = rng.uniform(1, 500)
        tv = TiltedViewplane(delta, epsilon, d)
        rt = rng.uniform(-0.5, 0.5, (40, 2)) * d
        fh = tv.forward(rt)
        ok = ~np.isnan(fh[:, 0])
        assert ok.sum() > 10
        expected = tilted_by_ray_intersection(delta, epsilon, d, rt[ok])
        np.testing.assert_allclose(fh[ok], expected, atol=1e-9 * d * (1 + np.abs(expected).max()))


def test_tilted_matrices_agree_with_formulas():
    rng = np.random.default_rng(10)
    for _ in range(50):
        delta, epsilon = rng.uniform(-1.3, 1.3, 2)
        d = rng.uniform(1, 500)
        tv = TiltedViewplane(delta, epsilon, d)
        rt = rng.uniform(-0.4, 0.4, (40, 2)) * d
        fh = tv.forward(rt)
        ok = ~np.isnan(fh[:, 0])
        scale = d * (1 + np.abs(fh[ok]).max() / d)
        np.testing.assert_allclose(homogeneous(tv.matrix, rt[ok]), fh[ok], atol=1e-9 * scale)
        np.testing.assert_allclose(
            homogeneous(tv.inverse_matrix, fh[ok]), rt[ok], atol=1e-9 * scale
        )
        product = tv.matrix @ tv.inverse_matrix
        np.testing.assert_allclose(product / product[2, 2], np.eye(3), atol=1e-12)
        # OpenCV applies the same homography
        cv = cv2.perspectiveTransform(rt[ok][None], tv.matrix)[0]
        np.testing.assert_allclose(cv, fh[ok], atol=1e-9 * scale)


def test_tilted_zero_angles_is_identity():
    tv = TiltedViewplane(0.0, 0.0, 7.0)
    rt = np.random.default_rng(11).normal(size=(10, 2)) * 5
    np.testing.assert_array_equal(tv.forward(rt), rt)
    np.testing.assert_array_equal(tv.inverse(rt), rt)
    np.testing.assert_array_equal(tv.matrix, np.eye(3))
    np.testing.assert_array_equal(tv.inverse_matrix, np.eye(3))


def test_tilted_viewpoint_is_fixed_and_stretch_at_centre():
    tv = TiltedViewplane(0.4, -0.25, 100.0)
    np.testing.assert_array_equal(tv.forward((0.0, 0.0)), (0.0, 0.0))
    step = 1e-6
    f, _ = tv.forward((step, 0.0))
    _, h = tv.forward((0.0, step))
    assert f / step == pytest.approx(1 / math.cos(-0.25), rel=1e-6)
    assert h / step == pytest.approx(1 / math.cos(0.4), rel=1e-6)


def test_tilted_beyond_the_horizon_is_nan():
    d = 10.0
    tv = TiltedViewplane(math.radians(30), 0.0, d)
    # D = 1 + (t/d) tan δ: the horizon is at t = -d / tan δ
    t_h = -d / math.tan(math.radians(30))
    fh = tv.forward([(0.0, t_h + 1.0), (0.0, t_h), (0.0, t_h - 1.0), (np.nan, 0.0)])
    assert np.isfinite(fh[0]).all()
    assert np.isnan(fh[1:]).all()
    # E = 1 - (h/d) sin δ
    h_h = d / math.sin(math.radians(30))
    rt = tv.inverse([(0.0, h_h - 1.0), (0.0, h_h), (0.0, h_h + 1.0)])
    assert np.isfinite(rt[0]).all()
    assert np.isnan(rt[1:]).all()


def vertical_scene():
    """Bottom and top ends of vertical lines in front of a camera looking north."""
    rng = np.random.default_rng(12)
    xy = np.column_stack([rng.uniform(-15, 15, 25), rng.uniform(25, 45, 25)])
    bottom = np.column_stack([xy, np.zeros(25)])
    top = np.column_stack([xy, np.full(25, 30.0)])
    return bottom, top


def line_angles(lower, upper):
    """Angle of each image segment from the viewplane's t axis, radians."""
    delta = upper - lower
    return np.arctan2(delta[:, 0], delta[:, 1])


@pytest.mark.parametrize(
    ("alpha_deg", "gamma_deg", "beta_deg"),
    [(20.0, 0.0, 0.0), (35.0, 12.0, 0.0), (-15.0, -8.0, 0.0), (25.0, 5.0, 4.0)],
)
def test_delta_minus_alpha_makes_verticals_parallel(alpha_deg, gamma_deg, beta_deg):
    alpha, gamma, beta = (math.radians(v) for v in (alpha_deg, gamma_deg, beta_deg))
    d = 1500.0
    cam = Camera((0.0, 0.0, 12.0), alpha, beta, gamma, d)
    bottom, top = vertical_scene()
    unroll = unroll_matrix(beta)
    rt_bottom = homogeneous(unroll, cam.project(bottom))
    rt_top = homogeneous(unroll, cam.project(top))
    assert np.isfinite(rt_bottom).all() and np.isfinite(rt_top).all()
    before = line_angles(rt_bottom, rt_top)
    assert np.ptp(before) > math.radians(5)  # the verticals converge
    tv = TiltedViewplane(-alpha, 0.0, d)
    after = line_angles(tv.forward(rt_bottom), tv.forward(rt_top))
    np.testing.assert_allclose(after, 0.0, atol=1e-9)  # parallel and vertical
    half = line_angles(
        *(TiltedViewplane(-alpha / 2, 0.0, d).forward(p) for p in (rt_bottom, rt_top))
    )
    assert np.ptp(half) > math.radians(1)  # a half correction leaves them converging


def test_delta_minus_alpha_epsilon_minus_gamma_gives_a_front_view():
    """With δ = -α, ε = -γ a façade y = const maps to a similarity: its grid stays square."""
    alpha, gamma, d = math.radians(22), math.radians(-17), 900.0
    cam = Camera((1.0, 0.0, 1.5), alpha, 0.0, gamma, d)
    xs, zs = np.meshgrid(np.arange(-6.0, 7.0, 2.0), np.arange(4.0, 20.0, 3.0))
    facade = np.column_stack([xs.ravel(), np.full(xs.size, 30.0), zs.ravel()])
    rt = cam.project(facade)
    assert np.isfinite(rt).all()
    fh = TiltedViewplane(-alpha, -gamma, d).forward(rt)
    scale = (fh[1, 0] - fh[0, 0]) / 2.0
    expected = scale * (facade[:, [0, 2]] - facade[0, [0, 2]]) + fh[0]
    np.testing.assert_allclose(fh, expected, atol=1e-9 * d)
    # before, the façade's horizontals converge (t varies along a row) and its verticals too
    rows = rt[:, 1].reshape(xs.shape)
    cols = rt[:, 0].reshape(xs.shape)
    assert np.ptp(rows, axis=1).min() > 1.0
    assert np.ptp(cols[:, 0]) > 1.0


# --------------------------------------------------------------------------- pixel frame


def test_pixel_frame_default_principal_point_is_the_centre_of_the_pixel_grid():
    frame = PixelFrame(4, 3, 100.0)
    assert frame.principal_point == (1.5, 1.0)
    np.testing.assert_array_equal(frame.to_viewplane((1.5, 1.0)), (0.0, 0.0))
    assert frame.d == 100.0


def test_pixel_frame_signs():
    """Asymmetric: right of the principal point is r > 0, above it (smaller row) t > 0."""
    frame = PixelFrame(640, 480, 500.0, principal_point=(300.0, 200.0))
    np.testing.assert_array_equal(
        frame.to_viewplane([(310.0, 200.0), (300.0, 190.0)]), [(10.0, 0.0), (0.0, 10.0)]
    )
    np.testing.assert_array_equal(frame.to_pixels((3.0, 4.0)), (303.0, 196.0))


def test_pixel_frame_round_trip_and_matrices():
    rng = np.random.default_rng(13)
    frame = PixelFrame(800, 600, 750.0, principal_point=(412.25, 287.5))
    colrow = rng.uniform((0, 0), (799, 599), (50, 2))
    rt = frame.to_viewplane(colrow)
    np.testing.assert_allclose(frame.to_pixels(rt), colrow, atol=1e-12)
    np.testing.assert_allclose(homogeneous(frame.matrix, colrow), rt, atol=1e-12)
    np.testing.assert_allclose(homogeneous(frame.inverse_matrix, rt), colrow, atol=1e-12)
    np.testing.assert_allclose(frame.inverse_matrix @ frame.matrix, np.eye(3), atol=1e-15)
    nan_in = frame.to_pixels([(np.nan, 1.0)])
    assert np.isnan(nan_in[0, 0])


def test_composed_pixel_homography_matches_the_chain():
    frame = PixelFrame(1200, 900, 1100.0, principal_point=(610.0, 440.0))
    tv = TiltedViewplane(-0.3, 0.1, frame.d)
    H = frame.inverse_matrix @ tv.matrix @ frame.matrix
    colrow = np.random.default_rng(14).uniform((0, 0), (1199, 899), (40, 2))
    chained = frame.to_pixels(tv.forward(frame.to_viewplane(colrow)))
    np.testing.assert_allclose(cv2.perspectiveTransform(colrow[None], H)[0], chained, atol=1e-8)


def test_pixel_frame_from_focal_lengths():
    frame = PixelFrame.from_focal_mm(6000, 4000, 50.0, 36.0)
    assert frame.focal_px == pytest.approx(50.0 * 6000 / 36.0)
    assert (frame.width, frame.height) == (6000, 4000)
    ff = PixelFrame.from_focal_35mm(6000, 4000, 50.0)
    assert ff.focal_px == pytest.approx(50.0 * math.hypot(6000, 4000) / math.hypot(36, 24))
    assert camera.DIAGONAL_35MM == math.hypot(36, 24)
    # a full-frame sensor of 3:2: both ways agree
    assert ff.focal_px == pytest.approx(frame.focal_px, rel=1e-12)
    # a 4:3 sensor with crop factor 2 (17.3 mm x 13 mm): 25 mm is 50 mm equivalent
    crop = PixelFrame.from_focal_mm(4000, 3000, 25.0, 17.3)
    equiv = PixelFrame.from_focal_35mm(4000, 3000, 25.0 * 43.27 / math.hypot(17.3, 13.0))
    assert equiv.focal_px == pytest.approx(crop.focal_px, rel=1e-2)
    given_pp = PixelFrame.from_focal_mm(100, 80, 5.0, 10.0, (10.0, 20.0))
    assert given_pp.principal_point == (10.0, 20.0)


# --------------------------------------------------------------------------- bad input


CAM = Camera((0.0, 0.0, 0.0), 0.1, 0.0, 0.2, 10.0)
TV = TiltedViewplane(0.1, 0.1, 10.0)
FRAME = PixelFrame(10, 10, 10.0)


@pytest.mark.parametrize(
    ("call", "error", "match"),
    [
        (lambda: Camera((0.0, 0.0), 0, 0, 0, 1), InputError, r"position: expected a 3-vector"),
        (lambda: Camera((0, 0, 0), np.nan, 0, 0, 1), InputError, r"alpha: expected a finite"),
        (lambda: Camera((0, 0, 0), 0, 0, 0, 0.0), InputError, r"d: expected a positive"),
        (lambda: Camera((0, 0, np.inf), 0, 0, 0, 1), InputError, r"position: expected finite"),
        (lambda: Camera.look_at((0, 0), (1, 1, 1)), InputError, r"position: expected a 3-vec"),
        (lambda: Camera.look_at((0, 0, 0), (1, 1, 1), roll="x"), InputError, r"roll"),
        (lambda: CAM.project(np.zeros((4, 2))), InputError, r"shape \(3,\) or \(N, 3\)"),
        (lambda: CAM.project([[0.0, np.inf, 0.0]]), InputError, r"finite values.*index 0"),
        (lambda: CAM.project([[1.0, 1.0, 1.0], [0.0, np.nan, 0.0]]), InputError, r"index 1"),
        (lambda: TiltedViewplane(math.pi / 2, 0, 1), InputError, r"delta.*90"),
        (lambda: TiltedViewplane(0, -1.6, 1), InputError, r"epsilon.*90"),
        (lambda: TiltedViewplane(0, 0, -1.0), InputError, r"d: expected a positive"),
        (lambda: TiltedViewplane(np.nan, 0, 1), InputError, r"delta: expected a finite"),
        (lambda: TV.forward(np.zeros((3, 3))), InputError, r"rt: expected shape \(2,\)"),
        (lambda: TV.forward([[np.inf, 0.0]]), InputError, r"no infinite values"),
        (lambda: TV.inverse(np.zeros(3)), InputError, r"fh: expected shape"),
        (lambda: implicit_matrix(np.zeros((2, 3)), 1.0), InputError, r"rt: expected shape"),
        (lambda: implicit_matrix(np.zeros((2, 2)), 0.0), InputError, r"d: expected a positive"),
        (lambda: implicit_matrix([[np.nan, 0.0]], 1.0), InputError, r"finite"),
        (lambda: unroll_matrix(np.inf), InputError, r"beta: expected a finite"),
        (lambda: PixelFrame(0, 10, 10.0), InputError, r"width: expected a positive integer"),
        (lambda: PixelFrame(10, 10.5, 10.0), InputError, r"height: expected a positive int"),
        (lambda: PixelFrame(10, 10, -1.0), InputError, r"focal_px: expected a positive"),
        (lambda: PixelFrame(10, 10, 5.0, (1, 2, 3)), InputError, r"principal_point: expected"),
        (lambda: PixelFrame.from_focal_mm(10, 10, 5.0, 0.0), InputError, r"sensor_width_mm"),
        (lambda: PixelFrame.from_focal_35mm(10, 10, np.nan), InputError, r"focal_35mm"),
        (lambda: FRAME.to_viewplane(np.zeros((2, 2, 2))), InputError, r"colrow: expected"),
        (lambda: FRAME.to_pixels([np.inf, 0.0]), InputError, r"rt: expected no infinite"),
    ],
)
def test_bad_input(call, error, match):
    with pytest.raises(error, match=match):
        call()


def test_values_are_frozen_and_normalised():
    cam = Camera(np.array([1, 2, 3]), 0, 0, 0, 2)
    assert cam.position == (1.0, 2.0, 3.0)
    assert cam == Camera((1.0, 2.0, 3.0), 0.0, 0.0, 0.0, 2.0)
    with pytest.raises(AttributeError):
        cam.d = 3.0  # type: ignore[misc]
    assert hash(TiltedViewplane(0.1, 0.2, 3)) == hash(TiltedViewplane(0.1, 0.2, 3.0))
