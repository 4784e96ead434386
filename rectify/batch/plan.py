"""Discovery and planning: one :class:`~rectify.batch.job.Job` per image of a folder tree
(the rules: ``docs/batch.md``). Relative paths are POSIX, to the input or output folder."""

from __future__ import annotations

import contextlib
import dataclasses
import fnmatch
import os
import tempfile
from collections import deque
from dataclasses import dataclass
from pathlib import Path

from rectify import points as points_io
from rectify.batch.job import Job, file_states
from rectify.batch.records import SUMMARY_NAME, Record, read_summary
from rectify.batch.spec import FORMATS, BatchSpec, check_alpha
from rectify.errors import InputError, OutputError
from rectify.files import MAX_TEXT_BYTES, check_regular_file

__all__ = ["IMAGE_SUFFIXES", "BatchPlan", "discover", "plan_batch"]

#: Extensions of the files a batch treats as images (compared in lower case).
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".webp")


def discover(input_dir: str | os.PathLike, *, glob: str | None = None,
             output_dir: Path | None = None) -> list[Path]:
    """The images of a folder tree, relative to it, sorted by path components (the rules of
    hidden files, links and ``glob``: ``docs/batch.md``); a followed link to a folder that
    holds ``output_dir`` (resolved) or lies inside it is an :class:`OutputError`."""
    root = Path(input_dir)
    if not root.is_dir():
        raise InputError(f"{root}: expected a folder of images")
    pattern = None if glob is None else glob.lower()
    visited = {os.path.realpath(root)}
    links: deque[str] = deque()  # linked folders, followed after the real ones
    found = []

    def fail(error: OSError) -> None:
        raise error

    def walk(top: str) -> None:
        for folder, subfolders, names in os.walk(top, onerror=fail):
            keep = []
            for d in sorted(subfolders):
                path = os.path.join(folder, d)
                if d.startswith("."):
                    continue
                if os.path.islink(path):
                    links.append(path)
                elif (real := os.path.realpath(path)) not in visited:  # else walked already
                    visited.add(real)
                    keep.append(d)
            subfolders[:] = keep
            for name in names:
                if name.startswith(".") or Path(name).suffix.lower() not in IMAGE_SUFFIXES:
                    continue
                rel = Path(folder, name).relative_to(root)
                subject = rel.as_posix() if pattern and "/" in pattern else name
                if pattern is None or fnmatch.fnmatchcase(subject.lower(), pattern):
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


@dataclass
class BatchPlan:
    """The jobs of a batch (absolute folders) and the records before it runs: one per
    discovered image, the previous summary's ``kept`` (images not in this run) and all of
    them by input path (``previous``); ``summary_state``: its :func:`file_states`."""

    input_dir: Path
    output_dir: Path
    spec: BatchSpec
    jobs: list[Job]
    records: list[Record]
    kept: list[Record]
    previous: dict[str, Record]
    summary_state: tuple | None = None

    @property
    def summary_path(self) -> Path:
        return self.output_dir / SUMMARY_NAME


def _is_within(inner: Path, outer: Path) -> bool:
    return inner == outer or outer in inner.parents


def plan_batch(input_dir: str | os.PathLike, output_dir: str | os.PathLike,
               spec: BatchSpec = BatchSpec(), *, glob: str | None = None,
               resume: bool = False) -> BatchPlan:
    """Discover the images and prepare one job per image, writing nothing.

    ``resume`` skips finished, unchanged images of the previous summary; with
    ``spec.options.overwrite`` it is read too (one that cannot be read is replaced).

    Raises
    ------
    InputError
        No images; the control-point file missing; a summary that cannot be read (resume).
    OutputError
        Output folder misplaced or a file; a previous summary without resume or overwrite.
    """
    input_dir, output_dir = _check_folders(Path(input_dir), Path(output_dir))
    points = None
    if spec.points is not None:
        check_regular_file(spec.points, "control-point file", max_bytes=MAX_TEXT_BYTES)
        points = spec.points.resolve()
    summary = output_dir / SUMMARY_NAME
    summary_state = file_states([summary])[0]
    previous = _previous_records(summary, spec.options.overwrite, resume)
    images = discover(input_dir, glob=glob, output_dir=output_dir)
    if not images:
        what = f" matching {glob!r}" if glob is not None else ""
        raise InputError(f"{input_dir}: no images{what} "
                         f"({', '.join(IMAGE_SUFFIXES)}, hidden files skipped)")
    outputs = [p.with_suffix(FORMATS[spec.format] if spec.format else p.suffix).as_posix()
               for p in images]
    for suffix, example in sorted({Path(o).suffix.lower(): o for o in outputs}.items()):
        check_alpha(spec.options, suffix, ("background",), example)  # before any image
    # names that differ in case alone are one file where the file system ignores case
    fold = len({o.lower() for o in outputs}) < len(set(outputs)) and _ignores_case(output_dir)
    planner = _Planner(input_dir, output_dir, spec, points, previous, resume, fold)
    for image, output in zip(images, outputs):
        planner.add(image.as_posix(), output)
    seen = {r.input for r in planner.records}
    kept = [r for key, r in sorted(previous.items())
            if key not in seen and (input_dir / key).is_file()]
    return BatchPlan(input_dir, output_dir, spec, planner.jobs, planner.records, kept,
                     previous, summary_state)


def _check_folders(input_dir: Path, output_dir: Path) -> tuple[Path, Path]:
    input_dir, output_dir = input_dir.resolve(), output_dir.resolve()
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
    return input_dir, output_dir


