"""Tests of rectify.ortho: planes, camera recovery, the paper's drawings, DEM orthophotos.

Independent references: the scenes of ``samples/make_ortho_samples.py`` (cameras built in
OpenCV's axes by a look-at of their own, façades rendered through their exact homography,
the hill ray cast against its DEM), OpenCV's ``projectPoints`` and
``decomposeProjectionMatrix``, SciPy's ``Rotation`` for C41 (passive = transposed
intrinsic active) and ``RegularGridInterpolator`` for the DEM, and projections worked out
by hand from the paper's formulas.
"""

from __future__ import annotations

import importlib.util
import math
import sys
import tracemalloc
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator
from scipy.spatial.transform import Rotation

from rectify import ortho, resection, sampler
from rectify.camera import Camera, PixelFrame
from rectify.errors import DegenerateError, InputError
from rectify.georef import write_world_file
from rectify.projective import ProjectiveMapping
from rectify.warp import GridOptions, OutputGrid, warp_array

_spec = importlib.util.spec_from_file_location(
    "make_ortho_samples", Path(__file__).parents[1] / "samples" / "make_ortho_samples.py")
scenes = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = scenes
_spec.loader.exec_module(scenes)
import cube_drawings  # noqa: E402 - on the path once the scenes are loaded

# OpenCV's camera axes in the paper's camera frame, typed from the relation
# x_cv = u, y_cv = -w, z_cv = v
S = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=float)


def c41_scipy(alpha, beta, gamma):
    return Rotation.from_euler("ZXY", (gamma, alpha, beta)).as_matrix().T


def psnr(a, b):
    mse = np.mean((np.asarray(a, float) - np.asarray(b, float)) ** 2)
    return 10 * np.log10(255.0**2 / mse)


@pytest.fixture(scope="module")
def building():
    return scenes.building_scene(size=(480, 360), res=0.04, noise=0.1)


@pytest.fixture(scope="module")
def hill():
    return scenes.hill_scene()


# --------------------------------------------------------------------------- planes


@pytest.mark.parametrize(("spec", "point", "uv", "normal"), [
    ("y=2", (3.0, 2.0, 5.0), (3.0, 5.0), (0, -1, 0)),
    ("x=1", (1.0, 4.0, 5.0), (4.0, 5.0), (1, 0, 0)),
    ("z=-3", (3.0, 4.0, -3.0), (3.0, 4.0), (0, 0, 1)),
    ("Y = 2", (3.0, 2.0, 5.0), (3.0, 5.0), (0, -1, 0)),
])
def test_axis_planes_follow_the_table(spec, point, uv, normal):
    plane = ortho.Plane.parse(spec)
    assert plane.to_plane([point])[0] == pytest.approx(uv)
    assert plane.distance([point])[0] == pytest.approx(0.0)
    assert plane.normal == pytest.approx(normal)
    assert plane.to_object([uv])[0] == pytest.approx(point)


def test_three_point_plane_gram_schmidt():
    # origin (1, 1, 1), u along +x, the third point off-square: v is its part orthogonal to u
    plane = ortho.Plane.parse("1,1,1:3,1,1:2,1,4")
    assert plane.u_axis == pytest.approx((1, 0, 0))
    assert plane.v_axis == pytest.approx((0, 0, 1))
    assert plane.normal == pytest.approx((0, -1, 0))
    assert plane.to_plane([(2.0, 1.0, 4.0)])[0] == pytest.approx((1.0, 3.0))
    same = ortho.Plane.parse("0,0,0:1,0,0:0,0,1")
    y0 = ortho.Plane.parse("y=0")
    assert (same.origin, same.u_axis, same.v_axis) == (y0.origin, y0.u_axis, y0.v_axis)


def test_plane_mean_and_errors():
    pts = np.array([[0, 0, 1.0], [1, 0, 2.0], [0, 1, 6.0]])
    assert ortho.Plane.parse("z=mean", pts).origin == (0.0, 0.0, 3.0)
    with pytest.raises(InputError, match="'mean' needs the control points"):
        ortho.Plane.parse("z=mean")
    for bad in ("w=1", "y=", "y=abc", "1,2:3,4:5,6", "1,2,3:4,5,6", "", "y=inf"):
        with pytest.raises(InputError, match=r"expected x=C, y=C or z=C"):
            ortho.Plane.parse(bad)
    with pytest.raises(DegenerateError, match="collinear"):
        ortho.Plane.parse("0,0,0:1,1,1:2,2,2")


