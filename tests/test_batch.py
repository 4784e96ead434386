"""`rectify batch` end to end: real folders, real worker processes, a real Dask cluster.

Every output is compared with the single-image library call on the same image
(:func:`rectify.jobs.rectify_file`, :func:`rectify.jobs.correct_file`).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import psutil
import pytest
from compare import assert_same_file
from conftest import PlaneScene, invoke, smooth_texture, write_csv

import rectify.cli.batch  # noqa: F401  (registers the command)
from rectify import batch
from rectify import points as points_io
from rectify.batch import (
    SUMMARY_NAME,
    BatchInterrupted,
    BatchSpec,
    discover,
    plan_batch,
    run_batch,
)
from rectify.batch import plan as batch_plan
from rectify.batch import records as batch_records
from rectify.batch import runners as batch_runners
from rectify.errors import DegenerateError, InputError, OptionError, error_text
from rectify.jobs import WarpOptions, rectify_file

# A 6 m x 4 m façade (4 cm texels) seen obliquely in a 300 x 200 image.
H_SMALL = np.array([[95.0 / 3, -8.0 / 3, 50.0], [4.0 / 3, -70.0 / 3, 230.0],
                    [0.012, -0.018, 1.0]])
RES = "0.02"  # 2 cm output pixels: about 240 x 160
CLI = [sys.executable, "-c", "import rectify.cli.batch; from rectify.cli.app import main; main()"]


def scene(seed: int) -> PlaneScene:
    """A different texture and camera position per seed."""
    H = H_SMALL.copy()
    H[0, 2] += 3.0 * seed
    return PlaneScene(H, smooth_texture(100, 150, seed=seed), 0.04, (300, 200))


def add_image(root: Path, rel: str, seed: int, sidecar: str | None = ".csv") -> Path:
    """Write ``root/rel`` and, unless None, its sidecar of that extension."""
    path = root / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    sc = scene(seed)
    assert cv2.imwrite(str(path), sc.image)
    obj, im = sc.control_points(6, seed=seed)
    if sidecar == ".csv":
        write_csv(path.with_suffix(".csv"), obj, im)
    elif sidecar is not None:
        points_io.write(points_io.ControlPoints(image=im, object=obj), path.with_suffix(sidecar))
    return path


def make_tree(root: Path) -> dict[str, Path]:
    """Sub-folders, three sidecar formats, an upper-case extension, hidden files and
    folders, a text file, a truncated JPEG and a collinear point set.

    Returns the images that must succeed, by relative path, with their sidecars.
    """
    good = {
        "a.png": add_image(root, "a.png", 1).with_suffix(".csv"),
        "E.PNG": add_image(root, "E.PNG", 2).with_suffix(".csv"),
        "sub/b.jpg": add_image(root, "sub/b.jpg", 3, ".json").with_suffix(".json"),
        "sub/deeper/c.tif": add_image(root, "sub/deeper/c.tif", 4, ".points")
        .with_suffix(".points"),
    }
    add_image(root, ".hidden.png", 5)
    add_image(root, ".cache/h.png", 6)
    (root / "notes.txt").write_text("not an image\n")
    bad = add_image(root, "sub/corrupt.jpg", 7)
    bad.write_bytes(bad.read_bytes()[: bad.stat().st_size // 2])
    add_image(root, "flat.png", 8, sidecar=None)
    (root / "flat.csv").write_text("col,row,x,y\n10,10,0,0\n60,12,1,0\n110,14,2,0\n"
                                   "160,16,3,0\n210,18,4,0\n")
    return good


def summary_of(out: Path) -> dict:
    """The summary, parsed as strict JSON, checked for one line per image."""
    with open(out / SUMMARY_NAME, encoding="utf-8") as f:
        doc = json.load(f, parse_constant=lambda name: pytest.fail(f"{name} in the summary"))
    lines = (out / SUMMARY_NAME).read_text().splitlines()
    assert sum(ln.startswith('  {"input": ') for ln in lines) == len(doc["images"])
    assert sum(doc["counts"].values()) == len(doc["images"])
    return doc


def by_input(doc: dict) -> dict[str, dict]:
    return {e["input"]: e for e in doc["images"]}


def files_under(folder: Path) -> set[str]:
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()}


def mtimes(folder: Path, names) -> dict[str, int]:
    return {n: (folder / n).stat().st_mtime_ns for n in names}


def assert_same_image(got: Path, want: Path) -> None:
    a = cv2.imread(str(got), cv2.IMREAD_UNCHANGED)
    b = cv2.imread(str(want), cv2.IMREAD_UNCHANGED)
    assert a is not None and b is not None
    assert a.shape == b.shape and a.dtype == b.dtype
    np.testing.assert_array_equal(a, b)
    assert a.std() > 10  # a textured façade, not a blank background


# --- discovery and planning (no processes) ---------------------------------------------


def test_discover_sorted_recursive_skipping_hidden(tmp_path):
    make_tree(tmp_path)
    assert [p.as_posix() for p in discover(tmp_path)] == [
        "E.PNG", "a.png", "flat.png", "sub/b.jpg", "sub/corrupt.jpg", "sub/deeper/c.tif"]
    assert [p.as_posix() for p in discover(tmp_path, glob="*.png")] == [
        "E.PNG", "a.png", "flat.png"]
    assert [p.as_posix() for p in discover(tmp_path, glob="sub/*")] == [
        "sub/b.jpg", "sub/corrupt.jpg", "sub/deeper/c.tif"]
    assert [p.as_posix() for p in discover(tmp_path, glob="c.TIF")] == ["sub/deeper/c.tif"]
    assert discover(tmp_path, glob="*.webp") == []


def test_plan_refuses_sidecar_problems_and_output_collisions(tmp_path):
    src = tmp_path / "in"
    add_image(src, "one.png", 1)
    add_image(src, "two.png", 2, ".json")
    write_csv(src / "two.csv", *scene(2).control_points(6))  # two.csv and two.json
    add_image(src, "lone.png", 3, sidecar=None)
    add_image(src, "one.jpg", 4)  # with --format png: one.png again
    plan = plan_batch(src, tmp_path / "out", BatchSpec(format="png"))
    entries = {r.input: r.to_dict() for r in plan.records}
    assert [j.relative for j in plan.jobs] == ["one.jpg"]
    assert entries["one.png"]["error"] == "output one.png is also the output of one.jpg"
    assert entries["two.png"]["error"] == (
        "several control-point files: two.csv, two.json; keep one")
    assert entries["lone.png"]["error"].startswith(
        "no control points: expected lone.csv, lone.json or lone.points beside it")
    assert all(entries[n]["status"] == "failed" for n in ("one.png", "two.png", "lone.png"))
    assert not (tmp_path / "out").exists()  # planning writes nothing


def test_output_inside_input_refused(tmp_path, runner):
    src = tmp_path / "in"
    add_image(src, "inner/a.png", 1)
    r = invoke(runner, "batch", src, "-o", src / "rectified")
    assert r.exit_code == 1
    assert r.stderr.startswith("error: ") and "may not be inside the input folder" in r.stderr
    r = invoke(runner, "batch", src, "-o", src)
    assert r.exit_code == 1 and "may not be inside the input folder" in r.stderr
    r = invoke(runner, "batch", src / "inner", "-o", src)
    assert r.exit_code == 1 and "may not contain the input folder" in r.stderr
    assert files_under(src) == {"inner/a.png", "inner/a.csv"}


def test_usage_errors(tmp_path, runner):
    src = tmp_path / "in"
    add_image(src, "a.png", 1)
    out = tmp_path / "out"
    for args, hint in (
        (["--verticals", "sideways"], "--verticals"),
        (["--verticals", "95"], "--verticals"),
        (["--verticals", "12", "--resolution", "0.1"], "--resolution"),
        (["--verticals", "auto", "--world-file"], "--world-file"),
        (["--verticals", "auto", "--strength", "1.5"], "--strength"),
        (["--verticals", "auto", "--aspect", "0"], "--aspect"),
        (["--focal-px", "500"], "--focal-px"),
        (["--crop"], "--crop"),
        (["--verticals", "auto", "--focal-mm", "28"], "--focal-mm"),
        (["--format", "gif"], "--format"),
        (["--resolution", "0.1", "--size", "100"], "--size"),
        (["--workers", "0"], "--workers"),
        (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--workers"),
    ):
        r = invoke(runner, "batch", src, "-o", out, *args)
        assert r.exit_code == 2, args
        assert hint in r.stderr
        assert "Traceback" not in r.stderr
    r = invoke(runner, "batch", src, "-o", out, "--verticals", "auto", "--world-file")
    assert "verticals mode writes no world file" in r.stderr
    assert not out.exists()


def test_spec_checks_once_in_the_library(tmp_path):
    """The checks the command line relies on are the library's, naming the fields."""
    for kwargs, names in (
        ({"points": "p.csv", "verticals": "auto"}, ("points", "verticals")),
        ({"verticals": "up"}, ("verticals",)),
        ({"verticals": math.radians(90)}, ("verticals",)),
        ({"verticals": math.nan}, ("verticals",)),
        ({"format": "gif"}, ("format",)),
        ({"resolution": 0.1, "size": (100, None)}, ("resolution", "size")),
        ({"resolution": -1.0}, ("resolution",)),
        ({"verticals": "auto", "refine": True, "size": (9, None)}, ("size", "refine")),
        ({"verticals": "auto", "options": WarpOptions(world_file=True)}, ("world_file",)),
        ({"verticals": "auto", "focal_px": 500.0, "focal_mm": 28.0},
         ("focal_px", "focal_mm")),
        ({"verticals": "auto", "sensor_width_mm": 24.0}, ("focal_mm", "sensor_width_mm")),
        ({"verticals": "auto", "focal_px": 0.0}, ("focal_px",)),
        ({"crop": True, "aspect": 2.0}, ("aspect", "crop")),
        ({"verticals": "auto", "strength": 1.01}, ("strength",)),
        ({"verticals": "auto", "aspect": -1.0}, ("aspect",)),
    ):
        with pytest.raises(OptionError) as info:
            BatchSpec(**kwargs)
        assert info.value.names == names, kwargs
        assert str(info.value) == f"{', '.join(names)}: {info.value.reason}"
        assert isinstance(info.value, InputError)
    spec = BatchSpec(verticals=0.2, focal_mm=28, sensor_width_mm=24, format="PNG")
    assert spec.format == "png" and spec.focal_mm == 28.0 and type(spec.focal_mm) is float
    assert BatchSpec(points="p.csv", options=WarpOptions(world_file=True)).mode == "points"
    add_image(tmp_path / "in", "a.png", 1)
    plan = plan_batch(tmp_path / "in", tmp_path / "out")
    for kwargs, names in (({"workers": 2, "scheduler": "tcp://127.0.0.1:1"},
                           ("workers", "scheduler")), ({"workers": 0}, ("workers",))):
        with pytest.raises(OptionError) as info:
            run_batch(plan, **kwargs)
        assert info.value.names == names
    assert not (tmp_path / "out").exists()


