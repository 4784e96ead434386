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

from rectify.errors import InputError, OutputError

_TMP = ".rectify-tmp."
_ALPHABET = "abcdefghijklmnopqrstuvwxyz0123456789_"
_random = random.SystemRandom()


#: Largest text input (control points, sidecars, world files) read into memory, in bytes.
MAX_TEXT_BYTES = 64 << 20


def check_regular_file(path: str | os.PathLike, what: str, *,
                       max_bytes: int | None = None) -> int:
    """Refuse ``path`` unless it is a regular file (after links) of at most ``max_bytes``.

    A FIFO, a device (``/dev/zero``), a socket or a folder would block a read, or never
    end it; they are refused before anything is read. ``what`` names the file's role in
    the message ("control-point file", "image"). Returns the size in bytes.

    Raises
    ------
    InputError
        No such file, not a regular file, or larger than ``max_bytes``.
    """
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise InputError(f"{os.fsdecode(path)}: no such {what}") from None
    except OSError as exc:
        raise InputError(f"{os.fsdecode(path)}: cannot read the {what}: "
                         f"{exc.strerror}") from None
    if not stat.S_ISREG(st.st_mode):
        kind = ("a folder" if stat.S_ISDIR(st.st_mode) else "a FIFO" if stat.S_ISFIFO(
            st.st_mode) else "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(
            st.st_mode) else "a socket" if stat.S_ISSOCK(st.st_mode) else "not a file")
        raise InputError(f"{os.fsdecode(path)}: is {kind}, expected a regular {what}")
    if max_bytes is not None and st.st_size > max_bytes:
        raise InputError(f"{os.fsdecode(path)}: {st.st_size / 2**20:.1f} MiB is larger than "
                         f"a {what} may be ({max_bytes / 2**20:g} MiB)")
    return st.st_size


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
