"""The job layer: its options, and the work each job does exactly once."""

from __future__ import annotations

import math
import subprocess
import sys

import cv2
import pytest
from test_verticals import F, render, write

import rectify.files
import rectify.jobs as jobs
from rectify.errors import InputError, OptionError
from rectify.jobs import GridOptions, VerticalsOptions, WarpOptions


def _count(monkeypatch, module, name, key=lambda *a, **k: None):
    """Wrap ``module.name`` so that its calls are recorded (``key`` of their arguments)."""
    calls, original = [], getattr(module, name)

    def counted(*args, **kwargs):
        calls.append(key(*args, **kwargs))
        return original(*args, **kwargs)

    monkeypatch.setattr(module, name, counted)
    return calls


def test_a_warp_checks_its_outputs_once(tmp_path, monkeypatch, good):
    """``check_output`` once per job, and ``check_writable`` of the output twice: before
    any work and when its temporary file is created (it used to run three times)."""
    img, pts, _, _ = good
    out = tmp_path / "o.png"
    outputs = _count(monkeypatch, jobs, "check_output")
    writable = _count(monkeypatch, rectify.files, "check_writable", lambda p, *a, **k: p)
    monkeypatch.setattr(jobs, "check_writable", rectify.files.check_writable)  # the counted
    jobs.rectify_file(img, pts, out, resolution=0.02)
    assert len(outputs) == 1
    assert [str(p) for p in writable].count(str(out)) == 2


def test_a_correction_checks_its_outputs_once(tmp_path, monkeypatch):
    img = write(tmp_path / "f.png", render(800, 600, F, 20, 3))
    outputs = _count(monkeypatch, jobs, "check_output")
    jobs.correct_file(img, tmp_path / "o.png", tilt=math.radians(20), focal_px=F)
    assert len(outputs) == 1


def test_verticals_auto_decodes_the_image_once(tmp_path, monkeypatch):
    img = write(tmp_path / "f.png", render(800, 600, F, 20, 3))
    decodes = _count(monkeypatch, cv2, "imdecode")
    result = jobs.correct_file(img, tmp_path / "o.png", auto=True, focal_px=F)
    assert "tilt" in result.estimated
    assert len(decodes) == 1


def test_options_name_the_parameters_they_refuse():
    cases = [
        (lambda: WarpOptions(interp="bicubic"), ("interp",), "expected one of"),
        (lambda: WarpOptions(background="red"), ("background",), "expected 'transparent'"),
        (lambda: WarpOptions(quality=0), ("quality",), "1..100"),
        (lambda: GridOptions(resolution=1.0, size=(10, None)), ("resolution", "size"),
         "not both"),
        (lambda: GridOptions(resolution=0), ("resolution",), "positive"),
        (lambda: GridOptions(size="0x3"), ("size",), "positive pixels"),
        (lambda: GridOptions(extent=(0, 0, 0, 1)), ("extent",), "XMIN < XMAX"),
        (lambda: GridOptions(extent="left"), ("extent",), "got 'left'"),
        (lambda: VerticalsOptions(tilt=0.1, auto=True), ("tilt", "auto"), "not both"),
        (lambda: VerticalsOptions(), ("tilt", "auto"), "tilt"),
        (lambda: VerticalsOptions(tilt=0.1, strength=1.5), ("strength",), "0..1, got 1.5"),
        (lambda: VerticalsOptions(tilt=0.1, focal_px=1.0, focal_mm=2.0),
         ("focal_px", "focal_mm"), "not both"),
        (lambda: VerticalsOptions(tilt=0.1, focal_mm=24.0), ("focal_mm", "sensor_width_mm"),
         "sensor width"),
    ]
    for make, names, reason in cases:
        with pytest.raises(OptionError, match=reason) as caught:
            make()
        assert caught.value.names == names
        assert isinstance(caught.value, InputError)


def test_grid_options_read_their_text_forms():
    assert GridOptions(extent=" Image ").extent == "image"
    assert GridOptions(extent="0,1,2,3").extent == (0.0, 1.0, 2.0, 3.0)
    assert GridOptions(size="40x30").size == (40, 30)
    assert GridOptions(size=(40, None)).size == (40, None)
    v = VerticalsOptions(tilt=math.radians(10), pan="auto")
    assert v.auto_pan and v.tilt == pytest.approx(math.radians(10))


def test_the_old_keywords_build_the_options(tmp_path, good):
    img, pts, _, _ = good
    a = jobs.rectify_file(img, pts, tmp_path / "a.png", resolution=0.02)
    b = jobs.rectify_file(img, pts, tmp_path / "b.png", GridOptions(resolution=0.02))
    assert a.grid == b.grid
    with pytest.raises(TypeError):
        jobs.rectify_file(img, pts, tmp_path / "c.png", GridOptions(), resolution=0.02)


def test_a_plain_warp_loads_neither_ortho_nor_verticals():
    """``rectify warp`` imports only what it uses: the jobs of ortho and verticals (and
    their maths) load when first named."""
    code = ("import sys, rectify.jobs as j; before = set(sys.modules); j.correct_file, "
            "j.rectify_plane; print(sorted({'rectify.ortho', 'rectify.verticals'} & before),"
            " sorted({'rectify.ortho', 'rectify.verticals'} - set(sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["[]", "[]"]


def test_a_folder_is_swept_of_old_temporaries_once_per_process(tmp_path, monkeypatch, good):
    """The first job writing into a folder removes what a killed run left there (older
    than this process); later jobs into it list it no more: a batch of n images into one
    folder lists it once, not n times."""
    import os

    img, pts, _, _ = good
    monkeypatch.setattr(jobs, "_SWEPT", set())
    sweeps = _count(monkeypatch, jobs, "remove_leftovers", lambda p, **k: p.parent)
    (tmp_path / "a").mkdir()
    left = rectify.files.temporary_name(tmp_path / "a" / "o1.png")  # as a killed run left it
    left.write_bytes(b"partial")
    os.utime(left, (rectify.files.RUN_START - 60,) * 2)
    for name in ("o1.png", "o2.png", "o3.png"):
        jobs.rectify_file(img, pts, tmp_path / "a" / name, resolution=0.05)
    jobs.rectify_file(img, pts, tmp_path / "o4.png", resolution=0.05)
    assert sweeps == [tmp_path / "a", tmp_path]
    assert not left.exists()