def test_error_text():
    missing = FileNotFoundError(2, "No such file or directory", "/x/a.png")
    assert error_text(missing) == "/x/a.png: No such file or directory"
    rename = PermissionError(13, "Permission denied", "/x/.t", None, "/x/a.png")
    assert error_text(rename) == "/x/.t -> /x/a.png: Permission denied"
    assert error_text(ConnectionRefusedError(111, "Connection refused")) == (
        "ConnectionRefusedError: [Errno 111] Connection refused")
    assert error_text(DegenerateError("collinear points\nmore detail")) == "collinear points"
    assert error_text(DegenerateError()) == "DegenerateError"
    assert error_text(ValueError("bad\nworse")) == "ValueError: bad"
    assert error_text(MemoryError()) == "MemoryError"


# --- local runs -------------------------------------------------------------------------


def test_sidecars_failures_isolated_and_outputs_match_rectify_file(tmp_path, runner):
    src, out, ref = tmp_path / "in", tmp_path / "out", tmp_path / "ref"
    good = make_tree(src)
    r = invoke(runner, "batch", src, "-o", out, "--resolution", RES, "--workers", "2")
    assert r.exit_code == 1
    assert "error: 2 of 6 images failed" in r.stderr
    assert set(good) <= files_under(out)
    assert files_under(out) == set(good) | {SUMMARY_NAME}  # no hidden, temp or failed files
    for rel, sidecar in good.items():
        (ref / rel).parent.mkdir(parents=True, exist_ok=True)
        rectify_file(src / rel, sidecar, ref / rel, resolution=float(RES))
        assert_same_image(out / rel, ref / rel)
        assert_same_file(out / rel, ref / rel)

    doc = summary_of(out)
    entries = by_input(doc)
    assert list(entries) == ["E.PNG", "a.png", "flat.png", "sub/b.jpg", "sub/corrupt.jpg",
                             "sub/deeper/c.tif"]
    assert doc["counts"] == {"done": 4, "skipped": 0, "failed": 2, "interrupted": 0,
                             "pending": 0}
    assert doc["complete"] is True and doc["interrupted"] is False
    for rel in good:
        e = entries[rel]
        assert e["status"] == "done" and e["output"] == rel and e["error"] is None
        assert e["rms"] < 1e-6  # exact synthetic points
        assert len(e["fingerprint"]) == 64 and e["seconds"] > 0
    assert entries["sub/b.jpg"]["points"] == "sub/b.json"
    assert entries["sub/deeper/c.tif"]["points"] == "sub/deeper/c.points"
    flat, corrupt = entries["flat.png"], entries["sub/corrupt.jpg"]
    assert flat["status"] == "failed" and "collinear" in flat["error"]
    assert corrupt["status"] == "failed"
    assert corrupt["error"].startswith(f"cannot decode {src / 'sub/corrupt.jpg'}")
    for name in ("flat.png", "sub/corrupt.jpg"):
        assert name in r.stdout  # the table names the failures
    # plain progress lines (stderr is no terminal here), one per image
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("[")]
    assert len(lines) == 6 and lines[-1].startswith("[6/6] ")
    assert any(ln.endswith("a.png: " + f"{entries['a.png']['seconds']:.2f} s")
               for ln in lines)