def test_plane_homography_is_the_mapping_on_the_plane(building):
    mapping = ProjectiveMapping.fit(building.object_points, building.image_points)
    plane = ortho.Plane.parse("2,-1,0:3,-1,0.5:1,-0.5,3")
    H = ortho.plane_homography(mapping, plane)
    uv = np.random.default_rng(0).uniform(-5, 5, (20, 2))
    h = np.column_stack([uv, np.ones(20)]) @ H.T
    assert h[:, :2] / h[:, 2:] == pytest.approx(mapping(plane.to_object(uv)), abs=1e-9)


def test_plane_view_front_behind_edge_on(building):
    mapping = ProjectiveMapping.fit(building.object_points, building.image_points)
    angle = ortho.check_plane_view(mapping, ortho.Plane.parse("y=0"), (6.0, 4.0))
    # camera (21, -11, 1.7) to (6, 0, 4): sine = 11 / |(15, -11, -2.3)|
    assert math.sin(angle) == pytest.approx(11 / math.hypot(15, 11, 2.3), abs=2e-3)
    with pytest.raises(DegenerateError, match="seen from behind"):
        ortho.check_plane_view(mapping, ortho.Plane.parse("0,0,0:-1,0,0:0,0,1"), (-6.0, 4.0))
    height = resection.recover_camera(mapping).position[2]
    with pytest.raises(DegenerateError, match="edge-on"):
        ortho.check_plane_view(mapping, ortho.Plane.axis("z", height), (6.0, -5.0))
    with pytest.raises(InputError, match=r"expected a finite point \(u, v\), got \[nan, 1.0\]"):
        ortho.check_plane_view(mapping, ortho.Plane.parse("y=0"), (np.nan, 1.0))


@pytest.mark.parametrize("name", ["south", "east"])
def test_each_facade_rectified_like_the_true_homography(building, name):
    """Each façade from the one set of 3D points on both: PSNR against its texture within
    1 dB of a warp through the true homography, and far from a one-texel shift."""
    facade = building.facades[name]
    mapping = ProjectiveMapping.fit(building.object_points, building.image_points)
    plane = ortho.Plane.parse({"south": "y=0", "east": "x=12"}[name])
    grid = facade.grid
    shape = (grid.height, grid.width)
    got = warp_array(building.image, ortho.plane_homography(mapping, plane)
                     @ grid.object_from_grid, shape)
    true = warp_array(building.image, facade.homography(building.camera.P)
                      @ grid.object_from_grid, shape)
    inner = (slice(4, -4), slice(4, -4))
    ours = psnr(got[inner], facade.texture[inner])
    reference = psnr(true[inner], facade.texture[inner])
    assert reference > 28
    assert ours > reference - 1.0
    flipped = facade.texture[::-1]  # v up: row 0 is the top of the façade
    assert psnr(got[inner], flipped[inner]) < ours - 10
    shifted = np.roll(facade.texture, 1, axis=1)
    assert psnr(got[inner], shifted[inner]) < ours - 3


def test_default_plane_extent_is_the_points_on_the_plane(building):
    mapping = ProjectiveMapping.fit(building.object_points, building.image_points)
    plane = ortho.Plane.parse("y=0")
    grid, info = ortho.plan_plane_grid(mapping, plane, building.object_points)
    south = building.object_points[building.object_points[:, 1] == 0]
    assert info == {"extent_from": "points on the plane", "points_on_plane": len(south)}
    assert grid.xmin == pytest.approx(south[:, 0].min())
    assert grid.ymax == pytest.approx(south[:, 2].max())
    # about 0.04 m per pixel on the south façade in this 480 x 360 image
    assert 0.02 < grid.res < 0.08
    wide, info = ortho.plan_plane_grid(
        mapping, plane, building.object_points, GridOptions(extent="image", resolution=0.1),
        image_size=(480, 360))
    assert info["extent_from"] == "image"
    assert wide.xmin < grid.xmin and wide.xmax > 12


# --------------------------------------------------------------------------- camera recovery


