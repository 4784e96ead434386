"""The façade sample as a lens with barrel distortion would have taken it: ``facade_lens.jpg``,
its control points ``facade_lens.csv`` and the lens ``facade_lens.yml`` (OpenCV YAML).

``facade.jpg`` is a pinhole rendering; here each pixel of the distorted photograph is
undistorted (``cv2.undistortPoints``, iterated to 1e-12) and sampled there, and the control
points are distorted with ``cv2.projectPoints``. Run from the repository root:
``python samples/make_lens_sample.py``.
"""

from pathlib import Path

import cv2
import numpy as np

HERE = Path(__file__).resolve().parent
DISTORTION = np.array([-0.22, 0.05, 6e-4, -4e-4, 0.0])
CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)


def main() -> None:
    src = cv2.imread(str(HERE / "facade.jpg"))
    h, w = src.shape[:2]
    K = np.array([[0.9 * w, 0, (w - 1) / 2 + 7.3], [0, 0.9 * w, (h - 1) / 2 - 4.1], [0, 0, 1]])
    jj, ii = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    seen = np.stack([jj.ravel(), ii.ravel()], 1)[:, None]
    ideal = cv2.undistortPoints(seen, K, DISTORTION, P=K, criteria=CRITERIA)[:, 0]
    maps = [ideal[:, k].reshape(h, w).astype(np.float32) for k in (0, 1)]
    photo = cv2.remap(src, *maps, cv2.INTER_CUBIC, borderMode=cv2.BORDER_CONSTANT)
    cv2.imwrite(str(HERE / "facade_lens.jpg"), photo, [cv2.IMWRITE_JPEG_QUALITY, 88])
    rows = (HERE / "facade.csv").read_text().splitlines()
    header, data = rows[0], [r.split(",") for r in rows[1:] if r and not r.startswith("#")]
    cols = header.split(",")
    c, r = cols.index("col"), cols.index("row")
    pix = np.array([[float(d[c]), float(d[r])] for d in data])
    rays = np.column_stack([pix, np.ones(len(pix))]) @ np.linalg.inv(K).T
    moved = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), K, DISTORTION)[0][:, 0]
    for d, (u, v) in zip(data, moved):
        d[c], d[r] = f"{u:.3f}", f"{v:.3f}"
    (HERE / "facade_lens.csv").write_text("\n".join([header, *map(",".join, data)]) + "\n")
    fs = cv2.FileStorage(str(HERE / "facade_lens.yml"), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", w)
    fs.write("image_height", h)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", DISTORTION.reshape(-1, 1))
    fs.release()


if __name__ == "__main__":
    main()
