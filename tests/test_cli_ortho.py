"""`rectify ortho` end to end on files: façades of a building corner from one set of 3D
points, an orthophoto over a DEM against the true orthophoto and a flat-plane
rectification, hidden terrain, world files, every error, and the shipped samples."""

from __future__ import annotations

import importlib.util
import json
import shutil
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import invoke, psnr

import rectify.cli.ortho  # noqa: F401  (registers the command)
from rectify import georef
from rectify.warp import warp_array

ROOT = Path(__file__).parents[1]
_spec = importlib.util.spec_from_file_location(
    "make_ortho_samples", ROOT / "samples" / "make_ortho_samples.py")
scenes = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = scenes
_spec.loader.exec_module(scenes)

CRS = "EPSG:32633"


@pytest.fixture(scope="module")
def building(tmp_path_factory):
    d = tmp_path_factory.mktemp("building")
    scene = scenes.building_scene(size=(480, 360), res=0.04, noise=0.1)
    cv2.imwrite(str(d / "b.png"), scene.image)
    scenes.write_points_csv(d / "b.csv", scene.names, scene.object_points, scene.image_points)
    return scene, d / "b.png", d / "b.csv"


@pytest.fixture(scope="module")
def hill(tmp_path_factory):
    d = tmp_path_factory.mktemp("hill")
    scene = scenes.hill_scene()
    cv2.imwrite(str(d / "h.png"), scene.image)
    pts = scenes.write_points_csv(d / "h.csv", scene.names, scene.object_points,
                                  scene.image_points)
    pts.write_text(f"#CRS: {CRS}\n" + pts.read_text())
    dem = d / "dem.tif"
    cv2.imwrite(str(dem), scene.terrain.Z)
    georef.write_world_file(dem, scene.terrain.world)
    return scene, d / "h.png", pts, dem


def ortho(runner, *args):
    return invoke(runner, "ortho", *args)


def failed(result, out, *words):
    """Exit 1, one ``error:`` line naming ``words``, and no output file."""
    lines = result.stderr.strip().splitlines()
    assert result.exit_code == 1, result.stderr
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    for w in words:
        assert w in lines[0]
    assert not Path(out).exists()
    return lines[0]


# --------------------------------------------------------------------------- planes


@pytest.mark.parametrize(("name", "plane", "extent"), [
    ("south", "y=0", "0,0,12,8"), ("east", "x=12", "0,0,9,8")])
def test_facades_from_one_set_of_3d_points(tmp_path, runner, building, name, plane, extent):
    scene, img, pts = building
    out = tmp_path / f"{name}.png"
    r = ortho(runner, img, pts, "-o", out, "--plane", plane, "--extent", extent,
              "--resolution", "0.04")
    assert r.exit_code == 0, r.stderr
    facade = scene.facades[name]
    got = cv2.imread(str(out))
    assert got.shape == facade.texture.shape
    grid = facade.grid
    true = warp_array(cv2.imread(str(img)), facade.homography(scene.camera.P)
                      @ grid.object_from_grid, (grid.height, grid.width))
    inner = (slice(4, -4), slice(4, -4))
    ours = psnr(got[inner], facade.texture[inner])
    assert ours > 28
    assert ours > psnr(true[inner], facade.texture[inner]) - 1.0
    assert psnr(got[inner], np.roll(facade.texture, 1, axis=0)[inner]) < ours - 3


def test_three_point_plane_and_default_extent(tmp_path, runner, building):
    scene, img, pts = building
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    report = tmp_path / "a.json"
    r = ortho(runner, img, pts, "-o", a, "--plane", "y=0", "--report", report)
    assert r.exit_code == 0, r.stderr
    r = ortho(runner, img, pts, "-o", b, "--plane", "0,0,0:1,0,0:0,0,1")
    assert r.exit_code == 0, r.stderr
    assert np.array_equal(cv2.imread(str(a)), cv2.imread(str(b)))
    doc = json.loads(report.read_text())
    south = scene.object_points[scene.object_points[:, 1] == 0]
    assert doc["extent_from"] == "points on the plane"
    assert doc["grid"]["extent"][0] == pytest.approx(south[:, 0].min())
    assert doc["grid"]["extent"][3] == pytest.approx(south[:, 2].max())
    assert doc["plane"]["normal"] == pytest.approx([0, -1, 0])
    assert doc["camera"]["position"] == pytest.approx([21.0, -11.0, 1.7], abs=0.1)
    assert doc["adjustment"]["model"] == "11-parameter"