def test_resume_touches_nothing_finished(tmp_path, runner):
    src, out = tmp_path / "in", tmp_path / "out"
    good = make_tree(src)
    args = ["batch", src, "-o", out, "--resolution", RES, "--workers", "1"]
    assert invoke(runner, *args).exit_code == 1
    before = mtimes(out, good)
    first = by_input(summary_of(out))

    # without --resume or --overwrite, the previous batch is not replaced
    r = invoke(runner, *args)
    assert r.exit_code == 1 and "a previous batch wrote here" in r.stderr
    assert mtimes(out, good) == before

    # one new image, the degenerate sidecar fixed, the corrupt image removed
    add_image(src, "sub/new.png", 9)
    write_csv(src / "flat.csv", *scene(8).control_points(6, seed=8))
    (src / "sub/corrupt.jpg").unlink()
    r = invoke(runner, *args, "--resume")
    assert r.exit_code == 0, r.stderr
    assert mtimes(out, good) == before
    entries = by_input(summary_of(out))
    assert {k: e["status"] for k, e in entries.items()} == {
        "E.PNG": "skipped", "a.png": "skipped", "flat.png": "done", "sub/b.jpg": "skipped",
        "sub/deeper/c.tif": "skipped", "sub/new.png": "done"}
    for rel in good:  # a skipped image keeps its record
        for key in ("fingerprint", "rms", "size", "output"):
            assert entries[rel][key] == first[rel][key]

    # a changed input is redone: refused without --overwrite, replaced with it
    add_image(src, "sub/b.jpg", 10, sidecar=None)
    r = invoke(runner, *args, "--resume")
    assert r.exit_code == 1
    assert "exists already" in by_input(summary_of(out))["sub/b.jpg"]["error"]
    r = invoke(runner, *args, "--resume", "--overwrite")
    assert r.exit_code == 0, r.stderr
    after = mtimes(out, good)
    assert after.pop("sub/b.jpg") != before.pop("sub/b.jpg")
    assert after == before
    entries = by_input(summary_of(out))
    assert entries["sub/b.jpg"]["status"] == "done"
    assert entries["sub/b.jpg"]["fingerprint"] != first["sub/b.jpg"]["fingerprint"]
    assert sum(e["status"] == "skipped" for e in entries.values()) == 5


def test_one_points_file_glob_format_world_file(tmp_path, runner):
    src, out, ref = tmp_path / "in", tmp_path / "out", tmp_path / "ref"
    sc = scene(0)
    pts = write_csv(tmp_path / "camera.csv", *sc.control_points(6))
    for seed, rel in enumerate(("s1/p1.png", "s1/p2.png", "s2/p3.png", "s2/skip.jpg")):
        (src / rel).parent.mkdir(parents=True, exist_ok=True)
        texture = smooth_texture(100, 150, seed=seed)  # one camera, different façades
        cv2.imwrite(str(src / rel), PlaneScene(H_SMALL, texture, 0.04, (300, 200)).image)
    r = invoke(runner, "batch", src, "-o", out, "--points", pts, "--glob", "*.png",
               "--format", "tif", "--size", "200", "--world-file", "--quality", "80", "-q")
    assert r.exit_code == 0, r.stderr
    assert r.stdout == "" and r.stderr == ""
    assert files_under(out) == {"s1/p1.tif", "s1/p1.tfw", "s1/p2.tif", "s1/p2.tfw",
                                "s2/p3.tif", "s2/p3.tfw", SUMMARY_NAME}
    ref.mkdir()
    for rel in ("s1/p1", "s1/p2", "s2/p3"):
        want = ref / (Path(rel).name + ".tif")
        rectify_file(src / f"{rel}.png", pts, want, size=(200, None),
                     options=WarpOptions(world_file=True))
        assert_same_file(out / f"{rel}.tif", want)
        assert (out / f"{rel}.tfw").read_text() == want.with_suffix(".tfw").read_text()
    doc = summary_of(out)
    e = by_input(doc)["s1/p1.png"]
    assert e["output"] == "s1/p1.tif" and e["files"] == ["s1/p1.tif", "s1/p1.tfw"]
    assert e["size"][0] == 200 and e["points"] == str(pts)
    assert doc["options"]["mode"] == "points"
    assert "s2/skip.jpg" not in by_input(doc)


def test_narrowed_rerun_lists_and_counts_every_image(tmp_path, runner):
    """After a --glob rerun the summary still describes the whole output folder: the
    images left out keep their records, and the counts cover every image listed."""
    src, out = tmp_path / "in", tmp_path / "out"
    pts = write_csv(tmp_path / "camera.csv", *scene(0).control_points(6))
    for i, rel in enumerate(("s1/p1.png", "s1/p2.png", "s2/p3.png", "s2/p4.png", "s2/p5.png")):
        (src / rel).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(src / rel), scene(i).image)
    args = ["batch", src, "-o", out, "--points", pts, "--size", "100"]
    r = invoke(runner, *args, "--glob", "s1/*")
    assert r.exit_code == 0, r.stderr
    first = by_input(summary_of(out))
    assert list(first) == ["s1/p1.png", "s1/p2.png"]

    (src / "s2/p5.png").write_bytes(b"not a PNG")
    r = invoke(runner, *args, "--glob", "s2/*", "--resume")
    assert r.exit_code == 1
    assert "rectify batch: 3 images" in r.stdout  # the table describes the run
    doc = summary_of(out)
    entries = by_input(doc)
    assert list(entries) == ["s1/p1.png", "s1/p2.png", "s2/p3.png", "s2/p4.png", "s2/p5.png"]
    assert entries["s1/p1.png"] == first["s1/p1.png"]
    assert doc["counts"] == {"done": 4, "skipped": 0, "failed": 1, "interrupted": 0,
                             "pending": 0}

    r = invoke(runner, *args, "--resume")
    assert r.exit_code == 1
    doc = summary_of(out)
    assert doc["counts"] == {"done": 0, "skipped": 4, "failed": 1, "interrupted": 0,
                             "pending": 0}


def test_ctrl_c_after_the_last_image_is_complete(tmp_path):
    """A Ctrl-C that arrives once every image is finished leaves nothing pending: the
    summary says complete (and interrupted)."""
    src, out = tmp_path / "in", tmp_path / "out"
    for i in range(2):
        add_image(src, f"a{i}.png", i)
    add_image(src, "lone.png", 2, sidecar=None)
    plan = plan_batch(src, out, BatchSpec(size=(100, None)))

    def ctrl_c_at_the_end(event):
        if event.record is not None and event.finished == event.total:
            signal.raise_signal(signal.SIGINT)  # as a Ctrl-C in this very instant

    with pytest.raises(BatchInterrupted) as info:
        run_batch(plan, workers=1, progress=ctrl_c_at_the_end)
    result = info.value.result
    assert result.interrupted
    assert result.counts == {"done": 2, "skipped": 0, "failed": 1, "interrupted": 0,
                             "pending": 0}
    doc = summary_of(out)
    assert doc["complete"] is True and doc["interrupted"] is True
    assert doc["counts"] == result.counts
    assert files_under(out) == {"a0.png", "a1.png", SUMMARY_NAME}


