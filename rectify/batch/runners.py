"""Where jobs run: a local process pool (:mod:`rectify.batch.workers`) or a Dask
scheduler; each gives :class:`concurrent.futures.Future` objects of records. Only the
public API of :mod:`concurrent.futures` and :mod:`multiprocessing` is used."""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing
import os
import signal
import threading
import time
import uuid

from rectify.batch.job import Job, name_bytes, run_job
from rectify.batch.workers import pool_context, start_fork_server
from rectify.errors import InputError, error_text

__all__ = ["IN_FLIGHT_PER_WORKER", "LocalRunner", "DaskRunner", "default_workers"]

#: Jobs submitted at a time per local worker process (per worker thread on Dask).
IN_FLIGHT_PER_WORKER = 2
_CANCEL_WAIT = 1.0  # seconds to wait for a pool to drop the jobs it has not started
_DASK_CONNECT_TIMEOUT = 10.0  # seconds to wait for the scheduler (or Dask's, if shorter)
_DASK_WORKER_TIMEOUT = 30.0  # seconds to wait for a first worker on the scheduler
_DASK_RECOUNT = 5.0  # seconds between counts of the scheduler's worker threads


def default_workers() -> int:
    """The number of cores this process may run on."""
    if hasattr(os, "process_cpu_count"):
        return os.process_cpu_count() or 1
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0)) or 1
    return os.cpu_count() or 1


class _Abandoned(SystemExit):
    """Raised in a local worker by SIGTERM: unwinds atomic writes, then the worker exits."""


_running = False  # a local worker runs a job: SIGTERM unwinds it (else exits at once)


def _init_worker(alive) -> None:
    """OpenCV single-threaded, Ctrl-C and hang-ups left to the coordinator, and a thread
    that stops the worker once the coordinator is gone."""
    import cv2

    cv2.setNumThreads(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "SIGHUP"):
        signal.signal(signal.SIGHUP, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _on_sigterm)
    threading.Thread(target=_watch_coordinator, args=(alive,), daemon=True,
                     name="rectify-batch-coordinator").start()


def _watch_coordinator(alive) -> None:
    """Stop this worker as SIGTERM does once the coordinator's pipe ends (nothing is sent on
    it): else a coordinator killed outright leaves workers writing unrecorded outputs."""
    with contextlib.suppress(EOFError, OSError):
        while True:
            alive.recv_bytes()
    os.kill(os.getpid(), signal.SIGTERM)


def _on_sigterm(signum, frame):
    if not _running:
        os._exit(128 + signum)
    raise _Abandoned(128 + signum)


def _local_job(job: Job):
    global _running
    try:
        try:
            _running = True
            return run_job(job)
        finally:
            _running = False
    except _Abandoned as exc:
        os._exit(exc.code)


def _dask_job(job: Job):
    import cv2

    cv2.setNumThreads(1)
    return run_job(job)


