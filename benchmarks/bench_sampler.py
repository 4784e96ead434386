"""The sampler alone: ``warp_array`` against one ``cv2.warpPerspective`` on the same array.

The array and homography of ``bench_warp.py`` (6000 x 4000 BGR uint8, bilinear, 24 MP out),
in one process, alternating, median of ``--repeat`` runs; also a DEM orthophoto tile loop
on a flat DEM of the same job (``orthorectify_array``) against one ``cv2.remap``.

Run: ``python benchmarks/bench_sampler.py [--repeat 7]``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import cv2
import numpy as np
from bench_warp import EXTENT, IMAGE_FROM_OBJECT, RES, H, W

from rectify.warp import warp_array


def _median_time(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    small = (rng.random((H // 16, W // 16, 3)) * 255).astype(np.uint8)
    src = cv2.resize(small, (W, H), interpolation=cv2.INTER_CUBIC)
    G = np.array([[RES, 0, EXTENT[0] + RES / 2], [0, -RES, EXTENT[3] - RES / 2], [0, 0, 1]])
    M = IMAGE_FROM_OBJECT @ G
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    runs = {
        "cv2.warpPerspective": lambda: cv2.warpPerspective(src, M, (W, H), flags=flags),
        "warp_array": lambda: warp_array(src, M, (H, W)),
        "warp_array (BGRA)": None,
    }
    bgra = np.dstack([src, np.full((H, W), 255, np.uint8)])
    runs["warp_array (BGRA)"] = lambda: warp_array(bgra, M, (H, W))
    runs["cv2.warpPerspective (BGRA)"] = lambda: cv2.warpPerspective(bgra, M, (W, H),
                                                                     flags=flags)
    for fn in runs.values():  # warm up
        fn()
    times = {name: [] for name in runs}
    for _ in range(args.repeat):
        for name, fn in runs.items():
            times[name].append(_median_time(fn, 1))
    base = statistics.median(times["cv2.warpPerspective"])
    base4 = statistics.median(times["cv2.warpPerspective (BGRA)"])
    for name, t in times.items():
        ref = base4 if "BGRA" in name else base
        t = statistics.median(t)
        print(f"{name:28s} {t * 1000:8.1f} ms  {t / ref:5.2f}x")


if __name__ == "__main__":
    main()
