"""Make the README's before/after figures by running the README's commands on samples/.

Run from the repository root: ``python docs/make_figures.py [NAME …]``. Each figure is
the source image followed by the commands' results, all scaled to one height (layout
``"h"``) or width (``"v"``), written to ``docs/figures/NAME.jpg`` as a small JPEG.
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

#: name → (source image, [arguments after `rectify`, …], [result files, …], layout)
JOBS = {
    "facade": ("samples/facade.jpg", [
        ["warp", "samples/facade.jpg", "samples/facade.csv", "-o", "{out}/facade.png",
         "--extent", "-0.5,-0.5,12.5,9.5", "--resolution", "0.01"]], ["facade.png"], "h"),
    "lens": ("samples/facade_lens.jpg", [
        ["warp", "samples/facade_lens.jpg", "samples/facade_lens.csv", "-o", "{out}/bent.png",
         "--extent", "-0.5,-0.5,12.5,9.5", "--resolution", "0.01"],
        ["warp", "samples/facade_lens.jpg", "samples/facade_lens.csv", "-o",
         "{out}/straight.png", "--extent", "-0.5,-0.5,12.5,9.5", "--resolution", "0.01",
         "--camera", "samples/facade_lens.yml"]], ["bent.png", "straight.png"], "h"),
    "map": ("samples/map_scan.jpg", [
        ["warp", "samples/map_scan.jpg", "samples/map.points", "-o", "{out}/map.png",
         "--extent", "499650,5399650,503350,5402350", "--resolution", "2.5"]], ["map.png"], "h"),
    "verticals": ("samples/facade_up.jpg", [
        ["verticals", "samples/facade_up.jpg", "-o", "{out}/upright.jpg", "--auto"]],
        ["upright.jpg"], "h"),
    "text": ("samples/text.png", [
        ["warp", "samples/text.png", "samples/text.csv", "-o", "{out}/text.png",
         "--extent", "-0.5,-49.5,299.5,0.5", "--resolution", "1"]], ["text.png"], "v"),
    "building": ("samples/ortho_building.jpg", [
        ["ortho", "samples/ortho_building.jpg", "samples/ortho_building.csv", "-o",
         "{out}/south.png", "--plane", "y=0", "--resolution", "0.02"],
        ["ortho", "samples/ortho_building.jpg", "samples/ortho_building.csv", "-o",
         "{out}/east.png", "--plane", "x=12", "--resolution", "0.02"]],
        ["south.png", "east.png"], "h"),
    "hill": ("samples/ortho_hill.jpg", [
        ["ortho", "samples/ortho_hill.jpg", "samples/ortho_hill.csv", "--dem",
         "samples/ortho_hill_dem.tif", "-o", "{out}/hill.png", "--resolution", "0.5"],
        ["ortho", "samples/ortho_hill.jpg", "samples/ortho_hill.csv", "--plane", "z=mean",
         "--extent", "0,0,200,200", "--resolution", "0.5", "-o", "{out}/flat.png"]],
        ["hill.png", "flat.png"], "h"),
}


def compose(images: list[np.ndarray], layout: str) -> np.ndarray:
    """The images scaled to a common height (``"h"``) or width (``"v"``), with gaps."""
    def fit(img):
        if img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        h, w = img.shape[:2]
        scale = HEIGHT / h if layout == "h" else 2 * HEIGHT / w
        return cv2.resize(img, (round(w * scale), round(h * scale)),
                          interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_CUBIC)

    parts = []
    for img in map(fit, images):
        if parts:
            gap = (img.shape[0], 12, 3) if layout == "h" else (12, img.shape[1], 3)
            parts.append(np.full(gap, 255, np.uint8))
        parts.append(img)
    return np.hstack(parts) if layout == "h" else np.vstack(parts)


def main() -> None:
    FIGURES.mkdir(parents=True, exist_ok=True)
    names = sys.argv[1:] or list(JOBS)
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            source, commands, results, layout = JOBS[name]
            for args in commands:
                cmd = [sys.executable, "-m", "rectify"] + [a.format(out=tmp) for a in args]
                subprocess.run(cmd, check=True, cwd=ROOT)
            images = [cv2.imread(str(ROOT / source), cv2.IMREAD_COLOR)]
            images += [cv2.imread(str(Path(tmp) / r), cv2.IMREAD_COLOR) for r in results]
            out = FIGURES / f"{name}.jpg"
            cv2.imwrite(str(out), compose(images, layout), [cv2.IMWRITE_JPEG_QUALITY, 82])
            print(f"{out.relative_to(ROOT)}: {out.stat().st_size // 1024} KiB")


if __name__ == "__main__":
    main()
