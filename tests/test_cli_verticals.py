"""`rectify verticals` end to end, through the typer app in-process."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import invoke
from test_verticals import (
    NO_CONSENSUS,
    RANDOM_F,
    RANDOM_SIZE,
    F,
    files,
    p90,
    pillow_jpeg,
    read,
    render,
    strokes,
    vertical_deviations,
    write,
)

import rectify.cli.verticals  # noqa: F401  (registers the command on the app)
from rectify import camera
from rectify import verticals as vt
from rectify.camera import PixelFrame
from rectify.image.exif import Exif
from rectify.jobs import WarpOptions, correct_file


def plain(text: str) -> str:
    """Usage-error text without the panel rich draws around it, on one line."""
    return " ".join(text.translate({ord(c): " " for c in "│╭╮╰╯─"}).split())


@pytest.fixture
def facade(tmp_path):
    return write(tmp_path / "facade.png", render(800, 600, F, 20, 3))


def test_manual_command_equals_the_library(tmp_path, runner, facade):
    out = tmp_path / "out.png"
    r = invoke(runner, "verticals", facade, "-o", out, "--tilt", "20", "--roll", "3",
               "--focal-px", F, "--background", "transparent")
    assert r.exit_code == 0, r.stderr
    assert "tilt 20.000° (given), roll 3.000° (given); focal length 700.0 px (focal_px)" \
        in r.stderr
    assert "pan" not in r.stderr
    lib = correct_file(facade, tmp_path / "lib.png", tilt=math.radians(20),
                          roll=math.radians(3), focal_px=F,
                          options=WarpOptions(background="transparent"))
    got = read(out)
    np.testing.assert_array_equal(got, read(lib.warp.output))
    assert f"wrote {out} ({lib.grid.width} x {lib.grid.height} px)" in r.stderr
    assert p90(vertical_deviations(got, got[..., 3])) <= 0.25


def test_auto_command_reports_the_estimate(tmp_path, runner, facade):
    out, rep = tmp_path / "auto.jpg", tmp_path / "auto.json"
    r = invoke(runner, "verticals", facade, "-o", out, "--auto", "--focal-px", F,
               "--report", rep, "--quality", "90")
    assert r.exit_code == 0, r.stderr
    doc = json.loads(rep.read_text())
    assert doc["mode"] == "auto"
    assert doc["tilt"]["deg"] == pytest.approx(20.0, abs=0.5)
    assert doc["roll"]["deg"] == pytest.approx(3.0, abs=0.5)
    assert doc["tilt"]["rad"] == pytest.approx(math.radians(doc["tilt"]["deg"]))
    vp = doc["vertical_vanishing_point"]
    assert vp["supporting"] >= 20 and vp["spread_deg"] < 0.5
    assert f"tilt {doc['tilt']['deg']:.3f}° (estimated)" in r.stderr
    assert (f"vertical lines: {vp['supporting']} of {vp['candidates']} near-vertical "
            f"segments support the vanishing point, spread {vp['spread_deg']:.3f}°") in r.stderr
    assert doc["output"]["output"] == str(out)
    assert cv2.imread(str(out)).shape[:2] == (doc["grid"]["height"], doc["grid"]["width"])


def test_auto_with_pan(tmp_path, runner):
    img = write(tmp_path / "turned.png", render(800, 600, F, 18, -2, gamma_deg=-12))
    r = invoke(runner, "verticals", img, "--dry-run", "--auto", "--pan", "auto",
               "--focal-px", F)
    assert r.exit_code == 0, r.stderr
    found = re.search(r"pan (-?\d+\.\d+)° \(estimated\)", r.stderr)
    assert found, r.stderr
    assert float(found.group(1)) == pytest.approx(12.0, abs=0.5)  # ε = -γ
    assert "horizontal lines:" in r.stderr
    assert files(tmp_path) == ["turned.png"]


def test_dry_run_writes_nothing(tmp_path, runner, facade):
    r = invoke(runner, "verticals", facade, "-o", tmp_path / "out.png", "--auto",
               "--focal-px", F, "--dry-run", "--crop")
    assert r.exit_code == 0, r.stderr
    assert "dry run: the output would be" in r.stderr
    assert files(tmp_path) == ["facade.png"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--tilt", "20", "--auto"), "give --tilt or --auto, not both"),
        (("--auto", "--roll", "2"), "--auto estimates the roll"),
        (("--focal-px", "700"), "give the camera's tilt (--tilt DEG) or --auto"),
        (("--tilt", "20", "--focal-mm", "24"), "--focal-mm and --sensor-width-mm go together"),
        (("--tilt", "20", "--sensor-width-mm", "36"),
         "--focal-mm and --sensor-width-mm go together"),
        (("--tilt", "20", "--focal-px", "700", "--focal-mm", "24", "--sensor-width-mm", "36"),
         "give --focal-px or --focal-mm with --sensor-width-mm, not both"),
        (("--tilt", "20", "--pan", "left"), "expected an angle in degrees or 'auto', got 'left'"),
        (("--tilt", "20", "--strength", "1.5"), "expected a value in 0..1, got 1.5"),
        (("--tilt", "twenty"), "'twenty' is not a valid float"),
    ],
)
def test_usage_errors_exit_2(tmp_path, runner, facade, args, message):
    r = invoke(runner, "verticals", facade, "-o", tmp_path / "out.png", *args)
    assert r.exit_code == 2
    assert message in plain(r.stderr)
    assert files(tmp_path) == ["facade.png"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--aspect", "0"), "Invalid value for --aspect: expected a positive number, got 0"),
        (("--aspect", "-1"), "Invalid value for --aspect: expected a positive number, got -1"),
        (("--aspect", "nan"), "Invalid value for --aspect: expected a finite number, got nan"),
        (("--tilt", "95"), "Invalid value for --tilt: expected an angle with |tilt| < 90°, "
         "got 95°"),
        (("--tilt", "90"), "Invalid value for --tilt: expected an angle with |tilt| < 90°, "
         "got 90°"),
        (("--tilt", "-90"), "Invalid value for --tilt"),
        (("--tilt", "nan"), "Invalid value for --tilt"),
        (("--pan", "90"), "Invalid value for --pan: expected an angle with |pan| < 90°, got "
         "90°"),
        (("--pan", "-120"), "Invalid value for --pan"),
        (("--pan", "inf"), "Invalid value for --pan"),
        (("--roll", "nan"), "Invalid value for --roll: expected a finite number, got nan"),
        (("--focal-px", "-5"), "Invalid value for --focal-px: expected a positive number, "
         "got -5"),
        (("--focal-px", "0"), "Invalid value for --focal-px"),
        (("--focal-mm", "0", "--sensor-width-mm", "36"), "Invalid value for --focal-mm"),
        (("--focal-mm", "24", "--sensor-width-mm", "-36"), "Invalid value for --sensor-width-mm"),
        (("--strength", "-1"), "Invalid value for --strength: expected a value in 0..1, got -1"),
        (("--strength", "nan"), "Invalid value for --strength: expected a finite number, got nan"),
        (("--max-pixels", "0"), "Invalid value for --max-pixels"),
        (("--interp", "bicubic"), "Invalid value for --interp"),
        (("--background", "red"), "Invalid value for --background"),
    ],
)
def test_out_of_range_values_are_usage_errors(tmp_path, runner, facade, args, message):
    """Values the library would refuse are usage errors naming the option, on one line."""
    given = dict(zip(args[::2], args[1::2]))
    base = ["--tilt", "20"] if "--tilt" not in given else []
    if not {"--focal-px", "--focal-mm"} & given.keys():
        base += ["--focal-px", F]
    r = invoke(runner, "verticals", facade, "-o", tmp_path / "out.png", *base, *args)
    assert r.exit_code == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert message in lines[0]
    assert "Traceback" not in r.stderr
    assert files(tmp_path) == ["facade.png"]


def test_output_required_without_dry_run(tmp_path, runner, facade):
    r = invoke(runner, "verticals", facade, "--tilt", "20", "--focal-px", F)
    assert r.exit_code == 2
    assert "an output image is required (or --dry-run)" in plain(r.stderr)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--tilt", "60", "--focal-px", "300"),
         "error: the correction's horizon crosses the image 173 px from its centre, so the "
         "corrected image would fold"),
    ],
)
def test_errors_exit_1_with_one_line(tmp_path, runner, facade, args, message):
    r = invoke(runner, "verticals", facade, "-o", tmp_path / "out.png", *args)
    assert r.exit_code == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(message.format(img=facade))
    assert files(tmp_path) == ["facade.png"]


def test_unknown_focal_length_is_found_or_assumed_and_said(tmp_path, runner, facade):
    """No focal length given nor in the file: the turned façade's vanishing points give it
    (700 px rendered); the square-on façade (and given angles) get 28 mm-equivalent,
    800 x 600 px · 28 / 43.27 mm = 647.2 px, with the reason on its own line."""
    turned = write(tmp_path / "turned.png", render(800, 600, F, 18, -2, gamma_deg=-15))
    rep = tmp_path / "turned.json"
    r = invoke(runner, "verticals", turned, "--auto", "--dry-run", "--report", rep)
    assert r.exit_code == 0, r.stderr
    doc = json.loads(rep.read_text())
    assert doc["focal_source"] == "vanishing points" and doc["focal_note"] is None
    assert doc["focal_px"] == pytest.approx(F, rel=0.01)
    assert f"; focal length {doc['focal_px']:.1f} px (vanishing points)\n" in r.stderr
    assert "no focal length from the image" not in r.stderr
    r = invoke(runner, "verticals", facade, "--auto", "--dry-run")
    assert r.exit_code == 0, r.stderr
    lines = r.stderr.splitlines()
    assert lines[0].endswith("; focal length 647.2 px (28 mm-equivalent (assumed))"), lines
    assert lines[1].startswith("no focal length from the image: the horizontal lines are "
                               "nearly parallel (convergence "), lines
    r = invoke(runner, "verticals", facade, "-o", tmp_path / "out.png", "--tilt", "20")
    assert r.exit_code == 0, r.stderr
    assert r.stderr.startswith("tilt 20.000° (given), roll 0.000° (given); focal length "
                               "647.2 px (28 mm-equivalent (assumed))\nwrote "), r.stderr
    assert files(tmp_path) == ["facade.png", "out.png", "turned.json", "turned.png"]


def test_too_few_lines_exit_1(tmp_path, runner):
    blank = write(tmp_path / "blank.png", np.full((600, 800, 3), 128, np.uint8))
    r = invoke(runner, "verticals", blank, "-o", tmp_path / "out.png", "--auto",
               "--focal-px", F, "--report", tmp_path / "r.json")
    assert r.exit_code == 1
    assert r.stderr.startswith("error: found 0 near-vertical line segments, expected at least 8")
    assert files(tmp_path) == ["blank.png"]


def test_no_common_vanishing_point_exit_1(tmp_path, runner):
    """Random near-vertical strokes: refused with the support and the spread, no file."""
    img = write(tmp_path / "strokes.png", strokes(np.zeros(RANDOM_SIZE, np.uint8), 0, 80, 10.0,
                                                  background=200))
    r = invoke(runner, "verticals", img, "-o", tmp_path / "out.png", "--auto",
               "--focal-px", RANDOM_F, "--report", tmp_path / "r.json")
    assert r.exit_code == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert re.fullmatch("error: " + NO_CONSENSUS, lines[0]), lines[0]
    assert files(tmp_path) == ["strokes.png"]


def option_names(text: str) -> set[str]:
    return set(re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", text))


@pytest.mark.parametrize("extra", [(), ("--crop",)])
def test_oversized_output_names_verticals_options(tmp_path, runner, facade, extra):
    """An aspect of 1e12 makes the output some 6e14 px tall: the refusal names the options of
    ``verticals`` (not warp's --resolution or --extent), as does every message of
    rectify.verticals that names an option."""
    r = invoke(runner, "verticals", facade, "-o", tmp_path / "out.png", "--tilt", "10",
               "--focal-px", F, "--aspect", "1e12", *extra)
    assert r.exit_code == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert re.fullmatch(r"error: the corrected image would be \d+ x \d{15} px \(\d+ MP\), "
                        r"more than the limit of 500 MP: lower --strength or --aspect, use "
                        r"--crop, or raise --max-pixels", lines[0]), lines[0]
    assert files(tmp_path) == ["facade.png"]
    offered = option_names(invoke(runner, "verticals", "--help").stdout)
    source = Path(vt.__file__).read_text(encoding="utf-8")
    named = option_names(lines[0]) | option_names(source)
    assert named and named <= offered, named - offered


def test_never_overwrites_without_flag(tmp_path, runner, facade):
    out = write(tmp_path / "out.png", np.zeros((4, 4), np.uint8))
    args = ("verticals", facade, "-o", out, "--tilt", "20", "--focal-px", F)
    r = invoke(runner, *args)
    assert r.exit_code == 1 and "exists already (use --overwrite" in r.stderr
    assert read(out).shape == (4, 4)
    r = invoke(runner, *args, "--overwrite")
    assert r.exit_code == 0, r.stderr
    assert read(out).shape[:2] != (4, 4)


def test_help_documents_the_options(runner):
    r = invoke(runner, "verticals", "--help")
    assert r.exit_code == 0
    for option in ("--tilt", "--roll", "--pan", "--auto", "--focal-px", "--focal-mm",
                   "--sensor-width-mm", "--strength", "--aspect", "--crop", "--dry-run",
                   "--report", "--interp", "--background", "--quality", "--max-pixels",
                   "--ignore-exif", "--overwrite", "--no-antialias"):
        assert option in r.stdout


def test_help_states_the_scale_at_the_centre(runner):
    """The centre keeps its horizontal scale only; the vertical one is 1/cos(tilt), which
    --aspect cos(tilt) undoes (the module notes of rectify.verticals)."""
    text = " ".join(invoke(runner, "verticals", "--help").stdout.split())
    assert "keeping its scale" not in text
    assert "the horizontal scale is kept" in text
    assert "1/cos(tilt)" in text and "--aspect cos(tilt) restores it" in text
    tilt = math.radians(20)
    frame = PixelFrame(800, 600, F)
    H = np.linalg.inv(vt.correction_homography(frame, tilt))
    c, e = np.array([*frame.principal_point, 1.0]), 1e-4

    def to_plane(p):
        q = H @ p
        return q[:2] / q[2]

    dx = (to_plane(c + [e, 0, 0]) - to_plane(c)) / e
    dy = (to_plane(c + [0, e, 0]) - to_plane(c)) / e
    assert dx == pytest.approx([1.0, 0.0], abs=1e-6)
    assert dy == pytest.approx([0.0, -1 / math.cos(tilt)], abs=1e-6)
    assert 1 / math.cos(tilt) == pytest.approx(1.064, abs=5e-4)  # the 6.4 % of the help
    H = np.linalg.inv(vt.correction_homography(frame, tilt, aspect=math.cos(tilt)))
    dy = (to_plane(c + [0, e, 0]) - to_plane(c)) / e
    assert dy == pytest.approx([0.0, -1.0], abs=1e-6)


@pytest.mark.parametrize(("limit", "shown"), [("0.1", "0.1"), ("0.25", "0.25"),
                                              ("0.123456", "0.123")])
def test_pixel_limit_shown_with_its_digits(tmp_path, runner, facade, limit, shown):
    r = invoke(runner, "verticals", facade, "-o", tmp_path / "out.png", "--tilt", "20",
               "--focal-px", F, "--max-pixels", limit)
    assert r.exit_code == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert re.search(r"would be \d+ x \d+ px \(0\.\d+ MP\), more than the limit of "
                     + re.escape(shown) + " MP:", lines[0]), lines[0]
    assert files(tmp_path) == ["facade.png"]


def test_35mm_equivalent_focal_length_is_the_same_on_both_paths(tmp_path, runner):
    """The EXIF path (rectify.image.exif) and PixelFrame.from_focal_35mm use one diagonal,
    hypot(36, 24) = 43.2666 mm: 28 mm on a 1600 x 1200 image is 1294.30 px both ways
    (not 1294.20 px with 43.27 mm on one of them)."""
    assert camera.DIAGONAL_35MM == math.hypot(36.0, 24.0)
    exif = Exif(focal_length_35mm=28.0)
    expected = 28.0 * 2000.0 / math.hypot(36.0, 24.0)
    assert expected == pytest.approx(1294.30, abs=0.005)
    assert exif.focal_length_px(1600, 1200) == pytest.approx(expected, rel=1e-12)
    assert PixelFrame.from_focal_35mm(1600, 1200, 28.0).focal_px == \
        pytest.approx(expected, rel=1e-12)
    img = pillow_jpeg(tmp_path / "f35.jpg", render(800, 600, F, 20, 3), f35=30)
    rep = tmp_path / "r.json"
    r = invoke(runner, "verticals", img, "--tilt", "20", "--dry-run", "--report", rep)
    assert r.exit_code == 0, r.stderr
    doc = json.loads(rep.read_text())
    assert doc["focal_source"] == "exif FocalLengthIn35mmFilm"
    assert doc["focal_px"] == pytest.approx(
        PixelFrame.from_focal_35mm(800, 600, 30.0).focal_px, rel=1e-12)
