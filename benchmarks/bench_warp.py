"""Side-by-side benchmark of ``rectify warp`` against bare OpenCV on the same job.

The job: read a 24 MP JPEG (6000 x 4000), one ``warpPerspective`` (bilinear) onto a
24 MP grid, write a JPEG (quality 95). Each variant runs as its own process, alternating,
``--repeat`` times; the median of the back-to-back pairs' time ratios (and that of the
fastest runs) and the peak resident memory (``ru_maxrss`` of the child) are compared,
which is what a shared, noisy machine can measure.
Also compared: the same warp with ``--camera`` (a lens with k1 = −0.1, k2, tangential
terms: one remap per tile through the lens) against the warp without it; the start-up of
``rectify --help`` against ``python -c "import cv2, numpy, typer"``; and optionally
scikit-image's ``warp``.

Run: ``python benchmarks/bench_warp.py [--repeat 5] [--skimage]``.
"""

from __future__ import annotations

import argparse
import compileall
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

W, H = 6000, 4000
# object (façade metres) → image: a 12 m x 8 m façade, about 500 px per metre
IMAGE_FROM_OBJECT = np.array([[480.0, -30.0, 250.0], [12.0, -470.0, 3900.0],
                              [0.004, -0.006, 1.0]])
EXTENT = (0.0, 0.0, 12.0, 8.0)
RES = 0.002  # 6000 x 4000 output pixels


