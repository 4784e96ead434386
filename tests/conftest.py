"""Shared fixtures: synthetic scenes whose truth is known, and a CLI runner."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from rectify.cli.app import app


def smooth_texture(height: int, width: int, channels: int = 3, seed: int = 0,
                   feature: int = 12) -> np.ndarray:
    """A seeded, band-limited uint8 texture (features of about ``feature`` pixels) with a
    few sharp edges, so that interpolation errors stay small but misregistration shows."""
    rng = np.random.default_rng(seed)
    small = rng.random((height // feature + 3, width // feature + 3, channels)).astype(np.float32)
    tex = cv2.resize(small, (width, height), interpolation=cv2.INTER_CUBIC)
    tex = tex.reshape(height, width, channels)
    tex = np.clip(tex * 200 + 28, 0, 255).astype(np.uint8)
    return tex[..., 0] if channels == 1 else tex


class PlaneScene:
    """A textured object plane photographed through a known homography.

    The texture covers the object extent ``(0, 0, width_m, height_m)`` at ``res`` object
    units per texel, texel centres as in an output grid: texel ``(i, j)`` is at
    ``(x, y) = ((j + 0.5) res, height_m - (i + 0.5) res)``.
    """

    def __init__(self, image_from_object: np.ndarray, texture: np.ndarray, res: float,
                 image_size: tuple[int, int], origin=(0.0, 0.0)):
        self.H = np.asarray(image_from_object, dtype=np.float64)
        self.texture = texture
        self.res = res
        self.origin = origin
        th, tw = texture.shape[:2]
        self.extent = (origin[0], origin[1], origin[0] + tw * res, origin[1] + th * res)
        self.object_from_texel = np.array(
            [[res, 0, origin[0] + 0.5 * res], [0, -res, self.extent[3] - 0.5 * res], [0, 0, 1]]
        )
        M = self.H @ self.object_from_texel
        w, h = image_size
        self.image = cv2.warpPerspective(texture, M, (w, h), flags=cv2.INTER_LINEAR)

    def project(self, obj: np.ndarray) -> np.ndarray:
        p = np.column_stack([obj, np.ones(len(obj))]) @ self.H.T
        return p[:, :2] / p[:, 2:3]

    def control_points(self, n: int = 8, seed: int = 1, margin: float = 0.1) -> tuple:
        rng = np.random.default_rng(seed)
        x0, y0, x1, y1 = self.extent
        dx, dy = x1 - x0, y1 - y0
        obj = np.column_stack([
            rng.uniform(x0 + margin * dx, x1 - margin * dx, n),
            rng.uniform(y0 + margin * dy, y1 - margin * dy, n),
        ])
        # the four corners of the inner box first, for a well-spread set
        obj[:4] = [[x0 + margin * dx, y0 + margin * dy], [x1 - margin * dx, y0 + margin * dy],
                   [x1 - margin * dx, y1 - margin * dy], [x0 + margin * dx, y1 - margin * dy]]
        return obj, self.project(obj)


def write_csv(path, obj, img, names=None, enabled=None):
    names = names or [f"P{i + 1}" for i in range(len(obj))]
    lines = ["name,col,row,x,y" + (",enabled" if enabled is not None else "")]
    for k, (o, m) in enumerate(zip(obj, img)):
        row = f"{names[k]},{float(m[0])!r},{float(m[1])!r},{float(o[0])!r},{float(o[1])!r}"
        if enabled is not None:
            row += f",{int(enabled[k])}"
        lines.append(row)
    path.write_text("\n".join(lines) + "\n")
    return path


def psnr(a: np.ndarray, b: np.ndarray, peak: float = 255.0) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float("inf") if mse == 0 else 10 * np.log10(peak**2 / mse)


FACADE_H = np.array([[95.0, -8.0, 160.0], [4.0, -70.0, 700.0], [0.012, -0.018, 1.0]])


@pytest.fixture
def facade_scene() -> PlaneScene:
    """A 6 m x 4 m façade seen obliquely in an 900 x 800 image, 1 cm texels."""
    tex = smooth_texture(400, 600, seed=3)
    return PlaneScene(FACADE_H, tex, 0.01, (900, 800))


@pytest.fixture
def good(tmp_path, facade_scene):
    """The façade scene as files: ``(image, points, object points, image points)``, the
    image a PNG and six control points in a CSV."""
    img = tmp_path / "f.png"
    cv2.imwrite(str(img), facade_scene.image)
    obj, im = facade_scene.control_points(6)
    pts = write_csv(tmp_path / "f.csv", obj, im)
    return img, pts, obj, im


@pytest.fixture
def runner() -> CliRunner:
    return CliRunner()


def invoke(runner: CliRunner, *args):
    """Run the CLI in-process; returns the result with ``exit_code``, ``stdout``, ``stderr``."""
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def write_zero_png(path, width: int, height: int) -> None:
    """A real 16-bit grey PNG of zeros, written without holding its pixels: after a full
    flush every block of zeros compresses alike, so one block's deflate output is repeated
    (the checksum of n zero bytes is ``(n mod 65521) << 16 | 1``)."""
    import struct
    import zlib

    n = (2 * width + 1) * height  # a filter byte and two bytes a pixel, per row
    block = 1 << 20
    count, rest = divmod(n, block)
    assert count >= 1, "at least 1 MiB of pixel data"
    co = zlib.compressobj(9, zlib.DEFLATED, -15)
    first = co.compress(bytes(block)) + co.flush(zlib.Z_FULL_FLUSH)
    steady = co.compress(bytes(block)) + co.flush(zlib.Z_FULL_FLUSH)
    tail = co.compress(bytes(rest)) + co.flush()
    body = b"\x78\xda" + first + steady * (count - 1) + tail + struct.pack(
        ">I", (n % 65521) << 16 | 1)

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data)))

    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n")
        f.write(chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 16, 0, 0, 0, 0)))
        f.write(chunk(b"IDAT", body) + chunk(b"IEND", b""))


@pytest.fixture(scope="session")
def huge_png(tmp_path_factory):
    """A 30000 x 30000 16-bit PNG of a few MB that decodes to 1.8 GB."""
    path = tmp_path_factory.mktemp("huge") / "huge.png"
    write_zero_png(path, 30000, 30000)
    return path
