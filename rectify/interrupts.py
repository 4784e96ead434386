"""SIGTERM and SIGHUP as Ctrl-C: :class:`Terminated` (a ``KeyboardInterrupt``) raised in the
main thread, so every ``finally`` runs and no temporary file of :mod:`rectify.files` stays
(Python's default ends the process at once). The command line exits with ``128 + signal``;
ignored signals stay ignored (``nohup``); during a long OpenCV call a signal takes effect
when it returns.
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
    """Whether ``handler`` is Python's default or this module's: one that may be replaced."""
    return handler in (signal.SIG_DFL, _raise)
