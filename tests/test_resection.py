"""Tests of rectify.resection.resect: space resection with a known lens.

Independent references: the paper's C41 typed in from its closed form (section *Camera
Angles*), OpenCV's ``projectPoints`` rendering the observed points through the lens,
``solvePnP(SOLVEPNP_ITERATIVE)`` + ``solvePnPRefineLM`` minimising the same reprojection
error, and a textured façade rendered through the true camera by ``cv2.warpPerspective``.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from conftest import PlaneScene, psnr, smooth_texture

from rectify import resection
from rectify.errors import DegenerateError, InputError
from rectify.lens import Lens
from rectify.ortho import Plane, plane_homography
from rectify.projective import ProjectiveMapping
from rectify.warp import OutputGrid, warp_array

# OpenCV's camera axes in the paper's camera frame: x_cv = u, y_cv = −w, z_cv = v
S = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=float)

LENS = Lens(fx=1500.0, fy=1520.0, cx=655.3, cy=470.8, width=1280, height=960, k1=-0.12,
            k2=0.03, p1=1e-3, p2=-5e-4)


def c41(alpha, beta, gamma):
    """The paper's C41 = Y(β) X(α) Z(γ), typed in from its closed form."""
    ca, sa, cb, sb, cg, sg = (math.cos(alpha), math.sin(alpha), math.cos(beta),
                              math.sin(beta), math.cos(gamma), math.sin(gamma))
    return np.array([
        [cb * cg - sa * sb * sg, cb * sg + sa * sb * cg, -ca * sb],
        [-ca * sg, ca * cg, sa],
        [sb * cg + sa * cb * sg, sb * sg - sa * cb * cg, ca * cb],
    ])


def building_points() -> np.ndarray:
    """Control points on a 20 m × 12 m south façade (y = 0), an east façade (x = 20), the
    ground in front (z = 0) and the roof edge."""
    south = [(x, 0.0, z) for x in np.linspace(1.0, 19.0, 5) for z in (1.0, 6.0, 11.0)]
    east = [(20.0, y, z) for y in (2.0, 5.5, 9.0) for z in (2.0, 8.0)]
    ground = [(3.0, -5.0, 0.0), (10.0, -6.0, 0.0), (17.0, -4.0, 0.0)]
    return np.array(south + east + ground + [(6.0, 0.0, 12.0)])


def observe(X, position, angles, lens=LENS):
    """Observed pixels of object points by cv2.projectPoints through the lens."""
    R_cv = S @ c41(*angles)
    rvec = cv2.Rodrigues(R_cv)[0]
    tvec = -R_cv @ np.asarray(position, dtype=float)
    img, _ = cv2.projectPoints(X, rvec, tvec, lens.camera_matrix, lens.distortion)
    return img.reshape(-1, 2)


def paper_observe(X, position, angles, lens=LENS):
    """Observed pixels by the paper's relation ``u = C41 (x − a)``, col = cx + fx u/v,
    row = cy − fy w/v, then the lens (which test_lens checks against OpenCV): no
    rotation vector, which loses digits near a half turn (a camera looking down)."""
    u, v, w = c41(*angles) @ (X - position).T
    return lens.distort(np.column_stack([lens.cx + lens.fx * u / v, lens.cy - lens.fy * w / v]))


TRUE_POSITION = np.array([32.0, -30.0, 4.5])
TRUE_ANGLES = (0.08, -0.05, 0.62)  # α (up), β (roll), γ (azimuth: looking north-west)


def opencv_pose(X, img, lens=LENS):
    """cv2.solvePnP(ITERATIVE) refined by LM to its tightest criteria: (position, R_cv)."""
    ok, rvec, tvec = cv2.solvePnP(X, img, lens.camera_matrix, lens.distortion,
                                  flags=cv2.SOLVEPNP_ITERATIVE)
    assert ok
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 200, 1e-15)
    rvec, tvec = cv2.solvePnPRefineLM(X, img, lens.camera_matrix, lens.distortion, rvec, tvec,
                                      criteria)
    R_cv = cv2.Rodrigues(rvec)[0]
    return -R_cv.T @ tvec.ravel(), R_cv


# -- the synthetic building --------------------------------------------------------------


