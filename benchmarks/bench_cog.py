"""Side-by-side benchmark of the cloud-optimised GeoTIFF writer against our GeoTIFF writer.

The job: a 24 MP RGB uint8 array (6000 x 4000) in EPSG:25832, deflate, with overviews,
written by ``rectify.image.cog.write_cog`` (GDAL's COG driver: 512-px tiles, AVERAGE
overviews) and by ``rectify.image.geotiff.write_geotiff`` (tifffile: 256-px tiles). Each
variant runs as its own process, alternating, ``--repeat`` times; the median of the
back-to-back pairs' time ratios and the peak resident memory are compared.

Run: ``python benchmarks/bench_cog.py [--repeat 3]`` (rasterio: the geo or test extra).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

from bench_geotiff import MAKE, H, W, run

WRITE = """
import numpy as np
from rectify.georef import GeoTransform, parse_crs
from rectify.image.{module} import {function}
pixels = np.load({src!r})
{function}({out!r}, pixels, GeoTransform.from_grid(500000.0, 5400000.0, 0.5),
           parse_crs("EPSG:25832"), overwrite=True)
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        src = str(Path(tmp) / "pixels.npy")
        run(MAKE.format(out=src))
        jobs = {name: WRITE.format(module=module, function=name, src=src,
                                   out=str(Path(tmp) / f"{name}.tif"))
                for name, module in (("write_geotiff", "geotiff"), ("write_cog", "cog"))}
        times = {name: [] for name in jobs}
        memory = {name: [] for name in jobs}
        for _ in range(args.repeat):
            for name, code in jobs.items():
                dt, rss = run(code)
                times[name].append(dt)
                memory[name].append(rss)
        (a, ta), (b, tb) = times.items()
        print(f"job: {W}x{H} RGB uint8, deflate, overviews; {args.repeat} runs each "
              "(process wall time, imports included)")
        for name in jobs:
            print(f"{name:>24}: {statistics.median(times[name]):7.3f} s  "
                  f"{max(memory[name]):7.1f} MiB")
        paired = statistics.median(y / x for x, y in zip(ta, tb))
        print(f"{'ratio':>24}: {paired:7.3f} x time (median of back-to-back pairs), "
              f"{max(memory[b]) / max(memory[a]):.3f} x memory")


if __name__ == "__main__":
    main()