def synthetic_cameras(n, seed=0):
    """(alpha, beta, gamma, position, K) with the scene, radius 10, around the origin."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        alpha, beta, gamma = rng.uniform(-1.2, 1.2), rng.uniform(-0.4, 0.4), rng.uniform(-3, 3)
        C41 = c41_scipy(alpha, beta, gamma)
        position = -rng.uniform(25, 60) * C41[1] + rng.uniform(-2, 2, 3)
        fx = rng.uniform(500, 3000)
        K = np.array([[fx, rng.uniform(-2, 2), rng.uniform(200, 800)],
                      [0, fx * rng.uniform(0.9, 1.1), rng.uniform(150, 600)], [0, 0, 1]])
        yield alpha, beta, gamma, position, K


@pytest.mark.parametrize("case", range(12))
def test_camera_recovered_from_synthetic_cameras(case):
    alpha, beta, gamma, position, K = list(synthetic_cameras(12))[case]
    R_cv = S @ c41_scipy(alpha, beta, gamma)
    P = K @ R_cv @ np.hstack([np.eye(3), -position[:, None]])
    X = np.random.default_rng(case).uniform(-10, 10, (10, 3))
    h = np.column_stack([X, np.ones(10)]) @ P.T
    assert np.all(h[:, 2] > 0)
    mapping = ProjectiveMapping.fit(X, h[:, :2] / h[:, 2:])
    est = resection.recover_camera(mapping)
    scene = 20.0
    assert np.abs(est.position - position).max() < 1e-6 * scene
    assert est.alpha == pytest.approx(alpha, abs=1e-8)
    assert est.beta == pytest.approx(beta, abs=1e-8)
    assert est.gamma == pytest.approx(gamma, abs=1e-8)
    assert (est.fx, est.fy) == pytest.approx((K[0, 0], K[1, 1]), rel=1e-8)
    assert est.principal_point == pytest.approx((K[0, 2], K[1, 2]), abs=1e-5)
    assert est.skew == pytest.approx(K[0, 1], abs=1e-5)
    assert est.rotation_cv == pytest.approx(R_cv, abs=1e-9)
    # OpenCV's decomposition of the same matrix
    K_cv, R_ocv, c_h = cv2.decomposeProjectionMatrix(mapping.front_sign * mapping.matrix)[:3]
    assert est.intrinsic == pytest.approx(K_cv / K_cv[2, 2], rel=1e-7, abs=1e-5)
    assert est.position == pytest.approx(c_h[:3, 0] / c_h[3, 0], abs=1e-6 * scene)


def test_camera_of_a_level_look_at_photograph(building):
    """The scene's camera was built in OpenCV's axes by a look-at of its own: recovered,
    its angles are those of the paper's Camera.look_at, roll 0."""
    mapping = ProjectiveMapping.from_matrix(building.camera.P)
    est = resection.recover_camera(mapping)
    paper = Camera.look_at((21.0, -11.0, 1.7), (8.3, 3.2, 4.3))
    assert est.position == pytest.approx(paper.position, abs=1e-9)
    assert (est.alpha, est.beta, est.gamma) == pytest.approx(
        (paper.alpha, 0.0, paper.gamma), abs=1e-12)
    assert est.focal_px == pytest.approx(0.95 * 480)
    assert est.aspect == pytest.approx(1.0)
    assert est.principal_point == pytest.approx((239.5, 179.5))
    assert est.optical_axis == pytest.approx(paper.matrix[1])


def test_camera_recovery_with_noisy_points(building):
    est = resection.recover_camera(ProjectiveMapping.fit(building.object_points,
                                                     building.image_points))
    assert np.linalg.norm(est.position - (21.0, -11.0, 1.7)) < 0.1  # 0.5% of the distance
    assert est.focal_px == pytest.approx(456, rel=0.01)
    d = est.to_dict()
    assert set(d) == {"position", "alpha", "beta", "gamma", "alpha_deg", "beta_deg",
                      "gamma_deg", "focal_px", "fx", "fy", "aspect", "principal_point",
                      "skew", "optical_axis", "rotation"}
    assert d["gamma_deg"] == pytest.approx(math.degrees(est.gamma))


def test_recover_camera_refuses_what_has_no_camera():
    X = np.random.default_rng(2).uniform(-1, 1, (8, 3))
    cam = Camera.look_at((0, -10, 2), (0, 0, 0), roll=0.1)
    with pytest.raises(DegenerateError, match="affine"):
        resection.recover_camera(resection.camera_mapping(cam, parallel=True))
    central = resection.camera_mapping(Camera(cam.position, cam.alpha, cam.beta, cam.gamma, 800.0),
                                   frame=PixelFrame(640, 480, 800.0))
    mirrored = ProjectiveMapping.fit(X, np.column_stack([640 - central(X)[:, 0],
                                                         central(X)[:, 1]]))
    with pytest.raises(DegenerateError, match="mirrors the image"):
        resection.recover_camera(mirrored)
    with pytest.raises(InputError, match="11-parameter"):
        resection.recover_camera(ProjectiveMapping.from_matrix(np.eye(3)))


# --------------------------------------------------------------------------- drawings


