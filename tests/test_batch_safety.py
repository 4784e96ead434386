"""A batch loses nothing: one owner per output folder, no file replaced that it did not
write, inputs that could never be read refused, termination signals unwound.

Every concurrent case runs real processes: the batches, their workers and the writer of
the file that appears are separate processes.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import invoke
from test_batch import (
    CLI,
    RES,
    SUMMARY_NAME,
    add_image,
    by_input,
    files_under,
    slow_folder,
    summary_of,
    wait_for_a_recorded_image,
    wait_for_first_output,
)

from rectify.batch import LOCK_NAME, BatchSpec, plan_batch, run_batch, run_job
from rectify.errors import OptionError, OutputError
from rectify.jobs import WarpOptions

HOLD_LOCK = (  # holds an output folder's lock until its standard input closes
    "import sys; from pathlib import Path; from rectify.batch.coordinator import FolderLock\n"
    "lock = FolderLock(Path(sys.argv[1])); lock.acquire(); print('held', flush=True)\n"
    "sys.stdin.read(); lock.release()\n")


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def temporaries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob(".rectify-tmp.*"))


def holder(folder: Path) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(folder)],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


# --- a file that appears during the run --------------------------------------------------


def test_a_file_that_appears_during_the_run_is_never_replaced(tmp_path):
    """Another process writes a file at a later image's output path while the batch
    runs: that image fails ("exists already") and the file stays as it was."""
    src, out = tmp_path / "in", tmp_path / "out"
    for i in range(8):
        add_image(src, f"p{i}.png", i)
    user_file = tmp_path / "user.png"
    add_image(tmp_path, "user.png", 99, sidecar=None)
    want = digest(user_file)
    plan = plan_batch(src, out, BatchSpec(resolution=float(RES)))

    def progress(event):
        if event.finished == 1:  # a worker process is busy; p7 is not yet handed out
            subprocess.run(["cp", str(user_file), str(out / "p7.png")], check=True)

    result = run_batch(plan, workers=1, progress=progress)
    entries = by_input({"images": [r.to_dict() for r in result.records]})
    assert entries["p7.png"]["status"] == "failed"
    assert "p7.png: exists already" in entries["p7.png"]["error"]
    assert digest(out / "p7.png") == want
    assert [e["status"] for k, e in sorted(entries.items()) if k != "p7.png"] == ["done"] * 7
    assert temporaries(out) == [] and not (out / LOCK_NAME).exists()


def test_a_new_job_without_files_does_not_overwrite(tmp_path):
    """A job none of whose files existed at planning may replace nothing (``all([])``
    once made it an overwriting one). ``owned`` is then vacuously true, so that a resume
    after a kill may adopt what it wrote: only files of the very bytes it makes again."""
    src, out = tmp_path / "in", tmp_path / "out"
    add_image(src, "a.png", 1)
    plan = plan_batch(src, out, BatchSpec(resolution=float(RES)))
    [job] = plan.jobs
    assert job.replaceable == () and job.adopt is False and job.owned is True
    assert job.spec.options_for(job.output).overwrite is False
    out.mkdir()
    (out / "a.png").write_text("appeared after planning")
    record = run_job(job)
    assert record.status == "failed" and "exists already" in record.error
    assert (out / "a.png").read_text() == "appeared after planning"


# --- one owner per output folder ------------------------------------------------------------


def test_a_second_batch_into_a_busy_folder_is_refused_and_touches_nothing(tmp_path):
    pts = slow_folder(tmp_path, 16)
    other = tmp_path / "other"
    for i in range(4):
        add_image(other, f"q{i}.png", i)
    out = tmp_path / "out"
    first = subprocess.Popen([*CLI, "batch", str(tmp_path / "in"), "-o", str(out),
                              "--points", str(pts), "--size", "2000", "--workers", "1",
                              "--resume", "--quiet"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for_first_output(out, first)
    owner = json.loads((out / LOCK_NAME).read_text())
    assert (owner["pid"], owner["host"]) == (first.pid, socket.gethostname())
    second = subprocess.run([*CLI, "batch", str(other), "-o", str(out), "--resolution", RES,
                             "--resume", "--quiet"], capture_output=True, text=True,
                            timeout=120)
    stdout, stderr = first.communicate(timeout=120)
    assert first.returncode == 0, stderr
    assert second.returncode == 1
    assert second.stderr.splitlines() == [
        f"error: {out}: another rectify batch (pid {first.pid} on {socket.gethostname()}, "
        f"started {owner['started']}) is writing to this folder; wait for it to finish or "
        "choose another output folder"]
    doc = summary_of(out)
    assert doc["counts"]["done"] == 16 and len(doc["images"]) == 16
    assert files_under(out) == {f"img{i:02d}.png" for i in range(16)} | {SUMMARY_NAME}


def test_a_stale_lock_is_taken_over(tmp_path):
    """A lock file whose owner is gone (killed outright: nobody holds its lock) does not
    stop the next batch, which removes it when done."""
    src, out = tmp_path / "in", tmp_path / "out"
    add_image(src, "a.png", 1)
    out.mkdir()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    (out / LOCK_NAME).write_text(json.dumps({"pid": int(dead.stdout), "host": "x",
                                             "started": "then"}))
    result = run_batch(plan_batch(src, out, BatchSpec(resolution=float(RES))), workers=1)
    assert result.counts["done"] == 1
    assert not (out / LOCK_NAME).exists()


def test_a_held_lock_refuses_the_run_before_any_image(tmp_path):
    src, out = tmp_path / "in", tmp_path / "out"
    add_image(src, "a.png", 1)
    out.mkdir()
    plan = plan_batch(src, out, BatchSpec(resolution=float(RES)))
    proc = holder(out)
    try:
        with pytest.raises(OutputError, match=r"another rectify batch \(pid \d+ on .*\) is "
                                              r"writing to this folder"):
            run_batch(plan, workers=1)
    finally:
        proc.communicate("")
    assert files_under(out) == set()  # the holder released and removed its lock


def test_a_plan_whose_summary_changed_since_is_refused(tmp_path):
    src, out = tmp_path / "in", tmp_path / "out"
    add_image(src, "a.png", 1)
    plan = plan_batch(src, out, BatchSpec(resolution=float(RES)))
    run_batch(plan_batch(src, out, BatchSpec(resolution=float(RES))), workers=1)
    with pytest.raises(OutputError, match=r"changed since this batch was planned"):
        run_batch(plan, workers=1)


def test_a_dask_batch_into_a_busy_folder_is_refused(tmp_path):
    from distributed import LocalCluster

    src, out = tmp_path / "in", tmp_path / "out"
    add_image(src, "a.png", 1)
    out.mkdir()
    proc = holder(out)
    try:
        with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                          host="127.0.0.1", dashboard_address=None) as cluster:
            r = subprocess.run([*CLI, "batch", str(src), "-o", str(out), "--resolution", RES,
                                "--scheduler", cluster.scheduler_address],
                               capture_output=True, text=True, timeout=120)
    finally:
        proc.communicate("")
    assert r.returncode == 1
    assert "another rectify batch (pid" in r.stderr and len(r.stderr.splitlines()) == 1
    assert files_under(out) == set()


# --- inputs that a read could never finish ------------------------------------------------------


def test_fifos_and_devices_named_as_images_fail_alone_and_at_once(tmp_path):
    src, out = tmp_path / "in", tmp_path / "out"
    add_image(src, "good.png", 1)
    fifo = add_image(src, "pipe.jpg", 2)
    fifo.unlink()
    os.mkfifo(fifo)
    zero = add_image(src, "zero.jpg", 3)
    zero.unlink()
    zero.symlink_to("/dev/zero")
    t0 = time.monotonic()
    r = subprocess.run([*CLI, "batch", str(src), "-o", str(out), "--resolution", RES,
                        "--quiet"], capture_output=True, text=True, timeout=120)
    assert time.monotonic() - t0 < 60
    assert r.returncode == 1
    entries = by_input(summary_of(out))
    assert entries["good.png"]["status"] == "done"
    assert entries["pipe.jpg"]["status"] == "failed"
    assert entries["pipe.jpg"]["error"].endswith(
        "pipe.jpg: is a FIFO, expected a regular image file")
    assert entries["zero.jpg"]["error"].endswith("zero.jpg: is a device, expected a regular "
                                                 "image file")


def test_a_sidecar_that_never_ends_fails_its_image_alone(tmp_path):
    src, out = tmp_path / "in", tmp_path / "out"
    add_image(src, "good.png", 1)
    add_image(src, "zero.png", 2).with_suffix(".csv").unlink()
    (src / "zero.csv").symlink_to("/dev/zero")
    r = subprocess.run([*CLI, "batch", str(src), "-o", str(out), "--resolution", RES,
                        "--quiet"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1
    entries = by_input(summary_of(out))
    assert entries["good.png"]["status"] == "done"
    assert entries["zero.png"]["status"] == "failed"


# --- options refused before anything is made -------------------------------------------------


@pytest.mark.parametrize("args, name", [
    (["--format", "jpg"], "jpg"),
    ([], "a.jpg"),  # the input's own format
])
def test_a_transparent_background_without_alpha_is_refused_up_front(tmp_path, runner, args,
                                                                    name):
    src, out = tmp_path / "in", tmp_path / "out"
    add_image(src, "a.jpg", 1)
    r = invoke(runner, "batch", src, "-o", out, "--resolution", RES, "--background",
               "transparent", *args)
    assert r.exit_code == 2
    assert "a transparent background needs a format with alpha" in r.stderr
    assert name in r.stderr
    assert not out.exists()


def test_batch_spec_refuses_a_transparent_jpeg():
    with pytest.raises(OptionError, match=r"format, background: a transparent background "
                                          r"needs a format with alpha: \.jpg has none"):
        BatchSpec(format="jpg", options=WarpOptions(background="transparent"))


# --- termination signals ----------------------------------------------------------------------


@pytest.mark.parametrize("signum, code, name", [(signal.SIGTERM, 143, "SIGTERM"),
                                                (signal.SIGHUP, 129, "SIGHUP")])
def test_a_terminated_batch_writes_its_summary_and_leaves_no_temporary_file(tmp_path, signum,
                                                                            code, name):
    pts = slow_folder(tmp_path, 16)
    out = tmp_path / "out"
    proc = subprocess.Popen([*CLI, "batch", str(tmp_path / "in"), "-o", str(out), "--points",
                             str(pts), "--size", "2000", "--workers", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    progress = wait_for_a_recorded_image(proc)
    proc.send_signal(signum)  # to the coordinator alone, as `kill PID` sends it
    _, stderr = proc.communicate(timeout=60)
    stderr = progress + stderr
    assert proc.returncode == code, stderr
    assert "Traceback" not in stderr
    assert stderr.splitlines()[-1].startswith(f"error: terminated ({name}): ")
    doc = summary_of(out)
    assert doc["interrupted"] is True and doc["complete"] is False
    statuses = {e["status"] for e in doc["images"]}
    assert statuses <= {"done", "pending", "interrupted"} and "done" in statuses
    assert temporaries(out) == [] and not (out / LOCK_NAME).exists()
    done = {e["input"] for e in doc["images"] if e["status"] == "done"}
    assert {n for n in files_under(out) if n.startswith("img")} <= done | {
        e["input"] for e in doc["images"] if e.get("owned")}


# --- a job retried after its worker died ------------------------------------------------------


def test_a_retried_job_keeps_what_its_dead_worker_wrote_and_nothing_else(tmp_path):
    """The retry of a job whose worker died after renaming its output into place finds
    that output: the same bytes as its own are kept (done); other bytes are refused."""
    import dataclasses

    src, out = tmp_path / "in", tmp_path / "out"
    add_image(src, "a.png", 1)
    add_image(src, "b.png", 2)
    spec = BatchSpec(resolution=float(RES), options=WarpOptions(world_file=True))
    plan = plan_batch(src, out, spec)
    out.mkdir()
    first = run_job(plan.jobs[0]).to_dict()  # as the worker that died had done
    assert first["status"] == "done" and first["files"] == ["a.png", "a.pgw"]
    (out / "a.pgw").unlink()  # it died between the two renames
    written = digest(out / "a.png")
    again = run_job(dataclasses.replace(plan.jobs[0], adopt=True)).to_dict()
    assert again["status"] == "done" and again["files"] == ["a.png", "a.pgw"]
    assert digest(out / "a.png") == written and (out / "a.pgw").is_file()

    (out / "b.png").write_bytes((out / "a.png").read_bytes())  # not b's own
    foreign = run_job(dataclasses.replace(plan.jobs[1], adopt=True)).to_dict()
    assert foreign["status"] == "failed"
    assert foreign["error"] == f"{out / 'b.png'}: exists already (use --overwrite to replace it)"
    assert digest(out / "b.png") == written
    assert sorted(p.name for p in out.iterdir()) == ["a.pgw", "a.png", "b.png"]


def test_a_retry_with_overwrite_replaces_without_comparing(tmp_path):
    import dataclasses

    src, out = tmp_path / "in", tmp_path / "out"
    add_image(src, "a.png", 1)
    spec = BatchSpec(resolution=float(RES), options=WarpOptions(overwrite=True))
    plan = plan_batch(src, out, spec)
    out.mkdir()
    (out / "a.png").write_text("an old output the user asked to replace")
    entry = run_job(dataclasses.replace(plan.jobs[0], adopt=True)).to_dict()
    assert entry["status"] == "done", entry["error"]
    assert (out / "a.png").stat().st_size > 1000
    assert sorted(p.name for p in out.iterdir()) == ["a.png"]


def test_a_refused_rerun_keeps_the_finished_outputs_world_file(tmp_path, runner):
    """Changed options refused because the output exists: nothing of that output is
    touched, its world file included, and a resume with the first options skips it."""
    src, out = tmp_path / "in", tmp_path / "out"
    add_image(src, "a.png", 1)
    first = ["batch", src, "-o", out, "--resolution", RES, "--world-file", "--workers", "1",
             "-q"]
    assert invoke(runner, *first).exit_code == 0
    before = {n: digest(out / n) for n in ("a.png", "a.pgw")}
    r = invoke(runner, "batch", src, "-o", out, "--resolution", "0.03", "--world-file",
               "--workers", "1", "-q", "--resume")
    assert r.exit_code == 1
    entry = by_input(summary_of(out))["a.png"]
    assert entry["status"] == "failed" and "a.png: exists already" in entry["error"]
    assert entry["files"] == ["a.png", "a.pgw"]
    assert {n: digest(out / n) for n in ("a.png", "a.pgw")} == before
    r = invoke(runner, *first, "--resume")
    assert r.exit_code == 0 and by_input(summary_of(out))["a.png"]["status"] == "skipped"


def test_a_resume_never_takes_a_file_put_at_a_pending_path_for_its_own(tmp_path):
    """After a run killed outright, a pending image's path holds a file somebody put
    there since: the resume fails that image and keeps the file; the outputs the killed
    run wrote (the same bytes as a rerun's) are kept and recorded as done."""
    import psutil
    from test_batch import crashed_batch

    cmd, _, helpers = crashed_batch(tmp_path, set())
    out = tmp_path / "out"
    psutil.wait_procs(helpers, timeout=10)  # the workers stop once the coordinator is gone
    pending = [e["input"] for e in summary_of(out)["images"]
               if e["status"] == "pending" and not (out / e["input"]).exists()]
    written = sorted(n for n in files_under(out) if n.startswith("img"))
    assert pending and written
    mine = out / pending[-1]
    add_image(tmp_path, "mine.png", 42, sidecar=None).rename(mine)
    want = digest(mine)
    r = subprocess.run([*cmd, "--resume", "--quiet"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 1, r.stderr
    entries = by_input(summary_of(out))
    assert entries[pending[-1]]["status"] == "failed"
    assert "exists already" in entries[pending[-1]]["error"]
    assert digest(mine) == want
    assert all(entries[n]["status"] in ("done", "skipped") for n in written)
    assert temporaries(out) == [] and not any(p.name.startswith(".rectify-scratch.")
                                              for p in out.iterdir())


def test_scratch_folders_of_killed_jobs_are_removed_and_live_ones_kept(tmp_path):
    src, out = tmp_path / "in", tmp_path / "out"
    add_image(src, "a.png", 1)
    out.mkdir()
    dead = out / ".rectify-scratch.deadbeef"
    dead.mkdir()
    (dead / "lock").write_text("")
    (dead / "a.png").write_text("half of a killed job's output")
    live = out / ".rectify-scratch.livelive"
    live.mkdir()
    (live / "lock").write_text("")
    hold = subprocess.Popen([sys.executable, "-c", (
        "import fcntl, os, sys\nfd = os.open(sys.argv[1], os.O_RDONLY)\n"
        "fcntl.flock(fd, fcntl.LOCK_EX)\nprint('held', flush=True)\nsys.stdin.read()\n"),
        str(live / "lock")], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert hold.stdout.readline().strip() == "held"
        run_batch(plan_batch(src, out, BatchSpec(resolution=float(RES))), workers=1)
        assert not dead.exists() and live.is_dir()
    finally:
        hold.communicate("")