class LocalRunner:
    """A ``forkserver`` (else ``spawn``) process pool, replaced after a worker dies, and
    shut down in a thread of its own (which :meth:`close` joins)."""

    local = True  # worker deaths are retried here; the worker processes are ours

    def __init__(self, workers: int):
        self.workers = workers
        self.capacity = IN_FLIGHT_PER_WORKER * workers
        self.description = f"{workers} local worker{'s' if workers != 1 else ''}"
        self.broken = False
        self._context = pool_context()
        self._executor: cf.ProcessPoolExecutor | None = None  # made by the first submit
        self._alive = None  # (reader, writer): the workers' sign of this process's life
        self._stopping: list[threading.Thread] = []  # pools shutting down
        self._foreign = set(multiprocessing.active_children())

    def submit(self, job: Job) -> cf.Future:
        if self._executor is None or self.broken:
            if self._executor is not None:
                self._shut_down()
                start_fork_server()  # the fork server may have died with the worker
            if self._alive is None:  # only this process writes to it
                self._alive = self._context.Pipe(duplex=False)
            self._executor = cf.ProcessPoolExecutor(
                self.workers, mp_context=self._context, initializer=_init_worker,
                initargs=(self._alive[0],))
            self.broken = False
        try:
            return self._executor.submit(_local_job, job)
        except cf.BrokenExecutor:
            self.broken = True
            return self.submit(job)

    def _shut_down(self) -> None:
        """Shut the current pool down without waiting (the running jobs finish)."""
        executor, self._executor = self._executor, None
        if executor is not None:
            thread = threading.Thread(target=executor.shutdown, daemon=True,
                                      kwargs={"wait": True, "cancel_futures": True})
            thread.start()
            self._stopping.append(thread)

    def cancel_waiting(self, futures) -> None:
        """Drop the jobs no worker has started, waiting (at most ``_CANCEL_WAIT`` s) for it."""
        self._shut_down()
        deadline = time.monotonic() + _CANCEL_WAIT
        while (any(not (f.running() or f.done()) for f in futures)
               and time.monotonic() < deadline):
            time.sleep(0.001)

    def abandon(self) -> None:
        """Stop the running jobs: SIGTERM unwinds their atomic writes."""
        self._shut_down()
        workers = [p for p in multiprocessing.active_children() if p not in self._foreign]
        for p in workers:
            with contextlib.suppress(OSError, ValueError):
                p.terminate()
        for p in workers:
            p.join(5.0)
            if p.is_alive():
                p.kill()

    def close(self) -> None:
        self._shut_down()
        for thread in self._stopping:  # one still running at exit races the interpreter
            thread.join()
        self._stopping.clear()
        if self._alive is not None:  # the workers have exited
            for end in self._alive:
                end.close()
            self._alive = None


def connect_timeout() -> float:
    """Seconds to wait for a Dask scheduler: 10, or Dask's connect timeout if shorter."""
    import dask
    from dask.utils import parse_timedelta

    configured = dask.config.get("distributed.comm.timeouts.connect", None)
    if configured is None:
        return _DASK_CONNECT_TIMEOUT
    return min(_DASK_CONNECT_TIMEOUT, parse_timedelta(configured, default="s"))


class DaskRunner:
    """Tasks on a running ``dask.distributed`` scheduler."""

    local = False  # the scheduler retries the tasks of lost workers itself
    broken = False

    def __init__(self, address: str):
        try:
            from distributed import Client
        except ImportError:
            raise InputError("--scheduler needs dask.distributed: "
                             "pip install 'rectify[dask]'") from None
        try:
            self._client = Client(address, set_as_default=False, timeout=connect_timeout())
        except Exception as exc:  # the client raises OSError, TimeoutError or ValueError
            raise InputError(f"cannot connect to the Dask scheduler at {address}: "
                             f"{error_text(exc)}") from None
        try:
            self._client.wait_for_workers(1, timeout=_DASK_WORKER_TIMEOUT)
        except Exception:
            self._client.close()
            raise InputError(f"no Dask worker joined the scheduler at {address} within "
                             f"{_DASK_WORKER_TIMEOUT:g} s: start some with "
                             f"`dask worker {address}`") from None
        self._threads = sum(self._client.nthreads().values())
        self._counted = time.monotonic()
        self.description = f"Dask scheduler {address} ({self._threads} worker threads)"
        self._executor = self._client.get_executor(pure=False)

    @property
    def capacity(self) -> int:
        """Jobs to keep submitted, per worker thread (counted again every few seconds)."""
        now = time.monotonic()
        if now - self._counted > _DASK_RECOUNT:
            self._threads = sum(self._client.nthreads().values())
            self._counted = now
        return IN_FLIGHT_PER_WORKER * max(1, self._threads)

    def submit(self, job: Job) -> cf.Future:
        # a key is sent as UTF-8: a name that is not UTF-8 has its bytes escaped in it
        name = name_bytes(job.relative).decode("utf-8", "backslashreplace")
        return self._executor.submit(_dask_job, job,
                                     key=f"rectify-batch-{name}-{uuid.uuid4().hex[:12]}")

    def cancel_waiting(self, futures) -> None:
        return  # a cancelled Dask task may still be running on its worker: let all finish

    def abandon(self) -> None:
        self._executor.shutdown(wait=False)

    def close(self) -> None:
        self._client.close()
