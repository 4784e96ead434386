"""Local batch worker processes: how they start, and starting early.

Workers are forked from a fork server (``multiprocessing``'s ``forkserver``) that has
imported :mod:`rectify.batch` (and with it numpy, OpenCV and rectify) but run no OpenCV
operation, so that N workers cost one import instead of N, and no worker is a fork of a
process whose OpenCV threads may have started: a fork taken after OpenCV has run a
parallel operation can deadlock in the child. The idle BLAS thread pools that numpy and
OpenCV start on import re-initialise through ``pthread_atfork``. Where the platform has
no fork server (Windows), workers are spawned.

Importing the fork server's modules takes about 0.15 s. :func:`start_fork_server` starts
it at once, so that this import runs on another core while the caller does its own
start-up (``rectify batch`` calls it before it imports the library; :func:`rectify.batch.run_batch`
calls it too, if nobody has); the workers are forked from it when the pool is created. A
process has one fork server, started once; it keeps the modules it was started with.

Ctrl-C: started by :func:`start_fork_server` from the main thread, the fork server
ignores SIGINT from its start (the caller ignores it for the millisecond the start takes),
so that a Ctrl-C, which the terminal sends to the whole process group, reaches the
coordinating process alone, which ends the batch cleanly, and never prints a traceback
from the fork server's imports. Every worker forked from it starts with SIGINT ignored,
also those of other ``forkserver`` pools of the same process (the start method
``ProcessPoolExecutor`` uses by default from Python 3.14 on Linux): a Ctrl-C interrupts
their caller, not the tasks running in them.

The fork server listens on a Unix socket in multiprocessing's temporary folder, made in
the system's temporary folder: a ``TMPDIR`` too long for a socket address (108 bytes on
Linux) would make every pool fail ("AF_UNIX path too long"). That folder is then made in
the first short writable one of ``/tmp``, ``/var/tmp`` and ``/dev/shm`` instead.

This module imports only the standard library.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.context
import multiprocessing.util
import os
import signal
import tempfile
import threading

__all__ = ["PRELOAD", "pool_context", "start_fork_server"]

#: The module the fork server imports before it forks workers.
PRELOAD = "rectify.batch"

#: Bytes of a Unix socket address (``sun_path``), less its final NUL.
_SOCKET_PATH_MAX = 107
#: What multiprocessing adds to the system's temporary folder for its socket: the folder
#: ``/pymp-XXXXXXXX`` and the name ``/listener-XXXXXXXX``, with some margin.
_SOCKET_NAME_LENGTH = 40
_SHORT_TEMP_DIRS = ("/tmp", "/var/tmp", "/dev/shm")


def _short_socket_folder() -> None:
    """Make multiprocessing's temporary folder in a short folder where the system's one
    is too long for the fork server's socket (see the module notes)."""
    base = tempfile.gettempdir()
    if len(os.fsencode(base)) + _SOCKET_NAME_LENGTH <= _SOCKET_PATH_MAX:
        return
    for folder in _SHORT_TEMP_DIRS:
        if os.path.isdir(folder) and os.access(folder, os.W_OK | os.X_OK):
            break
    else:
        return  # nowhere shorter: the pool reports the OS's error
    saved = tempfile.tempdir
    tempfile.tempdir = folder
    try:  # made once per process, then reused by every socket of multiprocessing
        multiprocessing.util.get_temp_dir()
    finally:
        tempfile.tempdir = saved


def pool_context() -> multiprocessing.context.BaseContext:
    """``forkserver`` with :data:`PRELOAD` preloaded where the platform has it, else
    ``spawn``. The preload applies only if this process has not started its fork server
    yet."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload([PRELOAD])
    _short_socket_folder()
    return context


def start_fork_server() -> bool:
    """Start this process's fork server now, if the platform has one and it is not running.

    Returns at once: the fork server imports :data:`PRELOAD` in the background, and the
    first worker forked from it waits until it has.

    Returns
    -------
    bool
        True if this process's workers will be forked from its fork server; False where
        they are spawned (no fork server on the platform) and in a process that
        multiprocessing started, which starts nothing here.
    """
    if pool_context().get_start_method() != "forkserver":
        return False
    if (multiprocessing.parent_process() is not None
            or getattr(multiprocessing.current_process(), "_inheriting", False)):
        # a process that multiprocessing started: it may not start processes while it
        # starts itself (a worker re-importing the caller's main module), and a pool of
        # its own would fork from a fork server of its own anyway. ``_inheriting`` is
        # the flag multiprocessing itself checks there; parent_process() is set later.
        return False
    from multiprocessing import forkserver

    # The fork server ignores SIGINT on its own only once its imports are done; a Ctrl-C
    # before that would print its traceback. A signal ignored stays ignored across exec,
    # and Python then leaves it so. Handlers can only be set in the main thread, and None
    # (a handler set outside Python) could not be put back.
    main = threading.current_thread() is threading.main_thread()
    previous = signal.getsignal(signal.SIGINT) if main else None
    if previous is not None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        forkserver.ensure_running()  # the module's own entry point, as Process.start uses it
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    return True