def test_perspective_by_hand():
    # looking north from (0, -10, 0): u = x, v = y + 10, w = z; r = d u / v, t = d w / v
    m = resection.camera_mapping(Camera((0, -10, 0), 0.0, 0.0, 0.0, 2.0))
    assert m([[1.0, 0.0, 0.5]])[0] == pytest.approx((0.2, 0.1))
    assert m([[0.0, 10.0, 0.0]])[0] == pytest.approx((0.0, 0.0))
    assert m([[3.0, 5.0, -3.0]])[0] == pytest.approx((2 * 3 / 15, 2 * -3 / 15))
    assert m.beyond_horizon([[0.0, -11.0, 0.0]])[0]  # behind the camera
    par = resection.camera_mapping(Camera((0, -10, 0), 0.0, 0.0, 0.0, 2.0), parallel=True)
    assert par([[3.0, 5.0, -3.0]])[0] == pytest.approx((3.0, -3.0))


def test_camera_mapping_matches_camera_project_and_opencv():
    rng = np.random.default_rng(5)
    for _ in range(10):
        cam = Camera.look_at(rng.uniform(-30, 30, 3), rng.uniform(-3, 3, 3),
                             roll=rng.uniform(-0.5, 0.5))
        cam = Camera(cam.position, cam.alpha, cam.beta, cam.gamma, 700.0)
        X = rng.uniform(-3, 3, (15, 3))
        for parallel in (False, True):
            assert resection.camera_mapping(cam, parallel=parallel)(X) == pytest.approx(
                cam.project(X, parallel=parallel), rel=1e-9, abs=1e-9)
        frame = PixelFrame(800, 600, 700.0, (410.0, 290.0))
        px = resection.camera_mapping(cam, frame=frame)(X)
        R_cv = S @ cam.matrix
        K = np.array([[700.0, 0, 410.0], [0, 700.0, 290.0], [0, 0, 1]])
        rvec, _ = cv2.Rodrigues(R_cv)
        ref, _ = cv2.projectPoints(X, rvec, -R_cv @ np.asarray(cam.position), K, None)
        assert px == pytest.approx(ref[:, 0], abs=1e-7)
    with pytest.raises(InputError, match="focal length"):
        resection.camera_mapping(cam, frame=PixelFrame(800, 600, 500.0))


def test_isometric_by_hand():
    m = cube_drawings.isometric()
    r2, r6 = 1 / math.sqrt(2), 1 / math.sqrt(6)
    axes = m(np.eye(3))
    assert axes[0] == pytest.approx((r2, r6))  # x: right, rising 30°
    assert axes[1] == pytest.approx((-r2, r6))  # y: left, rising 30°
    assert axes[2] == pytest.approx((0, math.sqrt(2 / 3)))  # z: up
    assert np.linalg.norm(axes, axis=1) == pytest.approx([math.sqrt(2 / 3)] * 3)
    assert m([[1.0, 1.0, 1.0]])[0] == pytest.approx((0.0, 4 * r6))
    # around the near corner (0, 0, 1) of the unit cube the edges +x, +y, -z are at 120°
    corner = m([[0.0, 0.0, 1.0]])[0]
    edges = m([[1.0, 0, 1], [0, 1.0, 1], [0, 0, 0.0]]) - corner
    ang = np.degrees(np.arctan2(edges[:, 1], edges[:, 0]))
    assert np.sort((ang - ang[0]) % 360) == pytest.approx([0, 120, 240])


def test_cabinet_and_cavalier_by_hand():
    k = math.sqrt(0.5)
    cab = cube_drawings.cabinet()
    assert cab([[1.0, 1.0, 1.0]])[0] == pytest.approx((1 + 0.5 * k, 1 + 0.5 * k))
    front = np.array([[0.3, 0.0, 0.7], [2.0, 0.0, -1.0]])
    assert cab(front) == pytest.approx(front[:, [0, 2]])  # the front plane in true shape
    assert cube_drawings.cavalier()([[0.0, 2.0, 0.0]])[0] == pytest.approx((2 * k, 2 * k))
    steep = cube_drawings.cabinet(math.atan(2.0))
    assert steep([[0.0, 1.0, 0.0]])[0] == pytest.approx((0.5 / math.sqrt(5), 1 / math.sqrt(5)))
    with pytest.raises(InputError):
        cube_drawings.oblique(0.5, 0.0)