def test_ctrl_c_while_recording_loses_no_record(tmp_path):
    """A Ctrl-C while the coordinator records a finished image is held back until it
    waits again: every output on disk has its ``done`` record, the rest is pending."""
    src, out = tmp_path / "in", tmp_path / "out"
    for i in range(6):
        add_image(src, f"a{i}.png", i)
    plan = plan_batch(src, out, BatchSpec(size=(100, None)))
    returned = []

    def ctrl_c_while_recording(event):
        if event.record is not None and not returned:
            signal.raise_signal(signal.SIGINT)
            returned.append(event.record.input)  # reached: the Ctrl-C was held back

    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    with pytest.raises(BatchInterrupted) as info:
        run_batch(plan, workers=1, progress=ctrl_c_while_recording)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored
    assert len(returned) == 1
    statuses = {e["input"]: e["status"] for e in summary_of(out)["images"]}
    done = {k for k, v in statuses.items() if v == "done"}
    assert returned[0] in done and 1 <= len(done) <= 2  # at most the ones in flight
    assert set(statuses.values()) == {"done", "pending"}
    assert files_under(out) == done | {SUMMARY_NAME}
    assert info.value.result.counts["pending"] == 6 - len(done)


def test_summary_text_is_json_whatever_the_values():
    head = {"rectify_batch": 1, "input_dir": '/in/"quoted"\n]}', "complete": False,
            "options": {"mode": "points", "warp": {"background": [1, 2, 3], "x": None}},
            "counts": {"done": 1}}
    awkward = {"input": 'a "b"\n],\n {c}.png', "status": "failed", "rms": math.nan,
               "size": np.array([3, 4]), "resolution": np.float64(0.25),
               "error": "line one\r\n ]\n}", "seconds": 0.5, "fingerprint": None,
               "note": "façade ✓ \u2028 \\"}
    plain = {"input": "b.png", "status": "done", "rms": 0.1}
    for images in ([], [plain], [awkward], [plain, awkward, plain] * 4):
        text = batch_records.summary_text(head, images)
        doc = json.loads(text, parse_constant=lambda name: pytest.fail(name))
        assert {k: v for k, v in doc.items() if k != "images"} == head
        assert len(doc["images"]) == len(images)
        lines = text.splitlines()
        assert lines[0] == "{" and lines[-1] == "}" and text.endswith("}\n")
        rows = [ln for ln in lines if ln.startswith('  {"input": ')]
        assert len(rows) == len(images)  # one line per image
        assert [json.loads(row.rstrip(",")) for row in rows] == doc["images"]
        for got, want in zip(doc["images"], images):
            assert got["input"] == want["input"]
        if awkward in images:
            got = doc["images"][images.index(awkward)]
            assert got["rms"] is None and got["size"] == [3, 4] and got["resolution"] == 0.25
            assert got["error"] == awkward["error"] and got["note"] == awkward["note"]
    assert '"images": []' in batch_records.summary_text(head, [])
    with pytest.raises(ValueError):
        batch_records.summary_text({"images": []}, [plain])


def test_one_image_summary_parses(tmp_path, runner):
    src, out = tmp_path / "in", tmp_path / "out"
    add_image(src, "only.png", 1)
    r = invoke(runner, "batch", src, "-o", out, "--size", "80", "-q")
    assert r.exit_code == 0, r.stderr
    doc = summary_of(out)
    assert [e["input"] for e in doc["images"]] == ["only.png"]
    assert doc["complete"] is True and doc["counts"]["done"] == 1


def test_leftover_of_a_killed_writer_is_removed(tmp_path, runner):
    """A writer SIGKILLed inside ``atomic_output`` leaves its temporary file; the job that
    writes that output next removes it, and leaves the user's other files alone."""
    src, out = tmp_path / "in", tmp_path / "out"
    add_image(src, "sub/a.png", 1)
    (out / "sub").mkdir(parents=True)
    (out / "sub/.a.BACKUP01.png").write_bytes(b"a user's hidden file")
    writer = subprocess.Popen(
        [sys.executable, "-c",
         "import sys, time\nfrom rectify.files import atomic_output\n"
         "with atomic_output(sys.argv[1]) as tmp:\n"
         "    tmp.write_bytes(b'partial')\n    print(tmp, flush=True)\n    time.sleep(60)",
         str(out / "sub/a.png")], stdout=subprocess.PIPE, text=True)
    leftover = Path(writer.stdout.readline().strip())
    writer.kill()
    writer.wait(10)
    writer.stdout.close()
    assert leftover.parent == out / "sub" and leftover.read_text() == "partial"
    r = invoke(runner, "batch", src, "-o", out, "--size", "80", "-q", "--workers", "1")
    assert r.exit_code == 0, r.stderr
    assert not leftover.exists()
    assert files_under(out) == {"sub/a.png", "sub/.a.BACKUP01.png", SUMMARY_NAME}
    assert by_input(summary_of(out))["sub/a.png"]["status"] == "done"


def test_verticals_mode(tmp_path, runner):
    from rectify.jobs import correct_file

    src, out, ref = tmp_path / "in", tmp_path / "out", tmp_path / "ref"
    # a façade of windows photographed looking up: its verticals converge upwards
    w, h = 300, 400
    facade = np.full((h, w, 3), 215, np.uint8)
    for x in range(30, w - 30, 60):
        for y in range(30, h - 40, 70):
            cv2.rectangle(facade, (x, y), (x + 35, y + 45), (60, 50, 40), -1)
    keystone = cv2.getPerspectiveTransform(
        np.float32([[0, 0], [w, 0], [w, h], [0, h]]),
        np.float32([[40, 0], [w - 40, 0], [w, h], [0, h]]))
    photo = cv2.warpPerspective(facade, keystone, (w, h), borderValue=(215, 215, 215))
    (src / "sub").mkdir(parents=True)
    cv2.imwrite(str(src / "k1.png"), photo)
    cv2.imwrite(str(src / "sub/k2.jpg"), photo[:, ::-1])
    cv2.imwrite(str(src / "plain.png"), np.full((200, 300, 3), 128, np.uint8))

    r = invoke(runner, "batch", src, "-o", out, "--verticals", "auto", "--focal-px", "350")
    assert r.exit_code == 1
    entries = by_input(summary_of(out))
    assert entries["plain.png"]["status"] == "failed"
    assert "near-vertical line segments" in entries["plain.png"]["error"]
    ref.mkdir()
    for rel in ("k1.png", "sub/k2.jpg"):
        want = ref / Path(rel).name
        found = correct_file(src / rel, want, auto=True, focal_px=350.0)
        assert_same_file(out / rel, want)
        v = entries[rel]["verticals"]
        assert v["mode"] == "auto" and v["tilt_deg"] == pytest.approx(found.tilt_deg)
        assert v["tilt_deg"] > 5  # looking up
        assert entries[rel]["size"] == [found.grid.width, found.grid.height]

    out2 = tmp_path / "out2"
    r = invoke(runner, "batch", src, "-o", out2, "--verticals", "12", "--focal-mm", "28",
               "--sensor-width-mm", "24", "--strength", "0.8", "--crop", "--format", "png")
    assert r.exit_code == 0, r.stderr
    for rel in ("k1.png", "sub/k2.png", "plain.png"):
        want = ref / ("manual-" + Path(rel).name)
        source = src / (rel if rel != "sub/k2.png" else "sub/k2.jpg")
        correct_file(source, want, tilt=math.radians(12), focal_mm=28.0, sensor_width_mm=24.0,
                     strength=0.8, crop=True)
        assert_same_file(out2 / rel, want)
    entries = by_input(summary_of(out2))
    assert entries["k1.png"]["verticals"]["tilt_deg"] == pytest.approx(12.0)
    assert entries["k1.png"]["verticals"]["mode"] == "manual"