def test_noise_free_building_gives_the_camera():
    X = building_points()
    img = observe(X, TRUE_POSITION, TRUE_ANGLES)
    size = float(np.ptp(X, axis=0).max())
    names = [f"P{i}" for i in range(len(X))]
    res = resection.resect(X, img, LENS, names=names)
    assert np.abs(res.position - TRUE_POSITION).max() <= 1e-9 * size
    assert (res.alpha, res.beta, res.gamma) == pytest.approx(TRUE_ANGLES, abs=1e-9)
    rep = res.report
    assert (rep.n_params, rep.redundancy, rep.names) == (6, 2 * len(X) - 6, tuple(names))
    assert rep.rms < 1e-8
    assert res.parameters == ("x0", "y0", "z0", "alpha", "beta", "gamma")
    # the mapping runs object → ideal pixels, the lens then distorts to the observed ones
    assert LENS.distort(res.mapping(X)) == pytest.approx(img, abs=1e-8)
    assert np.abs(res.mapping(X) - img).max() > 5.0  # the lens matters in this scene
    # the same numbers as recover_camera gives for a DLT (solve prints these lines)
    cam = res.camera.to_dict()
    assert cam["position"] == pytest.approx(TRUE_POSITION.tolist(), abs=1e-9 * size)
    assert (cam["fx"], cam["fy"], cam["principal_point"]) == (1500.0, 1520.0, [655.3, 470.8])
    assert res.to_dict()["camera"]["gamma_deg"] == pytest.approx(math.degrees(0.62))
    # the DLT's decomposition of the mapping gives the camera back
    back = resection.recover_camera(res.mapping)
    assert back.position == pytest.approx(res.position, abs=1e-9 * size)
    assert (back.alpha, back.beta, back.gamma, back.fx, back.fy) == pytest.approx(
        (*TRUE_ANGLES, LENS.fx, LENS.fy), abs=1e-8)
    # OpenCV's independent solution on the same data is the same camera
    position, R_cv = opencv_pose(X, img)
    assert np.abs(position - TRUE_POSITION).max() <= 1e-6 * size
    assert res.camera.rotation_cv == pytest.approx(R_cv, abs=1e-7)


def test_noisy_points_give_opencvs_least_squares_camera():
    X = building_points()
    rng = np.random.default_rng(11)
    img = observe(X, TRUE_POSITION, TRUE_ANGLES) + rng.normal(0.0, 0.5, (len(X), 2))
    res = resection.resect(X, img, LENS)
    position, R_cv = opencv_pose(X, img)
    size = float(np.ptp(X, axis=0).max())
    # both minimise the same error: the same camera, ours no worse
    assert np.abs(res.position - position).max() <= 1e-5 * size
    assert res.camera.rotation_cv == pytest.approx(R_cv, abs=1e-7)
    rvec = cv2.Rodrigues(R_cv)[0]
    theirs = cv2.projectPoints(X, rvec, -R_cv @ position, LENS.camera_matrix,
                               LENS.distortion)[0].reshape(-1, 2)
    assert ((img - res.report.fitted) ** 2).sum() <= ((img - theirs) ** 2).sum() * (1 + 1e-9)
    # the report's fitted points are cv2.projectPoints of our camera
    ours_R = res.camera.rotation_cv
    ours = cv2.projectPoints(X, cv2.Rodrigues(ours_R)[0], -ours_R @ res.position,
                             LENS.camera_matrix, LENS.distortion)[0].reshape(-1, 2)
    assert res.report.fitted == pytest.approx(ours, abs=1e-8)
    assert res.report.residuals == pytest.approx(img - ours, abs=1e-8)
    assert 0.3 < res.report.sigma0 < 0.7
    assert np.all(np.isfinite(res.report.leave_one_out))


