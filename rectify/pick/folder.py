"""The one folder the page may read and write: paths given by the page are checked here.

A path is accepted when it is relative without ``..`` (or absolute and inside the folder),
names no NUL byte, and resolves, symbolic links followed, to a place inside the folder; a
file that is itself a symbolic link is refused for writing (it would be replaced).
"""

from __future__ import annotations

import os
from pathlib import Path, PurePosixPath, PureWindowsPath

from rectify.errors import InputError

__all__ = ["PathRefused", "Folder"]


class PathRefused(InputError):
    """A path outside the folder the page may use."""


class Folder:
    """The folder ``root`` (resolved once) and the checks of paths inside it."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(os.path.realpath(root))

    def resolve(self, text, *, writing: bool = False) -> Path:
        """The absolute path of ``text`` inside the folder, or :class:`PathRefused`."""
        if not isinstance(text, str) or not text.strip():
            raise InputError(f"expected a file path as a non-empty string, got {text!r}")
        if "\0" in text:
            raise PathRefused(f"{text!r}: a path with a NUL byte")
        parts = set(PurePosixPath(text).parts) | set(PureWindowsPath(text).parts)
        if ".." in parts:
            raise PathRefused(f"{text}: '..' is not allowed, give a path inside {self.root}")
        given = Path(text)
        path = given if given.is_absolute() else self.root / given
        real = Path(os.path.realpath(path))
        if not real.is_relative_to(self.root) or real == self.root:
            raise PathRefused(f"{text}: outside the folder {self.root} (symbolic links "
                              "followed)")
        if writing and path.is_symlink():
            raise PathRefused(f"{text}: is a symbolic link; write to a plain file name")
        return real if not writing else path

    def contains(self, path) -> bool:
        """Whether :meth:`resolve` accepts ``path`` for writing."""
        try:
            self.resolve(os.fspath(path), writing=True)
        except InputError:
            return False
        return True

    def shown(self, path: Path) -> str:
        """``path`` relative to the folder, as the page shows it."""
        try:
            return Path(os.path.relpath(path, self.root)).as_posix()
        except ValueError:  # pragma: no cover - another drive on Windows
            return str(path)