def test_in_viewport_workstation_transformation():
    m = cube_drawings.in_viewport(cube_drawings.cabinet(), (-1.0, 0.0, 3.0, 2.0), (400, 300))
    # the window 4 x 2 fills the width (100 px per unit), centred in height; t up → row down
    drawing = np.array([[-1.0, 0.0, 0.0], [3.0, 0.0, 2.0], [1.0, 0.0, 1.0]])  # y = 0: r, t = x, z
    assert m(drawing) == pytest.approx(np.array([[-0.5, 249.5], [399.5, 49.5], [199.5, 149.5]]))
    assert m.front_sign == 1


def test_cube_sheet_shows_four_drawings():
    sheet = cube_drawings.cube_projections(panel=200)
    assert sheet.shape == (400, 400, 3)
    for r in (0, 200):
        for c in (0, 200):
            panel = sheet[r + 40 : r + 190, c + 10 : c + 190]
            assert (panel < 250).mean() > 0.2  # a drawing, not a blank panel


# --------------------------------------------------------------------------- DEM


def test_dem_sample_is_bilinear():
    rng = np.random.default_rng(3)
    Z = rng.uniform(0, 50, (7, 9)).astype(np.float32)
    dem = ortho.Dem(Z, (2.0, 0.0, 0.0, -3.0, 100.0, 500.0))  # posts at x = 100 + 2j, y = 500 - 3i
    xs, ys = 100 + 2 * np.arange(9), 500 - 3 * np.arange(7)
    ref = RegularGridInterpolator((ys[::-1], xs), Z[::-1].astype(float))
    x, y = rng.uniform(100, 116, 200), rng.uniform(482, 500, 200)
    assert dem.sample(x, y) == pytest.approx(ref(np.column_stack([y, x])), abs=1e-4)
    assert dem.sample(xs[3], ys[5]) == pytest.approx(Z[5, 3])
    assert dem.sample(xs[-1], ys[-1]) == pytest.approx(Z[-1, -1])
    assert np.isnan(dem.sample([99.0, 117.0, 105.0], [490.0, 490.0, 501.0])).all()
    with_hole = Z.copy()
    with_hole[2, 2] = np.nan
    holed = ortho.Dem(with_hole, dem.world)
    assert np.isnan(holed.sample(xs[2] + 1, ys[2] - 1))
    assert np.isfinite(holed.sample(xs[4] + 1, ys[4] - 1))


def test_dem_sample_on_posts_ignores_no_data_neighbours_of_weight_zero():
    """0 · NaN is NaN: a post beside a no-data post (to its right, below, diagonal) keeps
    its own value, and so does the line between two valid posts; off-post points whose
    cell touches the hole are NaN."""
    Z = np.arange(30, dtype=np.float32).reshape(5, 6) * 1.5 + 10
    Z[2, 3] = np.nan
    world = (2.0, 0.0, 0.0, -3.0, 100.0, 500.0)  # posts at x = 100 + 2j, y = 500 - 3i
    dem = ortho.Dem(Z, world)
    cols, rows = np.meshgrid(np.arange(6.0), np.arange(5.0))
    x, y = dem.transform(cols, rows)
    got = dem.sample(x, y)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(Z))
    np.testing.assert_allclose(got[~np.isnan(Z)], Z[~np.isnan(Z)], rtol=1e-12)
    # the posts left of and above the hole: their cells' far corners are the hole
    assert dem.sample(*dem.transform(2.0, 2.0)) == pytest.approx(Z[2, 2])
    assert dem.sample(*dem.transform(3.0, 1.0)) == pytest.approx(Z[1, 3])
    assert dem.sample(*dem.transform(2.0, 1.0)) == pytest.approx(Z[1, 2])
    # on a line between two posts: NaN towards the hole, linear between two valid posts
    assert np.isnan(dem.sample(*dem.transform(2.5, 2.0)))
    assert dem.sample(*dem.transform(3.5, 1.0)) == pytest.approx((Z[1, 3] + Z[1, 4]) / 2)
    assert dem.sample(*dem.transform(2.0, 1.5)) == pytest.approx((Z[1, 2] + Z[2, 2]) / 2)
    assert dem.sample(*dem.transform(4.0, 2.5)) == pytest.approx((Z[2, 4] + Z[3, 4]) / 2)
    # off-post points in the four cells around the hole are NaN; the others are not
    for dc in (-0.5, 0.5):
        for dr in (-0.5, 0.5):
            assert np.isnan(dem.sample(*dem.transform(3 + dc, 2 + dr)))
            assert np.isnan(dem.sample(*dem.transform(3 + 0.9 * dc, 2 + 0.1 * dr)))
    assert np.isfinite(dem.sample(*dem.transform(1.5, 0.5)))
    # a coordinate a rounding error off a post counts as on it
    assert dem.sample(*dem.transform(2.0 + 1e-12, 2.0 - 1e-12)) == pytest.approx(Z[2, 2])


