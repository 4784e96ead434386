"""Make the README's before/after figures by running the README's commands on samples/.

Run from the repository root: ``python docs/make_figures.py``. Each figure is the source
image and the command's result side by side, each scaled to the same height, written
to ``docs/figures/`` as a small JPEG.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
FIGURES = ROOT / "docs" / "figures"
HEIGHT = 360

#: (figure name, source image, command arguments after `rectify`, result file name,
#: layout: "h" side by side at a common height, "v" one above the other at a common width)
JOBS = [
    ("facade", "samples/facade.jpg",
     ["warp", "samples/facade.jpg", "samples/facade.csv", "-o", "{out}/facade.png",
      "--extent", "-0.5,-0.5,12.5,9.5", "--resolution", "0.01"], "facade.png", "h"),
    ("map", "samples/map_scan.jpg",
     ["warp", "samples/map_scan.jpg", "samples/map.points", "-o", "{out}/map.png",
      "--extent", "499650,5399650,503350,5402350", "--resolution", "2.5"], "map.png", "h"),
    ("verticals", "samples/facade_up.jpg",
     ["verticals", "samples/facade_up.jpg", "-o", "{out}/upright.jpg", "--auto"],
     "upright.jpg", "h"),
    ("text", "samples/text.png",
     ["warp", "samples/text.png", "samples/text.csv", "-o", "{out}/text.png",
      "--extent", "-0.5,-49.5,299.5,0.5", "--resolution", "1"], "text.png", "v"),
]


def compose(before: np.ndarray, after: np.ndarray, layout: str) -> np.ndarray:
    """Both images scaled to a common height (``"h"``) or width (``"v"``), with a gap."""
    def fit(img):
        if img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        h, w = img.shape[:2]
        scale = HEIGHT / h if layout == "h" else 2 * HEIGHT / w
        return cv2.resize(img, (round(w * scale), round(h * scale)),
                          interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_CUBIC)

    a, b = fit(before), fit(after)
    if layout == "h":
        return np.hstack([a, np.full((a.shape[0], 12, 3), 255, np.uint8), b])
    return np.vstack([a, np.full((12, a.shape[1], 3), 255, np.uint8), b])


def main() -> None:
    FIGURES.mkdir(parents=True, exist_ok=True)
    only = set(sys.argv[1:])
    with tempfile.TemporaryDirectory() as tmp:
        for name, source, args, result, layout in JOBS:
            if only and name not in only:
                continue
            cmd = [sys.executable, "-m", "rectify"] + [a.format(out=tmp) for a in args]
            subprocess.run(cmd, check=True, cwd=ROOT)
            before = cv2.imread(str(ROOT / source), cv2.IMREAD_COLOR)
            after = cv2.imread(str(Path(tmp) / result), cv2.IMREAD_COLOR)
            out = FIGURES / f"{name}.jpg"
            cv2.imwrite(str(out), compose(before, after, layout), [cv2.IMWRITE_JPEG_QUALITY, 82])
            print(f"{out.relative_to(ROOT)}: {out.stat().st_size // 1024} KiB")


if __name__ == "__main__":
    main()
