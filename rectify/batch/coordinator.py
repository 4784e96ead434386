"""Folder jobs: every image of a folder tree, in parallel processes or on a Dask cluster.

A batch applies the single-image functions to every image of a folder, one image per
job: :func:`rectify.pipeline.rectify_file` (control points) or
:func:`rectify.verticals.correct_file` (converging verticals). Nothing here warps,
fits or decodes on its own, so a batch output is byte for byte the output of the
single-image command with the same options.

Conventions
-----------
Those of :mod:`rectify.pipeline` and :mod:`rectify.points`: image coordinates
``(col, row)``, x right, y down, pixel centres at integers; object x right/east, y
up/north; an output extent bounds pixel edges; angles are radians (``BatchSpec.verticals``
is a tilt in radians or ``"auto"``). Control points refer to the image as a viewer shows
it (EXIF orientation applied) unless ``WarpOptions.ignore_exif``.

Folders
-------
- Discovery (:func:`discover`) walks ``input_dir`` recursively in sorted order, keeps the
  files whose extension is one of :data:`IMAGE_SUFFIXES` (case-insensitive) and skips
  hidden files and folders (names starting with ``.``). A glob pattern narrows the set:
  without ``/`` it matches the file name, with ``/`` the path relative to ``input_dir``
  (``*`` matches across folders); matching is case-insensitive.
- Symbolic links to files are images like the others. Links to folders are followed,
  after the folders reached without a link, and a folder whose real path was walked
  already (a second link to it, a loop) is skipped: each folder is walked once, at the
  path that reaches it without a link if there is one, else under the first link to it.
- Output paths mirror the input sub-paths: ``input_dir/a/b.jpg`` becomes
  ``output_dir/a/b.jpg``, or ``output_dir/a/b.png`` with ``format="png"``.
  ``output_dir`` may not be ``input_dir``, inside it, or contain it, also not through a
  followed link (to the output folder, into it or to a folder that holds it).
- No file that existed before the batch is overwritten or removed without
  ``WarpOptions.overwrite``, but files that this output folder's batch wrote for the same
  image and that a rerun may replace (see "Summary and resume" and :attr:`Job.replaceable`).
  A job's files (:attr:`Job.writes`) are its output and the world file and ``.prj``
  beside it: those it writes, and those it removes because they would georeference the
  new output wrongly (:func:`rectify.pipeline.georeference_files`). A replaceable file
  is removed only while it is still the file planned on; any other file at a job's paths,
  also one that appears during the run, is replaced only with ``overwrite``. Every file
  is written atomically (a temporary file beside the target, renamed), so an interrupted
  or failed job leaves no partial file.
- One batch at a time writes into an output folder: :func:`run_batch` holds its lock
  (:data:`LOCK_NAME`, with the owner's pid, host and start) for the whole run, and refuses
  a folder another batch holds, or whose summary changed since the plan was made. A lock
  left by a batch killed outright is taken over (see :class:`_FolderLock`).

Job model
---------
:func:`plan_batch` turns the folder into one :class:`Job` per image: source and output
path, control-point file (``BatchSpec.points`` for all, else the sidecar ``NAME.csv``,
``NAME.json`` or ``NAME.points`` beside ``NAME.ext``; none in verticals mode) and the
:class:`BatchSpec`. An image without a usable sidecar, or whose output path another image
already takes, is failed at planning. Output paths are compared exactly, or ignoring
case where the output folder's file system does (``a.jpg`` and ``A.jpg`` are one file
there): that is probed, only when two outputs differ in case alone, with a temporary
file made and removed at once in ``output_dir`` or its nearest existing ancestor.
:func:`run_job` runs one job wherever it is sent and returns its summary entry; it never
raises for a bad image: an unreadable file, a bad sidecar or a degenerate point set fail
that image alone.

:func:`run_batch` executes the jobs in a local process pool (workers forked from a fork
server, or spawned where there is none: see :mod:`rectify.workers`; each worker
runs OpenCV single-threaded so that N workers use N cores) or as tasks on a running
``dask.distributed`` scheduler, which must answer within 10 s (or Dask's
``distributed.comm.timeouts.connect`` when that is shorter) and have a worker within 30 s;
the output folder is created only then. At most :data:`IN_FLIGHT_PER_WORKER` jobs per worker
(per worker thread on Dask, counted again as workers join) are submitted at a time, so
memory stays bounded on a folder of any size. A local worker
process that dies (a crash in a codec, the out-of-memory killer) takes the images it
held with it; those are retried one at a time in a fresh pool, and the one whose worker
dies again fails alone. Before it writes, a job removes the temporary files that a
writer killed outright (SIGKILL) left beside its outputs, and a batch those in the
output folder: only those older than the run that no live writer holds
(:mod:`rectify.files`). A worker whose result never came back (it died after renaming
its output into place) leaves an output that the retry finds in its way: it keeps it if
it holds the bytes it makes again itself, and fails the image ("exists already")
otherwise, so that nothing of anybody else's is ever taken for its own. A coordinating
process killed outright leaves no local worker behind: each one watches a pipe that only
the coordinator holds open and, once that ends, stops as SIGTERM stops it (its atomic
writes unwound), so that none goes on writing outputs that no summary records, or waits
forever with the fork server. Tasks already running on Dask workers finish there.

Summary and resume
------------------
``output_dir/rectify-batch.json`` (:data:`SUMMARY_NAME`, written atomically during the run
and at its end) describes the output folder: it lists every image with its ``status``
(``done``, ``skipped``, ``failed``, or after Ctrl-C ``interrupted``/``pending``), output,
RMS of the control-point fit (image pixels), error message, seconds and fingerprint. The
previous summary is read with ``resume`` and with ``overwrite`` (one that cannot be read
is then replaced). After a run narrowed by a glob, the images of the input folder that the
run left out keep the records an earlier run wrote, so that a later ``resume`` still skips
them. A failed attempt does not discard the record of an output that it left in place: an
image that fails while the finished output of its previous record is there, untouched (a
changed input or changed options refused because that output exists, a sidecar gone or
doubled), keeps that output's ``fingerprint``, ``files``, RMS, size and resolution in its
``failed`` record, so that a later resume with the original input, points and options
skips it. ``counts`` (images per status) always describes the ``images`` listed, while
:attr:`BatchResult.counts` describes the images of the run. ``complete`` is true once no
image of the run is ``pending`` or ``interrupted``, ``interrupted`` once a Ctrl-C stopped
the run (both can be true when the Ctrl-C came after the last image). The file is JSON
with one image per line, in ASCII: a file name that is not valid UTF-8 (``caf\\xe9.jpg``
in Latin-1) is listed as Python carries it (:func:`os.fsdecode`), each byte that is not
UTF-8 a lone surrogate written as an escape (``"caf\\udce9.jpg"``), which Python's
:mod:`json` reads back exactly (readers in other languages may replace it with U+FFFD).

The fingerprint is the SHA-256 of the input image's bytes, the control-point file's bytes,
the normalised options (:meth:`BatchSpec.normalized`) and the output's relative path (in
UTF-8, a name's bytes that are not UTF-8 as they are). Content rather than ``(size,
mtime_ns)``: an edit that keeps the size and the time stamp (``exiftool -P`` changing the
orientation), copies and restores that change time stamps but not content, and the coarse
or skewed clocks of network file systems shared by a Dask cluster would all defeat a time
stamp. Hashing reads each input once more; it runs in the workers, in parallel, before the
decode that reads the same bytes again from the cache.

With ``resume=True`` an image whose previous record is ``done`` or ``skipped`` (or
``failed`` with the ``files`` of an output left in place), whose recorded files exist and
whose fingerprint is unchanged is skipped and nothing of it is rewritten; every other
image runs again, and replaces an existing file only with ``overwrite``, but for a world
file or ``.prj`` that the finished record lists (in ``files``) beside an output since
removed (stale: removed). The records of a run's jobs are ``pending`` until they finish (a
resume's finished images keep their earlier record instead), and owned when each file at
the image's output paths that existed when the run planned it is one this folder's batch
wrote for the image; a run killed outright (its summary is written at most once a second)
or stopped by a second Ctrl-C may have written such an image after its last summary, and a
resume redoes it: it has no fingerprint to be skipped by. The files it then finds at the
image's paths are kept if they hold the bytes it makes again, and refused ("exists
already") if not (:attr:`Job.adopt`): a file put there by something else is replaced only
with ``overwrite``.

Interruption
------------
Local workers ignore SIGINT and SIGHUP, so a Ctrl-C or a hang-up reaches the coordinating
process only. SIGTERM and SIGHUP to the coordinator (where Python's default or
:mod:`rectify.interrupts`' handler is set) act as two quick Ctrl-Cs: the running jobs are
abandoned as described below, and :class:`BatchInterrupted` carries the signal. Run from
the main thread with Python's default SIGINT handler, the coordinator takes a Ctrl-C only
while it waits for jobs (looking for one every 0.1 s there), never between a finished job
and its record nor inside the locks of :mod:`concurrent.futures`. It then submits nothing
more, cancels the jobs not yet started (``pending``; a local pool is shut down, which
drops them), lets the running ones finish (their records are exact), writes the summary
and raises :class:`BatchInterrupted`. A second Ctrl-C abandons the running jobs: once the
pool has dropped the cancelled jobs, local workers are sent SIGTERM, which unwinds the
atomic writes (no temporary file is left) before they exit; Dask tasks are cancelled.
Those images are ``interrupted``, with no fingerprint and ``owned`` as their pending
record was: one whose output was renamed into place in that instant keeps it, and a
resume redoes it (see "Summary and resume").
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import fnmatch
import hashlib
import json
import math
import os
import shutil
import signal
import socket
import tempfile
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from rectify import __version__, raster
from rectify import points as points_io
from rectify.checks import below_right_angle, number, positive
from rectify.errors import InputError, OptionError, OutputError, error_text
from rectify.files import (
    MAX_TEXT_BYTES,
    OutputSet,
    check_regular_file,
    remove_leftovers,
    temporary_name,
    try_lock,
    write_text,
)
from rectify.interrupts import TERMINATING, is_default
from rectify.pipeline import (
    WarpOptions,
    check_background_format,
    georeference_files,
    rectify_file,
)
from rectify.warp import parse_background
from rectify.workers import pool_context, start_fork_server

__all__ = [
    "IMAGE_SUFFIXES",
    "FORMATS",
    "SUMMARY_NAME",
    "LOCK_NAME",
    "STATUSES",
    "IN_FLIGHT_PER_WORKER",
    "BatchSpec",
    "Job",
    "BatchPlan",
    "BatchProgress",
    "BatchResult",
    "BatchInterrupted",
    "OptionError",
    "discover",
    "plan_batch",
    "fingerprint",
    "run_job",
    "run_batch",
    "default_workers",
]

#: Extensions of the files a batch treats as images (compared in lower case).
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".webp")
#: Output formats selectable with ``BatchSpec.format``, and the extension each writes.
FORMATS = {"png": ".png", "jpg": ".jpg", "tif": ".tif"}
#: File name of the summary in the output folder.
SUMMARY_NAME = "rectify-batch.json"
#: File name of the lock that a running batch holds in its output folder.
LOCK_NAME = ".rectify-batch.lock"
#: Every status an image can have in the summary.
STATUSES = ("done", "skipped", "failed", "interrupted", "pending")
#: Jobs submitted at a time per local worker process (per worker thread on Dask).
IN_FLIGHT_PER_WORKER = 2

_SUMMARY_VERSION = 1
#: What a failed image keeps of the record of an earlier output left in place.
_KEPT = ("fingerprint", "files", "rms", "size", "resolution", "verticals")
_FINGERPRINT_TAG = b"rectify-batch-fingerprint-1\0"
_QUALITY_SUFFIXES = (".jpg", ".jpeg", ".webp")
_SUMMARY_INTERVAL = 1.0  # seconds between summary writes during a run
_CTRL_C_POLL = 0.1  # seconds between looks for a Ctrl-C while the coordinator waits
_CANCEL_WAIT = 1.0  # seconds to wait for a pool to drop its cancelled jobs
_DASK_CONNECT_TIMEOUT = 10.0  # seconds to wait for the scheduler (or Dask's, if shorter)
_DASK_WORKER_TIMEOUT = 30.0  # seconds to wait for a first worker on the scheduler
_DASK_RECOUNT = 5.0  # seconds between counts of the scheduler's worker threads


# --------------------------------------------------------------------------- the spec


def _checked(check: Callable, value, name: str) -> float:
    """``check(value, name)`` of :mod:`rectify.checks`, its error as an :class:`OptionError`."""
    try:
        return check(value, name)
    except InputError as exc:
        raise OptionError((name,), str(exc).removeprefix(f"{name}: ")) from None



@dataclass(frozen=True)
class BatchSpec:
    """What to do with every image of a batch.

    Parameters
    ----------
    points : path, optional
        One control-point file for every image (a fixed camera, a copy stand). When
        None and ``verticals`` is None, each image ``NAME.ext`` uses the sidecar
        ``NAME.csv``, ``NAME.json`` or ``NAME.points`` beside it.
    verticals : "auto" or float, optional
        Correct converging verticals instead of using control points: ``"auto"``
        estimates the tilt from the image, a float is the camera's tilt in radians
        (``|tilt| < π/2``).
    extent, resolution, size, refine, robust
        As for :func:`rectify.pipeline.rectify_file` (control-point modes only).
    focal_px, focal_mm, sensor_width_mm : float, optional
        Focal length for verticals mode where the EXIF data has none: in pixels, or in
        mm with the sensor width in mm (see :func:`rectify.verticals.focal_length`).
    strength, aspect : float
        Verticals mode: the fraction of the tilt corrected (0..1) and the scale of the
        output's vertical axis (> 0), as for :func:`rectify.verticals.correct_file`.
    crop : bool
        Verticals mode: keep the largest axis-aligned rectangle of valid pixels.
    options : WarpOptions
        Interpolation, background, world file, quality, pixel limit, EXIF, overwrite.
        ``quality`` applies to JPEG and WebP outputs and is dropped for the others; a
        world file needs control points.
    format : {"png", "jpg", "tif"}, optional
        Output format for every image (any case; stored in lower case); default the
        input's own extension.

    Raises
    ------
    OptionError
        ``points`` and ``verticals`` both given; a tilt that is not finite or not below
        90° in magnitude; an unknown format; both ``resolution`` and ``size``, or a
        resolution <= 0; control-point options or a world file in verticals mode (its
        output is not georeferenced), or verticals options without it; a focal length in
        pixels and in mm, one in mm without the sensor width (or the reverse), or one <= 0;
        a strength outside 0..1 or an aspect <= 0.
    """

    points: Path | None = None
    verticals: str | float | None = None
    extent: str | tuple[float, float, float, float] = "points"
    resolution: float | None = None
    size: tuple[int, int | None] | None = None
    refine: bool = False
    robust: str | None = None
    focal_px: float | None = None
    focal_mm: float | None = None
    sensor_width_mm: float | None = None
    strength: float = 1.0
    aspect: float = 1.0
    crop: bool = False
    options: WarpOptions = WarpOptions()
    format: str | None = None

    def __post_init__(self):
        def put(name: str, value) -> None:
            object.__setattr__(self, name, value)

        if self.points is not None:
            put("points", Path(self.points))
        if self.points is not None and self.verticals is not None:
            raise OptionError(("points", "verticals"),
                              "give control points or verticals, not both")
        if isinstance(self.verticals, str):
            if self.verticals != "auto":
                raise OptionError(("verticals",), "expected 'auto' or a tilt in radians, "
                                  f"got {self.verticals!r}")
        elif self.verticals is not None:
            put("verticals", _checked(below_right_angle, self.verticals, "verticals"))
        if self.format is not None:
            if str(self.format).lower() not in FORMATS:
                raise OptionError(("format",), f"expected one of {', '.join(FORMATS)}, "
                                  f"got {self.format!r}")
            put("format", str(self.format).lower())
        if self.format is not None:
            _check_alpha(self.options, FORMATS[self.format], ("format", "background"))
        if self.resolution is not None and self.size is not None:
            raise OptionError(("resolution", "size"),
                              "give either a resolution or a size, not both")
        if self.resolution is not None:
            put("resolution", _checked(positive, self.resolution, "resolution"))
        if self.verticals is not None:
            self._check_verticals_mode()
        else:
            given = [name for name, value, default in (
                ("focal_px", self.focal_px, None), ("focal_mm", self.focal_mm, None),
                ("sensor_width_mm", self.sensor_width_mm, None),
                ("strength", self.strength, 1.0), ("aspect", self.aspect, 1.0),
                ("crop", self.crop, False)) if value != default]
            if given:
                raise OptionError(given, "verticals options do not apply to control points")
        strength = _checked(number, self.strength, "strength")
        if not 0.0 <= strength <= 1.0:
            raise OptionError(("strength",), f"expected a value in 0..1, got {strength:g}")
        put("strength", strength)
        put("aspect", _checked(positive, self.aspect, "aspect"))

    def _check_verticals_mode(self) -> None:
        """The checks of verticals mode: no control-point options, no world file, one
        complete focal length; the focal lengths given become floats."""
        given = [name for name, value, default in (
            ("extent", self.extent, "points"), ("resolution", self.resolution, None),
            ("size", self.size, None), ("refine", self.refine, False),
            ("robust", self.robust, None)) if value != default]
        if given:
            raise OptionError(given, "control-point options do not apply to verticals mode")
        if self.options.world_file:
            raise OptionError(("world_file",), "verticals mode writes no world file: its "
                              "outputs are not georeferenced")
        focal = {name: getattr(self, name) for name in ("focal_px", "focal_mm",
                                                        "sensor_width_mm")}
        given = [name for name, value in focal.items() if value is not None]
        if self.focal_px is not None and len(given) > 1:
            raise OptionError(given, "give the focal length in pixels, or in mm with the "
                              "sensor width, not both")
        if (self.focal_mm is None) != (self.sensor_width_mm is None):
            raise OptionError(("focal_mm", "sensor_width_mm"), "a focal length in mm needs "
                              "the sensor width in mm along the image's width, and the "
                              "reverse")
        for name in given:
            object.__setattr__(self, name, _checked(positive, focal[name], name))

    @property
    def mode(self) -> str:
        """``"points"`` (one set for all), ``"sidecar"`` or ``"verticals"``."""
        if self.verticals is not None:
            return "verticals"
        return "points" if self.points is not None else "sidecar"

    def normalized(self) -> dict:
        """The options that decide an output's content, as plain JSON data.

        Paths are left out (their files' bytes enter the fingerprint instead), and so is
        ``overwrite``, which decides whether an output may be replaced, not what it holds.
        """
        warp = dataclasses.asdict(self.options)
        del warp["overwrite"]
        background = parse_background(self.options.background)
        warp["background"] = list(background) if isinstance(background, tuple) else background
        extent = self.extent if isinstance(self.extent, str) else [float(v) for v in self.extent]
        return {
            "mode": self.mode,
            "verticals": self.verticals,
            "extent": extent,
            "resolution": self.resolution,
            "size": None if self.size is None else list(self.size),
            "refine": self.refine,
            "robust": self.robust,
            "focal_px": self.focal_px,
            "focal_mm": self.focal_mm,
            "sensor_width_mm": self.sensor_width_mm,
            "strength": self.strength,
            "aspect": self.aspect,
            "crop": self.crop,
            "format": self.format,
            "warp": warp,
        }

    def digest(self) -> str:
        """SHA-256 (hex) of :meth:`normalized` as canonical JSON."""
        text = json.dumps(self.normalized(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    def options_for(self, output: Path) -> WarpOptions:
        """The warp options of one output: ``quality`` only for JPEG and WebP files."""
        if self.options.quality is not None and output.suffix.lower() not in _QUALITY_SUFFIXES:
            return dataclasses.replace(self.options, quality=None)
        return self.options


def _check_alpha(options: WarpOptions, suffix: str, names: tuple[str, ...],
                 example: str | None = None) -> None:
    """Refuse a transparent background for outputs of a format without alpha (the rule
    of :func:`rectify.pipeline.check_background_format`), as an :class:`OptionError`."""
    try:
        check_background_format(Path(f"output{suffix}"), options)
    except OutputError:
        what = f"{example} would be written as {suffix}" if example else f"{suffix} has none"
        raise OptionError(names, f"a transparent background needs a format with alpha: "
                          f"{what}; choose png or tif") from None


# --------------------------------------------------------------------------- discovery


def discover(input_dir: str | os.PathLike, *, glob: str | None = None) -> list[Path]:
    """The images of a folder tree, as paths relative to it, in sorted order.

    Parameters
    ----------
    input_dir : path
        The folder to walk, recursively. Symbolic links to folders are followed once
        the folders reached without links are walked; a folder whose real path was
        walked already (a second link to it, a loop) is skipped.
    glob : str, optional
        Keep only images matching this pattern (case-insensitive): without ``/`` it
        matches the file name, with ``/`` the relative path in POSIX form, where ``*``
        also matches ``/``.

    Returns
    -------
    list of pathlib.Path
        Relative paths of files with an extension in :data:`IMAGE_SUFFIXES`, hidden files
        and everything under hidden folders left out, sorted by path components
        (``a/z.jpg`` before ``a.jpg``, as ``("a", "z.jpg") < ("a.jpg",)``).

    Raises
    ------
    InputError
        ``input_dir`` is not a folder.
    OSError
        A sub-folder cannot be listed.
    """
    root = Path(input_dir)
    if not root.is_dir():
        raise InputError(f"{root}: expected a folder of images")
    return _walk(root, glob)


def _walk(root: Path, glob: str | None, output_dir: Path | None = None) -> list[Path]:
    """:func:`discover`; with ``output_dir`` (resolved), an :class:`OutputError` for a
    followed link whose folder holds ``output_dir`` or lies inside it."""
    pattern = None if glob is None else glob.lower()

    def fail(error: OSError) -> None:
        raise error

    visited = {os.path.realpath(root)}
    links: deque[str] = deque()  # linked folders, followed after the real ones
    found = []

    def walk(top: str) -> None:
        for folder, subfolders, names in os.walk(top, onerror=fail):
            keep = []
            for d in sorted(subfolders):
                if d.startswith("."):
                    continue
                path = os.path.join(folder, d)
                if os.path.islink(path):
                    links.append(path)
                    continue
                real = os.path.realpath(path)
                if real not in visited:  # else walked already (from inside a link)
                    visited.add(real)
                    keep.append(d)
            subfolders[:] = keep
            for name in names:
                if name.startswith(".") or Path(name).suffix.lower() not in IMAGE_SUFFIXES:
                    continue
                rel = Path(folder, name).relative_to(root)
                if pattern is not None:
                    subject = rel.as_posix() if "/" in pattern else name
                    if not fnmatch.fnmatchcase(subject.lower(), pattern):
                        continue
                found.append(rel)

    walk(os.fspath(root))
    while links:
        link = links.popleft()
        real = os.path.realpath(link)
        if real in visited or not os.path.isdir(link):
            continue  # walked already (a loop, a second way there) or dangling
        if output_dir is not None and (_is_within(output_dir, Path(real))
                                       or _is_within(Path(real), output_dir)):
            raise OutputError(f"{output_dir}: the output folder may not be inside the "
                              f"input folder {root}, also not through the link {link} "
                              f"(to {real}): its outputs would be inputs of the next run")
        visited.add(real)
        walk(link)
    return sorted(found, key=lambda p: p.parts)


def _sidecars(folder: Path, cache: dict[Path, dict[str, list[Path]]]) -> dict[str, list[Path]]:
    """Control-point files of one folder by stem (visible files, any case of extension)."""
    if folder not in cache:
        by_stem: dict[str, list[Path]] = {}
        with os.scandir(folder) as entries:
            for e in entries:
                p = Path(e.path)
                if (not e.name.startswith(".") and p.suffix.lower() in points_io.SUFFIXES
                        and e.is_file()):
                    by_stem.setdefault(p.stem, []).append(p)
        cache[folder] = {stem: sorted(paths) for stem, paths in by_stem.items()}
    return cache[folder]


# --------------------------------------------------------------------------- planning


@dataclass(frozen=True)
class Job:
    """One image of a batch, complete enough to run on any worker that sees the files.

    Attributes
    ----------
    input, output : pathlib.Path
        Absolute paths of the source image and of the output file.
    relative, output_relative : str
        The same paths relative to the input and output folders (POSIX form), as in
        the summary.
    points : pathlib.Path or None
        Control-point file (None in verticals mode).
    points_label : str or None
        ``points`` as the summary names it: relative to the input folder when inside it.
    spec : BatchSpec
        What to do.
    spec_digest : str
        :meth:`BatchSpec.digest`, computed once for the batch.
    previous : str or None
        Fingerprint of a finished record of the same output in the previous summary
        (read with resume or overwrite): ``done`` or ``skipped``, or ``failed`` with the
        ``files`` of an earlier output it left in place.
    previous_files : tuple of pathlib.Path
        Absolute paths of the files that record lists (output, world file, ``.prj``).
    resume : bool
        Skip the job when its fingerprint equals ``previous`` and ``previous_files``
        exist.
    replaceable : tuple of (pathlib.Path, tuple)
        Stale files the job removes without ``overwrite``: the world file and ``.prj``
        that the finished record lists beside an output that was gone at planning, each
        with its ``(device, inode, size, mtime_ns)`` then. They are removed only while
        the output is still gone and each is still that file; any other file at the
        job's paths, also one that appears during the run, is replaced only with
        ``overwrite``.
    owned : bool
        Each of the job's files that existed at planning is one this output folder's
        batch wrote for the image (also a finished output, which only ``overwrite``
        replaces); written as ``"owned": true`` into the job's ``pending`` and
        ``interrupted`` records, so that a resume may redo it.
    since : float or None
        When the run started (``time.time()``, set by :func:`run_batch`): temporary files
        beside the job's outputs that are older and that no live writer holds are
        leftovers of a killed run, removed before the job writes; newer ones are not
        this job's to remove.
    adopt : bool
        Files at the job's paths may be this folder's batch's own work that no record
        lists: a worker that died after renaming its output into place (the job runs
        again), or a run killed outright whose record is ``pending`` or ``interrupted``
        and ``owned``. The job then writes its files aside first: each file there
        already must hold the same bytes as the one made again (the same code on the
        same input and options), and is kept; any other is "exists already".
    """

    input: Path
    output: Path
    relative: str
    output_relative: str
    points: Path | None
    points_label: str | None
    spec: BatchSpec
    spec_digest: str
    previous: str | None = None
    previous_files: tuple[Path, ...] = ()
    resume: bool = False
    replaceable: tuple[tuple[Path, tuple], ...] = ()
    owned: bool = False
    since: float | None = None
    adopt: bool = False

    @property
    def writes(self) -> tuple[Path, ...]:
        """Every file the job may write or remove: the output, and the world file and
        ``.prj`` beside it, those it writes (``WarpOptions.world_file``) and those it
        removes as they would georeference the new output wrongly
        (:func:`rectify.pipeline.georeference_files`)."""
        written, removed = georeference_files(self.output, self.spec.options)
        return (self.output, *written, *removed)

    def warp_options(self) -> WarpOptions:
        """The warp options of this output (:meth:`BatchSpec.options_for`)."""
        return self.spec.options_for(self.output)


@dataclass
class BatchPlan:
    """The jobs of a batch and the records that exist before it runs.

    Attributes
    ----------
    input_dir, output_dir : pathlib.Path
        Absolute folders.
    spec : BatchSpec
        What to do with every image.
    jobs : list of Job
        The images to run, in discovery order.
    entries : list of dict
        One summary entry per discovered image, in discovery order, as it stands before
        the run: the previous record of a finished image (resume; also one ``failed``
        that kept an earlier output's record), ``pending`` for other jobs, ``failed``
        for an image refused at planning (with the record of its earlier output, if it
        is in place, when the sidecar is the problem).
    kept : list of dict
        Records of the previous summary (resume or overwrite) for images of the input
        folder that are not in this run (another glob), kept as they were so that a
        later run can still resume them.
    previous : dict
        Records of the previous summary by input path (resume or overwrite), to carry
        the RMS and size of skipped images and of failed ones whose earlier output is
        in place.
    summary_state : tuple or None
        ``(device, inode, size, mtime_ns)`` of the summary at planning (None: there was
        none); :func:`run_batch` refuses a plan whose summary has changed since.
    """

    input_dir: Path
    output_dir: Path
    spec: BatchSpec
    jobs: list[Job]
    entries: list[dict]
    kept: list[dict]
    previous: dict[str, dict]
    summary_state: tuple | None = None

    @property
    def summary_path(self) -> Path:
        """``output_dir / SUMMARY_NAME``."""
        return self.output_dir / SUMMARY_NAME


def _new_entry(relative: str, output_relative: str | None, points: str | None) -> dict:
    return {"input": relative, "output": output_relative, "points": points,
            "status": "pending", "rms": None, "size": None, "resolution": None,
            "error": None, "seconds": None, "fingerprint": None}


def _is_within(inner: Path, outer: Path) -> bool:
    return inner == outer or outer in inner.parents


def _label(path: Path, root: Path) -> str:
    return path.relative_to(root).as_posix() if _is_within(path, root) else str(path)


def plan_batch(input_dir: str | os.PathLike, output_dir: str | os.PathLike,
               spec: BatchSpec = BatchSpec(), *, glob: str | None = None,
               resume: bool = False) -> BatchPlan:
    """Discover the images and prepare one job per image; write nothing (but a probe of
    whether the output folder ignores case, removed at once: see the module notes).

    Parameters
    ----------
    input_dir : path
        Folder of images, walked recursively (see :func:`discover`).
    output_dir : path
        Folder for the outputs (created by :func:`run_batch`); not inside
        ``input_dir``, and not containing it.
    spec : BatchSpec
        What to do with every image.
    glob : str, optional
        Narrow the images, as in :func:`discover`.
    resume : bool
        Read the previous summary in ``output_dir`` so that finished, unchanged images
        are skipped. With ``spec.options.overwrite`` it is read too (one that cannot be
        read is then ignored), for the records of the images that the run leaves out and
        of the files the batch wrote, but nothing is skipped.

    Returns
    -------
    BatchPlan

    Raises
    ------
    InputError
        No images found; the control-point file is missing; a previous summary that
        cannot be read (resume).
    OutputError
        ``output_dir`` is ``input_dir``, inside it or contains it, or is a file; a
        previous summary exists and neither ``resume`` nor ``overwrite`` is set.
    """
    input_dir = Path(input_dir).resolve()
    output_dir = Path(output_dir).resolve()
    if not input_dir.is_dir():
        raise InputError(f"{input_dir}: expected a folder of images")
    if _is_within(output_dir, input_dir):
        raise OutputError(f"{output_dir}: the output folder may not be inside the input "
                          f"folder {input_dir} (its outputs would be inputs of the next run)")
    if _is_within(input_dir, output_dir):
        raise OutputError(f"{output_dir}: the output folder may not contain the input "
                          f"folder {input_dir}")
    if output_dir.exists() and not output_dir.is_dir():
        raise OutputError(f"{output_dir}: is a file, expected a folder")
    points = None
    if spec.points is not None:
        check_regular_file(spec.points, "control-point file", max_bytes=MAX_TEXT_BYTES)
        points = spec.points.resolve()

    summary = output_dir / SUMMARY_NAME
    summary_state = _states([summary])[0]
    previous: dict[str, dict] = {}
    if summary.exists():
        if resume:
            previous = _read_summary(summary)
        elif not spec.options.overwrite:
            raise OutputError(f"{summary}: a previous batch wrote here: use --resume to "
                              "continue it or --overwrite to redo it")
        else:  # for the records to keep; one that cannot be read is replaced
            with contextlib.suppress(InputError):
                previous = _read_summary(summary)

    images = _walk(input_dir, glob, output_dir)
    if not images:
        what = f" matching {glob!r}" if glob is not None else ""
        raise InputError(f"{input_dir}: no images{what} "
                         f"({', '.join(IMAGE_SUFFIXES)}, hidden files skipped)")

    digest = spec.digest()
    outputs = [rel_path.with_suffix(FORMATS[spec.format] if spec.format is not None
                                    else rel_path.suffix).as_posix() for rel_path in images]
    by_suffix = {Path(o).suffix.lower(): o for o in outputs}
    for suffix, example in sorted(by_suffix.items()):  # before any image is tried
        _check_alpha(spec.options, suffix, ("background",), example)
    # names that differ in case alone are one file where the file system ignores case
    fold = (len({o.lower() for o in outputs}) < len(set(outputs))
            and _ignores_case(output_dir))
    cache: dict[Path, dict[str, list[Path]]] = {}
    taken: dict[str, str] = {}
    jobs, entries = [], []
    for rel_path, out_rel in zip(images, outputs):
        rel = rel_path.as_posix()
        source = input_dir / rel_path
        job_points, problem = points, _not_regular(source, "image file")
        if problem is None and spec.mode == "sidecar":
            found = _sidecars(source.parent, cache).get(source.stem, [])
            if not found:
                problem = (f"no control points: expected {source.stem}.csv, "
                           f"{source.stem}.json or {source.stem}.points beside it "
                           "(or give one file for all)")
            elif len(found) > 1:
                problem = ("several control-point files: "
                           f"{', '.join(p.name for p in found)}; keep one")
            else:
                job_points = found[0]
        label = None if job_points is None else _label(job_points, input_dir)
        entry = _new_entry(rel, out_rel, label)
        record = previous.get(rel, {})
        same = record.get("output") == out_rel
        finished = same and _finished(record)
        listed = record.get("files")
        if not (isinstance(listed, list) and listed and all(isinstance(f, str) for f in listed)):
            listed = [out_rel]
        files = tuple(output_dir / f for f in listed)
        key = out_rel.lower() if fold else out_rel
        if problem is not None:  # a sidecar problem: the earlier output stays untouched
            entry.update(status="failed", error=problem)
            if finished and all(p.is_file() for p in files):
                for name in _KEPT:
                    if name in record:
                        entry[name] = record[name]
        elif key in taken:
            entry.update(status="failed",
                         error=f"output {out_rel} is also the output of {taken[key]}")
        else:
            taken[key] = rel
            if finished and resume:
                entry = dict(record)
            job = Job(
                input=source, output=output_dir / out_rel, relative=rel,
                output_relative=out_rel, points=job_points, points_label=label, spec=spec,
                spec_digest=digest, previous=record["fingerprint"] if finished else None,
                previous_files=files if finished else (), resume=resume,
            )
            # the files at the job's paths that this folder's batch wrote for the image,
            # and those of them a rerun may replace without overwrite
            adopt = False
            if finished:  # its world file and .prj are stale once the output is gone
                own = set(files)
                replaceable = set() if job.output.exists() else own - {job.output}
            elif (same and record.get("status") in ("pending", "interrupted")
                  and record.get("owned") is True):
                own, replaceable, adopt = set(job.writes), set(), True
            else:
                own = replaceable = set()
            there = [p for p in job.writes if p.exists()]
            job = dataclasses.replace(
                job, owned=all(p in own for p in there), adopt=adopt and bool(there),
                replaceable=tuple((p, st) for p, st in zip(there, _states(there))
                                  if p in replaceable and st is not None))
            if job.owned and entry["status"] == "pending":
                entry["owned"] = True
            jobs.append(job)
        entries.append(entry)
    seen = {e["input"] for e in entries}
    kept = [r for key, r in sorted(previous.items())
            if key not in seen and (input_dir / key).is_file()]
    return BatchPlan(input_dir, output_dir, spec, jobs, entries, kept, previous,
                     summary_state)


def _not_regular(path: Path, what: str, max_bytes: int | None = None) -> str | None:
    """Why ``path`` cannot be read whole (a FIFO, a device, too large), or None."""
    try:
        check_regular_file(path, what, max_bytes=max_bytes)
    except InputError as exc:
        return str(exc)
    return None


def _ignores_case(folder: Path) -> bool:
    """Whether the file system of ``folder``, or of its nearest existing ancestor, ignores
    the case of names: a temporary file made there (and removed) is found under its
    upper-case name. True when that cannot be tried (no writable folder): refusing two
    outputs as one is safe, writing both to one file is not."""
    probe_in = folder
    while not probe_in.exists():
        if probe_in.parent == probe_in:
            return True
        probe_in = probe_in.parent
    try:
        fd, name = tempfile.mkstemp(prefix=".rectify-case-probe-", dir=probe_in)
    except OSError:
        return True
    os.close(fd)
    try:
        head, tail = os.path.split(name)
        try:
            return os.path.samefile(name, os.path.join(head, tail.upper()))
        except OSError:  # no such file: the upper-case name is another
            return False
    finally:
        with contextlib.suppress(OSError):
            os.unlink(name)


def _finished(record: dict) -> bool:
    """A record of a finished output, with its fingerprint: ``done`` or ``skipped``, or
    ``failed`` with the ``files`` of an earlier output that its attempt left in place."""
    status = record.get("status")
    return bool(record.get("fingerprint")) and (
        status in ("done", "skipped") or (status == "failed" and bool(record.get("files"))))


def _read_summary(path: Path) -> dict[str, dict]:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        records = doc["images"]
        if not isinstance(records, list):
            raise TypeError("images is not a list")
        return {str(r["input"]): r for r in records}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"{path}: cannot resume from this summary ({exc}); remove it or "
                         "use --overwrite") from None


# --------------------------------------------------------------------------- one job


def _file_sha256(path: Path) -> bytes:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.digest()


def fingerprint(image: str | os.PathLike, points: str | os.PathLike | None, spec_digest: str,
                output_relative: str) -> str:
    """SHA-256 (hex) identifying what an output is made from.

    Parameters
    ----------
    image : path
        The input image; its bytes are hashed.
    points : path or None
        The control-point file; its bytes are hashed.
    spec_digest : str
        :meth:`BatchSpec.digest` of the options.
    output_relative : str
        The output's path relative to the output folder.

    Returns
    -------
    str
        64 hexadecimal digits.
    """
    check_regular_file(image, "image file")  # a FIFO or /dev/zero would never end the hash
    if points is not None:
        check_regular_file(points, "control-point file", max_bytes=MAX_TEXT_BYTES)
    h = hashlib.sha256(_FINGERPRINT_TAG)
    h.update(_file_sha256(Path(image)))
    h.update(_file_sha256(Path(points)) if points is not None else bytes(32))
    h.update(spec_digest.encode() + b"\0" + _name_bytes(output_relative))
    return h.hexdigest()


def _name_bytes(name: str) -> bytes:
    """A path's name as UTF-8, the bytes of a name that is not UTF-8 as they are in it
    (Python carries them as the surrogate escapes of :func:`os.fsdecode`); the same on
    every machine, unlike :func:`os.fsencode`, whose encoding is the platform's."""
    try:
        return name.encode("utf-8", "surrogateescape")
    except UnicodeEncodeError:  # a lone surrogate of a Windows name
        return name.encode("utf-8", "surrogatepass")


def _jsonable(value):
    """Plain JSON data from a result dict (numpy scalars and arrays, paths, tuples)."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if hasattr(value, "tolist"):
        return _jsonable(value.tolist())
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def run_job(job: Job) -> dict:
    """Run one image of a batch and return its summary entry; never raises for bad input.

    Computes the fingerprint; skips the image (with ``job.resume``) when ``job.previous``
    equals it and the recorded files exist; otherwise creates the output's folder,
    removes temporary files a killed earlier attempt left beside the outputs, and calls
    :func:`rectify.pipeline.rectify_file` (control points) or
    :func:`rectify.verticals.correct_file` (verticals). Any ``Exception`` makes the entry
    ``failed`` with a one-line message; ``KeyboardInterrupt`` and ``SystemExit`` pass
    through, after the atomic writes have removed their temporary files. A failed attempt
    that leaves the finished output of ``job.previous`` in place, untouched (every one of
    ``job.previous_files`` the same file, of the same size and time stamp, as before it),
    keeps that output's ``fingerprint`` and ``files`` in its entry.

    Parameters
    ----------
    job : Job

    Returns
    -------
    dict
        The summary entry: ``input``, ``output``, ``points``, ``status`` (``done``,
        ``skipped`` or ``failed``), ``rms`` (control-point fit, image pixels), ``size``
        (``[width, height]``), ``resolution`` (object units per pixel), ``error``,
        ``seconds``, ``fingerprint``, and ``files`` (the files written, relative to the
        output folder) and, in verticals mode, ``verticals`` (the angles used, in
        degrees, whether estimated, the focal length and its source).
    """
    t0 = time.perf_counter()
    entry = _new_entry(job.relative, job.output_relative, job.points_label)
    before = _states(job.previous_files) if job.previous is not None else None
    try:
        entry["fingerprint"] = fingerprint(job.input, job.points, job.spec_digest,
                                           job.output_relative)
        if (job.resume and job.previous is not None and entry["fingerprint"] == job.previous
                and job.previous_files and all(p.is_file() for p in job.previous_files)):
            entry["status"] = "skipped"
        else:
            job.output.parent.mkdir(parents=True, exist_ok=True)
            _remove_leftovers(job, job.since)
            _remove_replaceable(job)
            entry.update(_rectify_adopting(job) if job.adopt else _rectify(job))
            entry["status"] = "done"
    except Exception as exc:  # one image fails alone, whatever went wrong with it
        entry.update(status="failed", error=error_text(exc))
        if before and None not in before and _states(job.previous_files) == before:
            # the earlier output is untouched: a later resume may still skip it
            root = job.output.parents[len(Path(job.output_relative).parts) - 1]
            with contextlib.suppress(ValueError):  # a file outside the folder: not kept
                entry.update(files=[p.relative_to(root).as_posix()
                                    for p in job.previous_files], fingerprint=job.previous)
    entry["seconds"] = round(time.perf_counter() - t0, 4)
    return entry


def _states(paths) -> tuple:
    """``(device, inode, size, mtime_ns)`` of each file, None for one that is missing."""
    states = []
    for path in paths:
        try:
            st = path.stat()
        except OSError:
            states.append(None)
        else:
            states.append((st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns))
    return tuple(states)


def _remove_replaceable(job: Job) -> None:
    """Remove the stale files of :attr:`Job.replaceable` while the output is still gone:
    each is first moved to a temporary name, and removed only if it is the very file
    planned on (else it is put back)."""
    if job.output.exists():  # written since planning: its world file is not stale now
        return
    for path, state in job.replaceable:
        aside = temporary_name(path)
        try:
            os.rename(path, aside)
        except FileNotFoundError:
            continue
        if _states([aside]) == (state,):
            aside.unlink()
        else:
            os.replace(aside, path)


def _remove_leftovers(job: Job, since: float | None) -> None:
    """Remove the temporary files that a process killed while writing this job's outputs
    (SIGKILL, power loss) left beside them, older than ``since`` and held by no live
    writer: the output's, and with a world file the world file's and ``.prj``'s (the
    files a job removes are not written)."""
    paths = [job.output]
    if job.spec.options.world_file:
        paths += [raster.world_file_path(job.output), job.output.with_suffix(".prj")]
    for path in paths:
        remove_leftovers(path, since=since)


def _rectify(job: Job) -> dict:
    """The single-image library call of a job; the fields it adds to the entry."""
    spec = job.spec
    options = job.warp_options()
    if spec.mode == "verticals":
        from rectify.verticals import correct_file

        angles = {"auto": True} if spec.verticals == "auto" else {"tilt": spec.verticals}
        result = correct_file(job.input, job.output, **angles, focal_px=spec.focal_px,
                              focal_mm=spec.focal_mm, sensor_width_mm=spec.sensor_width_mm,
                              strength=spec.strength, aspect=spec.aspect, crop=spec.crop,
                              options=options)
        found = result.to_dict()
        fields = {"verticals": _jsonable({
            "mode": found["mode"], "tilt_deg": found["tilt"]["deg"],
            "roll_deg": found["roll"]["deg"], "focal_px": found["focal_px"],
            "focal_source": found["focal_source"], "segments": found["segments_detected"],
        })}
        warp = result.warp
    else:
        warp = rectify_file(job.input, job.points, job.output, extent=spec.extent,
                            resolution=spec.resolution, size=spec.size, options=options,
                            refine=spec.refine, robust=spec.robust)
        fields = {"rms": _jsonable(warp.extra["rms"])}
    if warp is not None:
        folder = Path(job.output_relative).parent
        written = [job.output_relative]
        for extra in (warp.world_file, warp.prj):
            if extra is not None:
                written.append((folder / Path(extra).name).as_posix())
        fields.update(size=[warp.grid.width, warp.grid.height],
                      resolution=warp.grid.res, files=written)
    return fields


_SCRATCH = ".rectify-scratch."
_SCRATCH_LOCK = "lock"


def _rectify_adopting(job: Job) -> dict:
    """:func:`_rectify` for a job that may find its own files in place (:attr:`Job.adopt`):
    written into a scratch folder beside the output, then each file already at its path
    must hold the same bytes (and is kept), the others are moved into place; a file of
    other content is "exists already". With ``overwrite``, or where nothing is there, as
    usual."""
    if job.spec.options.overwrite or not any(p.exists() for p in job.writes):
        return _rectify(job)
    _remove_scratch_leftovers(job.output.parent)
    scratch = Path(tempfile.mkdtemp(prefix=_SCRATCH, dir=job.output.parent))
    lock = os.open(scratch / _SCRATCH_LOCK, os.O_WRONLY | os.O_CREAT, 0o600)
    try:
        try_lock(lock)  # held while the folder is in use (where there is no flock, a killed
        # job's folder stays)
        fields = _rectify(dataclasses.replace(job, output=scratch / job.output.name))
        made = [scratch / Path(f).name for f in fields.get("files", [job.output_relative])]
        with OutputSet() as outputs:  # the missing ones together, none replacing another
            for path in made:
                target = job.output.with_name(path.name)
                if not target.exists():
                    os.replace(path, outputs.new(target))
                elif _file_sha256(target) != _file_sha256(path):
                    raise OutputError(f"{target}: exists already (use --overwrite to replace "
                                      "it)")
        return fields
    finally:
        os.close(lock)
        shutil.rmtree(scratch, ignore_errors=True)


def _remove_scratch_leftovers(folder: Path) -> None:
    """Remove the scratch folders of :func:`_rectify_adopting` in ``folder`` that a job
    killed outright left: those whose lock nobody holds."""
    try:
        found = [p for p in folder.iterdir() if p.name.startswith(_SCRATCH) and p.is_dir()]
    except OSError:
        return
    for path in found:
        try:
            fd = os.open(path / _SCRATCH_LOCK, os.O_RDONLY)
        except OSError:
            continue  # no lock file yet, or not ours to judge
        try:
            if try_lock(fd):
                shutil.rmtree(path, ignore_errors=True)
        finally:
            os.close(fd)


# --------------------------------------------------------------------------- executors


class _Abandoned(SystemExit):
    """Raised in a local worker by SIGTERM: unwinds atomic writes, then the worker exits."""


def _init_worker(alive=None) -> None:
    """Local worker start-up: OpenCV single-threaded, Ctrl-C left to the coordinator, and
    a thread that stops the worker once the coordinator is gone (``alive``: the reading
    end of a pipe that only the coordinator holds open for writing)."""
    import cv2

    cv2.setNumThreads(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "SIGHUP"):  # a hang-up reaches the coordinator, which stops us
        signal.signal(signal.SIGHUP, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _on_sigterm)
    if alive is not None:
        threading.Thread(target=_watch_coordinator, args=(alive,), daemon=True,
                         name="rectify-batch-coordinator").start()


def _watch_coordinator(alive) -> None:
    """Wait for the end of the coordinator's pipe, then stop this worker as SIGTERM does.

    A coordinator killed outright (SIGKILL, the out-of-memory killer) leaves its workers
    running: they would finish the jobs queued for them, outputs that no summary
    records, and then wait for more forever, with the fork server and the resource
    tracker. Nothing is ever sent on the pipe; it ends when the coordinator has gone.
    """
    with contextlib.suppress(EOFError, OSError):
        while True:
            alive.recv_bytes()
    os.kill(os.getpid(), signal.SIGTERM)


_running = False  # a local worker runs a job (see _on_sigterm)


def _on_sigterm(signum, frame):
    if not _running:  # starting up or between jobs: nothing to unwind, nothing to print
        os._exit(128 + signum)
    raise _Abandoned(128 + signum)


def _local_job(job: Job) -> dict:
    global _running
    try:
        try:
            _running = True
            return run_job(job)
        finally:
            _running = False
    except _Abandoned as exc:
        os._exit(exc.code)


def _dask_job(job: Job) -> dict:
    import cv2

    cv2.setNumThreads(1)
    return run_job(job)


def default_workers() -> int:
    """The number of cores this process may run on."""
    if hasattr(os, "process_cpu_count"):
        return os.process_cpu_count() or 1
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0)) or 1
    return os.cpu_count() or 1


class _LocalRunner:
    """A ``forkserver`` (else ``spawn``) process pool; restarted after a worker dies."""

    local = True  # worker deaths are retried here; the worker processes are ours

    def __init__(self, workers: int):
        self.workers = workers
        self.capacity = IN_FLIGHT_PER_WORKER * workers
        self.description = f"{workers} local worker{'s' if workers != 1 else ''}"
        self._context = pool_context()
        self._executor: cf.ProcessPoolExecutor | None = None  # made by the first submit
        self._stopping: tuple | None = None  # see _shut_down()
        self._managers: list = []  # of pools shut down without waiting: joined by close()
        self._alive = None  # (reader, writer): the workers' sign of this process's life
        self.broken = False

    def _new(self) -> cf.ProcessPoolExecutor:
        if self._executor is not None:  # a restart: the fork server may have died too
            start_fork_server()  # (the first one is started by run_batch)
        if self._alive is None:  # only this process writes to it: see _watch_coordinator
            self._alive = self._context.Pipe(duplex=False)
        return cf.ProcessPoolExecutor(self.workers, mp_context=self._context,
                                      initializer=_init_worker, initargs=(self._alive[0],))

    def submit(self, job: Job) -> cf.Future:
        if self._executor is None or self.broken:
            if self._executor is not None:
                self._managers.append(getattr(self._executor, "_executor_manager_thread",
                                              None))
                self._executor.shutdown(wait=False, cancel_futures=True)
            self._executor = self._new()
            self._stopping = None
            self.broken = False
        try:
            return self._executor.submit(_local_job, job)
        except cf.BrokenExecutor:
            self.broken = True
            return self.submit(job)

    def cancel_waiting(self, futures) -> None:
        for f in futures:
            f.cancel()  # only succeeds for jobs no worker has taken
        self._shut_down()

    def _shut_down(self) -> None:
        """Shut the pool down without waiting: its manager thread drops the jobs not
        started (cancelled) from its table at once and lets the running ones finish.
        Its process table and manager thread, which ``shutdown()`` forgets, are kept
        for :meth:`abandon`."""
        executor = self._executor
        if executor is None or self._stopping is not None:
            return
        self._stopping = (getattr(executor, "_processes", None),
                          getattr(executor, "_executor_manager_thread", None))
        self._managers.append(self._stopping[1])
        executor.shutdown(wait=False, cancel_futures=True)

    def abandon(self) -> None:
        executor = self._executor
        if executor is None:
            return
        self._shut_down()
        processes, manager = self._stopping
        # The manager thread marks the jobs it holds failed once a worker is gone; a
        # cancelled one still in its table makes it raise InvalidStateError (printed as
        # "Exception in thread", Python < 3.12). It drops them on the shutdown's wake-up
        # (clearing the flag): wait for that before stopping the workers.
        deadline = time.monotonic() + _CANCEL_WAIT
        while (getattr(executor, "_cancel_pending_futures", False) and manager is not None
               and manager.is_alive() and time.monotonic() < deadline):
            time.sleep(0.001)
        # the executor offers no way to signal its workers after a shutdown (not even
        # terminate_workers() of Python 3.14) but the table of its manager thread
        processes = list(processes.copy().values()) if processes else []
        for p in processes:
            with contextlib.suppress(OSError, ValueError):
                p.terminate()
        for p in processes:
            p.join(5.0)
            if p.is_alive():
                p.kill()

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
        # Pools shut down earlier forgot their manager threads; one still running at
        # exit races the interpreter's own clean-up of it (a traceback at exit).
        for manager in self._managers:
            if manager is not None:
                manager.join()
        self._managers.clear()
        if self._alive is not None:  # the workers have exited
            for end in self._alive:
                end.close()
            self._alive = None


def _connect_timeout() -> float:
    """Seconds to wait for a Dask scheduler to answer: 10 s, or Dask's
    ``distributed.comm.timeouts.connect`` when that is shorter."""
    import dask
    from dask.utils import parse_timedelta

    configured = dask.config.get("distributed.comm.timeouts.connect", None)
    if configured is None:
        return _DASK_CONNECT_TIMEOUT
    return min(_DASK_CONNECT_TIMEOUT, parse_timedelta(configured, default="s"))


class _DaskRunner:
    """Tasks on a running ``dask.distributed`` scheduler."""

    local = False  # the scheduler retries the tasks of lost workers itself
    broken = False

    def __init__(self, address: str):
        try:
            from distributed import Client
        except ImportError:
            raise InputError("--scheduler needs dask.distributed: "
                             "pip install 'rectify[dask]'") from None
        try:
            self._client = Client(address, set_as_default=False, timeout=_connect_timeout())
        except Exception as exc:  # the client raises OSError, TimeoutError or ValueError
            raise InputError(f"cannot connect to the Dask scheduler at {address}: "
                             f"{error_text(exc)}") from None
        try:
            self._client.wait_for_workers(1, timeout=_DASK_WORKER_TIMEOUT)
        except Exception:
            self._client.close()
            raise InputError(f"no Dask worker joined the scheduler at {address} within "
                             f"{_DASK_WORKER_TIMEOUT:g} s: start some with "
                             f"`dask worker {address}`") from None
        self._threads = sum(self._client.nthreads().values())
        self._counted = time.monotonic()
        self.description = f"Dask scheduler {address} ({self._threads} worker threads)"
        self._executor = self._client.get_executor(pure=False)

    @property
    def capacity(self) -> int:
        """Jobs to keep submitted: per worker thread, counted again every few seconds
        so that workers joining during the run (an adaptive cluster) get work."""
        now = time.monotonic()
        if now - self._counted > _DASK_RECOUNT:
            self._threads = sum(self._client.nthreads().values())
            self._counted = now
        return IN_FLIGHT_PER_WORKER * max(1, self._threads)

    def submit(self, job: Job) -> cf.Future:
        # a key is sent as UTF-8: a name that is not UTF-8 has its bytes escaped in it
        name = _name_bytes(job.relative).decode("utf-8", "backslashreplace")
        key = f"rectify-batch-{name}-{uuid.uuid4().hex[:12]}"
        return self._executor.submit(_dask_job, job, key=key)

    def cancel_waiting(self, futures) -> None:
        # a cancelled Dask task may still be running on its worker: let all finish
        return

    def abandon(self) -> None:
        self._executor.shutdown(wait=False)

    def close(self) -> None:
        self._client.close()


# --------------------------------------------------------------------------- the lock


class _FolderLock:
    """The output folder's lock: one batch at a time writes into a folder.

    ``LOCK_NAME`` in the folder holds the owner's pid, host and start time as JSON, and
    the owner holds an advisory lock (``flock``) on it for the whole run. The kernel
    drops that lock when the owner exits, however it ends (also SIGKILL), so a lock file
    that nobody holds is stale and taken over. Where the file system has no ``flock``
    (some network file systems), a lock file is stale when it names a process of this
    host that no longer runs; one of another host is then left to the user to remove.
    """

    def __init__(self, folder: Path):
        self.path = folder / LOCK_NAME
        self._fd: int | None = None

    def acquire(self) -> None:
        """Take the lock, or raise :class:`OutputError` naming its owner."""
        for _ in range(100):  # an owner that releases while we open: open again
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                held = try_lock(fd)
                owner = _lock_owner(fd)
                if held is None:  # no flock here: judge by the owner's pid
                    held = not _owner_alive(owner)
                if not held:
                    raise OutputError(self._busy(owner))
                if os.fstat(fd).st_ino != os.stat(self.path).st_ino:
                    raise FileNotFoundError  # released and removed since we opened it
            except FileNotFoundError:
                os.close(fd)
                continue
            except BaseException:
                os.close(fd)
                raise
            me = {"pid": os.getpid(), "host": _host(),
                  "started": datetime.now(timezone.utc).isoformat(timespec="seconds")}
            os.ftruncate(fd, 0)
            os.pwrite(fd, (json.dumps(me) + "\n").encode(), 0)
            self._fd = fd
            return
        raise OutputError(f"{self.path}: cannot take the batch lock of {self.path.parent}")

    def release(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                self.path.unlink()  # before the unlock: nobody takes a removed file
            os.close(self._fd)
            self._fd = None

    def _busy(self, owner: dict) -> str:
        who = (f"pid {owner.get('pid')} on {owner.get('host')}, started "
               f"{owner.get('started')}" if owner else "a process")
        hint = ""
        if owner and owner.get("host") != _host():
            hint = f"; if it no longer runs, remove {self.path}"
        return (f"{self.path.parent}: another rectify batch ({who}) is writing to this "
                f"folder; wait for it to finish or choose another output folder{hint}")


def _lock_owner(fd: int) -> dict:
    try:
        owner = json.loads(os.pread(fd, 4096, 0).decode("utf-8"))
    except (OSError, ValueError):
        return {}
    return owner if isinstance(owner, dict) else {}


def _owner_alive(owner: dict) -> bool:
    """Whether the owner of a lock file runs: on this host, by its pid; elsewhere,
    assumed (it cannot be asked)."""
    if not owner:
        return False
    if owner.get("host") != _host():
        return True
    try:
        os.kill(int(owner["pid"]), 0)
    except (ProcessLookupError, KeyError, TypeError, ValueError):
        return False
    except PermissionError:  # another user's process
        return True
    return True


def _host() -> str:
    return socket.gethostname()


# --------------------------------------------------------------------------- running


@dataclass(frozen=True)
class BatchProgress:
    """One step of a batch, for a progress display.

    Attributes
    ----------
    total : int
        Images of the run.
    finished : int
        Images done, skipped or failed so far.
    failed : int
        Images failed so far.
    entry : dict or None
        The summary entry of the image that just finished; None for the first event
        and for ``stopping``.
    stopping : int or None
        After Ctrl-C: the number of running images the batch waits for.
    """

    total: int
    finished: int
    failed: int
    entry: dict | None = None
    stopping: int | None = None


@dataclass
class BatchResult:
    """What a batch did.

    Attributes
    ----------
    summary : pathlib.Path
        The summary file.
    entries : list of dict
        One entry per image of the run, in discovery order (see :func:`run_job`).
    interrupted : bool
        The run was stopped by Ctrl-C.
    seconds : float
        Wall time of the run.
    executor : str
        Where the jobs ran.
    """

    summary: Path
    entries: list[dict]
    interrupted: bool
    seconds: float
    executor: str

    @property
    def counts(self) -> dict[str, int]:
        """Images of the run per status, every status of :data:`STATUSES` present."""
        return _count(self.entries)

    @property
    def failed(self) -> list[dict]:
        """The entries of failed images."""
        return [e for e in self.entries if e["status"] == "failed"]

    def to_dict(self) -> dict:
        """``summary``, ``interrupted``, ``seconds``, ``executor``, ``counts``, ``images``."""
        return {"summary": str(self.summary), "interrupted": self.interrupted,
                "seconds": self.seconds, "executor": self.executor,
                "counts": self.counts, "images": self.entries}


class BatchInterrupted(KeyboardInterrupt):
    """Ctrl-C, SIGTERM or SIGHUP stopped a batch; the summary is written and ``result``
    describes it. ``signum`` is the terminating signal, None for Ctrl-C."""

    def __init__(self, result: BatchResult, signum: int | None = None):
        super().__init__("interrupted")
        self.result = result
        self.signum = signum


def _count(entries: list[dict]) -> dict[str, int]:
    """Entries per status, every status of :data:`STATUSES` present, in that order."""
    counts = dict.fromkeys(STATUSES, 0)
    for e in entries:
        counts[e["status"]] += 1
    return counts


def _json(value, *, indent: int | None = None) -> str:
    """``value`` as strict JSON text in ASCII: non-finite floats become null (see
    :func:`_jsonable`), and every other character an escape, also the lone surrogates
    that stand for the bytes of a name that is not UTF-8 (``\\udce9``), which a UTF-8
    file could not hold."""
    return json.dumps(_jsonable(value), indent=indent, allow_nan=False, ensure_ascii=True)


def _summary_text(head: dict, images: list[dict]) -> str:
    """The summary file's text: one member of ``head`` per line, then ``images``.

    Each image is one line, which keeps a summary of thousands of images readable. Every
    value is serialised whole by :func:`json.dumps`, and the pieces are only joined with
    braces, brackets, commas and white space (the indentation of a nested value is
    widened by rewriting its newlines, which ``json.dumps`` never leaves inside a
    string), so the text parses as ``{**head, "images": images}`` whatever the values.
    """
    if "images" in head:
        raise ValueError("head: 'images' is written from the image list")
    members = []
    for key, value in head.items():
        text = _json(value, indent=1).replace("\n", "\n ")
        members.append(f" {json.dumps(str(key), ensure_ascii=True)}: {text}")
    if images:
        rows = ",\n".join(f"  {_json(e)}" for e in images)
        members.append(f' "images": [\n{rows}\n ]')
    else:
        members.append(' "images": []')
    return "{\n" + ",\n".join(members) + "\n}\n"


class _Summary:
    """The summary file, rewritten atomically at most every ``_SUMMARY_INTERVAL`` s."""

    def __init__(self, plan: BatchPlan, executor: str):
        self.plan = plan
        self.executor = executor
        self.started = datetime.now(timezone.utc)
        self.t0 = time.perf_counter()
        self.last = -math.inf

    def write(self, entries: list[dict], *, final: bool, interrupted: bool = False) -> None:
        """Write the summary of the run's ``entries`` and the records kept from before.

        ``final`` writes now (else at most every ``_SUMMARY_INTERVAL`` s) and lets
        ``complete`` be true: when no entry is ``pending`` or ``interrupted``.
        """
        now = time.perf_counter()
        if not final and now - self.last < _SUMMARY_INTERVAL:
            return
        self.last = now
        images = sorted([*entries, *self.plan.kept], key=lambda e: e["input"].split("/"))
        unfinished = any(e["status"] in ("pending", "interrupted") for e in entries)
        head = {
            "rectify_batch": _SUMMARY_VERSION,
            "rectify": __version__,
            "input_dir": str(self.plan.input_dir),
            "output_dir": str(self.plan.output_dir),
            "executor": self.executor,
            "started": self.started.isoformat(timespec="seconds"),
            "updated": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "seconds": round(now - self.t0, 3),
            "complete": final and not unfinished,
            "interrupted": interrupted,
            "options": self.plan.spec.normalized(),
            "points": None if self.plan.spec.points is None else str(self.plan.spec.points),
            "counts": _count(images),
        }
        write_text(self.plan.summary_path, _summary_text(head, images), overwrite=True)


class _CtrlC:
    """Ctrl-C held back while the coordinator updates its records, raised where it waits.

    A ``KeyboardInterrupt`` between a finished job and its record (or between a submit
    and the bookkeeping of its future) would lose the record of an output already
    written, and one raised inside :func:`concurrent.futures.wait` can leave a future's
    lock held, which hangs the pool's manager thread and with it the batch. In the main
    thread, while SIGINT has Python's default handler, each Ctrl-C is therefore only
    counted by the handler, and raised as ``KeyboardInterrupt`` by :meth:`wait` (which
    looks every ``_CTRL_C_POLL`` s) or :meth:`deliver` (called before more jobs are
    submitted), one per Ctrl-C; a Ctrl-C during the final clean-up and summary is not
    raised at all. Elsewhere SIGINT is left as it is.
    """

    def __init__(self):
        self.requested = 0
        self.delivered = 0
        self.signum: int | None = None  # SIGTERM or SIGHUP, once one came
        self._previous: dict[int, object] = {}

    def __enter__(self) -> _CtrlC:
        if threading.current_thread() is not threading.main_thread():
            return self
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            self._previous[signal.SIGINT] = signal.signal(signal.SIGINT, self._on_sigint)
        for signum in TERMINATING:
            if is_default(signal.getsignal(signum)):
                self._previous[signum] = signal.signal(signum, self._on_termination)
        return self

    def __exit__(self, *exc) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous.clear()

    def _on_sigint(self, signum, frame) -> None:
        self.requested += 1

    def _on_termination(self, signum, frame) -> None:
        # as two quick Ctrl-Cs: the running jobs are abandoned, their writes unwound
        self.signum = signum
        self.requested = max(self.requested, self.delivered) + 2

    def deliver(self) -> None:
        """Raise ``KeyboardInterrupt`` for a Ctrl-C counted but not yet raised."""
        if self.delivered < self.requested:
            self.delivered += 1
            raise KeyboardInterrupt

    def wait(self, futures) -> set:
        """The futures done once the first of ``futures`` is; a Ctrl-C raises here."""
        while True:
            self.deliver()
            done, _ = cf.wait(futures, timeout=_CTRL_C_POLL, return_when=cf.FIRST_COMPLETED)
            if done:
                return done


def run_batch(plan: BatchPlan, *, workers: int | None = None, scheduler: str | None = None,
              progress: Callable[[BatchProgress], None] | None = None) -> BatchResult:
    """Run the jobs of a plan, locally or on a Dask cluster, and write the summary.

    The summary is rewritten at most once a second during the run and at its end; local
    workers stop if this process is killed, and a later resume redoes the images whose
    records it left ``pending`` (see the module notes, "Summary and resume").

    Parameters
    ----------
    plan : BatchPlan
        From :func:`plan_batch`.
    workers : int, optional
        Local worker processes (default :func:`default_workers`, at most one per job).
    scheduler : str, optional
        Address of a running ``dask.distributed`` scheduler (``tcp://HOST:PORT``): the
        jobs become tasks there instead of local processes. The workers must import
        ``rectify`` and see the input and output folders at the same paths.
    progress : callable, optional
        Called with a :class:`BatchProgress` at the start, after every image, and when
        a Ctrl-C starts the stop.

    Returns
    -------
    BatchResult

    Raises
    ------
    BatchInterrupted
        Ctrl-C; the summary is written first (see the module notes).
    OptionError
        ``workers`` < 1, or both ``workers`` and ``scheduler``.
    InputError
        The scheduler does not answer within 10 s (or Dask's
        ``distributed.comm.timeouts.connect`` when shorter), or has no worker within 30 s;
        dask is not installed. Nothing is written then: the output folder is created once
        the workers are ready.
    """
    if workers is not None and scheduler is not None:
        raise OptionError(("workers", "scheduler"), "the workers of a Dask cluster are "
                          "those started with `dask worker`; give a number of workers for "
                          "local runs only")
    if workers is not None and workers < 1:
        raise OptionError(("workers",), f"expected at least 1, got {workers}")
    entries = [dict(e) for e in plan.entries]
    index = {e["input"]: i for i, e in enumerate(entries)}
    total = len(entries)
    tally = {"finished": 0, "failed": 0}

    def report(entry=None, stopping=None) -> None:
        if progress is not None:
            progress(BatchProgress(total, tally["finished"], tally["failed"], entry, stopping))

    if scheduler is not None:
        runner = _DaskRunner(scheduler)
    else:
        runner = _LocalRunner(max(1, min(workers or default_workers(), len(plan.jobs))))
        if plan.jobs:
            # if nobody has: SIGINT ignored from its start. Now, before the batch takes
            # Ctrl-C: the start ignores SIGINT for an instant, which would lose one.
            start_fork_server()
    lock = _FolderLock(plan.output_dir)
    started = time.time()
    try:
        plan.output_dir.mkdir(parents=True, exist_ok=True)
        lock.acquire()
        if _states([plan.summary_path])[0] != plan.summary_state:
            raise OutputError(f"{plan.summary_path}: changed since this batch was planned "
                              "(another batch wrote here): plan it again")
        # of a run killed while writing (the summary, images since gone from the input)
        remove_leftovers(plan.summary_path, since=started, folder=True)
        _remove_scratch_leftovers(plan.output_dir)
    except BaseException:
        lock.release()
        runner.close()
        raise
    summary = _Summary(plan, runner.description)

    def record(job: Job, entry: dict) -> None:
        if entry["status"] == "skipped" or (entry["status"] == "failed" and "files" in entry):
            old = plan.previous.get(job.relative, {})  # the output's, left in place
            for key in ("rms", "size", "resolution", "files", "verticals"):
                if key in old:
                    entry[key] = old[key]
        entries[index[job.relative]] = entry
        if entry["status"] in ("done", "skipped", "failed"):
            tally["finished"] += 1
            tally["failed"] += entry["status"] == "failed"
            report(entry)

    def collect(done, in_flight: dict, suspects: deque, alone: set) -> None:
        for future in done:
            job = in_flight.pop(future)
            if future.cancelled():
                continue  # stays pending
            exc = future.exception()
            if exc is None:
                record(job, future.result())
                continue
            entry = _new_entry(job.relative, job.output_relative, job.points_label)
            if isinstance(exc, cf.BrokenExecutor) and runner.local:
                runner.broken = True
                if job.relative not in alone:
                    suspects.append(job)
                    continue
                exc_text = ("the worker process died while rectifying this image (a crash "
                            "in a codec, or out of memory)")
                _remove_leftovers(job, None)  # the dead worker's; live writers hold theirs
            else:
                exc_text = f"the worker could not run this image: {error_text(exc)}"
            entry.update(status="failed", error=exc_text)
            record(job, entry)

    queue = deque(dataclasses.replace(job, since=started) for job in plan.jobs)
    suspects: deque[Job] = deque()
    alone: set[str] = set()
    in_flight: dict[cf.Future, Job] = {}
    interrupted = False
    t0 = time.perf_counter()
    with _CtrlC() as ctrl_c:
        try:
            try:
                report()
                planned = {job.relative for job in plan.jobs}
                for entry in entries:
                    if entry["status"] == "failed" and entry["input"] not in planned:
                        tally["finished"] += 1
                        tally["failed"] += 1
                        report(entry)
                summary.write(entries, final=False)
                while queue or suspects or in_flight:
                    ctrl_c.deliver()  # a Ctrl-C held back: before anything more is sent
                    if suspects:
                        if not in_flight:  # a job whose worker died runs alone
                            # its dead worker's temporary files are newer than the run
                            job = dataclasses.replace(suspects.popleft(), since=None,
                                                      adopt=True)
                            alone.add(job.relative)
                            in_flight[runner.submit(job)] = job
                    else:
                        while queue and len(in_flight) < runner.capacity:
                            job = queue.popleft()
                            in_flight[runner.submit(job)] = job
                    done = ctrl_c.wait(in_flight)
                    collect(done, in_flight, suspects, alone)
                    summary.write(entries, final=False)
                ctrl_c.deliver()  # one that came after the last image: nothing is pending
            except KeyboardInterrupt:
                interrupted = True
                runner.cancel_waiting(list(in_flight))
                for future in [f for f in in_flight if f.cancelled()]:
                    del in_flight[future]  # stays pending (a pool shut down with
                    # cancel_futures never notifies a waiter of a cancelled future)
                report(stopping=len(in_flight))
                try:
                    while in_flight:
                        done = ctrl_c.wait(in_flight)
                        collect(done, in_flight, deque(),
                                alone | {j.relative for j in in_flight.values()})
                except KeyboardInterrupt:
                    runner.abandon()
                    for job in in_flight.values():
                        # no fingerprint: what the job left (an output renamed into
                        # place in that instant, say) is not known; a resume redoes it
                        entry = _new_entry(job.relative, job.output_relative,
                                           job.points_label)
                        entry["status"] = "interrupted"
                        if job.owned:
                            entry["owned"] = True
                        entries[index[job.relative]] = entry
                        if runner.local:  # the workers are gone: nobody writes these now
                            _remove_leftovers(job, None)
                    in_flight.clear()
        finally:
            try:
                runner.close()
            finally:
                try:
                    summary.write(entries, final=True, interrupted=interrupted)
                finally:
                    lock.release()
    result = BatchResult(plan.summary_path, entries, interrupted,
                         round(time.perf_counter() - t0, 3), runner.description)
    if interrupted:
        raise BatchInterrupted(result, ctrl_c.signum)
    return result