def test_world_file_in_plane_coordinates(tmp_path, runner, building):
    _, img, pts = building
    out = tmp_path / "south.png"
    r = ortho(runner, img, pts, "-o", out, "--plane", "y=0", "--extent", "2,1,10,7",
              "--resolution", "0.05", "--world-file")
    assert r.exit_code == 0, r.stderr
    # u = x, v = z: the centre of the upper-left pixel at (2.025, 6.975)
    assert georef.read_world_file(out).to_world_file() == pytest.approx(
        (0.05, 0, 0, -0.05, 2.025, 6.975))
    assert not out.with_suffix(".prj").exists()


# --------------------------------------------------------------------------- DEM


def test_orthophoto_beats_flat_plane(tmp_path, runner, hill):
    scene, img, pts, dem = hill
    grid = ("--extent", "0,0,200,200", "--resolution", "1", "--background", "transparent")
    ours, flat = tmp_path / "ortho.png", tmp_path / "flat.png"
    r = ortho(runner, img, pts, "-o", ours, "--dem", dem, *grid)
    assert r.exit_code == 0, r.stderr
    r = ortho(runner, img, pts, "-o", flat, "--plane", "z=mean", *grid)
    assert r.exit_code == 0, r.stderr
    a, b = (cv2.imread(str(p), cv2.IMREAD_UNCHANGED) for p in (ours, flat))
    assert a.shape == b.shape == (200, 200, 4)
    va, vb = a[..., 3] == 255, b[..., 3] == 255
    good = psnr(a[..., :3][va], scene.texture[va])
    assert good > 24
    both = va & vb
    assert psnr(b[..., :3][both], scene.texture[both]) < good - 6
    assert psnr(a[..., :3][both], scene.texture[both]) > good - 1


def test_hidden_terrain_is_background(tmp_path, runner, hill):
    _, img, pts, dem = hill
    seen, kept = tmp_path / "seen.png", tmp_path / "kept.png"
    args = ("--dem", dem, "--background", "transparent")
    assert ortho(runner, img, pts, "-o", seen, *args).exit_code == 0
    assert ortho(runner, img, pts, "-o", kept, *args, "--no-visibility").exit_code == 0
    a, b = (cv2.imread(str(p), cv2.IMREAD_UNCHANGED)[..., 3] for p in (seen, kept))
    # DEM grid: 2 m posts, row 0 at y = 199; behind the hill's top (100, 112): y 150..190
    behind = (slice(5, 25), slice(45, 56))
    front = (slice(55, 80), slice(45, 56))
    assert (a[behind] == 0).all() and (b[behind] == 255).all()
    assert (a[front] == 255).all()


def test_dem_default_grid_world_file_and_prj(tmp_path, runner, hill):
    _, img, pts, dem = hill
    out = tmp_path / "o.tif"
    report = tmp_path / "o.json"
    r = ortho(runner, img, pts, "-o", out, "--dem", dem, "--world-file", "--report", report)
    assert r.exit_code == 0, r.stderr
    assert "100 x 100 px" in r.stderr
    assert georef.read_world_file(out) == georef.read_world_file(dem)  # pixels on posts
    assert out.with_suffix(".prj").read_text().strip() == CRS
    doc = json.loads(report.read_text())
    assert doc["pixels"]["hidden"] > 500 and doc["pixels"]["seen"] > 5000
    assert doc["dem"]["shape"] == [100, 100]


# --------------------------------------------------------------------------- errors


def test_coplanar_points_say_use_warp(tmp_path, runner, building):
    scene, img, _ = building
    south = scene.object_points[:, 1] == 0
    pts = scenes.write_points_csv(tmp_path / "flat.csv", np.array(scene.names)[south],
                                  scene.object_points[south], scene.image_points[south])
    out = tmp_path / "o.png"
    failed(ortho(runner, img, pts, "-o", out, "--plane", "y=0"), out, "coplanar",
           "rectify warp")


def test_2d_points_say_use_warp(tmp_path, runner, building):
    scene, img, _ = building
    pts = tmp_path / "2d.csv"
    pts.write_text("col,row,x,y\n" + "".join(
        f"{c},{r},{x},{z}\n" for (c, r), (x, _, z) in zip(scene.image_points,
                                                       scene.object_points)))
    out = tmp_path / "o.png"
    failed(ortho(runner, img, pts, "-o", out, "--plane", "y=0"), out, "2D", "rectify warp")


def test_fewer_than_six_points(tmp_path, runner, building):
    scene, img, _ = building
    pick = [0, 1, 7, 8, 9]
    pts = scenes.write_points_csv(tmp_path / "five.csv", np.array(scene.names)[pick],
                                  scene.object_points[pick], scene.image_points[pick])
    out = tmp_path / "o.png"
    failed(ortho(runner, img, pts, "-o", out, "--plane", "y=0"), out, "5 enabled",
           "at least 6")


