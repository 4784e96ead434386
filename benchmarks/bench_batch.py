"""Throughput of ``rectify batch`` with 1 and with 2 worker processes, in the same run.

The job: 12 JPEGs of 3000 x 2000 (6 MP), one control-point set for all, each rectified
onto a 3000 x 2000 grid (bilinear) and written as JPEG (quality 95): decode, warp,
encode. Each batch runs in its own child process, the worker counts alternating,
``--repeat`` times each after one warm-up batch (which also brings the inputs into the
page cache). Reported: the median wall time of each worker count, throughput in images
per second, their ratio (of the medians, of the best runs, and per alternating pair);
the same without the pool's start-up (the time until the first worker began its first
image: the fork server importing numpy and OpenCV), which does not grow with the folder;
and the peak resident memory over all batches of the coordinating process (its
``ru_maxrss``) and of the largest worker process (its
``VmHWM`` in ``/proc``, read after every image: the high-water mark only grows, so the
reading after the last image is the worker's peak). Linux: ``/proc`` and psutil
(installed with dask.distributed).

Run: ``python benchmarks/bench_batch.py [--repeat 3] [--images 12]``.
"""

from __future__ import annotations

import argparse
import compileall
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

W, H = 3000, 2000
# object (façade metres) → image: a 12 m x 8 m façade, about 250 px per metre
IMAGE_FROM_OBJECT = (
    ((240.0, -15.0, 125.0), (6.0, -235.0, 1950.0), (0.004, -0.006, 1.0))
)
EXTENT = (0.0, 0.0, 12.0, 8.0)
RES = 0.004  # 3000 x 2000 output pixels
WORKER_COUNTS = (1, 2)