def make_inputs(folder: Path) -> None:
    rng = np.random.default_rng(0)
    small = (rng.random((H // 16, W // 16, 3)) * 255).astype(np.uint8)
    img = cv2.resize(small, (W, H), interpolation=cv2.INTER_CUBIC)
    cv2.putText(img, "rectify benchmark", (400, 2000), cv2.FONT_HERSHEY_SIMPLEX, 12,
                (255, 255, 255), 30)
    src = folder / "src.jpg"
    cv2.imwrite(str(src), img, [cv2.IMWRITE_JPEG_QUALITY, 92])
    obj = np.array([[1, 1], [11, 1], [11, 7], [1, 7], [6, 4], [3, 5.5]], dtype=float)
    p = np.column_stack([obj, np.ones(len(obj))]) @ IMAGE_FROM_OBJECT.T
    im = p[:, :2] / p[:, 2:]
    fs = cv2.FileStorage(str(folder / "camera.yml"), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", W)
    fs.write("image_height", H)
    fs.write("camera_matrix", np.array([[5200.0, 0, 3010.3], [0, 5190.0, 1994.1], [0, 0, 1]]))
    fs.write("distortion_coefficients", np.array([[-0.1], [0.02], [4e-4], [-3e-4], [0.0]]))
    fs.release()
    pts = folder / "pts.csv"
    pts.write_text("col,row,x,y\n" + "".join(
        f"{c!r},{r!r},{x!r},{y!r}\n" for (c, r), (x, y) in zip(im.tolist(), obj.tolist())))


def bare_script(src: Path, out: Path) -> str:
    G = np.array([[RES, 0, EXTENT[0] + RES / 2], [0, -RES, EXTENT[3] - RES / 2], [0, 0, 1]])
    M = (IMAGE_FROM_OBJECT @ G).tolist()
    return (
        "import cv2, numpy as np\n"
        f"img = cv2.imread({str(src)!r}, cv2.IMREAD_UNCHANGED)\n"
        f"out = cv2.warpPerspective(img, np.array({M!r}), ({W}, {H}),"
        " flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)\n"
        f"cv2.imwrite({str(out)!r}, out, [cv2.IMWRITE_JPEG_QUALITY, 95])\n"
    )


def skimage_script(src: Path, out: Path) -> str:
    G = np.array([[RES, 0, EXTENT[0] + RES / 2], [0, -RES, EXTENT[3] - RES / 2], [0, 0, 1]])
    M = (IMAGE_FROM_OBJECT @ G).tolist()
    return (
        "import cv2, numpy as np\n"
        "from skimage.transform import ProjectiveTransform, warp\n"
        f"img = cv2.imread({str(src)!r}, cv2.IMREAD_UNCHANGED)\n"
        f"out = warp(img, ProjectiveTransform(np.array({M!r})), output_shape=({H}, {W}),"
        " order=1, preserve_range=True).astype(np.uint8)\n"
        f"cv2.imwrite({str(out)!r}, out, [cv2.IMWRITE_JPEG_QUALITY, 95])\n"
    )


def run(cmd: list[str]) -> tuple[float, float]:
    """Wall time (s) and peak RSS (MiB) of one child process."""
    t0 = time.perf_counter()
    # Popen starts the child with vfork/posix_spawn, so the child's peak RSS does not
    # include a copy of this process's pages (as it would after a plain fork)
    child = subprocess.Popen(cmd, stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(child.pid, 0)
    child.returncode = os.waitstatus_to_exitcode(status)
    dt = time.perf_counter() - t0
    if child.returncode != 0:
        raise SystemExit(f"failed: {' '.join(cmd)}")
    return dt, usage.ru_maxrss / 1024.0


def compare(name_a, cmd_a, name_b, cmd_b, repeat, before=None):
    ta, tb, ma, mb = [], [], [], []
    for _ in range(repeat):
        for cmd, t, m in ((cmd_a, ta, ma), (cmd_b, tb, mb)):
            if before:
                before()
            dt, rss = run(cmd)
            t.append(dt)
            m.append(rss)
    a, b = statistics.median(ta), statistics.median(tb)
    # each pair ran back to back, so a pair's ratio cancels most of a shared machine's load
    paired = statistics.median(y / x for x, y in zip(ta, tb))
    print(f"{name_a:>28}: {a:7.3f} s  {max(ma):7.1f} MiB")
    print(f"{name_b:>28}: {b:7.3f} s  {max(mb):7.1f} MiB")
    print(f"{'ratio':>28}: {paired:7.3f} x time (median of {repeat} back-to-back pairs; "
          f"fastest runs {min(tb) / min(ta):.3f} x), {max(mb) / max(ma):.3f} x memory")
    return paired, max(mb) / max(ma)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--skimage", action="store_true", help="also time scikit-image's warp")
    ap.add_argument("--make", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--diff", type=Path, nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.make:  # runs in a child, so that this process stays small
        make_inputs(args.make)
        return
    if args.diff:
        diff = np.abs(cv2.imread(str(args.diff[0])).astype(np.int16)
                      - cv2.imread(str(args.diff[1])).astype(np.int16))
        print(f"{'outputs differ by':>28}: max {diff.max()}, mean {diff.mean():.4f} levels")
        return
    exe = sys.executable
    rectify = [exe, "-m", "rectify"]
    # byte-compile the package as an installed one would be (this matters where
    # PYTHONDONTWRITEBYTECODE is set: every start would compile the sources again)
    import rectify as package

    compileall.compile_dir(Path(package.__file__).parent, quiet=1)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        # images are made and compared in children: a child starts with this process's
        # pages, which would otherwise count in its peak memory
        subprocess.run([exe, __file__, "--make", str(folder)], check=True)
        src, pts = folder / "src.jpg", folder / "pts.csv"
        out_bare, out_ours = folder / "bare.jpg", folder / "ours.jpg"
        ours = rectify + ["warp", str(src), str(pts), "-o", str(out_ours), "--overwrite",
                          "--extent", ",".join(map(str, EXTENT)), "--resolution", str(RES),
                          "--quality", "95"]
        print(f"job: {W}x{H} JPEG → warpPerspective (linear) → {W}x{H} JPEG q95; "
              f"{args.repeat} runs each, median time, peak RSS")
        print(f"OpenCV {cv2.__version__}, numpy {np.__version__}, {os.cpu_count()} cores")
        compare("bare OpenCV", [exe, "-c", bare_script(src, out_bare)], "rectify warp", ours,
                args.repeat)
        subprocess.run([exe, __file__, "--diff", str(out_bare), str(out_ours)], check=True)
        print()
        compare("rectify warp", ours, "rectify warp --camera",
                ours + ["--camera", str(folder / "camera.yml")], args.repeat)
        print()
        compare("import cv2, numpy, typer", [exe, "-c", "import cv2, numpy, typer"],
                "rectify --help", rectify + ["--help"], max(args.repeat, 10))
        if args.skimage:
            print()
            compare("bare OpenCV", [exe, "-c", bare_script(src, out_bare)],
                    "scikit-image warp", [exe, "-c", skimage_script(src, out_bare)], 1)


if __name__ == "__main__":
    main()