@pytest.mark.parametrize(("plane", "extent", "words"), [
    ("0,0,0:-1,0,0:0,0,1", None, ("seen from behind", "mirrored")),
    ("z=1.7", None, ("edge-on",)),
    ("y=0", "100,100,110,110", ("outside what the camera saw",)),
])
def test_plane_errors(tmp_path, runner, building, plane, extent, words):
    _, img, pts = building
    out = tmp_path / "o.png"
    extra = () if extent is None else ("--extent", extent)
    failed(ortho(runner, img, pts, "-o", out, "--plane", plane, *extra), out, *words)


def test_dem_without_georeferencing(tmp_path, runner, hill):
    _, img, pts, dem = hill
    bare = tmp_path / "bare.tif"
    shutil.copy(dem, bare)
    out = tmp_path / "o.png"
    failed(ortho(runner, img, pts, "-o", out, "--dem", bare), out, "no georeferencing",
           "bare.tfw")


def test_dem_outside_what_the_camera_saw(tmp_path, runner, hill):
    scene, img, pts, _ = hill
    far = tmp_path / "far.tif"
    cv2.imwrite(str(far), scene.terrain.Z)
    A, D, B, E, C, F = scene.terrain.world
    georef.write_world_file(far, (A, D, B, E, C + 10_000, F))
    out = tmp_path / "o.png"
    failed(ortho(runner, img, pts, "-o", out, "--dem", far), out,
           "outside what the camera saw")


def test_existing_output_is_kept(tmp_path, runner, building):
    _, img, pts = building
    out = tmp_path / "o.png"
    out.write_bytes(b"keep")
    r = ortho(runner, img, pts, "-o", out, "--plane", "y=0")
    assert r.exit_code == 1 and "exists already" in r.stderr
    assert out.read_text() == "keep"
    r = ortho(runner, img, pts, "-o", out, "--plane", "y=0", "--overwrite")
    assert r.exit_code == 0, r.stderr
    assert cv2.imread(str(out)) is not None


@pytest.mark.parametrize("args", [
    (), ("--plane", "y=0", "--dem", "d.tif"), ("--plane", "w=3"), ("--plane", "1,2:3"),
    ("--plane", "y=0", "--resolution", "1", "--size", "100"),
])
def test_usage_errors(tmp_path, runner, building, args):
    _, img, pts = building
    out = tmp_path / "o.png"
    r = ortho(runner, img, pts, "-o", out, *args)
    assert r.exit_code == 2
    assert not out.exists()


def usage_error(result, out, option, *words):
    """Exit 2, one ``error:`` line naming ``option`` and ``words``, and no output file."""
    lines = result.stderr.strip().splitlines()
    assert result.exit_code == 2, result.stderr
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert f"Invalid value for {option}:" in lines[0], lines[0]
    for w in words:
        assert w in lines[0], lines[0]
    assert not Path(out).exists()


@pytest.mark.parametrize(("args", "option", "words"), [
    (("--resolution", "0"), "--resolution", ("expected a positive number, got 0",)),
    (("--resolution", "-1"), "--resolution", ("got -1",)),
    (("--resolution", "nan"), "--resolution", ("got nan",)),
    (("--extent", "3,2,1,4"), "--extent", ("XMIN < XMAX",)),
    (("--interp", "bicubic"), "--interp", ("'bicubic'",)),
    (("--background", "red"), "--background", ("'red'",)),
    (("--max-pixels", "0"), "--max-pixels", ()),
])
@pytest.mark.parametrize("surface", ["plane", "dem"])
def test_out_of_range_values_are_usage_errors(tmp_path, runner, building, hill, args, option,
                                              words, surface):
    if surface == "plane":
        _, img, pts = building
        where = ("--plane", "y=0")
    else:
        _, img, pts, dem = hill
        where = ("--dem", dem)
    out = tmp_path / "o.png"
    usage_error(ortho(runner, img, pts, "-o", out, *where, *args), out, option, *words)


@pytest.mark.parametrize(("args", "option"), [
    (("--nodata", "5"), "--nodata"), (("--no-visibility",), "--no-visibility"),
    (("--nodata", "-9999", "--no-visibility"), "--nodata"),
])
def test_dem_options_without_dem_are_usage_errors(tmp_path, runner, building, args, option):
    _, img, pts = building
    out = tmp_path / "o.png"
    usage_error(ortho(runner, img, pts, "-o", out, "--plane", "y=0", *args), out, option,
                "applies only with --dem")


