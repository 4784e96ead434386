"""Running a plan: the folder lock, Ctrl-C and terminating signals, and the one
coordinator that hands jobs to a runner and records what comes back (``docs/batch.md``)."""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import json
import os
import signal
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from rectify.batch.job import Job, file_states, remove_leftovers_of, remove_scratch_leftovers
from rectify.batch.plan import BatchPlan
from rectify.batch.records import SUMMARY_NAME, Record, Summary, count
from rectify.batch.runners import DaskRunner, LocalRunner, default_workers
from rectify.batch.workers import start_fork_server
from rectify.errors import OptionError, OutputError, error_text
from rectify.files import remove_leftovers, try_lock
from rectify.interrupts import TERMINATING, is_default

__all__ = ["LOCK_NAME", "BatchProgress", "BatchResult", "BatchInterrupted", "run_batch"]

#: File name of the lock that a running batch holds in its output folder.
LOCK_NAME = ".rectify-batch.lock"
_CTRL_C_POLL = 0.1  # seconds between looks for a Ctrl-C while the coordinator waits


@dataclass(frozen=True)
class BatchProgress:
    """One step of a batch: ``record`` of the image that just finished (None at the start
    and for ``stopping``, the running images waited for after Ctrl-C)."""

    total: int
    finished: int
    failed: int
    record: Record | None = None
    stopping: int | None = None


@dataclass
class BatchResult:
    """What a batch did: ``records`` of the images of the run in discovery order."""

    summary: Path
    records: list[Record]
    interrupted: bool
    seconds: float
    executor: str

    @property
    def counts(self) -> dict[str, int]:
        """Images of the run per status, every status present."""
        return count(self.records)

    @property
    def failed(self) -> list[Record]:
        return [r for r in self.records if r.status == "failed"]


class BatchInterrupted(KeyboardInterrupt):
    """Ctrl-C, SIGTERM or SIGHUP stopped a batch once its summary was written; ``signum``
    is the terminating signal, None for Ctrl-C."""

    def __init__(self, result: BatchResult, signum: int | None = None):
        super().__init__("interrupted")
        self.result = result
        self.signum = signum


