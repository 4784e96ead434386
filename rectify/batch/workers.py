"""Local batch worker processes: forked from a fork server that has imported the library
but run no OpenCV operation (a fork after OpenCV's threads started can deadlock), spawned
where there is none (Windows); starting it early, with SIGINT ignored (``docs/batch.md``).
This module imports only the standard library."""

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
PRELOAD = "rectify.batch.runners"

#: Bytes of a Unix socket address (``sun_path``), less its final NUL.
_SOCKET_PATH_MAX = 107
#: What multiprocessing adds to the system's temporary folder for its socket: the folder
#: ``/pymp-XXXXXXXX`` and the name ``/listener-XXXXXXXX``, with some margin.
_SOCKET_NAME_LENGTH = 40
_SHORT_TEMP_DIRS = ("/tmp", "/var/tmp", "/dev/shm")


def _short_socket_folder() -> None:
    """Make multiprocessing's temporary folder in a short folder where the system's one
    is too long for the fork server's socket (108 bytes on Linux)."""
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
    """``forkserver`` preloading :data:`PRELOAD` (unless started already), else ``spawn``."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload([PRELOAD])
    _short_socket_folder()
    return context


def start_fork_server() -> bool:
    """Start this process's fork server now (it imports :data:`PRELOAD` in the background)
    if the platform has one and it is not running. False where workers are spawned, and
    in a process that multiprocessing started, which starts nothing."""
    if pool_context().get_start_method() != "forkserver":
        return False
    if (multiprocessing.parent_process() is not None
            or multiprocessing.current_process().name != "MainProcess"):
        # a process that multiprocessing started, also while it re-imports the caller's
        # main module (its name is set then, its parent later): it may not start processes
        return False
    from multiprocessing import forkserver

    # Started with SIGINT ignored (kept across exec), a Ctrl-C during its imports prints no
    # traceback; handlers are set in the main thread only, and None could not be put back.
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