def test_help_explains_when_to_use_ortho(runner):
    r = invoke(runner, "ortho", "--help")
    assert r.exit_code == 0
    text = " ".join(r.stdout.split())
    assert "rectify warp" in text and "--plane" in text and "--dem" in text


# --------------------------------------------------------------------------- samples


def test_readme_commands_on_the_shipped_samples(tmp_path, runner):
    s = ROOT / "samples"
    south, east = tmp_path / "south.png", tmp_path / "east.png"
    ortho_png, flat = tmp_path / "hill_ortho.png", tmp_path / "hill_flat.png"
    runs = [
        (s / "ortho_building.jpg", s / "ortho_building.csv", "-o", south, "--plane", "y=0",
         "--resolution", "0.02"),
        (s / "ortho_building.jpg", s / "ortho_building.csv", "-o", east, "--plane", "x=12",
         "--resolution", "0.02"),
        (s / "ortho_hill.jpg", s / "ortho_hill.csv", "-o", ortho_png, "--dem",
         s / "ortho_hill_dem.tif", "--resolution", "0.5", "--background", "transparent"),
        (s / "ortho_hill.jpg", s / "ortho_hill.csv", "-o", flat, "--plane", "z=mean",
         "--extent", "0,0,200,200", "--resolution", "0.5", "--background", "transparent"),
    ]
    for args in runs:
        r = ortho(runner, *args)
        assert r.exit_code == 0, r.stderr
    assert cv2.imread(str(ortho_png), cv2.IMREAD_UNCHANGED).shape == (400, 400, 4)
    sheet = cv2.imread(str(s / "cube_projections.png"))
    assert sheet.shape == (800, 800, 3)
    total = sum(p.stat().st_size for p in s.glob("*") if p.name.startswith(("ortho_", "cube_")))
    assert total < 1_000_000


# --------------------------------------------------------------------------- nothing lost


def _shifted_points(path, src, shift):
    """The control points with their image columns moved by ``shift`` pixels."""
    lines = src.read_text().splitlines()
    head = next(i for i, line in enumerate(lines) if line and not line.startswith("#"))
    cols = lines[head].split(",")
    k = cols.index("col")
    out = lines[:head + 1]
    for line in lines[head + 1:]:
        f = line.split(",")
        if len(f) > k and not line.startswith("#"):
            f[k] = repr(float(f[k]) + shift)
        out.append(",".join(f))
    path.write_text("\n".join(out) + "\n")
    return path


@pytest.mark.parametrize("extent", [[], ["--extent", "image"]])
def test_dem_points_beside_the_image_are_background_only(tmp_path, runner, hill, extent):
    """Every control point 5000 px beside the image: nothing of the DEM is seen; refused
    (before the orthophoto is allocated) rather than an all-black image with exit 0."""
    _, img, pts, dem = hill
    far = _shifted_points(tmp_path / "far.csv", pts, 5000.0)
    out = tmp_path / "o.png"
    failed(ortho(runner, img, far, "-o", out, "--dem", dem, *extent), out,
           "outside what the camera saw")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["far.csv"]


def test_plane_points_beside_the_image_are_background_only(tmp_path, runner, building):
    _, img, pts = building
    far = _shifted_points(tmp_path / "far.csv", pts, 5000.0)
    out = tmp_path / "o.png"
    failed(ortho(runner, img, far, "-o", out, "--plane", "y=0", "--resolution", "0.05"), out,
           "would be background only")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["far.csv"]


def test_a_dem_or_image_over_the_pixel_limit_is_refused(tmp_path, runner, hill):
    _, img, pts, dem = hill
    out = tmp_path / "o.png"
    line = failed(ortho(runner, img, pts, "-o", out, "--dem", dem, "--max-pixels", "0.001"),
                  out, "MP on pixels decoded; raise --max-pixels to read it")
    assert line.startswith(f"error: {dem}: the image is ")
    assert list(tmp_path.iterdir()) == []


def test_report_and_image_appear_together(tmp_path, runner, building, monkeypatch):
    import rectify.jobs

    _, img, pts = building
    out, report = tmp_path / "o.png", tmp_path / "r.json"

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(rectify.jobs, "report_text", interrupt)
    r = ortho(runner, img, pts, "-o", out, "--plane", "y=0", "--report", report)
    assert r.exit_code == 130 and list(tmp_path.iterdir()) == []
    monkeypatch.undo()
    r = ortho(runner, img, pts, "-o", out, "--plane", "y=0", "--report", report)
    assert r.exit_code == 0, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o.png", "r.json"]