def test_asymmetric_camera_in_the_papers_pixels():
    """A camera whose three angles differ in size and sign, seen through the paper's pixel
    relation col = cx + fx u/v, row = cy − fy w/v: a swapped angle, sign or x/y fails."""
    lens = Lens(fx=900.0, fy=960.0, cx=410.0, cy=290.0, width=800, height=600)
    position = np.array([-3.0, -25.0, 8.0])
    angles = (-0.21, 0.13, -0.35)  # looking down, rolled clockwise, turned east
    X = building_points()
    res = resection.resect(X, paper_observe(X, position, angles, lens), lens)
    assert res.position == pytest.approx(position, abs=1e-9)
    assert (res.alpha, res.beta, res.gamma) == pytest.approx(angles, abs=1e-9)
    assert res.rotation == pytest.approx(c41(*angles), abs=1e-12)
    # the optical axis, row 2 of C41, looks east of north and down
    axis = res.camera.optical_axis
    assert axis[0] > 0 and axis[1] > 0 and axis[2] < 0
    ahead = position + 20.0 * axis + (0.0, 0.0, 1.0)  # above the axis: above the centre
    col, row = res.mapping(ahead[None, :])[0]
    assert row < lens.cy and abs(col - lens.cx) < 0.2 * lens.width


@pytest.mark.parametrize("points", [[0, 14, 16, 22], [0, 2, 12, 14]],
                         ids=["in space", "on the facade"])
def test_four_points_are_enough(points):
    X = building_points()[points]
    res = resection.resect(X, observe(X, TRUE_POSITION, TRUE_ANGLES), LENS)
    assert res.position == pytest.approx(TRUE_POSITION, abs=1e-9)
    assert (res.alpha, res.beta, res.gamma) == pytest.approx(TRUE_ANGLES, abs=1e-9)
    assert res.report.redundancy == 2
    # the mapping's front is in front of the camera
    axis = res.camera.optical_axis
    ahead_behind = np.array([TRUE_POSITION + 5.0 * axis, TRUE_POSITION - 5.0 * axis])
    assert res.mapping.beyond_horizon(ahead_behind).tolist() == [False, True]


def test_jacobian_matches_central_differences():
    """The analytic Jacobian, in the paper's angles and in turns about the camera's axes."""
    X = building_points()
    pose = resection._Pose(X, LENS)
    for angles, turns in ((TRUE_ANGLES, False), (TRUE_ANGLES, True),
                          ((-math.pi / 2, 0.0, 0.3), True)):
        p = np.array([*(TRUE_POSITION - pose.centroid), *angles])
        _, J = pose.observed(p, jacobian=True, turns=turns)
        moved = resection._turned if turns else np.add
        numeric = np.empty_like(J)
        for k in range(6):
            h = 1e-6 * (pose.extent if k < 3 else 1.0)
            step = np.zeros(6)
            step[k] = h
            numeric[:, :, k] = (pose.observed(moved(p, step))
                                - pose.observed(moved(p, -step))) / (2 * h)
        assert np.abs(J - numeric).max() <= 1e-7 * np.abs(J).max()


@pytest.mark.parametrize("off_nadir", [0.0, 1e-9, 1e-6, 1e-3])
def test_nadir_camera_at_gimbal_lock(off_nadir):
    """Looking (nearly) straight down, α → −π/2, β and γ turn about (nearly) one axis: the
    camera is still found, and its covariance is of turns about the camera's axes."""
    X = building_points()
    position = np.array([10.0, 5.0, 60.0])
    angles = (-math.pi / 2 + off_nadir, 0.02, 0.3)
    img = paper_observe(X, position, angles)
    res = resection.resect(X, img, LENS)
    assert res.position == pytest.approx(position, abs=1e-9 * 60.0)
    assert res.rotation == pytest.approx(c41(*angles), abs=1e-10)
    locked = ("omega_u", "omega_v", "omega_w")
    assert (res.parameters[3:] == locked) == (off_nadir < 1e-4)
    noisy = resection.resect(X, img + np.random.default_rng(2).normal(0.0, 0.3, img.shape),
                             LENS)
    assert noisy.position == pytest.approx(position, abs=0.2)
    assert noisy.rotation == pytest.approx(c41(*angles), abs=3e-3)
    assert np.all(np.isfinite(noisy.report.covariance))


def test_report_statistics_match_the_noise():
    """Over seeded repetitions σ0² averages the noise variance (redundancy 2N − 6) and the
    reported variances of the 6 parameters are the spread of the estimates."""
    X = building_points()
    clean = observe(X, TRUE_POSITION, TRUE_ANGLES)
    rng = np.random.default_rng(7)
    runs = [resection.resect(X, clean + rng.normal(0.0, 0.5, clean.shape), LENS)
            for _ in range(40)]
    assert np.mean([r.report.sigma0**2 for r in runs]) == pytest.approx(0.25, rel=0.1)
    estimates = np.array([[*r.position, r.alpha, r.beta, r.gamma] for r in runs])
    reported = np.mean([np.diag(r.report.covariance) for r in runs], axis=0)
    assert estimates.var(axis=0) == pytest.approx(reported, rel=0.35)