def test_dem_hole_voids_only_its_own_posts_in_an_orthophoto(tmp_path, hill):
    """A 5 x 5 no-data hole in the DEM's own grid leaves 25 output pixels without terrain,
    not 36 (the posts to its right and below were voided by 0 · NaN)."""
    mapping = ProjectiveMapping.fit(hill.object_points, hill.image_points)
    full = _hill_dem(hill)
    Z = full.elevation.copy()
    Z[40:45, 50:55] = -9999
    path = tmp_path / "dem.tif"
    cv2.imwrite(str(path), Z)
    write_world_file(path, full.world)
    dem = ortho.Dem.read(path, nodata=-9999)
    assert int(np.isnan(dem.elevation).sum()) == 25
    _, base = ortho.orthorectify_array(hill.image, mapping, full, full.grid())
    out, stats = ortho.orthorectify_array(hill.image, mapping, dem, dem.grid())
    assert stats.no_terrain - base.no_terrain == 25
    assert (out[40:45, 50:55] == 0).all()


def test_dem_grid_puts_pixel_centres_on_posts(tmp_path):
    dem = ortho.Dem(np.zeros((4, 5), np.float32), (2.0, 0.0, 0.0, -2.0, 11.0, 31.0))
    grid = dem.grid()
    assert (grid.width, grid.height, grid.res) == (5, 4, 2.0)
    assert grid.extent == (10.0, 24.0, 20.0, 32.0)
    assert grid.world_file == dem.world
    with pytest.raises(InputError, match="rotated or its posts are not square.*resolution"):
        ortho.Dem(np.zeros((4, 5)), (2.0, 0.5, 0.0, -2.0, 11.0, 31.0)).grid()


def test_dem_read_and_its_errors(tmp_path):
    Z = np.arange(12, dtype=np.float32).reshape(3, 4)
    Z[0, 0] = -9999
    path = tmp_path / "dem.tif"
    cv2.imwrite(str(path), Z)
    with pytest.raises(InputError, match="the DEM has no georeferencing: no world file"):
        ortho.Dem.read(path)
    write_world_file(path, (1.0, 0.0, 0.0, -1.0, 0.5, 2.5))
    dem = ortho.Dem.read(path, nodata=-9999)
    assert np.isnan(dem.elevation[0, 0]) and dem.elevation[2, 3] == 11
    assert dem.z_range == (1.0, 11.0)
    rgb = tmp_path / "rgb.tif"
    cv2.imwrite(str(rgb), np.zeros((3, 4, 3), np.uint8))
    write_world_file(rgb, (1.0, 0.0, 0.0, -1.0, 0.5, 2.5))
    with pytest.raises(InputError, match="single-band"):
        ortho.Dem.read(rgb)


def _hill_dem(hill):
    return ortho.Dem(hill.terrain.Z, hill.terrain.world)


def test_orthophoto_matches_truth_and_beats_a_flat_plane(hill):
    mapping = ProjectiveMapping.fit(hill.object_points, hill.image_points)
    grid = hill.texture_grid
    out, stats = ortho.orthorectify_array(hill.image, mapping, _hill_dem(hill), grid,
                                          background="transparent")
    valid = out[..., 3] == 255
    assert valid.mean() > 0.6
    ours = psnr(out[..., :3][valid], hill.texture[valid])
    plane = ortho.Plane.parse("z=mean", hill.object_points)
    flat = warp_array(hill.image, ortho.plane_homography(mapping, plane) @ grid.object_from_grid,
                      (grid.height, grid.width), background="transparent")
    both = valid & (flat[..., 3] == 255)
    assert ours > 24
    assert ours > psnr(flat[..., :3][both], hill.texture[both]) + 6
    assert stats.pixels == grid.pixels
    assert stats.seen + stats.hidden + stats.outside + stats.no_terrain == grid.pixels
    # a hard image edge, as in a warp: exactly the pixels seen are opaque
    assert int((out[..., 3] > 0).sum()) == stats.seen
    assert set(np.unique(out[..., 3]).tolist()) <= {0, 255}


