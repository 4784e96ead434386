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

from bench_geotiff import WRITE, H, W, bench


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    bench(lambda tmp, src: {
        name: WRITE.format(module=module, function=name, src=src, out=str(tmp / f"{name}.tif"))
        for name, module in (("write_geotiff", "geotiff"), ("write_cog", "cog"))},
        args.repeat, f"{W}x{H} RGB uint8, deflate, overviews (process wall time, imports "
        "included)")


if __name__ == "__main__":
    main()