def test_weights_scale_sigma0_not_the_camera():
    X = building_points()
    rng = np.random.default_rng(3)
    img = observe(X, TRUE_POSITION, TRUE_ANGLES) + rng.normal(0.0, 0.5, (len(X), 2))
    plain = resection.resect(X, img, LENS)
    heavy = resection.resect(X, img, LENS, weights=np.full(len(X), 4.0))
    assert heavy.position == pytest.approx(plain.position, abs=1e-9)
    assert heavy.report.sigma0 == pytest.approx(2 * plain.report.sigma0, rel=1e-9)
    # a blunder of 20 px, weighted down 10⁴ times, hardly moves the camera
    bad = img.copy()
    bad[4] += 20.0
    w = np.ones(len(X))
    w[4] = 1e-4
    without = resection.resect(np.delete(X, 4, axis=0), np.delete(img, 4, axis=0), LENS)
    assert resection.resect(X, bad, LENS, weights=w).position == pytest.approx(
        without.position, abs=1e-4)
    assert np.abs(resection.resect(X, bad, LENS).position - without.position).max() > 1e-2


# -- the orthophoto: resection from 5 points against the DLT from 8 ------------------------

FACADE_LENS = Lens(fx=820.0, fy=835.0, cx=455.5, cy=338.0, width=900, height=700)
FACADE_POSITION = np.array([9.5, -11.0, 2.2])
FACADE_ANGLES = (0.06, 0.03, 0.42)
# 0-3 on the 8 m × 6 m façade y = 0, 4-5 on the side wall x = 8, 6-7 on the ground
FACADE_POINTS = np.array([
    [0.6, 0.0, 0.5], [7.4, 0.0, 0.7], [7.2, 0.0, 5.6], [0.9, 0.0, 5.3],
    [8.0, 3.0, 1.0], [8.0, 4.5, 4.8], [2.0, -3.0, 0.0], [6.0, -2.5, 0.0]])
DLT_POINTS = list(range(8))
RESECTION_POINTS = [0, 2, 3, 5, 7]


@pytest.fixture(scope="module")
def facade():
    """The façade (texels of 2 cm) photographed through the true distortion-free camera."""
    R_cv = S @ c41(*FACADE_ANGLES)
    P = FACADE_LENS.camera_matrix @ np.column_stack([R_cv, -R_cv @ FACADE_POSITION])
    plane = Plane.axis("y", 0.0)
    H = plane_homography(ProjectiveMapping.from_matrix(P), plane)
    texture = smooth_texture(300, 400, seed=7)
    scene = PlaneScene(H, texture, 0.02, (FACADE_LENS.width, FACADE_LENS.height))
    return scene, plane, ProjectiveMapping.from_matrix(P)


def _ortho_psnr(scene, plane, mapping, margin=15):
    grid = OutputGrid.from_resolution(scene.extent, scene.res)
    H = plane_homography(mapping, plane) @ grid.object_from_grid
    out = warp_array(scene.image, H, (grid.height, grid.width), valid_sign=mapping.front_sign)
    inner = (slice(margin, -margin), slice(margin, -margin))
    return psnr(out[inner], scene.texture[inner])


def test_orthophoto_from_5_points_beats_the_dlt_from_8(facade):
    """0.5 px noise: the resection's façade from 5 of the points is closer to the truth than
    the DLT's from all 8 on average over 20 seeds (one seed's gain scatters by ±2.3 dB)."""
    scene, plane, true = facade
    assert _ortho_psnr(scene, plane, true) > 50.0  # the rendering itself
    clean = true(FACADE_POINTS)
    gains = []
    for seed in range(20):
        img = clean + np.random.default_rng(seed).normal(0.0, 0.5, clean.shape)
        dlt = ProjectiveMapping.fit(FACADE_POINTS[DLT_POINTS], img[DLT_POINTS])
        res = resection.resect(FACADE_POINTS[RESECTION_POINTS], img[RESECTION_POINTS],
                               FACADE_LENS)
        ours = _ortho_psnr(scene, plane, res.mapping)
        assert ours > 30.0
        gains.append(ours - _ortho_psnr(scene, plane, dlt))
    assert np.mean(gains) >= 0.5, gains
    assert np.median(gains) >= 0.0, gains


