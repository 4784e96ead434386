"""Bad input for every command: one ``error:`` line, exit 1 (usage errors 2), never a
traceback, never a partial or temporary file, never a file replaced or an input changed.

Each case runs the real command in-process on real files (the shipped samples, and bad
files made here: FIFOs, devices, truncated images, garbled points files, huge declared
sizes). The number of cases is printed by ``pytest --collect-only -q`` on this module.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import struct
import zlib
from pathlib import Path

import pytest
from conftest import invoke

import rectify.cli.batch  # noqa: F401  (registers every command)

SAMPLES = Path(__file__).resolve().parents[1] / "samples"

# --- bad files -----------------------------------------------------------------------------


def _png_header(width: int, height: int, depth: int = 16, colour: int = 2) -> bytes:
    """A PNG whose IHDR declares ``width`` x ``height`` and whose one IDAT holds a few
    rows: the declared size is what a decoder would allocate."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))
    ihdr = struct.pack(">IIBBBBB", width, height, depth, colour, 0, 0, 0)
    idat = zlib.compress(b"\0" * (1 + width * 6) * 4)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(
        b"IEND", b"")


def _fifo(path: Path) -> None:
    os.mkfifo(path)


def _link(target: str):
    def make(path: Path) -> None:
        path.symlink_to(target)
    return make


def _bytes(data: bytes):
    def make(path: Path) -> None:
        path.write_bytes(data)
    return make


def _text(text: str):
    def make(path: Path) -> None:
        path.write_text(text, encoding="utf-8")
    return make


def _truncated(sample: str, fraction: float):
    def make(path: Path) -> None:
        data = (SAMPLES / sample).read_bytes()
        path.write_bytes(data[: int(len(data) * fraction)])
    return make


def _folder(path: Path) -> None:
    path.mkdir()


def _sparse(size: int):
    def make(path: Path) -> None:
        with open(path, "wb") as f:
            f.truncate(size)
    return make


def _scaled_points(sample: str, scale: float, shift_col: float = 0.0):
    def make(path: Path) -> None:
        lines = (SAMPLES / sample).read_text().splitlines()
        out = [lines[0]]
        head = lines[0].split(",")
        for line in lines[1:]:
            f = line.split(",")
            row = dict(zip(head, f))
            row["x"] = repr(float(row["x"]) * scale)
            row["y"] = repr(float(row["y"]) * scale)
            row["col"] = repr(float(row["col"]) + shift_col)
            out.append(",".join(row[h] for h in head))
        path.write_text("\n".join(out) + "\n")
    return make


#: Image files that no command can use: (suffix, maker).
BAD_IMAGES = {
    "missing": (".jpg", None),
    "empty": (".jpg", _bytes(b"")),
    "folder": (".jpg", _folder),
    "fifo": (".jpg", _fifo),
    "dev-zero": (".jpg", _link("/dev/zero")),
    "dangling-link": (".jpg", _link("/nonexistent/nothing.jpg")),
    "text-as-jpeg": (".jpg", _text("this is not an image\n")),
    "text-as-png": (".png", _text("this is not an image either\n")),
    "random-bytes": (".tif", _bytes(bytes(range(256)) * 64)),
    "truncated-jpeg": (".jpg", _truncated("facade.jpg", 0.3)),
    "jpeg-header-only": (".jpg", _truncated("facade.jpg", 0.002)),
    "truncated-png": (".png", _truncated("text.png", 0.5)),
    "png-signature-only": (".png", _bytes(b"\x89PNG\r\n\x1a\n")),
    "huge-declared-png": (".png", _bytes(_png_header(30000, 30000))),
    "zero-size-png": (".png", _bytes(_png_header(0, 0))),
    "unknown-extension": (".gif", _bytes(b"GIF89a" + bytes(100))),
    "text-without-extension": ("", _text("neither an image nor named as one\n")),
}