def make_inputs(folder: Path, n: int) -> Path:
    """``n`` distinct 6 MP JPEGs in ``folder/in`` and the points file; returns the latter."""
    import cv2
    import numpy as np

    rng = np.random.default_rng(0)
    small = (rng.random((H // 8, W // 8, 3)) * 255).astype(np.uint8)
    base = cv2.resize(small, (W, H), interpolation=cv2.INTER_CUBIC)
    (folder / "in").mkdir()
    for i in range(n):
        img = np.roll(base, 37 * i, axis=1)
        cv2.putText(img, f"facade {i:02d}", (300, 1000), cv2.FONT_HERSHEY_SIMPLEX, 8,
                    (255, 255, 255), 20)
        cv2.imwrite(str(folder / "in" / f"facade{i:02d}.jpg"), img,
                    [cv2.IMWRITE_JPEG_QUALITY, 92])
    obj = np.array([[1, 1], [11, 1], [11, 7], [1, 7], [6, 4], [3, 5.5]], dtype=float)
    p = np.column_stack([obj, np.ones(len(obj))]) @ np.array(IMAGE_FROM_OBJECT).T
    im = p[:, :2] / p[:, 2:]
    points = folder / "camera.csv"
    points.write_text("col,row,x,y\n" + "".join(
        f"{c!r},{r!r},{x!r},{y!r}\n" for (c, r), (x, y) in zip(im.tolist(), obj.tolist())))
    return points


def worker_processes(me) -> list:
    """The pool's workers among this process's descendants: spawned ones run
    ``spawn_main``; forked ones are children of the fork server (a child of this one)."""
    kids = me.children(recursive=True)
    servers = {p.pid for p in kids
               if p.ppid() == me.pid and "forkserver" in " ".join(p.cmdline())}
    return [p for p in kids if p.ppid() in servers or "spawn_main" in " ".join(p.cmdline())]


def high_water_mib(pid: int) -> float | None:
    """Peak resident memory (``VmHWM``) of a live process, MiB."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def run_batch_child(src: Path, points: Path, out: Path, workers: int) -> None:
    """Run one batch in this (child) process as ``rectify batch`` does; print the wall
    time and the peak memory of this process and of its largest worker as JSON."""
    from rectify.workers import start_fork_server

    started = time.perf_counter()
    start_fork_server()  # as `rectify batch` does, before it imports the library
    import psutil

    from rectify.batch import BatchSpec, plan_batch, run_batch

    me = psutil.Process()
    peaks: dict[int, float] = {}
    first: list[float] = []  # when the first image finished, less its own job time

    def watch(event) -> None:
        if event.entry is not None and not first:
            first.append(time.perf_counter() - event.entry["seconds"])
        for p in worker_processes(me):
            mib = high_water_mib(p.pid)
            if mib is not None:
                peaks[p.pid] = max(mib, peaks.get(p.pid, 0.0))

    spec = BatchSpec(points=points, extent=EXTENT, resolution=RES)
    t0 = time.perf_counter()
    result = run_batch(plan_batch(src, out, spec), workers=workers, progress=watch)
    wall = time.perf_counter() - t0
    if result.failed:
        raise SystemExit(f"batch failed: {result.failed[0]['error']}")
    print(json.dumps({
        "wall": wall,
        "startup": first[0] - t0,
        "imports": t0 - started,
        "workers": len(peaks),
        "coordinator_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "worker_mib": max(peaks.values()),
    }))


def timed(folder: Path, points: Path, workers: int) -> dict:
    """One library batch in a child process (:func:`run_batch_child`)."""
    out = folder / f"out-{workers}"
    shutil.rmtree(out, ignore_errors=True)
    r = subprocess.run([sys.executable, __file__, "--child", str(folder / "in"), str(points),
                        str(out), str(workers)], check=True, capture_output=True, text=True)
    n_out = len(list(out.glob("*.jpg")))
    shutil.rmtree(out)
    result = json.loads(r.stdout.strip().splitlines()[-1])
    result["outputs"] = n_out
    return result


def rectify_command() -> list[str]:
    """The installed ``rectify`` console script beside this interpreter (else
    ``python -m rectify``), without a shell or version-manager shim in front."""
    script = Path(sys.executable).with_name("rectify")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "rectify"]


def timed_command(folder: Path, points: Path, workers: int) -> dict:
    """One ``rectify batch`` command, timed from its start to its exit."""
    out = folder / f"cmd-{workers}"
    shutil.rmtree(out, ignore_errors=True)
    x0, y0, x1, y1 = EXTENT
    args = [*rectify_command(), "batch", str(folder / "in"), "-o", str(out), "--points",
            str(points), "--extent", f"{x0},{y0},{x1},{y1}", "-r", str(RES), "-j",
            str(workers), "--quiet"]
    t0 = time.perf_counter()
    subprocess.run(args, check=True)
    wall = time.perf_counter() - t0
    n_out = len(list(out.glob("*.jpg")))
    shutil.rmtree(out)
    return {"wall": wall, "outputs": n_out, "workers": workers}


def walls(runs: list[dict]) -> str:
    return ", ".join(f"{r['wall']:.2f}" for r in runs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--images", type=int, default=12)
    ap.add_argument("--make", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.make:
        make_inputs(args.make, args.images)
        return
    if args.child:
        src, points, out, workers = args.child
        run_batch_child(Path(src), Path(points), Path(out), int(workers))
        return
    import rectify as package

    # byte-compile the package as an installed one would be: every worker imports it
    compileall.compile_dir(Path(package.__file__).parent, quiet=1)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        # inputs are made in a child, so that this process stays small
        subprocess.run([sys.executable, __file__, "--make", str(folder), "--images",
                        str(args.images)], check=True)
        points = folder / "camera.csv"
        print(f"job: {args.images} JPEGs {W}x{H} → warp (linear) onto {W}x{H} → JPEG q95; "
              f"{args.repeat} batches per worker count after a warm-up, median wall time")
        print(f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start")
        timed(folder, points, 2)  # warm-up: page cache, byte code
        kinds = {"run": timed, "command": timed_command}
        runs: dict[tuple[str, int], list[dict]] = {
            (k, w): [] for k in kinds for w in WORKER_COUNTS}
        for _ in range(args.repeat):
            for kind, run in kinds.items():
                for w in WORKER_COUNTS:
                    r = run(folder, points, w)
                    if r["outputs"] != args.images or r["workers"] != w:
                        raise SystemExit(f"{r['workers']} workers (of {w}) wrote "
                                         f"{r['outputs']} of {args.images} images")
                    runs[kind, w].append(r)
        median = {key: statistics.median(r["wall"] for r in rs) for key, rs in runs.items()}
        print("batch run (run_batch, from the call to its return: planning, pool start-up, "
              "images, shutdown):")
        for w in WORKER_COUNTS:
            rs = runs["run", w]
            print(f"  {w} worker{'s' if w > 1 else ' '}: median {median['run', w]:6.2f} s "
                  f"(runs {walls(rs)}), "
                  f"{args.images / median['run', w]:5.2f} images/s; peak RSS: coordinator "
                  f"{max(r['coordinator_mib'] for r in rs):.0f} MiB, largest worker "
                  f"{max(r['worker_mib'] for r in rs):.0f} MiB")
        one, two = runs["run", 1], runs["run", 2]
        ratios = [a["wall"] / b["wall"] for a, b in zip(one, two)]
        best = [min(r["wall"] for r in rs) for rs in (one, two)]
        print(f"  throughput 2 workers / 1 worker: {median['run', 1] / median['run', 2]:.2f}x "
              f"(medians), {best[0] / best[1]:.2f}x (best runs, the least disturbed by other "
              f"load), per pair {', '.join(f'{r:.2f}' for r in ratios)}; goal >= 1.7x")
        startup = statistics.median(r["startup"] for r in one + two)
        imports = statistics.median(r["imports"] for r in one + two)
        steady = [statistics.median(r["wall"] - r["startup"] for r in rs) for rs in (one, two)]
        print(f"  before the call: the coordinator's imports, {imports:.2f} s (median), while "
              f"the fork server starts; after it, {startup:.2f} s until the first image "
              f"starts; without those: 1 worker {steady[0]:.2f} s, 2 workers {steady[1]:.2f} s, "
              f"{steady[0] / steady[1]:.2f}x")
        print(f"whole command ({' '.join(Path(a).name for a in rectify_command())} batch … "
              "--quiet, from its start to its exit: interpreter, imports, batch run, exit):")
        for w in WORKER_COUNTS:
            rs = runs["command", w]
            print(f"  {w} worker{'s' if w > 1 else ' '}: median {median['command', w]:6.2f} s "
                  f"(runs {walls(rs)})")
        print(f"  2 workers / 1 worker: {median['command', 1] / median['command', 2]:.2f}x "
              "(medians)")
        print(f"load average {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