# -- refusals ------------------------------------------------------------------------------


def test_refuses_fewer_than_four_points():
    X = building_points()[:3]
    with pytest.raises(DegenerateError, match="at least 4 control points.*got 3"):
        resection.resect(X, observe(X, TRUE_POSITION, TRUE_ANGLES), LENS)


def test_refuses_collinear_object_points():
    X = np.array([[1.0, 0.0, 1.0], [4.0, 0.0, 3.0], [7.0, 0.0, 5.0], [10.0, 0.0, 7.0],
                  [13.0, 0.0, 9.0]])
    names = ["A", "B", "C", "D", "E"]
    with pytest.raises(DegenerateError, match="object points are all collinear \\(points A, B"):
        resection.resect(X, observe(X, TRUE_POSITION, TRUE_ANGLES), LENS, names=names)


def test_refuses_points_in_a_plane_through_the_camera():
    """Object points in a plane through the camera centre image onto one line."""
    X = np.array([[0.0, 0.0, 4.5], [10.0, 5.0, 4.5], [5.0, 8.0, 4.5], [15.0, -2.0, 4.5]])
    with pytest.raises(DegenerateError, match="image points are all collinear"):
        resection.resect(X, observe(X, TRUE_POSITION, TRUE_ANGLES), LENS)


def test_refuses_points_behind_the_camera():
    """A camera amid the building: points on both sides image through its centre."""
    lens = Lens(1500.0, 1500.0, 640.0, 480.0, 1280, 960)
    X = building_points()
    position = np.array([10.0, 5.0, 6.0])
    u, v, w = c41(0.0, 0.0, 0.0) @ (X - position).T
    img = np.column_stack([lens.cx + lens.fx * u / v, lens.cy - lens.fy * w / v])
    names = [f"P{i}" for i in range(len(X))]
    with pytest.raises(DegenerateError, match="points P[0-9]+.* lie behind the camera"):
        resection.resect(X, img, lens, names=names)


def test_refuses_when_it_does_not_converge(monkeypatch):
    X = building_points()
    rng = np.random.default_rng(5)
    img = observe(X, TRUE_POSITION, TRUE_ANGLES) + rng.normal(0.0, 0.5, (len(X), 2))
    monkeypatch.setattr(resection, "_MAX_ITER", 1)
    with pytest.raises(DegenerateError, match="does not converge in 1 iterations"):
        resection.resect(X, img, LENS)


def test_refuses_when_solvepnp_finds_no_pose(monkeypatch):
    def failing(*args, **kwargs):
        raise cv2.error("no solution")

    monkeypatch.setattr(resection.cv2, "solvePnP", failing)
    X = building_points()
    with pytest.raises(DegenerateError, match="cv2.solvePnP finds no camera pose"):
        resection.resect(X, observe(X, TRUE_POSITION, TRUE_ANGLES), LENS)


@pytest.mark.parametrize("kwargs, message", [
    ({"object_points": np.zeros((5, 2))}, "expected \\(N, 3\\) object points"),
    ({"image_points": np.zeros((4, 2))}, "got 5 object points but 4 image points"),
    ({"lens": "camera.yml"}, "lens: expected a rectify.lens.Lens"),
    ({"names": ["a", "b"]}, "got 2 names for 5 points"),
    ({"weights": [1, 1, 1, 1, 0]}, "weights of point 4 are not positive"),
    ({"object_points": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 0, 0]]},
     "object points 1, 4 are duplicates"),
])
def test_refuses_bad_input(kwargs, message):
    X = building_points()[[0, 4, 9, 16, 20]]
    args = {"object_points": X, "image_points": observe(X, TRUE_POSITION, TRUE_ANGLES),
            "lens": LENS, **kwargs}
    with pytest.raises(InputError, match=message):
        resection.resect(args.pop("object_points"), args.pop("image_points"), args.pop("lens"),
                         **args)
