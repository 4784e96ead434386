"""Side-by-side benchmark of our GeoTIFF writer against rasterio (GDAL) on the same job.

The job: a 24 MP RGB uint8 array (6000 x 4000) written as a tiled (256 px), deflate-
compressed GeoTIFF in EPSG:25832 with internal overviews (2, 4, … until one tile), by
``rectify.image.geotiff.write_geotiff`` and by rasterio (``write`` then
``build_overviews``, average resampling). Each variant runs as its own process,
alternating, ``--repeat`` times; the median of the back-to-back pairs' time ratios and the
peak resident memory are compared, which is what a shared, noisy machine can measure.

Run: ``python benchmarks/bench_geotiff.py [--repeat 5]`` (rasterio: the test extra).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

W, H = 6000, 4000
MAKE = f"""
import numpy as np, cv2
rng = np.random.default_rng(0)
small = (rng.random(({H} // 16, {W} // 16, 3)) * 255).astype(np.uint8)
np.save({{out!r}}, cv2.resize(small, ({W}, {H}), interpolation=cv2.INTER_CUBIC))
"""
#: One of our writers (``module``, ``function``) on the job, with its defaults.
WRITE = """
import numpy as np
from rectify.georef import GeoTransform, parse_crs
from rectify.image.{module} import {function}
pixels = np.load({src!r})
{function}({out!r}, pixels, GeoTransform.from_grid(500000.0, 5400000.0, 0.5),
           parse_crs("EPSG:25832"), overwrite=True)
"""
RASTERIO = """
import numpy as np, rasterio
from rasterio.enums import Resampling
from rasterio.transform import from_origin
pixels = np.load({src!r})[..., ::-1]  # BGR to RGB, as ours does
levels, n = [], 2
while max(pixels.shape[:2]) / n >= 256:
    levels.append(n)
    n *= 2
with rasterio.open({out!r}, "w", driver="GTiff", width={W}, height={H}, count=3,
                   dtype="uint8", crs="EPSG:25832", transform=from_origin(500000, 5400000, 0.5,
                   0.5), tiled=True, blockxsize=256, blockysize=256, compress="deflate",
                   num_threads="ALL_CPUS") as dst:
    dst.write(np.moveaxis(pixels, -1, 0))
    dst.build_overviews(levels, Resampling.average)
"""


def run(code: str) -> tuple[float, float]:
    """Wall time (s) and peak RSS (MiB) of one child process."""
    t0 = time.perf_counter()
    child = subprocess.Popen([sys.executable, "-c", code])
    _, status, usage = os.wait4(child.pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit("a child failed")
    return time.perf_counter() - t0, usage.ru_maxrss / 1024.0


def compare(jobs: dict[str, str], repeat: int, title: str) -> None:
    """Run each job's code in its own process, alternating, ``repeat`` times; print the
    median times, peak memory, and the second job's median ratio of back-to-back pairs."""
    times = {name: [] for name in jobs}
    memory = {name: [] for name in jobs}
    for _ in range(repeat):
        for name, code in jobs.items():
            dt, rss = run(code)
            times[name].append(dt)
            memory[name].append(rss)
    (a, ta), (b, tb) = times.items()
    print(f"job: {title}; {repeat} runs each")
    for name in jobs:
        print(f"{name:>24}: {statistics.median(times[name]):7.3f} s  "
              f"{max(memory[name]):7.1f} MiB")
    paired = [y / x for x, y in zip(ta, tb)]
    print(f"{'ratio':>24}: {statistics.median(paired):7.3f} x time (median of back-to-back "
          f"pairs; fastest runs {min(tb) / min(ta):.3f} x), "
          f"{max(memory[b]) / max(memory[a]):.3f} x memory")


def bench(jobs, repeat: int, title: str) -> None:
    """Make the job's pixels in a temporary folder, then :func:`compare` the codes that
    ``jobs(folder, pixels_path)`` gives."""
    with tempfile.TemporaryDirectory() as tmp:
        src = str(Path(tmp) / "pixels.npy")
        run(MAKE.format(out=src))
        compare(jobs(Path(tmp), src), repeat, title)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    bench(lambda tmp, src: {
        "rasterio (GDAL)": RASTERIO.format(src=src, out=str(tmp / "gdal.tif"), W=W, H=H),
        "rectify write_geotiff": WRITE.format(module="geotiff", function="write_geotiff",
                                              src=src, out=str(tmp / "ours.tif"))},
        args.repeat, f"{W}x{H} RGB uint8 → GeoTIFF, deflate, 256-px tiles, overviews")


if __name__ == "__main__":
    main()