def _previous_records(summary: Path, overwrite: bool, resume: bool) -> dict[str, Record]:
    if not summary.exists():
        return {}
    if resume:
        return read_summary(summary)
    if not overwrite:
        raise OutputError(f"{summary}: a previous batch wrote here: use --resume to "
                          "continue it or --overwrite to redo it")
    with contextlib.suppress(InputError):  # for the records to keep; else replaced
        return read_summary(summary)
    return {}


class _Planner:
    """The records and jobs of a plan, one image at a time."""

    def __init__(self, input_dir, output_dir, spec, points, previous, resume, fold):
        self.input_dir, self.output_dir, self.spec = input_dir, output_dir, spec
        self.points, self.previous, self.resume, self.fold = points, previous, resume, fold
        self.sidecars: dict[Path, dict[str, list[Path]]] = {}
        self.taken: dict[str, str] = {}  # output (folded) → input
        self.digests: dict[str, str] = {}  # by output suffix
        self.records: list[Record] = []
        self.jobs: list[Job] = []

    def add(self, rel: str, out_rel: str) -> None:
        source = self.input_dir / rel
        points, problem = self._points_of(source)
        label = None if points is None else self._label(points)
        record = Record(rel, out_rel, label)
        earlier = self.previous.get(rel)
        same = earlier is not None and earlier.output == out_rel
        finished = same and earlier.finished
        files = tuple(self.output_dir / f for f in (earlier.listed_files() if same
                                                     else [out_rel]))
        key = out_rel.lower() if self.fold else out_rel
        if problem is not None:  # the earlier output stays untouched: keep its record
            record.status, record.error = "failed", problem
            if finished and all(p.is_file() for p in files):
                record = record.keep(earlier)
        elif key in self.taken:
            record.status = "failed"
            record.error = f"output {out_rel} is also the output of {self.taken[key]}"
        else:
            self.taken[key] = rel
            if finished and self.resume:
                record = dataclasses.replace(earlier)
            job = self._job(source, rel, out_rel, points, label, earlier if finished else None,
                            files)
            job = self._ownership(job, earlier if same else None, files)
            if job.owned and record.status == "pending":
                record.owned = True
            self.jobs.append(job)
        self.records.append(record)

    def _points_of(self, source: Path) -> tuple[Path | None, str | None]:
        """The control-point file of an image, or why there is none usable."""
        try:
            check_regular_file(source, "image file")  # a FIFO or a device never ends
        except InputError as exc:
            return self.points, str(exc)
        if self.spec.mode != "sidecar":
            return self.points, None
        found = self._sidecars(source.parent).get(source.stem, [])
        if not found:
            return None, (f"no control points: expected {source.stem}.csv, "
                          f"{source.stem}.json or {source.stem}.points beside it "
                          "(or give one file for all)")
        if len(found) > 1:
            names = ", ".join(p.name for p in found)
            return None, f"several control-point files: {names}; keep one"
        return found[0], None

    def _sidecars(self, folder: Path) -> dict[str, list[Path]]:
        """Control-point files of one folder by stem (visible files, any case of suffix)."""
        if folder not in self.sidecars:
            by_stem: dict[str, list[Path]] = {}
            with os.scandir(folder) as entries:
                for e in entries:
                    p = Path(e.path)
                    if (not e.name.startswith(".") and p.suffix.lower() in points_io.SUFFIXES
                            and e.is_file()):
                        by_stem.setdefault(p.stem, []).append(p)
            self.sidecars[folder] = {stem: sorted(paths) for stem, paths in by_stem.items()}
        return self.sidecars[folder]

    def _label(self, path: Path) -> str:
        inside = _is_within(path, self.input_dir)
        return path.relative_to(self.input_dir).as_posix() if inside else str(path)

    def _job(self, source, rel, out_rel, points, label, finished, files) -> Job:
        suffix = Path(out_rel).suffix.lower()
        if suffix not in self.digests:
            self.digests[suffix] = self.spec.digest(suffix)
        return Job(input=source, output=self.output_dir / out_rel, relative=rel,
                   output_relative=out_rel, points=points, points_label=label, spec=self.spec,
                   spec_digest=self.digests[suffix],
                   previous=finished.fingerprint if finished else None,
                   previous_files=files if finished else (), resume=self.resume)

    def _ownership(self, job: Job, earlier: Record | None, files: tuple[Path, ...]) -> Job:
        """The job with ``owned``, ``replaceable`` and ``adopt`` set from what is there."""
        own, replaceable, adopt = set(), set(), False
        if job.previous is not None:  # its world file and .prj are stale once it is gone
            own = set(files)
            replaceable = set() if job.output.exists() else own - {job.output}
        elif (earlier is not None and earlier.status in ("pending", "interrupted")
              and earlier.owned is True):
            own, adopt = set(job.writes), True
        there = [p for p in job.writes if p.exists()]
        # no file there: owned (vacuously), so that a resume after a kill may adopt what
        # it wrote; adopting keeps only files of the very bytes the job makes again
        return dataclasses.replace(
            job, owned=all(p in own for p in there), adopt=adopt and bool(there),
            replaceable=tuple((p, st) for p, st in zip(there, file_states(there))
                              if p in replaceable and st is not None))


def _ignores_case(folder: Path) -> bool:
    """Whether the file system of ``folder`` (or its nearest existing ancestor) ignores the
    case of names; True when that cannot be tried (refusing two outputs as one is safe)."""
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
        return os.path.samefile(name, os.path.join(head, tail.upper()))
    except OSError:  # no such file: the upper-case name is another
        return False
    finally:
        with contextlib.suppress(OSError):
            os.unlink(name)