def _truth_visibility(hill, grid):
    """Visible and hidden output pixels from the ray-cast image: a pixel's terrain point is
    visible when the first hit of the image pixel it projects to is that point, hidden when
    the hit is more than 4 m nearer the camera."""
    jj, ii = np.meshgrid(np.arange(grid.width), np.arange(grid.height))
    x = grid.xmin + (jj.ravel() + 0.5) * grid.res
    y = grid.ymax - (ii.ravel() + 0.5) * grid.res
    z = hill.terrain.height(x, y)
    X = np.column_stack([x, y, z])
    p = hill.camera.project(np.nan_to_num(X))
    h, w = hill.hits.shape[:2]
    inside = np.isfinite(z) & (p[:, 0] >= 0) & (p[:, 0] <= w - 1) & (p[:, 1] >= 0) & (
        p[:, 1] <= h - 1)
    c = np.clip(np.round(p[:, 0]).astype(int), 0, w - 1)
    r = np.clip(np.round(p[:, 1]).astype(int), 0, h - 1)
    hit = hill.hits[r, c]
    to_point = np.linalg.norm(X - hill.camera.centre, axis=1)
    to_hit = np.linalg.norm(hit - hill.camera.centre, axis=1)
    visible = inside & (np.linalg.norm(hit - X, axis=1) < 1.5)
    hidden = inside & (to_hit < to_point - 4)
    return visible.reshape(grid.height, grid.width), hidden.reshape(grid.height, grid.width)


def test_hidden_terrain_becomes_background(hill):
    mapping = ProjectiveMapping.fit(hill.object_points, hill.image_points)
    grid = hill.texture_grid
    dem = _hill_dem(hill)
    out, stats = ortho.orthorectify_array(hill.image, mapping, dem, grid,
                                          background="transparent")
    visible, hidden = _truth_visibility(hill, grid)
    assert hidden.sum() > 3000  # the hill hides much of the ground behind it
    alpha = out[..., 3]
    assert (alpha[hidden] == 0).mean() > 0.97
    assert (alpha[visible] > 0).mean() > 0.99
    assert stats.hidden == pytest.approx(hidden.sum(), rel=0.05)
    kept, st = ortho.orthorectify_array(hill.image, mapping, dem, grid,
                                        background="transparent", visibility=False)
    assert st.hidden == 0
    assert (kept[..., 3][hidden] == 255).mean() > 0.97  # shows the hill in front instead


def test_visibility_of_a_camera_at_infinity():
    """A parallel view from the south, 45° down, over a 10 m wall along x whose top runs at
    y = 23.5..24.5 m: the ground behind it is hidden up to y = 24.5 + 10, seen beyond."""
    y_of_row = 59.5 - np.arange(60)
    Z = np.zeros((60, 60), np.float32)
    Z[(y_of_row > 23) & (y_of_row < 25)] = 10.0
    dem = ortho.Dem(Z, (1.0, 0.0, 0.0, -1.0, 0.5, 59.5))
    cam = Camera((30.0, -1000.0, 1000.0), -math.pi / 4, 0.0, 0.0, 1.0)
    mapping = resection.camera_mapping(cam, parallel=True, frame=PixelFrame(200, 200, 1.0))
    src = np.full((200, 200), 200, np.uint8)
    out, stats = ortho.orthorectify_array(src, mapping, dem, dem.grid())
    behind = (y_of_row > 25.0) & (y_of_row < 33.0)
    beyond = y_of_row > 36.0
    before = y_of_row < 22.0
    assert (out[behind, 5:55] == 0).all()
    assert (out[beyond, 5:55] == 200).all()
    assert (out[before, 5:55] == 200).all()
    assert stats.hidden >= behind.sum() * 60


def test_bgra_orthophoto_needs_no_full_size_float_buffer(hill):
    """A BGRA source is premultiplied one tile's crop at a time: its peak memory stays near
    a BGR source's, not 4 float32 bytes x 4 channels x its pixels above it."""
    mapping = ProjectiveMapping.fit(hill.object_points, hill.image_points)
    dem = _hill_dem(hill)
    h, w = hill.image.shape[:2]
    bgr = cv2.resize(hill.image, (3 * w, 3 * h), interpolation=cv2.INTER_LINEAR)
    bgra = np.dstack([bgr, np.full(bgr.shape[:2], 255, np.uint8)])
    grid = OutputGrid.from_resolution(hill.texture_grid.extent, 0.25)  # crops of a tile: small
    peaks = []
    for src in (bgr, bgra):
        tracemalloc.start()
        try:
            out, _ = ortho.orthorectify_array(src, mapping, dem, grid, tile=128,
                                              source_from_image=np.diag([3.0, 3.0, 1.0]),
                                              image_size=(w, h), visibility=False)
            peaks.append(tracemalloc.get_traced_memory()[1] - out.nbytes)
        finally:
            tracemalloc.stop()
    assert out.shape[2] == 4
    assert peaks[1] < 2 * peaks[0] + bgra.nbytes, peaks  # not + 16 bytes per source pixel


