"""Throughput of ``rectify batch`` with 1 and with 2 worker processes, in the same run.

The job: 12 JPEGs of 3000 x 2000 (6 MP), one control-point set for all, each rectified
onto a 3000 x 2000 grid (bilinear) and written as JPEG (quality 95): decode, warp,
encode. Three ways of running it, each in its own child process, 1 and 2 workers
alternating, ``--repeat`` times each after one warm-up batch (which also brings the
inputs into the page cache):

- ``bare``: the reference. Plain OpenCV (``imread``, ``warpPerspective``, ``imwrite``)
  in 1 or 2 processes forked after the imports, each taking every n-th image: the
  parallel speed-up this machine gives the job with no start-up, no scheduling and no
  bookkeeping at all.
- ``run``: :func:`rectify.batch.run_batch` as ``rectify batch`` calls it (the fork server
  started before the imports), timed from the call to its return: planning, the rest of
  the pool's start-up, every image, the summary and the shutdown.
- ``command``: the whole ``rectify batch … --quiet`` command, from its start to its exit
  (the interpreter, its imports, the run and the exit); the interpreter's start and the
  imports take the same time whatever the worker count.

Reported for each: the median wall time of each worker count, throughput in images per
second, and the ratio 2 workers / 1 worker (of the medians, of the best runs, and per
alternating pair). For ``run`` also: the time from the call until the first image
started (what remained of the pool's start-up), the ratio without it, and the peak
resident memory over all batches of the coordinating process (its ``ru_maxrss``) and of
the largest worker (its ``VmHWM`` in ``/proc``, read after every image: the high-water mark
only grows, so the reading after the last image is the worker's peak). Linux: ``fork``,
``/proc`` and psutil (installed with dask.distributed).

Run: ``python benchmarks/bench_batch.py [--repeat 5] [--images 12]``.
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


def bare_child(src: Path, out: Path, workers: int) -> None:
    """The job in plain OpenCV: ``workers`` processes forked after the imports, each
    rectifying every ``workers``-th image; print the wall time as JSON."""
    import cv2
    import numpy as np

    cv2.setNumThreads(1)  # before the fork; no OpenCV operation has run in this process
    files = sorted(src.glob("*.jpg"))
    x0, y0, x1, y1 = EXTENT
    # output pixel centre (i, j) → object (x0 + (i + ½) res, y1 − (j + ½) res) → image
    grid = np.array([[RES, 0.0, x0 + RES / 2], [0.0, -RES, y1 - RES / 2], [0.0, 0.0, 1.0]])
    pixel_to_source = np.array(IMAGE_FROM_OBJECT) @ grid
    size = (round((x1 - x0) / RES), round((y1 - y0) / RES))
    out.mkdir()
    t0 = time.perf_counter()
    children = []
    for k in range(workers):
        pid = os.fork()
        if pid == 0:
            for f in files[k::workers]:
                image = cv2.imread(str(f), cv2.IMREAD_COLOR)
                warped = cv2.warpPerspective(image, pixel_to_source, size,
                                             flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
                cv2.imwrite(str(out / f.name), warped, [cv2.IMWRITE_JPEG_QUALITY, 95])
            os._exit(0)
        children.append(pid)
    failed = [pid for pid in children if os.waitpid(pid, 0)[1] != 0]
    if failed:
        raise SystemExit(f"{len(failed)} bare processes failed")
    print(json.dumps({"wall": time.perf_counter() - t0, "workers": workers}))


def run_batch_child(src: Path, points: Path, out: Path, workers: int) -> None:
    """Run one batch in this (child) process as ``rectify batch`` does; print the wall
    time and the peak memory of this process and of its largest worker as JSON."""
    started = time.perf_counter()
    from rectify.batch.workers import start_fork_server

    start_fork_server()  # as `rectify batch` does, before it imports the library
    from rectify.batch import BatchSpec, plan_batch, run_batch

    imported = time.perf_counter()
    import psutil

    me = psutil.Process()
    peaks: dict[int, float] = {}
    first: list[float] = []  # when the first image finished, less its own job time

    def watch(event) -> None:
        if event.record is not None and not first:
            first.append(time.perf_counter() - event.record.seconds)
        for p in worker_processes(me):
            mib = high_water_mib(p.pid)
            if mib is not None:
                peaks[p.pid] = max(mib, peaks.get(p.pid, 0.0))

    spec = BatchSpec(points=points, extent=EXTENT, resolution=RES)
    t0 = time.perf_counter()
    result = run_batch(plan_batch(src, out, spec), workers=workers, progress=watch)
    wall = time.perf_counter() - t0
    if result.failed:
        raise SystemExit(f"batch failed: {result.failed[0].error}")
    print(json.dumps({
        "wall": wall,
        "startup": first[0] - t0,
        "imports": imported - started,
        "workers": len(peaks),
        "coordinator_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "worker_mib": max(peaks.values()),
    }))


def timed_child(mode: str, folder: Path, points: Path, workers: int) -> dict:
    """One batch in a child process: ``mode`` is ``--child`` (:func:`run_batch_child`) or
    ``--bare`` (:func:`bare_child`)."""
    out = folder / f"{mode.strip('-')}-{workers}"
    shutil.rmtree(out, ignore_errors=True)
    args = [str(folder / "in"), str(out), str(workers)]
    if mode == "--child":
        args.insert(1, str(points))
    r = subprocess.run([sys.executable, __file__, mode, *args], check=True,
                       capture_output=True, text=True)
    n_out = len(list(out.glob("*.jpg")))
    shutil.rmtree(out)
    result = json.loads(r.stdout.strip().splitlines()[-1])
    result["outputs"] = n_out
    return result


def timed(folder: Path, points: Path, workers: int) -> dict:
    return timed_child("--child", folder, points, workers)


def timed_bare(folder: Path, points: Path, workers: int) -> dict:
    return timed_child("--bare", folder, points, workers)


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


def ratios(one: list[dict], two: list[dict]) -> str:
    """2 workers / 1 worker: of the medians, of the best runs, per alternating pair."""
    med = statistics.median(r["wall"] for r in one) / statistics.median(r["wall"] for r in two)
    best = min(r["wall"] for r in one) / min(r["wall"] for r in two)
    pairs = ", ".join(f"{a['wall'] / b['wall']:.2f}" for a, b in zip(one, two))
    return (f"{med:.2f}x (medians), {best:.2f}x (best runs, the least disturbed by other "
            f"load), per pair {pairs}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--images", type=int, default=12)
    ap.add_argument("--make", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    ap.add_argument("--bare", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.make:
        make_inputs(args.make, args.images)
        return
    if args.child:
        src, points, out, workers = args.child
        run_batch_child(Path(src), Path(points), Path(out), int(workers))
        return
    if args.bare:
        src, out, workers = args.bare
        bare_child(Path(src), Path(out), int(workers))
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
              f"{args.repeat} batches per worker count and way after a warm-up")
        print(f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start")
        timed(folder, points, 2)  # warm-up: page cache, byte code
        kinds = {"bare": timed_bare, "run": timed, "command": timed_command}
        runs: dict[tuple[str, int], list[dict]] = {
            (k, w): [] for k in kinds for w in WORKER_COUNTS}
        for _ in range(args.repeat):
            for kind, run in kinds.items():
                for w in WORKER_COUNTS:
                    r = run(folder, points, w)
                    if r["outputs"] != args.images or r["workers"] != w:
                        raise SystemExit(f"{kind}: {r['workers']} workers (of {w}) wrote "
                                         f"{r['outputs']} of {args.images} images")
                    runs[kind, w].append(r)
        median = {key: statistics.median(r["wall"] for r in rs) for key, rs in runs.items()}
        titles = {
            "bare": "bare OpenCV (imread, warpPerspective, imwrite in processes forked after "
                    "the imports; no start-up):",
            "run": "batch run (run_batch, from the call to its return: planning, pool "
                   "start-up, images, summary, shutdown):",
            "command": f"whole command ({' '.join(Path(a).name for a in rectify_command())} "
                       "batch … --quiet, from its start to its exit):",
        }
        for kind in kinds:
            print(titles[kind])
            for w in WORKER_COUNTS:
                rs = runs[kind, w]
                memory = ""
                if kind == "run":
                    memory = (f"; peak RSS: coordinator "
                              f"{max(r['coordinator_mib'] for r in rs):.0f} MiB, largest "
                              f"worker {max(r['worker_mib'] for r in rs):.0f} MiB")
                print(f"  {w} worker{'s' if w > 1 else ' '}: median {median[kind, w]:5.2f} s "
                      f"(runs {walls(rs)}), {args.images / median[kind, w]:5.2f} images/s"
                      f"{memory}")
            goal = "; goal >= 1.7x" if kind == "run" else ""
            print(f"  2 workers / 1 worker: {ratios(runs[kind, 1], runs[kind, 2])}{goal}")
            if kind == "run":
                one, two = runs["run", 1], runs["run", 2]
                startup = statistics.median(r["startup"] for r in one + two)
                imports = statistics.median(r["imports"] for r in one + two)
                steady = [statistics.median(r["wall"] - r["startup"] for r in rs)
                          for rs in (one, two)]
                print(f"  before the call, the coordinator's import of rectify took "
                      f"{imports:.2f} s while the fork server started; after it, "
                      f"{startup:.2f} s until the first image started (medians); without "
                      f"those: {steady[0] / steady[1]:.2f}x")
                print("  run / bare: " + ", ".join(
                    f"{w} worker{'s' if w > 1 else ''} {median['run', w] / median['bare', w]:.2f}x"
                    for w in WORKER_COUNTS))
        print(f"load average {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
