"""The one exception hierarchy: every error raised on purpose is a :class:`RectifyError`
(a ``ValueError``), which the command line turns into one ``error: …`` line and exit 1.
Messages say what was expected and what was got, naming file, line, point or value; bytes
of a name that are not UTF-8 are shown as ``\\xNN`` (:func:`shown`)."""

from __future__ import annotations

import codecs
import os


class RectifyError(ValueError):
    """Base class of all errors raised by rectify."""


class InputError(RectifyError):
    """Bad input: wrong shape, non-finite value, unknown name, malformed file."""


class DegenerateError(RectifyError):
    """Well-formed input whose geometry determines no unique answer (collinear control
    points, a singular normal matrix, gimbal lock)."""


class HorizonError(DegenerateError):
    """Points lie beyond, or on both sides of, a projective mapping's horizon."""


class FileFormatError(InputError):
    """A file could not be parsed; the message names the file, line and column."""


class OutputError(RectifyError):
    """An output cannot be written: exists without overwrite, too large, unsupported format."""


class OptionError(InputError):
    """Options that are refused: a bad value, or options that conflict.

    ``names`` are the library's parameter names (``resolution``, ``focal_px``), which the
    command line shows as its option flags; ``reason`` says what is wrong, without them.
    """

    def __init__(self, names, reason: str):
        self.names = tuple(names)
        self.reason = reason
        super().__init__(f"{', '.join(self.names)}: {reason}")

    def __reduce__(self):
        return type(self), (self.names, self.reason)


def _escape(char: str) -> str:
    code = ord(char)
    if 0xDC80 <= code <= 0xDCFF:  # a byte that is not UTF-8, as os.fsdecode carries it
        return f"\\x{code - 0xDC00:02x}"
    return f"\\u{code:04x}"


def shown(text) -> str:
    """``text`` (or a path) as printed: a non-UTF-8 byte, carried as a surrogate escape that
    no stream can encode, as ``\\xNN`` (``caf\\xe9.jpg``), other lone surrogates as
    ``\\uNNNN``."""
    text = os.fspath(text) if isinstance(text, os.PathLike) else str(text)
    return "".join(_escape(c) if "\ud800" <= c <= "\udfff" else c for c in text)


def _shown_errors(exc: UnicodeError):
    """Codec error handler ``"rectify.shown"``: what cannot be encoded, as :func:`shown`
    writes it, e.g. for ``sys.stderr.reconfigure(errors="rectify.shown")``."""
    if not isinstance(exc, UnicodeEncodeError):
        raise exc
    bad = exc.object[exc.start:exc.end]
    return "".join(_escape(c) if "\ud800" <= c <= "\udfff" else
                   c.encode("unicode_escape").decode("ascii") for c in bad), exc.end


codecs.register_error("rectify.shown", _shown_errors)


def error_text(exc: BaseException) -> str:
    """One line naming what went wrong: a :class:`RectifyError`'s first message line (or
    class name); ``FILE: STRERROR`` (``FILE -> FILE2: …``) for an ``OSError`` with a file;
    else ``TYPE: first line`` or ``TYPE``; names as :func:`shown` writes them."""
    text = str(exc).splitlines()[0] if str(exc) else ""
    if isinstance(exc, RectifyError):
        return shown(text or type(exc).__name__)
    if isinstance(exc, OSError) and exc.filename is not None:
        where = os.fsdecode(exc.filename)
        if exc.filename2 is not None:
            where += f" -> {os.fsdecode(exc.filename2)}"
        return shown(f"{where}: {exc.strerror or text or type(exc).__name__}")
    return shown(f"{type(exc).__name__}: {text}" if text else type(exc).__name__)