@pytest.mark.parametrize("columns", [40, 120])
def test_progress_bar_on_a_terminal(tmp_path, columns):
    import pty

    src = tmp_path / "in"
    for i in range(3):
        add_image(src, f"t{i}.png", i)
    add_image(src, "lone.png", 3, sidecar=None)
    leader, follower = pty.openpty()
    proc = subprocess.Popen([*CLI, "batch", str(src), "-o", str(tmp_path / "out"),
                             "--resolution", RES, "--workers", "1"],
                            stdout=subprocess.PIPE, stderr=follower, text=True,
                            env={**os.environ, "COLUMNS": str(columns)})
    os.close(follower)
    stdout, _ = proc.communicate(timeout=60)
    screen = b""
    while True:
        try:
            chunk = os.read(leader, 65536)
        except OSError:  # the terminal is closed once the process has gone
            break
        if not chunk:
            break
        screen += chunk
    os.close(leader)
    text = screen.decode("utf-8", "replace")
    assert proc.returncode == 1
    assert "4/4" in text and "1 failed" in text  # count and failures on the bar
    assert ("ETA" in text) == (columns >= 100)  # rate and times where they fit
    assert "[1/4]" not in text  # a bar, not the plain lines
    assert "error: 1 of 4 images failed" in text
    assert "lone.png" in stdout


# --- Dask -------------------------------------------------------------------------------


def test_dask_cluster_matches_local_run(tmp_path, runner):
    from distributed import LocalCluster

    src = tmp_path / "in"
    good = make_tree(src)
    local, remote = tmp_path / "local", tmp_path / "dask"
    args = ["--resolution", RES, "--format", "png", "--interp", "cubic"]
    r = invoke(runner, "batch", src, "-o", local, *args, "--workers", "2")
    assert r.exit_code == 1
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        address = cluster.scheduler_address
        r = invoke(runner, "batch", src, "-o", remote, *args, "--scheduler", address)
        assert r.exit_code == 1
        assert "error: 2 of 6 images failed" in r.stderr
        outputs = {Path(rel).with_suffix(".png").as_posix() for rel in good}
        assert files_under(remote) == files_under(local) == outputs | {SUMMARY_NAME}
        for rel in outputs:
            assert_same_file(remote / rel, local / rel)
        a, b = by_input(summary_of(local)), by_input(summary_of(remote))
        keys = ("output", "points", "status", "error", "fingerprint", "rms", "size")
        assert {k: [e[f] for f in keys] for k, e in a.items()} == \
            {k: [e[f] for f in keys] for k, e in b.items()}
        assert summary_of(remote)["executor"].startswith(f"Dask scheduler {address}")

        before = mtimes(remote, outputs)
        r = invoke(runner, "batch", src, "-o", remote, *args, "--scheduler", address,
                   "--resume")
        assert r.exit_code == 1
        assert mtimes(remote, outputs) == before
        statuses = {k: e["status"] for k, e in by_input(summary_of(remote)).items()}
        assert sorted(statuses.values()) == ["failed"] * 2 + ["skipped"] * 4


def test_unreachable_scheduler_creates_nothing(tmp_path, runner):
    import dask

    src = tmp_path / "in"
    add_image(src, "a.png", 1)
    t0 = time.monotonic()
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        r = invoke(runner, "batch", src, "-o", tmp_path / "out" / "deeper", "--scheduler",
                   "tcp://127.0.0.1:9")
    assert time.monotonic() - t0 < 8
    assert r.exit_code == 1
    assert r.stderr.startswith("error: cannot connect to the Dask scheduler at tcp://127.0.0.1:9")
    assert "after 1 s" in r.stderr
    assert not (tmp_path / "out").exists()


def test_scheduler_connect_timeout():
    """10 s unless Dask's connect timeout is shorter (Dask's own default is 30 s)."""
    import dask

    assert batch_runners.connect_timeout() == 10.0
    with dask.config.set({"distributed.comm.timeouts.connect": "2s"}):
        assert batch_runners.connect_timeout() == 2.0
    with dask.config.set({"distributed.comm.timeouts.connect": "1 minute"}):
        assert batch_runners.connect_timeout() == 10.0


# --- interruption and crashed workers (subprocesses) -------------------------------------


def slow_folder(root: Path, n: int) -> Path:
    """``n`` images for jobs of about 0.1 s each (--size 2000); returns the points file."""
    sc = scene(0)
    pts = write_csv(root / "camera.csv", *sc.control_points(6))
    (root / "in").mkdir()
    for i in range(n):
        cv2.imwrite(str(root / "in" / f"img{i:02d}.png"), sc.image)
    return pts


def wait_for_first_output(out: Path, proc: subprocess.Popen) -> None:
    deadline = time.monotonic() + 60
    while not any(out.glob("img*.png")):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.005)


def wait_for_a_recorded_image(proc: subprocess.Popen) -> str:
    """Read the batch's progress lines (stderr) until one says an image is done: the
    coordinator has recorded it, so a summary written from now on lists it as done. An
    output file on disk says less: its result may still be on its way from the worker."""
    seen = []
    for line in proc.stderr:
        seen.append(line)
        if line.startswith("[") and "] done " in line:
            return "".join(seen)
    pytest.fail(f"the batch ended before an image was done: {''.join(seen)[-400:]}")


