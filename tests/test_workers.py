"""The fork server of local batch workers: started before the library is imported."""

from __future__ import annotations

import json
import multiprocessing
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest

# Run in a fresh interpreter: a process has one fork server, started once.
FIND_SERVERS = r"""
import time
import psutil

def fork_servers():
    # the children running the fork server, once they have exec'd (within 10 s)
    deadline = time.monotonic() + 10
    while True:
        found = [p for p in psutil.Process().children()
                 if "multiprocessing.forkserver" in " ".join(p.cmdline())]
        if found or time.monotonic() > deadline:
            return found
        time.sleep(0.01)
"""

SCRIPT = FIND_SERVERS + r"""
import concurrent.futures as cf, json, os, sys
from rectify.batch.workers import pool_context, start_fork_server

started = start_fork_server()
light = not any(m in sys.modules for m in ("numpy", "cv2", "rectify.batch.runners"))
servers = fork_servers()
with cf.ProcessPoolExecutor(1, mp_context=pool_context()) as pool:
    parent = pool.submit(os.getppid).result()
    # imported by the fork server before the fork, not by this job
    preloaded = pool.submit(eval, "[m in __import__('sys').modules "
                                  "for m in ('numpy', 'cv2', 'rectify.batch.runners')]").result()
print(json.dumps({"started": started, "light": light, "parent": parent,
                  "servers": [[p.pid, " ".join(p.cmdline())] for p in servers],
                  "preloaded": preloaded}))
"""


needs_fork_server = pytest.mark.skipif(
    "forkserver" not in multiprocessing.get_all_start_methods(),
    reason="the platform has no fork server; workers are spawned")


def python(*args: str, **kwargs) -> subprocess.CompletedProcess:
    """Run this interpreter with ``args``; it must succeed."""
    r = subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=120,
                       **kwargs)
    assert r.returncode == 0, r.stderr
    return r


@needs_fork_server
def test_fork_server_starts_before_the_library_and_preloads_it():
    r = python("-c", SCRIPT)
    out = json.loads(r.stdout)
    assert out["started"] is True
    assert out["light"], "start_fork_server imported numpy, OpenCV or rectify.batch.runners"
    [(pid, cmdline)] = out["servers"]  # started at once, before any worker was asked for
    assert "rectify.batch.runners" in cmdline
    assert out["parent"] == pid  # the worker is forked by that server
    assert out["preloaded"] == [True, True, True]


@needs_fork_server
def test_start_fork_server_again_keeps_the_running_one():
    script = FIND_SERVERS + ("from rectify.batch.workers import start_fork_server\n"
                             "start_fork_server(); [a] = fork_servers()\n"
                             "start_fork_server(); [b] = fork_servers()\n"
                             "print(a.pid == b.pid)")
    r = python("-c", script)
    assert r.stdout.strip() == "True"


@needs_fork_server
def test_unguarded_start_in_a_script_is_harmless_to_its_workers(tmp_path):
    """Workers re-import the caller's main script; a start_fork_server() there, outside
    ``if __name__ == "__main__":``, must not try to start processes in them."""
    script = tmp_path / "job.py"
    script.write_text(
        "import concurrent.futures as cf, os\n"
        "from rectify.batch.workers import pool_context, start_fork_server\n"
        "start_fork_server()\n"
        "if __name__ == '__main__':\n"
        "    with cf.ProcessPoolExecutor(2, mp_context=pool_context()) as pool:\n"
        "        print(len({pool.submit(os.getppid).result() for _ in range(4)}))\n")
    r = python(str(script))
    assert r.stdout.strip() == "1"  # every worker forked by the one fork server


def test_a_batch_without_jobs_starts_no_process(tmp_path):
    """Every image failed at planning (sidecar mode, no sidecar): no pool is started."""
    (tmp_path / "in").mkdir()
    cv2.imwrite(str(tmp_path / "in" / "a.png"), np.zeros((8, 8), np.uint8))
    script = (
        "import psutil\n"
        "from rectify.batch import BatchSpec, plan_batch, run_batch\n"
        "if __name__ == '__main__':\n"
        f"    plan = plan_batch({str(tmp_path / 'in')!r}, {str(tmp_path / 'out')!r}, "
        "BatchSpec())\n"
        "    result = run_batch(plan, workers=2)\n"
        "    print(len(plan.jobs), result.counts['failed'], len(psutil.Process().children()))\n")
    r = python("-c", script)
    assert r.stdout.split() == ["0", "1", "0"]


@needs_fork_server
def test_ctrl_c_while_the_fork_server_imports_reaches_only_the_coordinator():
    """A Ctrl-C goes to the whole process group. One that comes while the fork server
    is still importing must neither kill it nor print its traceback."""
    script = FIND_SERVERS + r"""
import concurrent.futures as cf, os, signal, time
from rectify.batch.workers import pool_context, start_fork_server

caught = []
signal.signal(signal.SIGINT, lambda *_: caught.append(time.monotonic()))
start_fork_server()
[server] = fork_servers()  # it has exec'd: its interpreter starts or imports now
os.killpg(0, signal.SIGINT)
with cf.ProcessPoolExecutor(1, mp_context=pool_context()) as pool:
    assert pool.submit(os.getppid).result() == server.pid
print("caught", len(caught))
"""
    r = python("-c", script, start_new_session=True)
    assert r.stdout.split() == ["caught", "1"]  # the caller's own handler still ran
    assert "Traceback" not in r.stderr and "KeyboardInterrupt" not in r.stderr, r.stderr


@needs_fork_server
def test_a_temporary_folder_too_long_for_a_socket_still_runs_workers(tmp_path):
    long_tmp = tmp_path / ("t" * max(1, 150 - len(str(tmp_path))))
    long_tmp.mkdir()
    assert len(str(long_tmp)) >= 150  # far past a socket address's 107 bytes
    script = (
        "import concurrent.futures as cf, os\n"
        "from rectify.batch.workers import pool_context\n"
        "with cf.ProcessPoolExecutor(1, mp_context=pool_context()) as pool:\n"
        "    print(pool.submit(os.getppid).result() != os.getpid())\n"
    )
    r = python("-c", script, env={**os.environ, "TMPDIR": str(long_tmp)})
    assert r.stdout.strip() == "True"  # forked from the fork server, not this process