#: 2D control-point files that no fit can use: (suffix, maker).
BAD_POINTS_2D = {
    "missing": (".csv", None),
    "empty": (".csv", _text("")),
    "folder": (".csv", _folder),
    "fifo": (".csv", _fifo),
    "dev-zero": (".csv", _link("/dev/zero")),
    "too-large": (".csv", _sparse((64 << 20) + 1)),
    "header-only": (".csv", _text("col,row,x,y\n")),
    "three-points": (".csv", _text("col,row,x,y\n1,2,0,0\n30,2,1,0\n1,40,0,1\n")),
    "collinear": (".csv", _text("col,row,x,y\n1,1,0,0\n2,2,1,1\n3,3,2,2\n4,4,3,3\n5,5,4,4\n")),
    "duplicates": (".csv", _text("col,row,x,y\n1,1,0,0\n1,1,0,0\n50,1,1,0\n1,50,0,1\n")),
    "nan": (".csv", _text("col,row,x,y\n1,1,0,0\n50,1,nan,0\n50,50,1,1\n1,50,0,1\n")),
    "inf": (".csv", _text("col,row,x,y\n1,1,0,0\n50,1,inf,0\n50,50,1,1\n1,50,0,1\n")),
    "text-in-number": (".csv", _text("col,row,x,y\n1,1,0,0\n50,1,one,0\n50,50,1,1\n1,5,0,1\n")),
    "missing-column": (".csv", _text("col,row,x\n1,1,0\n50,1,1\n50,50,1\n1,50,0\n")),
    "semicolon-mixed": (".csv", _text("col;row;x;y\n1;1;0;0\n50,1,1,0\n")),
    "tab-separated": (".csv", _text("col\trow\tx\ty\n1\t1\t0\t0\n")),
    "no-header": (".csv", _text("1,1,0,0\n50,1,1,0\n50,50,1,1\n1,50,0,1\n")),
    "latin-1": (".csv", _bytes("name,col,row,x,y\nTür,1,1,0,0\n".encode("latin-1"))),
    "utf-16": (".csv", _bytes("col,row,x,y\n1,1,0,0\n".encode("utf-16"))),
    "binary": (".csv", _bytes(bytes(range(256)))),
    "json-not-object": (".json", _text("[1, 2, 3]")),
    "json-no-points": (".json", _text('{"pts": []}')),
    "json-bad-point": (".json", _text('{"points": [{"image": [1], "object": [0, 0]}]}')),
    "json-truncated": (".json", _text('{"points": [{"image": [1, 2], "obj')),
    "points-wrong-columns": (".points", _text("mapX,mapY,sourceX\n1,2,3\n")),
    "points-text": (".points", _text("mapX,mapY,sourceX,sourceY,enable\na,b,c,d,1\n")),
    "unknown-extension": (".txt", _text("col,row,x,y\n1,1,0,0\n")),
    "all-disabled": (".csv", _text("col,row,x,y,enabled\n1,1,0,0,0\n50,1,1,0,0\n"
                                   "50,50,1,1,0\n1,50,0,1,0\n")),
    "scaled-1e-300": (".csv", _scaled_points("facade.csv", 1e-300)),
    "scaled-1e200": (".csv", _scaled_points("facade.csv", 1e200)),
    "3d-for-2d": (".csv", _truncated("ortho_building.csv", 1.0)),
}

#: 3D control-point files that ``ortho`` cannot use.
BAD_POINTS_3D = {k: v for k, v in BAD_POINTS_2D.items() if k in (
    "missing", "empty", "folder", "fifo", "dev-zero", "too-large", "header-only", "nan",
    "binary", "json-truncated", "unknown-extension", "all-disabled")}
BAD_POINTS_3D.update({
    "five-points": (".csv", _text("col,row,x,y,z\n1,1,0,0,0\n50,1,1,0,0\n50,50,1,1,0\n"
                                  "1,50,0,1,1\n20,20,1,1,1\n")),
    "coplanar": (".csv", _text("col,row,x,y,z\n" + "".join(
        f"{10 + 30 * i},{10 + 17 * j},{i},{j},0\n" for i in range(3) for j in range(3)))),
    "2d-for-3d": (".csv", _truncated("facade.csv", 1.0)),
})


def _make(folder: Path, name: str, spec) -> Path:
    suffix, maker = spec
    path = folder / f"bad-{name}{suffix}"
    if maker is not None:
        maker(path)
    return path


# --- the harness --------------------------------------------------------------------------


def _digests(folder: Path) -> dict[str, str]:
    """Content digests of the regular files under ``folder`` (links to devices, FIFOs and
    folders by their kind only)."""
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder).as_posix()
        if p.is_symlink() or not p.is_file():
            out[rel] = "link" if p.is_symlink() else ("dir" if p.is_dir() else "special")
        else:
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


