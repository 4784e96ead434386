"""One image of a batch (:class:`Job`), its fingerprint, and running it through the
single-image functions of :mod:`rectify.jobs` (so its output is byte for byte theirs).
What a job replaces, removes or adopts at its paths: ``docs/batch.md``."""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from rectify.batch.records import Record
from rectify.batch.spec import BatchSpec
from rectify.checks import jsonable
from rectify.errors import OutputError, error_text
from rectify.files import (
    MAX_TEXT_BYTES,
    OutputSet,
    check_regular_file,
    remove_leftovers,
    temporary_name,
    try_lock,
)
from rectify.georef import aux_xml_path, world_file_path
from rectify.jobs import correct_file, georeference_files, rectify_file

__all__ = ["Job", "fingerprint", "run_job", "file_states", "remove_leftovers_of",
           "remove_scratch_leftovers"]

_FINGERPRINT_TAG = b"rectify-batch-fingerprint-1\0"
_SCRATCH = ".rectify-scratch."
_SCRATCH_LOCK = "lock"


@dataclass(frozen=True)
class Job:
    """One image of a batch, complete enough to run on any worker that sees the files.

    ``input`` and ``output`` are absolute, ``relative`` and ``output_relative`` POSIX paths
    as the summary names them; ``previous`` is the fingerprint of a finished record of the
    output, listing ``previous_files``. ``replaceable``, ``owned``, ``adopt`` and
    ``sweep``: what the job may replace, keep or remove at its paths (``docs/batch.md``).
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
    adopt: bool = False
    sweep: bool = False

    @property
    def writes(self) -> tuple[Path, ...]:
        """Every file the job may write or remove (:func:`rectify.jobs.georeference_files`)."""
        written, removed = georeference_files(self.output, self.spec.options)
        return (self.output, *written, *removed)

    def record(self, **fields) -> Record:
        """A record of this job's image."""
        return Record(self.relative, self.output_relative, self.points_label, **fields)


def _file_sha256(path: Path) -> bytes:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.digest()


def fingerprint(image: str | os.PathLike, points: str | os.PathLike | None, spec_digest: str,
                output_relative: str) -> str:
    """SHA-256 (hex) of what an output is made from: the image's and the control-point
    file's bytes, the options' digest and the output's relative path."""
    check_regular_file(image, "image file")  # a FIFO or /dev/zero would never end the hash
    if points is not None:
        check_regular_file(points, "control-point file", max_bytes=MAX_TEXT_BYTES)
    h = hashlib.sha256(_FINGERPRINT_TAG)
    h.update(_file_sha256(Path(image)))
    h.update(_file_sha256(Path(points)) if points is not None else bytes(32))
    h.update(spec_digest.encode() + b"\0" + name_bytes(output_relative))
    return h.hexdigest()


def name_bytes(name: str) -> bytes:
    """A name as UTF-8, with the bytes of a name that is not UTF-8 as they are (the same on
    every machine, unlike :func:`os.fsencode`)."""
    try:
        return name.encode("utf-8", "surrogateescape")
    except UnicodeEncodeError:  # a lone surrogate of a Windows name
        return name.encode("utf-8", "surrogatepass")


def file_states(paths) -> tuple:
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


