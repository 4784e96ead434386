"""The one exception hierarchy of rectify.

Every error the library raises on purpose is a :class:`RectifyError`. It derives from
``ValueError`` so that callers who only know the standard library still catch it. The
command line turns these (and only these) into one ``error: …`` line and exit code 1.

Messages say what was expected and what was got, and name the file, line, point or value
involved.
"""

from __future__ import annotations

import os


class RectifyError(ValueError):
    """Base class of all errors raised by rectify."""


class InputError(RectifyError):
    """Bad input: wrong shape, non-finite value, unknown name, malformed file."""


class DegenerateError(RectifyError):
    """The input is well formed but its geometry determines no unique answer.

    Examples: collinear control points, coplanar 3D points for the 11-parameter mapping,
    a rotation at gimbal lock asked for a unique angle, a singular normal-equation matrix.
    """


class HorizonError(DegenerateError):
    """Points lie beyond, or on both sides of, a projective mapping's horizon."""


class FileFormatError(InputError):
    """A file could not be parsed; the message names the file, line and column."""


class OutputError(RectifyError):
    """An output cannot be written: exists without overwrite, too large, unsupported format."""


def error_text(exc: BaseException) -> str:
    """One line naming what went wrong, as the summary and the command line show it.

    Parameters
    ----------
    exc : BaseException

    Returns
    -------
    str
        A :class:`RectifyError`: the first line of its message (its class
        name if it has none). An ``OSError`` naming a file: ``FILE: STRERROR``, or
        ``FILE -> FILE2: STRERROR`` for a rename. Anything else: ``TYPE: first line``,
        or ``TYPE`` alone.
    """
    text = str(exc).splitlines()[0] if str(exc) else ""
    if isinstance(exc, RectifyError):
        return text or type(exc).__name__
    if isinstance(exc, OSError) and exc.filename is not None:
        where = os.fsdecode(exc.filename)
        if exc.filename2 is not None:
            where += f" -> {os.fsdecode(exc.filename2)}"
        return f"{where}: {exc.strerror or text or type(exc).__name__}"
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