def test_tiles_and_split_footprints_do_not_change_the_result(hill, monkeypatch):
    mapping = ProjectiveMapping.fit(hill.object_points, hill.image_points)
    dem = _hill_dem(hill)
    grid = hill.texture_grid
    whole, _ = ortho.orthorectify_array(hill.image, mapping, dem, grid, tile=4096)
    tiled, _ = ortho.orthorectify_array(hill.image, mapping, dem, grid, tile=37)
    calls = []
    remap = cv2.remap

    def counting_remap(src, *args, **kwargs):
        calls.append(src.shape)
        return remap(src, *args, **kwargs)

    monkeypatch.setattr(sampler, "SHRT_MAX", 60)  # footprints of 60 px and more are split
    monkeypatch.setattr(sampler.cv2, "remap", counting_remap)
    split, _ = ortho.orthorectify_array(hill.image, mapping, dem, grid, tile=50)
    assert len(calls) > 16 and max(max(shape[:2]) for shape in calls) < 60
    for other in (tiled, split):
        # the same up to the 1/32 pixel rounding of float32 coordinates relative to a crop
        diff = np.abs(other.astype(int) - whole.astype(int))
        assert (diff <= 1).mean() > 0.999 and diff.mean() < 0.02


def test_remap_samples_at_fixed_point_coordinates(hill):
    """Against one cv2.remap of the whole grid with float maps built here from the paper's
    formulas and rounded to OpenCV's fixed-point 1/32 pixel (visibility off)."""
    mapping = ProjectiveMapping.fit(hill.object_points, hill.image_points)
    dem = _hill_dem(hill)
    grid = hill.texture_grid
    out, _ = ortho.orthorectify_array(hill.image, mapping, dem, grid, visibility=False)
    jj, ii = np.meshgrid(np.arange(grid.width), np.arange(grid.height))
    x = grid.xmin + (jj + 0.5) * grid.res
    y = grid.ymax - (ii + 0.5) * grid.res
    X = np.stack([x, y, dem.sample(x, y)], axis=-1).reshape(-1, 3)
    a1, a2, a3, b1, b2, b3, c1, c2, c3, a0, b0 = mapping.params
    D = 1 + X @ (c1, c2, c3)
    maps = [np.round(32 * np.nan_to_num(v, nan=-1e4).reshape(x.shape)) / 32
            for v in ((a0 + X @ (a1, a2, a3)) / D, (b0 + X @ (b1, b2, b3)) / D)]
    ref = cv2.remap(hill.image, maps[0].astype(np.float32), maps[1].astype(np.float32),
                    cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    # a hard image edge: background where the point falls outside the pixel edges
    h, w = hill.image.shape[:2]
    col, row = ((a0 + X @ (a1, a2, a3)) / D).reshape(x.shape), ((b0 + X @ (b1, b2, b3)) / D
                                                                 ).reshape(x.shape)
    outside = ~((D.reshape(x.shape) > 0) & (col >= -0.5) & (col <= w - 0.5) & (row >= -0.5)
                & (row <= h - 0.5))
    ref[outside] = 0
    diff = np.abs(out.astype(int) - ref.astype(int))
    assert (diff <= 1).mean() > 0.999 and diff.mean() < 0.05


def test_dem_grid_planning(hill):
    mapping = ProjectiveMapping.fit(hill.object_points, hill.image_points)
    dem = _hill_dem(hill)
    assert ortho.plan_dem_grid(dem, mapping, hill.object_points) == dem.grid()
    fine = ortho.plan_dem_grid(dem, mapping, hill.object_points,
                                GridOptions(extent=None, resolution=0.5))
    assert (fine.width, fine.height, fine.extent) == (400, 400, (0.0, 0.0, 200.0, 200.0))
    pts = ortho.plan_dem_grid(dem, mapping, hill.object_points, GridOptions())
    assert pts.xmin == pytest.approx(hill.object_points[:, 0].min())
    seen = ortho.plan_dem_grid(dem, mapping, hill.object_points,
                               GridOptions(extent="image"), image_size=(400, 300))
    assert 0 <= seen.xmin < 40 and seen.ymax == pytest.approx(200.0)
    far = OutputGrid.from_resolution((1000, 1000, 1100, 1100), 5.0)
    out, stats = ortho.orthorectify_array(hill.image, mapping, dem, far)
    assert stats.seen == 0 and stats.no_terrain == far.pixels
    assert not out.any()
