"""SIGTERM and SIGHUP handled as Ctrl-C is: as an exception that unwinds the stack.

Python's default for SIGTERM and SIGHUP is to end the process at once, which leaves the
temporary files of atomic writes (:mod:`rectify.files`) behind. With
:func:`raise_on_termination` installed, either signal raises :class:`Terminated` (a
``KeyboardInterrupt``) in the main thread instead, so that every ``finally`` and
``except BaseException`` runs, and the command line exits with ``128 + signal``
(143 for SIGTERM, 129 for SIGHUP), as a shell reports a process killed by it. A signal
that is ignored (``nohup`` ignores SIGHUP) stays ignored. As for Ctrl-C, Python runs the
handler between bytecodes: a signal that arrives during a long OpenCV call (encoding a
large output) takes effect when that call returns.

This module imports only the standard library.
"""

from __future__ import annotations

import signal
import threading

__all__ = ["TERMINATING", "Terminated", "raise_on_termination", "is_default"]

#: The signals that :func:`raise_on_termination` turns into :class:`Terminated`.
TERMINATING = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP")
                    if hasattr(signal, name))


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP arrived; ``signum`` is the signal, ``exit_code`` 128 + it."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum
        self.exit_code = 128 + signum

    def __reduce__(self):
        return type(self), (self.signum,)


def _raise(signum, frame):
    raise Terminated(signum)


def raise_on_termination() -> None:
    """Make SIGTERM and SIGHUP raise :class:`Terminated` in the main thread, except where
    they are ignored. Does nothing outside the main thread (no handler can be set there)."""
    if threading.current_thread() is not threading.main_thread():
        return
    for signum in TERMINATING:
        if signal.getsignal(signum) is not signal.SIG_IGN:
            signal.signal(signum, _raise)


def is_default(handler) -> bool:
    """Whether ``handler`` is Python's default for a terminating signal or this module's:
    one that code wishing to take the signal over for a while may replace."""
    return handler in (signal.SIG_DFL, _raise)
