"""Comparisons of files and images that hold on any machine and fail with a short message.

- :func:`assert_same_file`: two files written on this machine by the same code path must
  match exactly; compared by size and SHA-256, so a failure prints two digests, never a
  diff of megabytes.
- :func:`assert_images_close`: encoded images made on different machines (committed
  samples against a fresh run) are decoded and compared within a stated tolerance, as
  CPUs take other SIMD paths through the codecs and resamplers.
- :func:`assert_text_close`: text files whose numbers may differ in their last digits
  across machines (libm, BLAS); every number within a relative tolerance, the rest equal.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from pathlib import Path

import cv2
import numpy as np

_NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


def _digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def assert_same_file(got, want) -> None:
    """``got`` and ``want`` hold the same bytes (same size and SHA-256)."""
    got, want = Path(got), Path(want)
    a, b = _digest(got), _digest(want)
    assert a == b, (f"{got.name}: {got.stat().st_size} bytes, sha256 {a}… differs from "
                    f"{want.name}: {want.stat().st_size} bytes, sha256 {b}…")


def assert_images_close(got, want, *, max_diff: int = 3, max_fraction: float = 1e-3) -> None:
    """Decoded ``got`` and ``want`` have the same shape and type, and at most
    ``max_fraction`` of their samples differ, by at most ``max_diff`` levels."""
    got, want = Path(got), Path(want)
    a = cv2.imread(str(got), cv2.IMREAD_UNCHANGED)
    b = cv2.imread(str(want), cv2.IMREAD_UNCHANGED)
    assert a is not None and b is not None, f"cannot decode {got.name} or {want.name}"
    assert (a.shape, a.dtype) == (b.shape, b.dtype), (
        f"{got.name}: {a.shape} {a.dtype}, expected {b.shape} {b.dtype}")
    diff = np.abs(a.astype(np.int64) - b.astype(np.int64))
    worst, changed = int(diff.max()), float(np.mean(diff > 0))
    first = np.argwhere(diff > 0)[:1].tolist()
    assert worst <= max_diff and changed <= max_fraction, (
        f"{got.name}: {changed:.2e} of the samples differ (at most {max_fraction:g} may), by "
        f"up to {worst} levels (at most {max_diff}); first at {first}")


def _fields(text: str) -> tuple[list[str], list[float]]:
    """The text with each number replaced by a marker, and the numbers."""
    numbers = [float(m) for m in _NUMBER.findall(text)]
    return _NUMBER.split(text), numbers


def assert_text_close(got, want, *, rel: float = 1e-9, abs_: float = 1e-9) -> None:
    """``got`` and ``want`` are the same text but for numbers within ``rel`` / ``abs_``.

    JSON files are compared as parsed data, so that a number printed with another count
    of digits still matches.
    """
    got, want = Path(got), Path(want)
    a_text, b_text = got.read_text(encoding="utf-8"), want.read_text(encoding="utf-8")
    if got.suffix == ".json":
        _close_data(json.loads(a_text), json.loads(b_text), got.name, rel, abs_, "")
        return
    a_words, a_nums = _fields(a_text)
    b_words, b_nums = _fields(b_text)
    assert a_words == b_words, f"{got.name}: the text differs from {want.name} beyond numbers"
    _close_numbers(a_nums, b_nums, got.name, rel, abs_)


def _close_numbers(a, b, name, rel, abs_) -> None:
    assert len(a) == len(b), f"{name}: {len(a)} numbers, expected {len(b)}"
    for i, (x, y) in enumerate(zip(a, b)):
        assert math.isclose(x, y, rel_tol=rel, abs_tol=abs_), (
            f"{name}: number {i} is {x!r}, expected {y!r} (rel {rel:g})")


def _close_data(a, b, name, rel, abs_, where) -> None:
    if isinstance(b, dict):
        assert isinstance(a, dict) and a.keys() == b.keys(), f"{name}{where}: other keys"
        for k in b:
            _close_data(a[k], b[k], name, rel, abs_, f"{where}.{k}")
    elif isinstance(b, list):
        assert isinstance(a, list) and len(a) == len(b), f"{name}{where}: other length"
        for i, (x, y) in enumerate(zip(a, b)):
            _close_data(x, y, name, rel, abs_, f"{where}[{i}]")
    elif isinstance(b, float) or (isinstance(b, int) and isinstance(a, float)):
        assert math.isclose(a, b, rel_tol=rel, abs_tol=abs_), (
            f"{name}{where}: {a!r}, expected {b!r}")
    else:
        assert a == b, f"{name}{where}: {a!r}, expected {b!r}"
