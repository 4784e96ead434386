"""Files: bounded text input, and output written to a temporary file, then renamed.

Output never leaves a partial file at a target path and replaces an existing file only with
``overwrite=True``. Temporary files, ``.rectify-tmp.STEM.XXXXXXXX.SUFFIX`` beside their
target, are locked by their writer; an unlocked one is a leftover (``docs/files.md``).
"""

from __future__ import annotations

import codecs
import contextlib
import errno
import os
import random
import re
import stat
import time
from collections.abc import Iterable, Iterator
from pathlib import Path

from rectify.errors import FileFormatError, InputError, OutputError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no advisory locks, the age rule only
    fcntl = None

_TMP = ".rectify-tmp."
_ALPHABET = "abcdefghijklmnopqrstuvwxyz0123456789_"
_random = random.SystemRandom()
#: The bytes a temporary name adds to its target's: the prefix, a dot and 8 characters.
TEMPORARY_EXTRA = len(_TMP) + 9
_LEFTOVER = re.compile(r"\.rectify-tmp\..*\.[a-z0-9_]{8}(\.[^.]*)?", re.DOTALL)

#: When this module was imported: temporary files newer than this may be a live run's.
RUN_START = time.time()

#: Largest text input (control points, sidecars, world files) read into memory, in bytes.
MAX_TEXT_BYTES = 64 << 20


def check_regular_file(path: str | os.PathLike, what: str, *,
                       max_bytes: int | None = None) -> int:
    """The size of ``path``; :class:`InputError` unless it is a regular file (after links)
    of at most ``max_bytes``, as a FIFO, a device or a folder would block a read or never
    end it. ``what`` names the file's role ("control-point file")."""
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
        raise InputError(f"{os.fsdecode(path)}: {st.st_size:,} bytes, larger than a {what} "
                         f"may be ({max_bytes / 2**20:.6g} MiB)")
    return st.st_size


def read_text(path: str | os.PathLike, what: str = "text file") -> str:
    """The UTF-8 text of a regular file of at most :data:`MAX_TEXT_BYTES`, byte-order marks
    dropped and line ends made ``\\n``; :class:`InputError` for a file that is no regular
    file, too large or unreadable, :class:`FileFormatError` (naming the line) if not UTF-8.

    The read stops after ``MAX_TEXT_BYTES + 1`` bytes: the file may grow after the check.
    """
    limit = MAX_TEXT_BYTES
    check_regular_file(path, what, max_bytes=limit)
    name = os.fsdecode(path)
    chunks: list[bytes] = []
    size = 0
    try:
        # O_NONBLOCK: a FIFO put in the file's place after the check opens at once (and is
        # refused below) instead of waiting for a writer
        with open(os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0)), "rb",
                  buffering=0) as f:
            if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
                raise InputError(f"{name}: is no longer a regular file, expected a regular "
                                 f"{what}")
            while size <= limit:
                chunk = f.read(min(1 << 20, limit + 1 - size))
                if not chunk:
                    break
                chunks.append(chunk)
                size += len(chunk)
    except OSError as e:
        raise InputError(f"{name}: cannot read the {what}: {e.strerror or e}") from None
    if size > limit:
        raise InputError(f"{name}: more than {limit / 2**20:g} MiB, larger than a {what} may be")
    return _decode(name, b"".join(chunks))


def _decode(name: str, data: bytes) -> str:
    if data.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        raise FileFormatError(f"{name}, line 1: starts with a UTF-16 byte-order mark, expected "
                              "UTF-8 text (save the file as UTF-8)")
    # text never holds NUL; UTF-16 without a byte-order mark always does (and passes for UTF-8)
    nul = data.find(b"\0")
    if nul >= 0:
        raise FileFormatError(f"{name}, line {_line_at(data, nul)}: a NUL byte at byte {nul}, "
                              "expected UTF-8 text (UTF-16 text? save the file as UTF-8)")
    skip = len(codecs.BOM_UTF8) if data.startswith(codecs.BOM_UTF8) else 0
    try:
        text = data[skip:].decode("utf-8")
    except UnicodeDecodeError as e:
        at = skip + e.start
        raise FileFormatError(f"{name}, line {_line_at(data, at)}: not UTF-8 text ({e.reason} at "
                              f"byte {at}), expected UTF-8 (a Latin-1 or Windows-1252 export? save "
                              "the file as UTF-8)") from None
    # some writers put a second mark after the first
    return text.lstrip("\ufeff").replace("\r\n", "\n").replace("\r", "\n")


def _line_at(data: bytes, offset: int) -> int:
    """The number of the line (from 1) that holds byte ``offset``."""
    return data[:offset].replace(b"\r\n", b"\n").replace(b"\r", b"\n").count(b"\n") + 1


def _stat(path: Path, how=os.lstat) -> os.stat_result | None:
    """``os.lstat`` (or ``how``), None for a path that is missing or cannot be looked at."""
    try:
        return how(path)
    except (OSError, ValueError):
        return None


