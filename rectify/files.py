"""Safe output files: written to a temporary file in the target folder, then renamed.

A failure or Ctrl-C while writing never leaves a partial file at the target path, and an
existing file is replaced only when ``overwrite=True``.
"""

from __future__ import annotations

import contextlib
import glob
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from rectify.errors import OutputError


def check_writable(path: str | os.PathLike, overwrite: bool = False) -> Path:
    """Raise :class:`OutputError` unless ``path`` may be written; return it as a Path."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path}: is a folder, expected a file path")
    if path.exists() and not overwrite:
        raise OutputError(f"{path}: exists already (use --overwrite to replace it)")
    if not path.parent.exists():
        raise OutputError(f"{path}: folder {path.parent} does not exist")
    return path


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    The temporary name keeps the target's suffix so that codecs choosing the format by
    extension (OpenCV's ``imwrite``) write the right one. On any exception, including
    ``KeyboardInterrupt``, the temporary file is removed and the target is untouched.
    """
    path = check_writable(path, overwrite)
    fd, tmp = tempfile.mkstemp(prefix=_prefix(path), suffix=path.suffix, dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        if not overwrite and path.exists():
            raise OutputError(f"{path}: appeared while writing (use --overwrite to replace it)")
        os.replace(tmp_path, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp_path.unlink()
        raise


def _prefix(path: Path) -> str:
    return f".{path.stem}."


def remove_leftovers(path: str | os.PathLike) -> int:
    """Remove temporary files of :func:`atomic_output` for ``path`` that a process killed
    while writing (SIGKILL, power loss) left behind; returns how many.

    They are named ``.STEM.`` + 8 random characters + ``SUFFIX`` beside ``path``; no other
    writer should be writing ``path`` at the same time.
    """
    path = Path(path)
    pattern = f"{glob.escape(_prefix(path))}{'?' * 8}{glob.escape(path.suffix)}"
    removed = 0
    for leftover in path.parent.glob(pattern):
        with contextlib.suppress(OSError):
            leftover.unlink()
            removed += 1
    return removed


def write_text(path: str | os.PathLike, text: str, overwrite: bool = False) -> Path:
    """Write ``text`` (UTF-8) atomically to ``path``."""
    with atomic_output(path, overwrite) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)
