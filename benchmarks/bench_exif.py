"""Pillow's lazy EXIF reader against rectify's own header parser, on the warp path.

A warp needs, before decoding, the orientation and the focal-length tags (focal length,
35 mm equivalent, focal-plane resolution) of one file. Compared per call:

- ``rectify``: :func:`rectify.image.exif.read_exif` (the whole header probe: JPEG frame,
  truncation check, EXIF), and its EXIF part alone on the raw block;
- ``pillow``: ``PIL.Image.open(path).getexif()`` with ``get_ifd(0x8769)`` and the tags read;
- ``pillow block``: ``PIL.Image.Exif().load(block)`` on the raw block the probe finds.

the import each one adds to a process that has loaded what the warp path loads anyway
(median of ``python -X importtime`` runs), and the import plus one call in a fresh process.
Files: ``samples/*.jpg`` and a 24 MP JPEG encoded by
OpenCV with an EXIF block written by Pillow (with a 32 KB maker note, as cameras write).

Run: ``python benchmarks/bench_exif.py [--repeat 7]``.
"""

from __future__ import annotations

import argparse
import statistics
import struct
import subprocess
import sys
import tempfile
import timeit
from pathlib import Path

import cv2
import numpy as np
from PIL import Image, TiffImagePlugin

from rectify.image import exif as ours

ROOT = Path(__file__).resolve().parent.parent
TAGS = (0x920A, 0xA405, 0xA20E, 0xA20F, 0xA210, 0xA002, 0xA003)


def pillow_exif(path: Path) -> tuple:
    with Image.open(path) as im:
        exif = im.getexif()
        sub = exif.get_ifd(0x8769)
        return exif.get(0x0112), exif.get(0x010F), tuple(sub.get(t) for t in TAGS)


def pillow_block(block: bytes) -> tuple:
    exif = Image.Exif()
    exif.load(block)
    sub = exif.get_ifd(0x8769)
    return exif.get(0x0112), exif.get(0x010F), tuple(sub.get(t) for t in TAGS)


def exif_block(path: Path) -> bytes:
    """The TIFF structure of the first APP1 ``Exif`` segment, found independently."""
    data = path.read_bytes()
    start = data.index(b"Exif\0\0") + 6
    (length,) = struct.unpack(">H", data[start - 8 : start - 6])
    return data[start : start - 8 + length]


def make_24mp(path: Path) -> Path:
    rng = np.random.default_rng(0)
    small = (rng.random((250, 375, 3)) * 255).astype(np.uint8)
    jpeg = cv2.imencode(".jpg", cv2.resize(small, (6000, 4000)), [cv2.IMWRITE_JPEG_QUALITY, 95])
    exif = Image.Exif()
    exif.update({0x0112: 1, 0x010F: "Acme", 0x0110: "Rectifier 3000"})
    sub = exif.get_ifd(0x8769)
    sub.update({0x920A: TiffImagePlugin.IFDRational(24, 1), 0xA405: 36,
                0xA20E: TiffImagePlugin.IFDRational(6000 * 100, 2350),
                0xA20F: TiffImagePlugin.IFDRational(4000 * 100, 1567), 0xA210: 4,
                0xA002: 6000, 0xA003: 4000, 0x927C: bytes(rng.integers(0, 256, 32768, np.uint8))})
    segment = b"Exif\0\0" + exif.tobytes()
    encoded = jpeg[1].tobytes()
    path.write_bytes(encoded[:2] + b"\xff\xe1" + struct.pack(">H", len(segment) + 2) + segment
                     + encoded[2:])
    return path


def per_call_us(function, arg, repeat: int) -> float:
    number = 200
    return min(timeit.repeat(lambda: function(arg), number=number, repeat=repeat)) / number * 1e6


PRELOAD = "import numpy, cv2, rectify.camera, rectify.files"  # on the warp path anyway


def import_ms(modules: tuple[str, ...], repeat: int) -> dict[str, float]:
    """Median time ``-X importtime`` gives the top-level imports after :data:`PRELOAD`, the
    modules measured in turn."""
    times: dict[str, list[float]] = {m: [] for m in modules}
    for _ in range(repeat):
        for module in modules:
            command = [sys.executable, "-X", "importtime", "-c", f"{PRELOAD}; import {module}"]
            p = subprocess.run(command, capture_output=True, text=True, check=True)
            lines = p.stderr.splitlines()
            after = max(i for i, line in enumerate(lines) if line.endswith("| rectify.files"))
            total = 0
            for line in lines[after + 1 :]:
                _, cumulative, name = line.split("|")
                if not name.startswith("  "):  # a top-level import: its cumulative time
                    total += int(cumulative)
            times[module].append(total / 1000)
    return {m: statistics.median(t) for m, t in times.items()}


FIRST_CALL = {
    "rectify": "from rectify.image.exif import read_exif; read_exif(path)",
    "pillow": ("from PIL import Image\n"
               "with Image.open(path) as im:\n"
               "    e = im.getexif(); e.get(0x0112); e.get_ifd(0x8769).get(0x920A)"),
}


def first_call_ms(path: Path, repeat: int) -> dict[str, float]:
    """Median wall time of the import and one call in a fresh process, as a warp makes it;
    the two readers in turn."""
    runs: dict[str, list[float]] = {kind: [] for kind in FIRST_CALL}
    for _ in range(repeat):
        for kind, call in FIRST_CALL.items():
            code = (f"{PRELOAD}, time\npath = {str(path)!r}\nt = time.perf_counter()\n"
                    f"{call}\nprint(time.perf_counter() - t)")
            p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                               check=True)
            runs[kind].append(float(p.stdout) * 1000)
    return {kind: statistics.median(r) for kind, r in runs.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        files = [*sorted((ROOT / "samples").glob("*.jpg")), make_24mp(Path(tmp) / "24mp.jpg")]
        print(f"{'file':24} {'rectify probe':>14} {'rectify EXIF':>13} {'pillow open':>12} "
              f"{'pillow block':>13}   (µs per call, best of {args.repeat})")
        for path in files:
            block = exif_block(path) if b"Exif\0\0" in path.read_bytes()[:65536] else b""
            row = [per_call_us(ours.read_exif, path, args.repeat),
                   per_call_us(ours._parse_exif_block, block, args.repeat) if block
                   else float("nan"),
                   per_call_us(pillow_exif, path, args.repeat),
                   per_call_us(pillow_block, block, args.repeat) if block else float("nan")]
            print(f"{path.name:24} " + " ".join(f"{v:13.1f}" for v in row))
        print(f"\nimport after the warp path's own ({PRELOAD}), ms, median of "
              f"{args.repeat}:")
        for module, ms in import_ms(("PIL.Image", "rectify.image.exif"), args.repeat).items():
            print(f"  {module:24} {ms:6.1f}")
        print(f"\nimport and first call in a fresh process, ms, median of {args.repeat}:")
        for path in (ROOT / "samples" / "facade_up.jpg", files[-1]):
            ms = first_call_ms(path, args.repeat)
            print(f"  {path.name:24} rectify {ms['rectify']:6.1f}   pillow {ms['pillow']:6.1f}")


if __name__ == "__main__":
    main()