def write_error(path: str | os.PathLike, exc: OSError) -> OutputError:
    """``PATH: cannot write: REASON`` for an OS error writing ``path`` (never a temporary)."""
    path = Path(path)
    if exc.errno in (errno.EACCES, errno.EPERM):
        return OutputError(f"{path}: cannot write in folder {path.parent} (permission denied)")
    if exc.errno == errno.ENAMETOOLONG:
        return OutputError(f"{path}: file name too long")
    return OutputError(f"{path}: cannot write: {exc.strerror or exc}")


def check_writable(path: str | os.PathLike, overwrite: bool = False) -> Path:
    """``path`` as a Path, or :class:`OutputError`: a name too long with its temporary
    name's :data:`TEMPORARY_EXTRA` bytes, no writable folder, a folder, or an existing file
    without ``overwrite`` (checked in this order)."""
    path = Path(path)
    folder = path.parent
    folder_st = _folder_stat(path)
    size = len(os.fsencode(path.name))
    try:
        limit = int(os.pathconf(folder, "PC_NAME_MAX")) - TEMPORARY_EXTRA
    except (OSError, ValueError, AttributeError):
        limit = 255 - TEMPORARY_EXTRA
    if size > limit:
        raise OutputError(f"{path}: file name too long ({size} bytes; at most {limit} in "
                          f"{folder}, as its temporary file adds {TEMPORARY_EXTRA})")
    if not stat.S_ISDIR(folder_st.st_mode):
        raise OutputError(f"{path}: {folder} is not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"{path}: cannot write in folder {folder} (permission denied)")
    target = _stat(path, os.stat)
    if target is not None and stat.S_ISDIR(target.st_mode):
        raise OutputError(f"{path}: is a folder, expected a file path")
    if _stat(path) is not None and not overwrite:
        raise OutputError(f"{path}: exists already (use --overwrite to replace it)")
    return path


def _folder_stat(path: Path) -> os.stat_result:
    folder = path.parent
    try:
        return os.stat(folder)
    except FileNotFoundError:
        raise OutputError(f"{path}: folder {folder} does not exist") from None
    except OSError as exc:
        if exc.errno in (errno.EACCES, errno.EPERM):
            raise write_error(path, exc) from None
        raise OutputError(f"{path}: folder {folder}: {exc.strerror}") from None


def check_distinct(inputs: Iterable, outputs: Iterable) -> None:
    """Refuse an output that is an input or another output (resolved; None ignored)."""
    seen = {Path(p).resolve(): "input" for p in inputs if p is not None}
    for p in (p for p in outputs if p is not None):
        key = Path(p).resolve()
        if seen.get(key) == "input":
            raise OutputError(f"{p}: is an input of this command; choose another output path")
        if key in seen:
            raise OutputError(f"{p}: is given for two outputs of this command")
        seen[key] = "output"


def temporary_name(path: str | os.PathLike) -> Path:
    """A fresh temporary name for ``path`` in its folder (not created)."""
    path = Path(path)
    middle = "".join(_random.choice(_ALPHABET) for _ in range(8))
    return path.with_name(f"{_TMP}{path.stem}.{middle}{path.suffix}")


def try_lock(fd: int) -> bool | None:
    """An exclusive ``flock`` on ``fd`` without waiting, held until it is closed: True,
    False if another process holds it, None where there is no ``flock``."""
    if fcntl is None:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    except OSError as exc:
        if exc.errno in (errno.ENOLCK, errno.EOPNOTSUPP, errno.EINVAL):
            return None
        raise
    return True


#: Errors of ``os.link`` where a file system has no hard links (FAT, some network shares).
_NO_LINKS = {errno.EPERM, errno.EXDEV, errno.EMLINK, errno.ENOSYS,
             getattr(errno, "ENOTSUP", errno.EOPNOTSUPP), errno.EOPNOTSUPP}


def _appeared(path: Path) -> OutputError:
    return OutputError(f"{path}: appeared while writing (use --overwrite to replace it)")


def _place(tmp: Path, path: Path, overwrite: bool) -> None:
    """Move ``tmp`` onto ``path``; without ``overwrite`` by a hard link, which fails if a
    file appeared there meanwhile (``os.replace`` would replace it)."""
    if overwrite:
        os.replace(tmp, path)
        return
    try:
        os.link(tmp, path, follow_symlinks=False)
    except FileExistsError:
        raise _appeared(path) from None
    except OSError as exc:
        if exc.errno not in _NO_LINKS:
            raise
        if _stat(path) is not None:
            raise _appeared(path) from None
        os.replace(tmp, path)
        return
    os.unlink(tmp)


class OutputSet:
    """Files that appear together or not at all, renamed in the order added (put the main
    file last); a context manager that commits on success (``docs/files.md``)."""

    def __init__(self, overwrite: bool = False):
        self.overwrite = overwrite
        self._entries: list[tuple[Path, Path, int]] = []  # target, temporary, descriptor
        self._remove: list[Path] = []

    def __enter__(self) -> OutputSet:
        return self

    def __exit__(self, kind, value, traceback) -> None:
        if kind is None:
            self.commit()
        else:
            self.abort()

    def new(self, path: str | os.PathLike) -> Path:
        """The temporary file for ``path`` (:func:`check_writable`), with its suffix."""
        path = check_writable(path, self.overwrite)
        for _ in range(100):
            tmp = temporary_name(path)
            try:
                fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            except FileExistsError:
                continue
            except OSError as exc:
                raise write_error(path, exc) from None
            self._entries.append((path, tmp, fd))
            with contextlib.suppress(OSError):  # a file system without locks: unlocked
                try_lock(fd)
            return tmp
        raise OutputError(f"{path}: no free temporary name in {path.parent}")

    def write_bytes(self, path: str | os.PathLike, data: bytes) -> Path:
        """Add ``path`` with the content ``data``; returns ``path``."""
        tmp = self.new(path)
        try:
            with open(tmp, "wb") as f:
                f.write(data)
        except OSError as exc:
            raise write_error(path, exc) from None
        return Path(path)

    def write_text(self, path: str | os.PathLike, text: str) -> Path:
        """Add ``path`` with ``text`` as UTF-8; returns ``path``."""
        return self.write_bytes(path, text.encode("utf-8"))

    def remove(self, path: str | os.PathLike) -> None:
        """Remove ``path`` (if it exists) once the files are in place."""
        self._remove.append(Path(path))

    def commit(self) -> None:
        """Rename every temporary file onto its target, then remove the stale files."""
        done: list[tuple[Path, bool]] = []
        try:
            for path, _, _ in self._entries:
                if not self.overwrite and _stat(path) is not None:
                    raise _appeared(path)
            for path, tmp, _ in self._entries:
                st = _stat(path)
                if st is not None and not stat.S_ISLNK(st.st_mode):
                    os.chmod(tmp, stat.S_IMODE(st.st_mode))
                try:
                    _place(tmp, path, self.overwrite)
                except OSError as exc:
                    raise write_error(path, exc) from None
                done.append((path, st is None))
        except BaseException:
            for path, created in done:
                if created:
                    with contextlib.suppress(OSError):
                        path.unlink()
            self.abort()
            raise
        self._close()
        for path in self._remove:
            try:
                path.unlink(missing_ok=True)
            except OSError as exc:
                raise OutputError(f"{path}: cannot remove it: {exc.strerror}") from None

    def abort(self) -> None:
        """Remove the temporary files that are still there."""
        for _, tmp, _ in self._entries:
            with contextlib.suppress(OSError):
                tmp.unlink()
        self._close()

    def _close(self) -> None:
        for _, _, fd in self._entries:
            with contextlib.suppress(OSError):
                os.close(fd)
        self._entries = []


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, overwrite: bool = False) -> Iterator[Path]:
    """A temporary path beside ``path``, renamed onto it on success."""
    with OutputSet(overwrite) as outputs:
        yield outputs.new(path)


