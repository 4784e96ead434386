"""The summary of an output folder, ``rectify-batch.json``, one typed record per image:
strict JSON in ASCII, an image per line, names that are not UTF-8 as :func:`os.fsdecode`'s
surrogates (escaped). The status of records: ``docs/batch.md``."""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from rectify import __version__
from rectify.checks import jsonable
from rectify.errors import InputError
from rectify.files import write_text

__all__ = ["SUMMARY_NAME", "STATUSES", "Record", "count", "read_summary", "Summary"]

SUMMARY_NAME = "rectify-batch.json"
STATUSES = ("done", "skipped", "failed", "interrupted", "pending")
_VERSION = 1
_INTERVAL = 1.0  # seconds between summary writes during a run


@dataclass
class Record:
    """One image of the summary. ``rms`` in image pixels (control-point fit), ``size``
    ``[width, height]``, ``resolution`` in object units per pixel, ``files`` relative to
    the output folder; ``verticals`` the angles (degrees) and focal length used."""

    input: str
    output: str | None = None
    points: str | None = None
    status: str = "pending"
    rms: float | None = None
    size: list[int] | None = None
    resolution: float | None = None
    error: str | None = None
    seconds: float | None = None
    fingerprint: str | None = None
    files: list[str] | None = None
    verticals: dict | None = None
    owned: bool = False

    #: What a failed image keeps of the record of an earlier output left in place.
    KEPT = ("fingerprint", "files", "rms", "size", "resolution", "verticals")

    @classmethod
    def from_dict(cls, data: dict) -> Record:
        """A record as the summary holds it (unknown keys ignored)."""
        fields = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in fields})

    def to_dict(self) -> dict:
        """The summary's form: ``files``, ``verticals`` and ``owned`` only when set."""
        out = dataclasses.asdict(self)
        for name in ("files", "verticals", "owned"):
            if not out[name]:
                del out[name]
        return out

    @property
    def finished(self) -> bool:
        """A finished output with its fingerprint: ``done`` or ``skipped``, or ``failed``
        with the ``files`` of an earlier output that its attempt left in place."""
        return bool(self.fingerprint) and (self.status in ("done", "skipped") or (
            self.status == "failed" and bool(self.files)))

    def listed_files(self) -> list[str]:
        """The files of the record, or its output alone where it lists none usable."""
        usable = isinstance(self.files, list) and all(isinstance(f, str) for f in self.files)
        return self.files if usable and self.files else [self.output]

    def keep(self, earlier: Record) -> Record:
        """This record with the :attr:`KEPT` fields of ``earlier``."""
        return dataclasses.replace(self, **{k: getattr(earlier, k) for k in self.KEPT})


def count(records) -> dict[str, int]:
    """Records per status, every status of :data:`STATUSES` present, in that order."""
    counts = dict.fromkeys(STATUSES, 0)
    for r in records:
        counts[r.status] += 1
    return counts


def read_summary(path: Path) -> dict[str, Record]:
    """The records of a summary by input path."""
    try:
        images = json.loads(path.read_text(encoding="utf-8"))["images"]
        if not isinstance(images, list):
            raise TypeError("images is not a list")
        records = [Record.from_dict(r) for r in images]
        return {str(r.input): r for r in records}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise InputError(f"{path}: cannot resume from this summary ({exc}); remove it or "
                         "use --overwrite") from None


def _json(value, *, indent: int | None = None) -> str:
    # ASCII: the lone surrogates of names that are not UTF-8 cannot be written as UTF-8
    return json.dumps(jsonable(value), indent=indent, allow_nan=False, ensure_ascii=True)


def summary_text(head: dict, images: list[dict]) -> str:
    """``{**head, "images": images}`` as JSON, one member of ``head`` and one image per
    line; each value is serialised whole by :func:`json.dumps`, so it always parses."""
    if "images" in head:
        raise ValueError("head: 'images' is written from the image list")
    members = [f" {json.dumps(str(k), ensure_ascii=True)}: "
               + _json(v, indent=1).replace("\n", "\n ") for k, v in head.items()]
    rows = ",\n".join(f"  {_json(e)}" for e in images)
    members.append(f' "images": [\n{rows}\n ]' if images else ' "images": []')
    return "{\n" + ",\n".join(members) + "\n}\n"


class Summary:
    """The summary file of a run, rewritten atomically at most once a second."""

    def __init__(self, plan, executor: str):
        self.plan = plan
        self.executor = executor
        self.started = datetime.now(timezone.utc)
        self.t0 = time.perf_counter()
        self.last = -math.inf

    def write(self, records: list[Record], *, final: bool, interrupted: bool = False) -> None:
        """Write the run's ``records`` and the kept ones; ``final`` writes now."""
        now = time.perf_counter()
        if not final and now - self.last < _INTERVAL:
            return
        self.last = now
        plan = self.plan
        images = sorted([*records, *plan.kept], key=lambda r: r.input.split("/"))
        unfinished = any(r.status in ("pending", "interrupted") for r in records)
        head = {
            "rectify_batch": _VERSION, "rectify": __version__,
            "input_dir": str(plan.input_dir), "output_dir": str(plan.output_dir),
            "executor": self.executor, "started": self.started.isoformat(timespec="seconds"),
            "updated": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "seconds": round(now - self.t0, 3), "complete": final and not unfinished,
            "interrupted": interrupted, "options": plan.spec.normalized(),
            "points": None if plan.spec.points is None else str(plan.spec.points),
            "counts": count(images),
        }
        text = summary_text(head, [r.to_dict() for r in images])
        write_text(plan.summary_path, text, overwrite=True)