class FolderLock:
    """One batch at a time writes into a folder: :data:`LOCK_NAME` holds the owner's pid,
    host and start, and the owner a ``flock`` on it (without ``flock``: the pid alive)."""

    def __init__(self, folder: Path):
        self.path = folder / LOCK_NAME
        self._fd: int | None = None

    def acquire(self) -> None:
        """Take the lock, or raise :class:`OutputError` naming its owner."""
        for _ in range(100):  # an owner that releases while we open: open again
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                held = try_lock(fd)
                owner = _lock_owner(fd)
                if held is None:  # no flock here: judge by the owner's pid
                    held = not _owner_alive(owner)
                if not held:
                    raise OutputError(self._busy(owner))
                if os.fstat(fd).st_ino != os.stat(self.path).st_ino:
                    raise FileNotFoundError  # released and removed since we opened it
            except FileNotFoundError:
                os.close(fd)
                continue
            except BaseException:
                os.close(fd)
                raise
            me = {"pid": os.getpid(), "host": socket.gethostname(),
                  "started": datetime.now(timezone.utc).isoformat(timespec="seconds")}
            os.ftruncate(fd, 0)
            os.lseek(fd, 0, os.SEEK_SET)  # not os.pwrite: Windows has none
            os.write(fd, (json.dumps(me) + "\n").encode())
            self._fd = fd
            return
        raise OutputError(f"{self.path}: cannot take the batch lock of {self.path.parent}")

    def release(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                self.path.unlink()  # before the unlock: nobody takes a removed file
            os.close(self._fd)
            self._fd = None

    def _busy(self, owner: dict) -> str:
        who = (f"pid {owner.get('pid')} on {owner.get('host')}, started "
               f"{owner.get('started')}" if owner else "a process")
        hint = ""
        if owner and owner.get("host") != socket.gethostname():
            hint = f"; if it no longer runs, remove {self.path}"
        return (f"{self.path.parent}: another rectify batch ({who}) is writing to this "
                f"folder; wait for it to finish or choose another output folder{hint}")


def _lock_owner(fd: int) -> dict:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        owner = json.loads(os.read(fd, 4096).decode("utf-8"))
    except (OSError, ValueError):
        return {}
    return owner if isinstance(owner, dict) else {}


def _owner_alive(owner: dict) -> bool:
    """Whether a lock's owner runs: on this host, by its pid; elsewhere assumed."""
    if not owner:
        return False
    if owner.get("host") != socket.gethostname():
        return True
    try:
        os.kill(int(owner["pid"]), 0)
    except (ProcessLookupError, KeyError, TypeError, ValueError):
        return False
    except PermissionError:  # another user's process
        return True
    return True


class _CtrlC:
    """Ctrl-C held back while the coordinator updates its records, raised where it waits
    (one inside :func:`concurrent.futures.wait` can leave a future's lock held); with the
    default handlers of the main thread, SIGTERM and SIGHUP count two."""

    def __init__(self):
        self.requested = self.delivered = 0
        self.signum: int | None = None  # SIGTERM or SIGHUP, once one came
        self._previous: dict[int, object] = {}

    def __enter__(self) -> _CtrlC:
        if threading.current_thread() is threading.main_thread():
            if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
                self._previous[signal.SIGINT] = signal.signal(signal.SIGINT, self._on_sigint)
            for signum in TERMINATING:
                if is_default(signal.getsignal(signum)):
                    self._previous[signum] = signal.signal(signum, self._on_termination)
        return self

    def __exit__(self, *exc) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous.clear()

    def _on_sigint(self, signum, frame) -> None:
        self.requested += 1

    def _on_termination(self, signum, frame) -> None:
        self.signum = signum  # as two quick Ctrl-Cs: the running jobs are abandoned
        self.requested = max(self.requested, self.delivered) + 2

    def deliver(self) -> None:
        """Raise ``KeyboardInterrupt`` for a Ctrl-C counted but not yet raised."""
        if self.delivered < self.requested:
            self.delivered += 1
            raise KeyboardInterrupt


class Coordinator:
    """Runs the jobs of a plan on a runner, holding the folder's lock, and writes the
    summary; a job whose local worker died is retried alone, once."""

    def __init__(self, plan: BatchPlan, runner, progress: Callable | None = None):
        self.plan, self.runner, self.progress = plan, runner, progress
        self.records = [dataclasses.replace(r) for r in plan.records]
        self.index = {r.input: i for i, r in enumerate(self.records)}
        self.finished = self.failed = 0
        self.queue = deque(plan.jobs)
        self.suspects: deque[Job] = deque()  # jobs of a worker that died, to retry alone
        self.alone: set[str] = set()
        self.in_flight: dict[cf.Future, Job] = {}
        self.ctrl_c = _CtrlC()
        self.summary = Summary(plan, runner.description)
        self.lock = FolderLock(plan.output_dir)

    def run(self) -> BatchResult:
        t0 = time.perf_counter()
        with contextlib.ExitStack() as failed:
            failed.callback(self.lock.release)
            failed.callback(self.runner.close)
            self._take_folder()
            failed.pop_all()  # taken: released below
        interrupted = False
        with self.ctrl_c, contextlib.ExitStack() as finish:  # last to first, each one
            finish.callback(self.lock.release)
            finish.callback(lambda: self.summary.write(self.records, final=True,
                                                       interrupted=interrupted))
            finish.callback(self.runner.close)
            try:
                self._run()
            except KeyboardInterrupt:
                interrupted = True
                self._stop()
        result = BatchResult(self.plan.summary_path, self.records, interrupted,
                             round(time.perf_counter() - t0, 3), self.runner.description)
        if interrupted:
            raise BatchInterrupted(result, self.ctrl_c.signum)
        return result

    def _take_folder(self) -> None:
        """Create and lock the output folder; remove what killed runs left in its folders."""
        plan = self.plan
        started = time.time()
        plan.output_dir.mkdir(parents=True, exist_ok=True)
        self.lock.acquire()
        if file_states([plan.summary_path])[0] != plan.summary_state:
            raise OutputError(f"{plan.summary_path}: changed since this batch was planned "
                              "(another batch wrote here): plan it again")
        for folder in sorted({plan.output_dir} | {job.output.parent for job in plan.jobs}):
            if folder.is_dir():
                remove_leftovers(folder / SUMMARY_NAME, since=started, folder=True)
        remove_scratch_leftovers(plan.output_dir)

    def _report(self, record: Record | None = None, stopping: int | None = None) -> None:
        if self.progress is not None:
            self.progress(BatchProgress(len(self.records), self.finished, self.failed,
                                        record, stopping))

    def _run(self) -> None:
        self._report()
        planned = {job.relative for job in self.plan.jobs}
        for record in self.records:  # refused at planning
            if record.status == "failed" and record.input not in planned:
                self.finished += 1
                self.failed += 1
                self._report(record)
        self.summary.write(self.records, final=False)
        while self.queue or self.suspects or self.in_flight:
            self.ctrl_c.deliver()  # a Ctrl-C held back: before anything more is sent
            if self.suspects:
                if not self.in_flight:  # a job whose worker died runs alone, and sweeps
                    job = dataclasses.replace(self.suspects.popleft(), sweep=True, adopt=True)
                    self.alone.add(job.relative)
                    self._submit(job)
            else:
                while self.queue and len(self.in_flight) < self.runner.capacity:
                    self._submit(self.queue.popleft())
            self._collect(self._wait(), self.alone)
            self.summary.write(self.records, final=False)
        self.ctrl_c.deliver()  # one after the last image: nothing is pending

    def _submit(self, job: Job) -> None:
        self.in_flight[self.runner.submit(job)] = job

    def _wait(self) -> set:
        """The futures done (or cancelled) once one is; a Ctrl-C held back raises here."""
        while True:
            self.ctrl_c.deliver()
            done, _ = cf.wait(self.in_flight, timeout=_CTRL_C_POLL,
                              return_when=cf.FIRST_COMPLETED)
            # a pool shut down with cancel_futures never notifies a waiter of those
            done |= {f for f in self.in_flight if f.cancelled()}
            if done:
                return done

    def _collect(self, done, alone) -> None:
        for future in done:
            job = self.in_flight.pop(future)
            if future.cancelled():
                continue  # stays pending
            exc = future.exception()
            if exc is None:
                self._record(job, future.result())
            elif isinstance(exc, cf.BrokenExecutor) and self.runner.local:
                self.runner.broken = True
                if job.relative not in alone:
                    self.suspects.append(job)
                    continue
                remove_leftovers_of(job)  # the dead worker's; live writers hold theirs
                self._record(job, job.record(status="failed", error=(
                    "the worker process died while rectifying this image (a crash in a "
                    "codec, or out of memory)")))
            else:
                self._record(job, job.record(status="failed", error=(
                    f"the worker could not run this image: {error_text(exc)}")))

    def _record(self, job: Job, record: Record) -> None:
        if record.status == "skipped" or (record.status == "failed" and record.files):
            earlier = self.plan.previous.get(job.relative)  # the output's, left in place
            if earlier is not None:
                record = record.keep(earlier)
        self.records[self.index[job.relative]] = record
        if record.status in ("done", "skipped", "failed"):
            self.finished += 1
            self.failed += record.status == "failed"
            self._report(record)

    def _stop(self) -> None:
        """After a Ctrl-C: let the running jobs finish; abandon them on a second one."""
        self.runner.cancel_waiting(list(self.in_flight))
        for future in [f for f in self.in_flight if f.cancelled()]:
            del self.in_flight[future]  # stays pending
        self._report(stopping=len(self.in_flight))
        alone = {job.relative for job in self.in_flight.values()}  # none is retried now
        try:
            while self.in_flight:
                self._collect(self._wait(), alone)
        except KeyboardInterrupt:
            self.runner.abandon()
            for job in self.in_flight.values():
                # no fingerprint: what the job left (an output renamed into place in
                # that instant) is not known; a resume redoes it
                self.records[self.index[job.relative]] = job.record(
                    status="interrupted", owned=job.owned)
                if self.runner.local:  # the workers are gone: nobody writes these now
                    remove_leftovers_of(job)
            self.in_flight.clear()


def run_batch(plan: BatchPlan, *, workers: int | None = None, scheduler: str | None = None,
              progress: Callable[[BatchProgress], None] | None = None) -> BatchResult:
    """Run the jobs of a plan on ``workers`` local processes (default: one per core) or on
    the ``dask.distributed`` scheduler at ``scheduler`` (``tcp://HOST:PORT``), and write the
    summary; ``progress`` gets a :class:`BatchProgress` at the start and after every image.

    Raises
    ------
    BatchInterrupted
        Ctrl-C, SIGTERM or SIGHUP; the summary is written first.
    OptionError
        ``workers`` < 1, or both ``workers`` and ``scheduler``.
    InputError
        No Dask scheduler, worker or package (nothing is written then).
    OutputError
        Another batch holds the output folder, or its summary changed since planning.
    """
    if workers is not None and scheduler is not None:
        raise OptionError(("workers", "scheduler"), "the workers of a Dask cluster are "
                          "those started with `dask worker`; give a number of workers for "
                          "local runs only")
    if workers is not None and workers < 1:
        raise OptionError(("workers",), f"expected at least 1, got {workers}")
    if scheduler is not None:
        runner = DaskRunner(scheduler)
    else:
        runner = LocalRunner(max(1, min(workers or default_workers(), len(plan.jobs))))
        if plan.jobs:  # before the batch takes Ctrl-C: starting it ignores SIGINT briefly
            start_fork_server()
    return Coordinator(plan, runner, progress).run()