def _is_leftover(name: str, path: Path | None) -> bool:
    """Whether ``name`` has the shape of a temporary name: of ``path`` if given."""
    if path is None:
        return _LEFTOVER.fullmatch(name) is not None
    shape = re.escape(f"{_TMP}{path.stem}.") + "[a-z0-9_]{8}" + re.escape(path.suffix)
    return re.fullmatch(shape, name, re.DOTALL) is not None


def _remove_if_abandoned(leftover: Path, since: float | None) -> bool:
    """Remove ``leftover`` unless it is no regular file, newer than ``since`` or locked by a
    live writer (taking the lock here, so no writer starts meanwhile)."""
    st = _stat(leftover)
    if st is None or not stat.S_ISREG(st.st_mode):
        return False
    if since is not None and st.st_mtime >= since:
        return False
    try:
        fd = os.open(leftover, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0)
                     | getattr(os, "O_NONBLOCK", 0))
    except OSError:
        return False
    try:
        if try_lock(fd) is not True and fcntl is not None:
            return False  # held by a writer, or not to be judged here: kept
        if os.fstat(fd).st_ino != st.st_ino:
            return False
        leftover.unlink()
        return True
    except OSError:  # locked: a process is writing it
        return False
    finally:
        os.close(fd)


def remove_leftovers(path: str | os.PathLike, *, since: float | None = None,
                     folder: bool = False) -> int:
    """Remove, and count, the unlocked temporary files of ``path`` (with ``folder``: of any
    target in its folder) that a killed process left; with ``since`` (e.g.
    :data:`RUN_START`) only those last modified before it."""
    path = Path(path)
    removed = 0
    try:
        candidates = list(path.parent.glob(f"{_TMP}*"))
    except OSError:
        return 0
    for leftover in candidates:
        if _is_leftover(leftover.name, None if folder else path):
            removed += _remove_if_abandoned(leftover, since)
    return removed


def write_text(path: str | os.PathLike, text: str, overwrite: bool = False,
               outputs: OutputSet | None = None) -> Path:
    """Write ``text`` (UTF-8) atomically to ``path``, or into ``outputs`` if given."""
    with OutputSet(overwrite) if outputs is None else contextlib.nullcontext(outputs) as into:
        return into.write_text(path, text)
