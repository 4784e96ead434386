"""Benchmark of ``rectify solve``: the fit and its adjustment report for many control points.

Times, for 2,000, 4,000 and 10,000 seeded points (a tilted façade photographed with
0.5 px noise, 2D object points: 8 parameters), what ``rectify solve`` does in the
library: ``ProjectiveMapping.fit`` and :func:`rectify.jobs.solve_report` (residuals,
standardized and leave-one-out residuals of every point); optionally also with 3D object
points (11 parameters), refinement and data snooping. Then the whole command,
``python -m rectify solve POINTS.csv`` (table and ``--json``), on a 10,000-point CSV, as a
child process. Each figure is the median wall time of ``--repeat`` runs.

Run: ``python benchmarks/bench_solve.py [--repeat 3] [--sizes 2000,4000,10000] [--all]``.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

# object (façade metres) → image: a 30 m x 20 m façade, about 100 px per metre
IMAGE_FROM_OBJECT = np.array([[95.0, -8.0, 160.0], [4.0, -70.0, 2700.0], [0.012, -0.018, 1.0]])
CAMERA = np.array([[800.0, 0.0, 1000.0, 0.0], [0.0, -800.0, 750.0, 0.0], [0.0, 0.0, 1.0, 0.0]])


def scene(n: int, dim: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Seeded object points and their noisy image points (σ = 0.5 px)."""
    rng = np.random.default_rng(seed)
    if dim == 2:
        x = rng.uniform([0.0, 0.0], [30.0, 20.0], (n, 2))
        p = np.column_stack([x, np.ones(n)]) @ IMAGE_FROM_OBJECT.T
    else:
        x = rng.uniform([-10.0, -8.0, 20.0], [10.0, 8.0, 40.0], (n, 3))
        p = np.column_stack([x, np.ones(n)]) @ CAMERA.T
    return x, p[:, :2] / p[:, 2:] + rng.normal(0.0, 0.5, (n, 2))


def write_csv(path: Path, x: np.ndarray, f: np.ndarray) -> None:
    cols = ",x,y,z" if x.shape[1] == 3 else ",x,y"
    rows = (",".join(repr(float(v)) for v in (*fi, *xi)) for xi, fi in zip(x, f))
    path.write_text(f"col,row{cols}\n" + "\n".join(rows) + "\n")


def time_library(n: int, dim: int, repeat: int, **fit_args) -> float:
    """Median time of fit + report as ``rectify solve`` runs them."""
    from rectify.jobs import solve_report
    from rectify.points import ControlPoints
    from rectify.projective import ProjectiveMapping

    x, f = scene(n, dim)
    pts = ControlPoints(image=f, object=x)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        mapping = ProjectiveMapping.fit(pts.object, pts.image, names=pts.names, **fit_args)
        solve_report(pts, mapping)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def time_command(args: list[str], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "rectify", "solve", *args], check=True,
                       stdout=subprocess.DEVNULL)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--sizes", default="2000,4000,10000",
                    help="numbers of points, comma-separated")
    ap.add_argument("--all", action="store_true",
                    help="also 3D points, --refine and --robust snooping")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    cases = [("2D (8 parameters)", 2, {})]
    if args.all:
        cases += [("3D (11 parameters)", 3, {}), ("2D, refine", 2, {"refine": True}),
                  ("2D, snooping", 2, {"robust": "snooping"})]
    print(f"fit + solve_report, median of {args.repeat} runs, seconds")
    print(f"{'points':>20}" + "".join(f"{n:>10,}" for n in sizes))
    for label, dim, fit_args in cases:
        row = [time_library(n, dim, args.repeat, **fit_args) for n in sizes]
        print(f"{label:>20}" + "".join(f"{t:10.3f}" for t in row), flush=True)
    n = max(sizes)
    with tempfile.TemporaryDirectory() as tmp:
        csv = Path(tmp) / "points.csv"
        write_csv(csv, *scene(n, 2))
        print(f"\nrectify solve on a {n:,}-point CSV (a child process), median of "
              f"{args.repeat} runs, seconds")
        for label, extra in (("table", []), ("--json", ["--json"])):
            print(f"{label:>20}{time_command([str(csv), *extra], args.repeat):10.3f}",
                  flush=True)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import rectify.cli"], check=True)
        print(f"{'(python start-up)':>20}{time.perf_counter() - t0:10.3f}")


if __name__ == "__main__":
    main()
