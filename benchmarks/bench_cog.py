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
import tempfile
from pathlib import Path

from bench_geotiff import MAKE, H, W, compare, run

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
        compare(jobs, args.repeat, f"{W}x{H} RGB uint8, deflate, overviews (process wall "
                "time, imports included)")


if __name__ == "__main__":
    main()