def test_ctrl_c_stops_cleanly_and_resume_finishes(tmp_path):
    pts = slow_folder(tmp_path, 16)
    src, out = tmp_path / "in", tmp_path / "out"
    cmd = [*CLI, "batch", str(src), "-o", str(out), "--points", str(pts), "--size", "2000",
           "--workers", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    progress = wait_for_a_recorded_image(proc)
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole process group
    stdout, stderr = proc.communicate(timeout=60)
    stderr = progress + stderr
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    assert "error: interrupted" in stderr
    doc = summary_of(out)
    assert doc["interrupted"] is True and doc["complete"] is False
    statuses = {e["input"]: e["status"] for e in doc["images"]}
    done = sorted(k for k, s in statuses.items() if s == "done")
    assert 1 <= len(done) < 16
    assert all(s in ("done", "pending") for s in statuses.values())
    assert files_under(out) == set(done) | {SUMMARY_NAME}  # no partial or temporary file
    want = tmp_path / "want.png"
    rectify_file(src / done[0], pts, want, size=(2000, None))
    assert_same_file(out / done[0], want)

    before = mtimes(out, done)
    r = subprocess.run([*cmd, "--resume", "--quiet"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert mtimes(out, done) == before
    statuses = {e["input"]: e["status"] for e in summary_of(out)["images"]}
    assert sorted(k for k, s in statuses.items() if s == "skipped") == done
    assert sum(s == "done" for s in statuses.values()) == 16 - len(done)


def test_killed_worker_fails_no_image(tmp_path):
    """A worker killed mid-run (as by the out-of-memory killer) breaks the pool; its
    images are retried in a fresh one and every image comes out right."""
    pts = slow_folder(tmp_path, 16)
    src, out = tmp_path / "in", tmp_path / "out"
    cmd = [*CLI, "batch", str(src), "-o", str(out), "--points", str(pts), "--size", "2000",
           "--workers", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for_first_output(out, proc)
    # forked by the fork server (a child of the batch), or spawned by the batch itself
    kids = psutil.Process(proc.pid).children(recursive=True)
    servers = {p.pid for p in kids
               if p.ppid() == proc.pid and "forkserver" in " ".join(p.cmdline())}
    workers = [p for p in kids if p.ppid() in servers or "spawn_main" in " ".join(p.cmdline())]
    assert len(workers) == 2
    workers[0].kill()
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr
    doc = summary_of(out)
    assert doc["counts"]["done"] == 16
    want = tmp_path / "want.png"
    rectify_file(src / "img00.png", pts, want, size=(2000, None))
    assert files_under(out) == {f"img{i:02d}.png" for i in range(16)} | {SUMMARY_NAME}
    for i in range(16):
        assert_same_file(out / f"img{i:02d}.png", want)


def test_quick_second_ctrl_c_prints_no_traceback(tmp_path):
    """Two Ctrl-Cs in quick succession, early in the run while jobs wait for the workers
    to start: the abandon path stops cleanly, with one error line and code 130."""
    pts = slow_folder(tmp_path, 16)
    src, out = tmp_path / "in", tmp_path / "out"
    cmd = [*CLI, "batch", str(src), "-o", str(out), "--points", str(pts), "--size", "2000",
           "--workers", "2"]
    for attempt in range(6):
        shutil.rmtree(out, ignore_errors=True)
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, start_new_session=True)
        deadline = time.monotonic() + 30
        while not (out / SUMMARY_NAME).exists():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline
            time.sleep(0.001)
        os.killpg(proc.pid, signal.SIGINT)
        time.sleep(0.01 * (attempt % 3))
        os.killpg(proc.pid, signal.SIGINT)
        try:
            stdout, stderr = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
            pytest.fail(f"attempt {attempt}: the batch hung after two Ctrl-Cs")
        assert proc.returncode == 130, (attempt, stderr)
        assert "Traceback" not in stderr and "Exception in thread" not in stderr, stderr
        errors = [ln for ln in stderr.splitlines() if ln.startswith("error:")]
        assert len(errors) == 1 and errors[0].startswith("error: interrupted: "), stderr
        doc = summary_of(out)
        assert set(by_input(doc)) == {f"img{i:02d}.png" for i in range(16)}
        done = {k for k, e in by_input(doc).items() if e["status"] == "done"}
        assert files_under(out) - done <= {SUMMARY_NAME} | {
            k for k, e in by_input(doc).items() if e["status"] == "interrupted"}


# --- names and folders --------------------------------------------------------------------


def test_symlinked_folders_are_followed_once(tmp_path, runner):
    src, other, out = tmp_path / "in", tmp_path / "other", tmp_path / "out"
    add_image(src, "a.png", 1)
    add_image(src, "sub/b.png", 2)
    add_image(other, "c.png", 3)
    add_image(other, "deeper/d.png", 4)
    (src / "sub/up").symlink_to("..")  # a loop
    (src / "alias").symlink_to("sub")  # a second way to a folder walked anyway
    (src / "ext").symlink_to(other)  # a folder outside
    (other / "back").symlink_to(src)  # a loop through the link
    (src / "dangling").symlink_to(tmp_path / "nowhere")
    assert [p.as_posix() for p in discover(src)] == [
        "a.png", "ext/c.png", "ext/deeper/d.png", "sub/b.png"]
    r = invoke(runner, "batch", src, "-o", out, "--size", "100", "-q")
    assert r.exit_code == 0, r.stderr
    assert files_under(out) == {"a.png", "ext/c.png", "ext/deeper/d.png", "sub/b.png",
                                SUMMARY_NAME}

    # a link to the output folder, or to a folder that holds it: refused
    for name, target in (("to_out", out), ("to_tmp", tmp_path)):
        link = other / name
        link.symlink_to(target)
        r = invoke(runner, "batch", src, "-o", out, "--size", "100", "-q", "--resume")
        assert r.exit_code == 1, name
        assert r.stderr.startswith("error: ") and "may not be inside the input folder" in \
            r.stderr and name in r.stderr
        link.unlink()


def test_names_differing_in_case_only_on_a_case_sensitive_file_system(tmp_path, runner):
    src, out = tmp_path / "in", tmp_path / "out"
    add_image(src, "a.png", 1)
    add_image(src, "A.png", 2)
    if len(list(src.iterdir())) < 4:
        pytest.skip("this file system ignores case")
    r = invoke(runner, "batch", src, "-o", out, "--size", "100", "-q")
    assert r.exit_code == 0, r.stderr
    assert files_under(out) == {"a.png", "A.png", SUMMARY_NAME}
    assert batch_plan._ignores_case(out) is False
    assert batch_plan._ignores_case(out / "not" / "yet") is False
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in", "out"]  # no probe left

NOT_UTF8 = os.fsdecode(b"caf\xe9")  # a Latin-1 name: not UTF-8


def add_image_renamed(root: Path, rel: str, seed: int, sidecar: bool = True) -> None:
    """:func:`add_image` under an ASCII name, renamed to ``rel`` (OpenCV crashes on names
    that are not UTF-8)."""
    add_image(root, "tmp.png", seed, ".csv" if sidecar else None)
    (root / rel).parent.mkdir(parents=True, exist_ok=True)
    os.rename(root / "tmp.png", root / rel)
    if sidecar:
        os.rename(root / "tmp.csv", (root / rel).with_suffix(".csv"))


def test_names_that_are_not_utf8(tmp_path):
    src, out = tmp_path / "in", tmp_path / "out"
    src.mkdir()
    try:
        (src / f"{NOT_UTF8}.txt").write_text("probe")
        (src / f"{NOT_UTF8}.txt").unlink()
    except (OSError, UnicodeError):
        pytest.skip("this file system does not take names that are not UTF-8")
    add_image_renamed(src, f"{NOT_UTF8}.png", 1)
    add_image_renamed(src, f"sub/{NOT_UTF8}.png", 2)
    add_image_renamed(src, f"lone-{NOT_UTF8}.png", 3, sidecar=False)
    cmd = [*CLI, "batch", str(src), "-o", str(out), "--size", "100", "--workers", "1"]
    r = subprocess.run(cmd, capture_output=True, text=True, errors="replace", timeout=120)
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr and "internal error" not in r.stderr
    assert "error: 1 of 3 images failed" in r.stderr
    assert "lone-caf\\xe9.png" in r.stdout  # the table names it, its byte escaped
    entries = by_input(summary_of(out))
    for rel in (f"{NOT_UTF8}.png", f"sub/{NOT_UTF8}.png"):
        assert entries[rel]["status"] == "done", entries[rel]
        assert entries[rel]["output"] == rel and entries[rel]["files"] == [rel]
        assert (out / rel).is_file()
    assert (out / SUMMARY_NAME).read_bytes().isascii()
    assert os.path.isfile(os.fsencode(out) + b"/caf\xe9.png")

    r = subprocess.run([*cmd, "--resume", "-q"], capture_output=True, text=True,
                       errors="replace", timeout=120)
    assert r.returncode == 1, r.stderr
    entries = by_input(summary_of(out))
    assert entries[f"{NOT_UTF8}.png"]["status"] == "skipped"
    assert entries[f"sub/{NOT_UTF8}.png"]["status"] == "skipped"


# --- resume after crashes, failures and narrowed or forced reruns --------------------


def test_resume_redoes_a_deleted_output_beside_its_own_world_file(tmp_path, runner):
    src, out = tmp_path / "in", tmp_path / "out"
    pts = write_csv(tmp_path / "camera.csv", *scene(0).control_points(6))
    src.mkdir()
    for i in range(2):
        cv2.imwrite(str(src / f"m{i}.jpg"), scene(i).image)
    args = ["batch", src, "-o", out, "--points", pts, "--size", "100", "--world-file", "-q"]
    assert invoke(runner, *args).exit_code == 0
    assert files_under(out) == {"m0.jpg", "m0.jgw", "m1.jpg", "m1.jgw", SUMMARY_NAME}
    want = tmp_path / "m0-first.jpg"
    (out / "m0.jpg").rename(want)
    before = mtimes(out, ["m1.jpg", "m1.jgw"])
    r = invoke(runner, *args, "--resume")
    assert r.exit_code == 0, r.stderr
    entries = by_input(summary_of(out))
    assert entries["m0.jpg"]["status"] == "done" and entries["m1.jpg"]["status"] == "skipped"
    assert_same_file(out / "m0.jpg", want)
    assert files_under(out) == {"m0.jpg", "m0.jgw", "m1.jpg", "m1.jgw", SUMMARY_NAME}
    assert mtimes(out, ["m1.jpg", "m1.jgw"]) == before


def test_a_stale_world_file_of_another_is_not_removed_without_overwrite(tmp_path, runner):
    """A world file or .prj beside an output that the batch does not write would
    georeference it wrongly: refused without --overwrite (the batch did not write it),
    removed with it."""
    src, out = tmp_path / "in", tmp_path / "out"
    add_image(src, "a.png", 1)
    add_image(src, "b.png", 2)
    out.mkdir()
    (out / "a.pgw").write_text("someone else's world file\n")
    (out / "b.prj").write_text("someone else's CRS\n")
    args = ["batch", src, "-o", out, "--size", "100", "-q", "--workers", "1"]
    r = invoke(runner, *args)
    assert r.exit_code == 1
    entries = by_input(summary_of(out))
    for rel, stale in (("a.png", "a.pgw"), ("b.png", "b.prj")):
        assert entries[rel]["status"] == "failed"
        assert "would georeference" in entries[rel]["error"] and stale in entries[rel]["error"]
    assert files_under(out) == {"a.pgw", "b.prj", SUMMARY_NAME}
    assert (out / "a.pgw").read_text() == "someone else's world file\n"

    r = invoke(runner, *args, "--resume", "--overwrite")
    assert r.exit_code == 0, r.stderr
    assert files_under(out) == {"a.png", "b.png", SUMMARY_NAME}


def crashed_batch(tmp_path: Path, existing: set[str]):
    """A batch of 16 images whose coordinating process is SIGKILLed once its first
    output is there (other than the ``existing`` files); returns the command, the points
    file and the processes it had started (workers, fork server, resource tracker)."""
    pts = slow_folder(tmp_path, 16)
    src, out = tmp_path / "in", tmp_path / "out"
    cmd = [*CLI, "batch", str(src), "-o", str(out), "--points", str(pts), "--size", "2000",
           "--workers", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while not {p.name for p in out.glob("img*.png")} - existing:
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.005)
    helpers = psutil.Process(proc.pid).children(recursive=True)
    proc.kill()
    proc.wait(10)
    return cmd, pts, helpers


def _alive(p: psutil.Process) -> bool:
    try:
        return p.is_running() and p.status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def test_resume_after_the_coordinator_was_killed(tmp_path):
    """Killed outright, the coordinator leaves outputs whose records still say pending.
    Its workers stop (nobody would record what they write), and --resume redoes those
    images, replacing what they wrote, without --overwrite; a file that was there before
    the crashed run is still never replaced."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "img15.png").write_bytes(b"someone else's file")
    cmd, pts, helpers = crashed_batch(tmp_path, {"img15.png"})
    try:
        deadline = time.monotonic() + 10
        while any(_alive(p) for p in helpers):
            assert time.monotonic() < deadline, "processes outlived the killed batch"
            time.sleep(0.05)
    finally:
        for p in helpers:
            with contextlib.suppress(psutil.Error):
                p.kill()
    doc = summary_of(out)
    written = {n for n in files_under(out) if n.startswith("img")} - {"img15.png"}
    statuses = by_input(doc)
    # written after the last summary (pending, owned), or just before the kill (done:
    # on a slow machine the first output can come a second after the first summary)
    assert written and all(statuses[n]["status"] == "done" or (
        statuses[n]["status"] == "pending" and statuses[n].get("owned") is True)
        for n in written)
    assert statuses["img15.png"]["status"] == "pending"
    assert "owned" not in statuses["img15.png"]

    r = subprocess.run([*cmd, "--resume", "--quiet"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 1, r.stderr
    assert "error: 1 of 16 images failed" in r.stderr
    entries = by_input(summary_of(out))
    assert entries["img15.png"]["status"] == "failed"
    assert "exists already" in entries["img15.png"]["error"]
    assert (out / "img15.png").read_text() == "someone else's file"
    assert {k for k, e in entries.items() if e["status"] in ("done", "skipped")} == {
        f"img{i:02d}.png" for i in range(15)}
    want = tmp_path / "want.png"
    rectify_file(tmp_path / "in" / "img00.png", pts, want, size=(2000, None))
    assert files_under(out) == {f"img{i:02d}.png" for i in range(16)} | {SUMMARY_NAME}
    for i in range(15):
        assert_same_file(out / f"img{i:02d}.png", want)


def test_failed_resume_keeps_the_finished_record(tmp_path, runner):
    """A resume that fails an image without touching its finished output (changed options
    refused without --overwrite, a sidecar gone) keeps that output's record, so that a
    later resume with the original options and points still skips it."""
    src, out = tmp_path / "in", tmp_path / "out"
    add_image(src, "a.png", 1)
    add_image(src, "b.png", 2)
    args = ["batch", src, "-o", out, "--workers", "1", "-q"]
    assert invoke(runner, *args, "--size", "100").exit_code == 0
    first = by_input(summary_of(out))
    before = mtimes(out, ["a.png", "b.png"])

    r = invoke(runner, *args, "--size", "120", "--resume")
    assert r.exit_code == 1
    entries = by_input(summary_of(out))
    for rel in ("a.png", "b.png"):
        e = entries[rel]
        assert e["status"] == "failed" and "exists already" in e["error"]
        for key in ("fingerprint", "files", "rms", "size", "resolution"):
            assert e[key] == first[rel][key], key
    assert mtimes(out, ["a.png", "b.png"]) == before

    sidecar = src / "b.csv"
    saved = sidecar.read_bytes()
    sidecar.unlink()
    r = invoke(runner, *args, "--size", "100", "--resume")
    assert r.exit_code == 1
    entries = by_input(summary_of(out))
    assert entries["a.png"]["status"] == "skipped"
    assert entries["b.png"]["status"] == "failed"
    assert entries["b.png"]["error"].startswith("no control points")
    assert entries["b.png"]["fingerprint"] == first["b.png"]["fingerprint"]

    sidecar.write_bytes(saved)
    r = invoke(runner, *args, "--size", "100", "--resume")
    assert r.exit_code == 0, r.stderr
    entries = by_input(summary_of(out))
    assert {k: e["status"] for k, e in entries.items()} == {"a.png": "skipped",
                                                           "b.png": "skipped"}
    for rel in ("a.png", "b.png"):
        for key in ("fingerprint", "files", "rms", "size", "resolution"):
            assert entries[rel][key] == first[rel][key], key
    assert mtimes(out, ["a.png", "b.png"]) == before


def test_overwrite_with_a_glob_keeps_the_records_of_the_others(tmp_path, runner):
    src, out = tmp_path / "in", tmp_path / "out"
    pts = write_csv(tmp_path / "camera.csv", *scene(0).control_points(6))
    for i, rel in enumerate(("s1/p1.png", "s2/p2.png", "s2/p3.png")):
        (src / rel).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(src / rel), scene(i).image)
    args = ["batch", src, "-o", out, "--points", pts, "--size", "100", "-q"]
    assert invoke(runner, *args).exit_code == 0
    first = by_input(summary_of(out))
    before = mtimes(out, ["s2/p2.png", "s2/p3.png"])

    r = invoke(runner, *args, "--overwrite", "--glob", "s1/*")
    assert r.exit_code == 0, r.stderr
    entries = by_input(summary_of(out))
    assert list(entries) == ["s1/p1.png", "s2/p2.png", "s2/p3.png"]
    assert entries["s2/p2.png"] == first["s2/p2.png"]
    assert entries["s1/p1.png"]["status"] == "done"

    r = invoke(runner, *args, "--resume")
    assert r.exit_code == 0, r.stderr
    assert {e["status"] for e in summary_of(out)["images"]} == {"skipped"}
    assert mtimes(out, ["s2/p2.png", "s2/p3.png"]) == before


# --- plans that overwrite nothing, records read typed, one sweep per folder ---------------------


def test_quality_enters_the_fingerprint_of_lossy_outputs_only(tmp_path, runner):
    """--quality decides a JPEG's bytes, not a PNG's: a rerun with another quality skips
    the PNG outputs and redoes the JPEG ones."""
    src, out = tmp_path / "in", tmp_path / "out"
    add_image(src, "a.png", 1)
    add_image(src, "b.jpg", 2)
    args = ["batch", src, "-o", out, "--size", "80", "-q", "--workers", "1"]
    assert invoke(runner, *args, "--quality", "80").exit_code == 0
    r = invoke(runner, *args, "--quality", "50", "--resume", "--overwrite")
    assert r.exit_code == 0, r.stderr
    entries = by_input(summary_of(out))
    assert entries["a.png"]["status"] == "skipped"
    assert entries["b.jpg"]["status"] == "done"


def test_verticals_records_come_from_the_typed_result(tmp_path, monkeypatch):
    """The verticals fields of a record are read from the result's attributes, not from
    its JSON form."""
    from rectify.jobs import VerticalsResult

    src = tmp_path / "in"
    src.mkdir()
    photo = np.full((200, 150, 3), 215, np.uint8)
    cv2.imwrite(str(src / "k.png"), photo)
    plan = plan_batch(src, tmp_path / "out", BatchSpec(verticals=math.radians(12),
                                                      focal_px=300.0))
    (tmp_path / "out").mkdir()

    def no_json(self):
        raise AssertionError("read through to_dict()")

    monkeypatch.setattr(VerticalsResult, "to_dict", no_json)
    record = batch.run_job(plan.jobs[0])
    record = record if isinstance(record, dict) else record.to_dict()
    assert record["status"] == "done", record["error"]
    assert record["verticals"]["mode"] == "manual"
    assert record["verticals"]["tilt_deg"] == pytest.approx(12.0)
    assert record["verticals"]["focal_px"] == 300.0


def test_a_job_sweeps_no_folder_and_a_run_each_folder_once(tmp_path, monkeypatch):
    """Leftovers of killed writers are looked for once per output folder and run: a job
    adds no listing of the folder to that of the single-image call it makes (a listing per
    image is quadratic in a folder of thousands)."""
    import pathlib

    src, out = tmp_path / "in", tmp_path / "out"
    for rel in ("a.png", "b.png", "c.png", "sub/d.png", "sub/e.png"):
        add_image(src, rel, len(rel))
    listings = []
    glob = pathlib.Path.glob

    def counted(self, pattern, *args, **kwargs):
        if pattern.startswith(".rectify-tmp."):
            listings.append(self)
        return glob(self, pattern, *args, **kwargs)

    monkeypatch.setattr(pathlib.Path, "glob", counted)
    plan = plan_batch(src, out, BatchSpec(size=(80, None)))
    (out / "sub").mkdir(parents=True)
    batch.run_job(plan.jobs[0])
    by_job = len(listings)
    listings.clear()
    (tmp_path / "one").mkdir()
    rectify_file(src / "a.png", src / "a.csv", tmp_path / "one" / "a.png", size=(80, None))
    assert by_job == len(listings)
    listings.clear()
    plan = plan_batch(src, out, BatchSpec(size=(80, None), options=WarpOptions(overwrite=True)))
    result = run_batch(plan, workers=1)  # the workers' listings are not counted here
    assert result.counts["done"] == 5
    assert sorted(listings) == [out, out / "sub"]


def test_the_batch_reads_no_private_name_of_the_standard_library():
    """concurrent.futures' and multiprocessing's private attributes change between Python
    versions; read through getattr defaults they would fail silently."""
    import ast

    privates = {"_processes", "_cancel_pending_futures", "_inheriting",
                "_executor_manager_thread"}
    root = Path(batch.__file__).parent
    files = sorted(root.glob("*.py")) if root.name == "batch" else [Path(batch.__file__)]
    found = []
    for path in files + [Path(batch.__file__).parent / "workers.py"]:
        if not path.exists():
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Attribute) and node.attr in privates:
                found.append((path.name, node.attr))
            if isinstance(node, ast.Constant) and node.value in privates:
                found.append((path.name, node.value))
    assert found == []


def test_option_digests_are_those_of_earlier_summaries():
    """A summary written before the batch package (and its typed option objects) still
    resumes: the digests of the options that enter the fingerprints are unchanged."""
    for spec, suffix, digest in (
        (BatchSpec(size=(80, None), options=WarpOptions(world_file=True)), ".png",
         "2d9ecc016b614090296a5f84c4b161de7d4194ef99679bf1f7b6d902daf3854e"),
        (BatchSpec(verticals="auto", focal_px=350.0), ".jpg",
         "a3555300cd828f94533d55db257090f48443ead1ed647fa62d0bcacd65a196af"),
        (BatchSpec(resolution=0.02, extent=(0, 0, 6, 4), options=WarpOptions(
            quality=80, interp="cubic", background="transparent")), ".webp",
         "197429c448ce464bfd5ef279eabef32d4ed2ff60c59f20d749cd7e279ce9795c"),
    ):
        assert spec.digest(suffix) == digest
