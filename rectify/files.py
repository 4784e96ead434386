"""Safe output files: written to a temporary file in the target folder, then renamed.

A failure or Ctrl-C while writing never leaves a partial file at the target path, and an
existing file is replaced only when ``overwrite=True``. New files get the usual
permissions (``0666`` less the umask); a replaced file keeps its own. Temporary files are
named ``.rectify-tmp.STEM.XXXXXXXX.SUFFIX`` beside the target (``X`` from
``[a-z0-9_]``), so that :func:`remove_leftovers` recognises exactly those.
"""

from __future__ import annotations

import contextlib
import os
import random
import stat
from collections.abc import Iterable, Iterator
from pathlib import Path

from rectify.errors import OutputError

_TMP = ".rectify-tmp."
_ALPHABET = "abcdefghijklmnopqrstuvwxyz0123456789_"
_random = random.SystemRandom()


def check_writable(path: str | os.PathLike, overwrite: bool = False) -> Path:
    """Raise :class:`OutputError` unless ``path`` may be written; return it as a Path."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path}: is a folder, expected a file path")
    if path.exists() and not overwrite:
        raise OutputError(f"{path}: exists already (use --overwrite to replace it)")
    if not path.parent.exists():
        raise OutputError(f"{path}: folder {path.parent} does not exist")
    if not os.access(path.parent, os.W_OK | os.X_OK):
        raise OutputError(f"{path}: cannot write in folder {path.parent} (permission denied)")
    return path


def check_distinct(inputs: Iterable, outputs: Iterable) -> None:
    """Refuse an output that is one of the inputs or another of the outputs.

    Paths are compared after resolving links and ``..``; ``None`` entries are ignored.
    """
    seen: dict[Path, Path] = {}
    for p in inputs:
        if p is not None:
            seen[Path(p).resolve()] = Path(p)
    inputs_resolved = set(seen)
    for p in outputs:
        if p is None:
            continue
        key = Path(p).resolve()
        if key in inputs_resolved:
            raise OutputError(f"{p}: is an input of this command; choose another output path")
        if key in seen:
            raise OutputError(f"{p}: is given for two outputs of this command")
        seen[key] = Path(p)


def temporary_name(path: str | os.PathLike) -> Path:
    """A fresh temporary name for ``path`` in its folder (not created)."""
    path = Path(path)
    middle = "".join(_random.choice(_ALPHABET) for _ in range(8))
    return path.with_name(f"{_TMP}{path.stem}.{middle}{path.suffix}")


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    The temporary name keeps the target's suffix. On any exception, including
    ``KeyboardInterrupt``, the temporary file is removed and the target is untouched.
    """
    path = check_writable(path, overwrite)
    for _ in range(100):
        tmp_path = temporary_name(path)
        try:
            fd = os.open(tmp_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        except OSError as e:
            raise OutputError(f"{path}: cannot write in {path.parent}: {e.strerror}") from None
        os.close(fd)
        break
    else:
        raise OutputError(f"{path}: no free temporary name in {path.parent}")
    try:
        yield tmp_path
        if path.exists():
            if not overwrite:
                raise OutputError(
                    f"{path}: appeared while writing (use --overwrite to replace it)")
            os.chmod(tmp_path, stat.S_IMODE(path.stat().st_mode))
        os.replace(tmp_path, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp_path.unlink()
        raise


def remove_leftovers(path: str | os.PathLike) -> int:
    """Remove temporary files of :func:`atomic_output` for ``path`` that a process killed
    while writing (SIGKILL, power loss) left behind; returns how many.

    They are named ``.rectify-tmp.STEM.`` + 8 characters of ``[a-z0-9_]`` + ``SUFFIX``
    beside ``path``; no other writer should be writing ``path`` at the same time.
    """
    path = Path(path)
    removed = 0
    for leftover in path.parent.glob(f"{_TMP}*"):
        name = leftover.name
        head, tail = f"{_TMP}{path.stem}.", path.suffix
        middle = name[len(head):len(name) - len(tail)] if tail else name[len(head):]
        if (name.startswith(head) and name.endswith(tail) and len(middle) == 8
                and all(c in _ALPHABET for c in middle)):
            with contextlib.suppress(OSError):
                leftover.unlink()
                removed += 1
    return removed


def write_text(path: str | os.PathLike, text: str, overwrite: bool = False) -> Path:
    """Write ``text`` (UTF-8) atomically to ``path``."""
    with atomic_output(path, overwrite) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)