@pytest.fixture
def work(tmp_path):
    """``(inputs, out)``: copies of the samples and an output folder holding one file
    that must survive every case."""
    inputs, out = tmp_path / "in", tmp_path / "out"
    inputs.mkdir()
    out.mkdir()
    for name in ("facade.jpg", "facade.csv", "facade_up.jpg", "ortho_building.jpg",
                 "ortho_building.csv", "text.png", "text.csv"):
        shutil.copy(SAMPLES / name, inputs / name)
    (out / "taken.png").write_bytes(b"somebody's picture")
    return inputs, out


def check_refused(runner, args, inputs: Path, out: Path, code: int | None = None,
                  match: str | None = None) -> str:
    """Run ``rectify ARGS``: it must fail as promised and leave everything as it was."""
    before_in, before_out = _digests(inputs), _digests(out)
    r = invoke(runner, *args)
    err = r.stderr
    assert r.exit_code in ((1, 2) if code is None else (code,)), (r.exit_code, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err and "internal error" not in err, err
    assert _digests(inputs) == before_in, "an input was changed"
    assert _digests(out) == before_out, f"output folder changed: {sorted(_digests(out))}"
    if match is not None:
        assert match in lines[0], lines[0]
    return lines[0]


# --- solve -------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(set(BAD_POINTS_2D) - {"3d-for-2d"}))  # solve fits 3D
def test_solve_bad_points(runner, work, name):
    inputs, out = work
    pts = _make(inputs, name, BAD_POINTS_2D[name])
    check_refused(runner, ["solve", pts], inputs, out, code=1)


@pytest.mark.parametrize("args", [
    ["--json", "--robust", "nonsense"], ["--robust", "ransac", "--refine", "--bogus"],
    ["--image"], ["--nonsense"],
], ids=["robust", "unknown-option", "image-without-value", "nonsense"])
def test_solve_bad_options(runner, work, args):
    inputs, out = work
    check_refused(runner, ["solve", inputs / "facade.csv", *args], inputs, out, code=2)


# --- warp --------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(BAD_IMAGES))
def test_warp_bad_images(runner, work, name):
    inputs, out = work
    img = _make(inputs, name, BAD_IMAGES[name])
    check_refused(runner, ["warp", img, inputs / "facade.csv", "-o", out / "x.png",
                           "--resolution", "0.01"], inputs, out, code=1)


@pytest.mark.parametrize("name", sorted(set(BAD_POINTS_2D) | {"outside-image"}))
def test_warp_bad_points(runner, work, name):
    inputs, out = work
    spec = (".csv", _scaled_points("facade.csv", 1.0, 5000.0)) if name == "outside-image" \
        else BAD_POINTS_2D[name]
    pts = _make(inputs, name, spec)
    check_refused(runner, ["warp", inputs / "facade.jpg", pts, "-o", out / "x.png",
                           "--resolution", "0.05"], inputs, out, code=1)


OUTPUTS = {
    "exists": lambda i, o: o / "taken.png",
    "is-input": lambda i, o: i / "facade.jpg",
    "is-points": lambda i, o: i / "facade.csv",
    "missing-folder": lambda i, o: o / "no" / "such" / "x.png",
    "is-folder": lambda i, o: o,
    "name-too-long": lambda i, o: o / ("a" * 300 + ".png"),
    "unsupported-format": lambda i, o: o / "x.gif",
    "no-extension": lambda i, o: o / "x",
    "folder-is-a-file": lambda i, o: o / "taken.png" / "x.png",
}


@pytest.mark.parametrize("name", sorted(OUTPUTS))
@pytest.mark.parametrize("command", ["warp", "verticals", "ortho"])
def test_bad_outputs(runner, work, name, command):
    inputs, out = work
    target = OUTPUTS[name](inputs, out)
    args = {
        "warp": ["warp", inputs / "facade.jpg", inputs / "facade.csv", "--resolution", "0.01"],
        "verticals": ["verticals", inputs / "facade_up.jpg", "--tilt", "10",
                      "--focal-px", "1500"],
        "ortho": ["ortho", inputs / "ortho_building.jpg", inputs / "ortho_building.csv",
                  "--plane", "y=0", "--resolution", "0.05"],
    }[command]
    if command == "verticals" and name == "is-points":
        target = inputs / "facade.csv"  # an unrelated file of the inputs folder: exists
    check_refused(runner, [*args, "-o", target], inputs, out)


@pytest.mark.parametrize("name", ["report-exists", "report-is-image", "overlay-exists",
                                  "overlay-is-report", "world-file-exists",
                                  "overlay-unsupported"])
def test_warp_bad_side_outputs(runner, work, name):
    inputs, out = work
    base = ["warp", inputs / "facade.jpg", inputs / "facade.csv", "-o", out / "x.png",
            "--resolution", "0.01"]
    extra = {
        "report-exists": ["--report", out / "taken.png"],
        "report-is-image": ["--report", out / "x.png"],
        "overlay-exists": ["--overlay", out / "taken.png"],
        "overlay-is-report": ["--overlay", out / "r.json", "--report", out / "r.json"],
        "world-file-exists": ["--world-file"],
        "overlay-unsupported": ["--overlay", out / "o.gif"],
    }[name]
    if name == "world-file-exists":
        (out / "x.pgw").write_text("1\n0\n0\n-1\n0\n0\n")
    check_refused(runner, [*base, *extra], inputs, out)


WARP_OPTIONS = [
    ["--resolution", "0"], ["--resolution", "-1"], ["--resolution", "nan"],
    ["--resolution", "inf"], ["--resolution", "abc"], ["--resolution", "1e-12"],
    ["--size", "0"], ["--size", "-5"], ["--size", "10x0"], ["--size", "axb"],
    ["--size", "100", "--resolution", "0.01"], ["--size", "10x10x10"],
    ["--extent", "1,1,0,0"], ["--extent", "0,0,1"], ["--extent", "nan,0,1,1"],
    ["--extent", "bogus"], ["--extent", "1000,1000,1001,1001"],
    ["--interp", "bogus"], ["--background", "bogus"], ["--background", "300"],
    ["--background", "1,2"], ["--background", "-1"], ["--background", "transparent"],
    ["--quality", "0"], ["--quality", "101"], ["--max-pixels", "0"],
    ["--max-pixels", "-1"], ["--max-pixels", "0.001"], ["--robust", "bogus"],
    ["--size", "100000"],
]


@pytest.mark.parametrize("args", WARP_OPTIONS, ids=[" ".join(a) for a in WARP_OPTIONS])
def test_warp_bad_options(runner, work, args):
    inputs, out = work
    base = ["warp", inputs / "facade.jpg", inputs / "facade.csv", "-o", out / "x.jpg"]
    if "--resolution" not in args and "--size" not in args:
        base += ["--resolution", "0.01"]
    check_refused(runner, [*base, *args], inputs, out)


# --- verticals ------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(BAD_IMAGES))
@pytest.mark.parametrize("mode", [["--tilt", "10"], ["--auto"]], ids=["tilt", "auto"])
def test_verticals_bad_images(runner, work, name, mode):
    inputs, out = work
    img = _make(inputs, name, BAD_IMAGES[name])
    check_refused(runner, ["verticals", img, "-o", out / "x.png", *mode, "--focal-px",
                           "1500"], inputs, out, code=1)


VERTICALS_OPTIONS = [
    ["--tilt", "95"], ["--tilt", "nan"], ["--tilt", "-90"], ["--tilt", "abc"],
    ["--tilt", "10", "--auto"], [], ["--tilt", "10", "--aspect", "0"],
    ["--tilt", "10", "--aspect", "-1"], ["--tilt", "10", "--aspect", "1e12"],
    ["--tilt", "10", "--strength", "2"], ["--tilt", "10", "--strength", "-0.5"],
    ["--tilt", "10", "--focal-px", "0"], ["--tilt", "10", "--focal-px", "-3"],
    ["--tilt", "10", "--focal-mm", "35"], ["--tilt", "10", "--focal-mm", "35",
                                             "--sensor-width-mm", "0"],
    ["--tilt", "10", "--interp", "bogus"], ["--tilt", "10", "--background", "9,9"],
    ["--tilt", "10", "--quality", "0"], ["--tilt", "10", "--max-pixels", "0"],
    ["--tilt", "89.9"], ["--tilt", "10", "--max-pixels", "0.01"],
]


@pytest.mark.parametrize("args", VERTICALS_OPTIONS,
                         ids=[" ".join(a) or "no-angle" for a in VERTICALS_OPTIONS])
def test_verticals_bad_options(runner, work, args):
    inputs, out = work
    base = ["verticals", inputs / "facade_up.jpg", "-o", out / "x.jpg"]
    if "--focal-mm" not in args:
        base += ["--focal-px", "1500"]
    check_refused(runner, [*base, *args], inputs, out)


# --- ortho ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(BAD_IMAGES))
def test_ortho_bad_images(runner, work, name):
    inputs, out = work
    img = _make(inputs, name, BAD_IMAGES[name])
    check_refused(runner, ["ortho", img, inputs / "ortho_building.csv", "-o", out / "x.png",
                           "--plane", "y=0", "--resolution", "0.05"], inputs, out, code=1)


@pytest.mark.parametrize("name", sorted(BAD_POINTS_3D))
def test_ortho_bad_points(runner, work, name):
    inputs, out = work
    pts = _make(inputs, name, BAD_POINTS_3D[name])
    check_refused(runner, ["ortho", inputs / "ortho_building.jpg", pts, "-o", out / "x.png",
                           "--plane", "y=0", "--resolution", "0.05"], inputs, out, code=1)


ORTHO_OPTIONS = [
    [], ["--plane", "y=0", "--dem", "x.tif"], ["--plane", "w=0"], ["--plane", "y=abc"],
    ["--plane", "0,0,0:1,0,0:2,0,0"], ["--plane", "0,0,0:1,0,0"], ["--plane", "y=0",
                                                                     "--nodata", "0"],
    ["--plane", "y=0", "--no-visibility"], ["--dem", "missing.tif"],
    ["--plane", "y=0", "--resolution", "0"], ["--plane", "y=0", "--extent", "1,1,0,0"],
    ["--plane", "y=0", "--extent", "1000,1000,1001,1001"], ["--plane", "y=1000"],
    ["--plane", "y=0", "--interp", "bogus"], ["--plane", "y=0", "--max-pixels", "0.0001"],
]


@pytest.mark.parametrize("args", ORTHO_OPTIONS,
                         ids=[" ".join(a) or "no-surface" for a in ORTHO_OPTIONS])
def test_ortho_bad_options(runner, work, args):
    inputs, out = work
    base = ["ortho", inputs / "ortho_building.jpg", inputs / "ortho_building.csv", "-o",
            out / "x.png"]
    if "--resolution" not in args and "--dem" not in args:
        base += ["--resolution", "0.05"]
    check_refused(runner, [*base, *args], inputs, out)


@pytest.mark.parametrize("name", ["missing", "empty", "fifo", "dev-zero", "text-as-png",
                                  "truncated-png", "huge-declared-png", "random-bytes"])
def test_ortho_bad_dems(runner, work, name):
    inputs, out = work
    dem = _make(inputs, name, BAD_IMAGES[name])
    check_refused(runner, ["ortho", inputs / "ortho_building.jpg",
                           inputs / "ortho_building.csv", "-o", out / "x.png", "--dem", dem],
                  inputs, out, code=1)


# --- batch ---------------------------------------------------------------------------------------


BATCH_CASES = {
    "no-such-folder": lambda i, o: [i / "nope", "-o", o / "b"],
    "input-is-a-file": lambda i, o: [i / "facade.jpg", "-o", o / "b"],
    "output-inside-input": lambda i, o: [i, "-o", i / "out"],
    "output-is-input": lambda i, o: [i, "-o", i],
    "output-contains-input": lambda i, o: [i, "-o", i.parent],
    "output-is-a-file": lambda i, o: [i, "-o", o / "taken.png"],
    "no-images-matching": lambda i, o: [i, "-o", o / "b", "--glob", "*.webp"],
    "points-missing": lambda i, o: [i, "-o", o / "b", "--points", i / "nope.csv"],
    "points-fifo": lambda i, o: [i, "-o", o / "b", "--points", i / "pipe.csv"],
    "points-and-verticals": lambda i, o: [i, "-o", o / "b", "--points", i / "facade.csv",
                                          "--verticals", "10"],
    "verticals-bogus": lambda i, o: [i, "-o", o / "b", "--verticals", "up"],
    "verticals-95": lambda i, o: [i, "-o", o / "b", "--verticals", "95"],
    "workers-0": lambda i, o: [i, "-o", o / "b", "--workers", "0"],
    "workers-and-scheduler": lambda i, o: [i, "-o", o / "b", "--workers", "2",
                                           "--scheduler", "tcp://127.0.0.1:1"],
    "format-gif": lambda i, o: [i, "-o", o / "b", "--format", "gif"],
    "transparent-jpg": lambda i, o: [i, "-o", o / "b", "--format", "jpg", "--background",
                                     "transparent"],
    "resolution-and-size": lambda i, o: [i, "-o", o / "b", "--resolution", "1", "--size",
                                         "10"],
    "resolution-0": lambda i, o: [i, "-o", o / "b", "--resolution", "0"],
    "strength-without-verticals": lambda i, o: [i, "-o", o / "b", "--strength", "0.5"],
    "world-file-verticals": lambda i, o: [i, "-o", o / "b", "--verticals", "10",
                                          "--world-file"],
    "focal-px-and-mm": lambda i, o: [i, "-o", o / "b", "--verticals", "10", "--focal-px",
                                     "100", "--focal-mm", "35", "--sensor-width-mm", "36"],
    "quality-0": lambda i, o: [i, "-o", o / "b", "--quality", "0"],
    "interp-bogus": lambda i, o: [i, "-o", o / "b", "--interp", "bogus"],
    "extent-reversed": lambda i, o: [i, "-o", o / "b", "--extent", "1,1,0,0"],
}


@pytest.mark.parametrize("name", sorted(BATCH_CASES))
def test_batch_refused_before_any_image(runner, work, name):
    inputs, out = work
    os.mkfifo(inputs / "pipe.csv")
    check_refused(runner, ["batch", *BATCH_CASES[name](inputs, out)], inputs, out)
    assert not (out / "b").exists()


def test_batch_of_bad_images_and_sidecars_fails_each_alone(runner, tmp_path):
    """One folder holding every bad image (with a good sidecar) and every bad sidecar
    (beside a good image): each fails alone with its own one-line error, the good image
    is done, and nothing partial, temporary or changed is left."""
    inputs, out = tmp_path / "in", tmp_path / "out"
    inputs.mkdir()
    shutil.copy(SAMPLES / "facade.jpg", inputs / "good.jpg")
    shutil.copy(SAMPLES / "facade.csv", inputs / "good.csv")
    bad = []
    for name, (suffix, maker) in BAD_IMAGES.items():
        if suffix in (".jpg", ".png", ".tif") and maker not in (None, _folder):
            bad.append(_make(inputs, name, (suffix, maker)).name)
            shutil.copy(SAMPLES / "facade.csv", inputs / f"bad-{name}.csv")
    for name, (suffix, maker) in BAD_POINTS_2D.items():
        if maker is not None and suffix != ".txt":
            image = inputs / f"img-{name}.jpg"
            shutil.copy(SAMPLES / "facade.jpg", image)
            maker(image.with_suffix(suffix))
            bad.append(image.name)
    outside = inputs / "img-outside-image.jpg"
    shutil.copy(SAMPLES / "facade.jpg", outside)
    _scaled_points("facade.csv", 1.0, 5000.0)(outside.with_suffix(".csv"))
    bad.append(outside.name)
    before = _digests(inputs)
    r = invoke(runner, "batch", inputs, "-o", out, "--resolution", "0.02", "--workers", "2",
               "--quiet")
    assert r.exit_code == 1, r.stderr
    assert r.stderr.strip().splitlines() == [
        f"error: {len(bad)} of {len(bad) + 1} images failed (see {out / 'rectify-batch.json'})"]
    import json

    entries = {e["input"]: e for e in json.loads((out / "rectify-batch.json").read_text())[
        "images"]}
    assert entries.pop("good.jpg")["status"] == "done"
    assert sorted(entries) == sorted(bad)
    for name, e in entries.items():
        assert e["status"] == "failed" and e["error"], name
        assert "\n" not in e["error"] and "internal error" not in e["error"], (name, e)
        assert "Traceback" not in e["error"], name
    assert _digests(inputs) == before
    assert sorted(p.name for p in out.iterdir()) == ["good.jpg", "rectify-batch.json"]