def run_job(job: Job) -> Record:
    """Run one image and return its record, ``failed`` with a one-line message for any
    ``Exception``; ``KeyboardInterrupt`` and ``SystemExit`` pass through."""
    t0 = time.perf_counter()
    record = job.record()
    before = file_states(job.previous_files) if job.previous is not None else None
    try:
        record.fingerprint = fingerprint(job.input, job.points, job.spec_digest,
                                         job.output_relative)
        if (job.resume and job.previous is not None and record.fingerprint == job.previous
                and job.previous_files and all(p.is_file() for p in job.previous_files)):
            record.status = "skipped"
        else:
            job.output.parent.mkdir(parents=True, exist_ok=True)
            if job.sweep:
                remove_leftovers_of(job)
            _remove_replaceable(job)
            fields = _rectify_adopting(job) if job.adopt else _rectify(job)
            record = dataclasses.replace(record, status="done", **fields)
    except Exception as exc:  # one image fails alone, whatever went wrong with it
        record.status, record.error = "failed", error_text(exc)
        if before and None not in before and file_states(job.previous_files) == before:
            # the earlier output is untouched: a later resume may still skip it
            root = job.output.parents[len(Path(job.output_relative).parts) - 1]
            with contextlib.suppress(ValueError):  # a file outside the folder: not kept
                record.files = [p.relative_to(root).as_posix() for p in job.previous_files]
                record.fingerprint = job.previous
    record.seconds = round(time.perf_counter() - t0, 4)
    return record


def _remove_replaceable(job: Job) -> None:
    """Remove the stale files of :attr:`Job.replaceable` while the output is still gone:
    each is moved aside and removed only if it is the file planned on, else put back."""
    if job.output.exists():  # written since planning: its world file is not stale now
        return
    for path, state in job.replaceable:
        aside = temporary_name(path)
        try:
            os.rename(path, aside)
        except FileNotFoundError:
            continue
        if file_states([aside]) == (state,):
            aside.unlink()
        else:
            os.replace(aside, path)


def remove_leftovers_of(job: Job) -> None:
    """Remove the temporary files beside the job's outputs that no live writer holds."""
    paths = [job.output, aux_xml_path(job.output)]
    if job.spec.options.world_file:
        paths += [world_file_path(job.output), job.output.with_suffix(".prj")]
    for path in paths:
        remove_leftovers(path)


def _rectify(job: Job) -> dict:
    """The single-image library call of a job; the record fields it sets."""
    spec, options = job.spec, job.spec.options_for(job.output)
    if spec.mode == "verticals":
        result = correct_file(job.input, job.output, spec.corrections, options=options,
                              camera=spec.lens)
        fields = {"verticals": jsonable({
            "mode": "auto" if result.estimated else "manual", "tilt_deg": result.tilt_deg,
            "roll_deg": result.roll_deg, "focal_px": result.focal_px,
            "focal_source": result.focal_source, "segments": result.detected})}
        warp = result.warp
    else:
        warp = rectify_file(job.input, job.points, job.output, spec.grid, options=options,
                            refine=spec.refine, robust=spec.robust, camera=spec.lens,
                            estimate_distortion=spec.estimate_distortion, crs=spec.crs)
        fields = {"rms": jsonable(warp.rms)}
    folder = Path(job.output_relative).parent
    files = [job.output_relative] + [(folder / Path(p).name).as_posix()
                                     for p in (warp.world_file, warp.prj, warp.aux_xml)
                                     if p is not None]
    return {**fields, "size": [warp.grid.width, warp.grid.height],
            "resolution": warp.grid.res, "files": files}


def _rectify_adopting(job: Job) -> dict:
    """:func:`_rectify` into a scratch folder beside the output; a file already at its
    path must hold the same bytes (kept), the others are moved into place together."""
    if job.spec.options.overwrite or not any(p.exists() for p in job.writes):
        return _rectify(job)
    remove_scratch_leftovers(job.output.parent)
    scratch = Path(tempfile.mkdtemp(prefix=_SCRATCH, dir=job.output.parent))
    lock = os.open(scratch / _SCRATCH_LOCK, os.O_WRONLY | os.O_CREAT, 0o600)
    try:
        try_lock(lock)  # held while in use (without flock, a killed job's folder stays)
        fields = _rectify(dataclasses.replace(job, output=scratch / job.output.name))
        with OutputSet() as outputs:  # the missing ones together, none replacing another
            for path in (scratch / Path(f).name for f in fields["files"]):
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


def remove_scratch_leftovers(folder: Path) -> None:
    """Remove the scratch folders in ``folder`` whose lock nobody holds (of killed jobs)."""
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
