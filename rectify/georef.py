"""Georeferencing: the affine pixel-to-map transform, ESRI world files and ``.prj`` files.

Conventions
-----------
- Pixel coordinates ``(col, row)`` have **pixel centres at integers**, the origin at the
  centre of the upper-left pixel (DESIGN.md). A :class:`GeoTransform` maps them to map
  coordinates: ``x = a·col + b·row + c``, ``y = d·col + e·row + f``.
- A world file holds six lines ``A, D, B, E, C, F`` with ``(C, F)`` the centre of the
  upper-left pixel, so it is the transform's coefficients as they are.
- GDAL's geotransform ``(c0, a, b, f0, d, e)`` and an output grid's extent refer to pixel
  **corners**; :meth:`GeoTransform.from_gdal`, :meth:`GeoTransform.to_gdal` and
  :meth:`GeoTransform.from_grid` are the only places that shift by half a pixel.

The class follows the ``affine`` package (https://github.com/rasterio/affine).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rectify.errors import DegenerateError, FileFormatError, InputError
from rectify.files import OutputSet, read_text, write_text

__all__ = ["GeoTransform", "world_file_path", "georeferencing_files", "write_world_file",
           "read_world_file", "write_prj"]

_WORLD_ORDER = "ADBECF"


@dataclass(frozen=True)
class GeoTransform:
    """An affine map from pixel ``(col, row)`` (centres at integers) to map ``(x, y)``.

    ``x = a·col + b·row + c``, ``y = d·col + e·row + f``.

    Examples
    --------
    A north-up grid of 2-unit pixels whose upper-left corner is at ``(100, 200)``:

    >>> t = GeoTransform.from_grid(100.0, 200.0, 2.0)
    >>> t.to_world_file()
    (2.0, 0.0, 0.0, -2.0, 101.0, 199.0)
    >>> t(0, 0), t(-0.5, -0.5)
    ((101.0, 199.0), (100.0, 200.0))
    >>> t.to_gdal()
    (100.0, 2.0, 0.0, 200.0, 0.0, -2.0)
    >>> (~t)(101.0, 199.0)
    (0.0, 0.0)
    >>> (GeoTransform.translation(10, 0) @ GeoTransform.scale(2, 3))(1, 1)
    (12.0, 3.0)
    """

    a: float
    b: float
    c: float
    d: float
    e: float
    f: float

    def __post_init__(self):
        for name in "abcdef":
            raw = getattr(self, name)
            try:
                value = float(raw)
            except (TypeError, ValueError):
                value = math.nan
            if not math.isfinite(value):
                raise InputError(f"GeoTransform: {name} must be a finite number, got {raw!r}")
            object.__setattr__(self, name, value)

    @classmethod
    def identity(cls) -> GeoTransform:
        return cls(1.0, 0.0, 0.0, 0.0, 1.0, 0.0)

    @classmethod
    def translation(cls, dx: float, dy: float) -> GeoTransform:
        return cls(1.0, 0.0, dx, 0.0, 1.0, dy)

    @classmethod
    def scale(cls, sx: float, sy: float) -> GeoTransform:
        return cls(sx, 0.0, 0.0, 0.0, sy, 0.0)

    @classmethod
    def from_grid(cls, xmin: float, ymax: float, res_x: float,
                  res_y: float | None = None) -> GeoTransform:
        """A north-up grid from its upper-left **corner** and pixel size (``res_y`` defaults
        to ``res_x``): ``a = res_x, e = -res_y, c = xmin + res_x/2, f = ymax - res_y/2``."""
        res_y = res_x if res_y is None else res_y
        return cls.from_gdal((xmin, res_x, 0.0, ymax, 0.0, -res_y))

    @classmethod
    def from_world_file(cls, six: Sequence[float]) -> GeoTransform:
        """From a world file's six numbers in its order ``A, D, B, E, C, F``; ``InputError``
        unless six finite numbers."""
        try:
            values = tuple(float(v) for v in six)
        except (TypeError, ValueError):
            values = ()
        if len(values) != 6:
            raise InputError(f"world file: expected 6 numbers (A, D, B, E, C, F), got {six!r}")
        for name, value in zip(_WORLD_ORDER, values):
            if not math.isfinite(value):
                raise InputError(f"world file: {name} must be finite, got {value!r}")
        a, d, b, e, c, f = values
        return cls(a, b, c, d, e, f)

    def to_world_file(self) -> tuple[float, float, float, float, float, float]:
        """The world file's six numbers ``A, D, B, E, C, F``."""
        return (self.a, self.d, self.b, self.e, self.c, self.f)

    @classmethod
    def from_gdal(cls, gt: Sequence[float]) -> GeoTransform:
        """From GDAL's corner-based ``(c0, a, b, f0, d, e)``."""
        c0, a, b, f0, d, e = (float(v) for v in gt)
        return cls(a, b, c0, d, e, f0) @ _CORNER_FROM_CENTRE

    def to_gdal(self) -> tuple[float, float, float, float, float, float]:
        """GDAL's corner-based ``(c0, a, b, f0, d, e)``: ``c0 = c - (a + b)/2``,
        ``f0 = f - (d + e)/2``."""
        g = self @ _CENTRE_FROM_CORNER
        return (g.c, g.a, g.b, g.f, g.d, g.e)

    @property
    def matrix(self) -> np.ndarray:
        """``(3, 3)``: ``[x, y, 1]ᵀ = matrix @ [col, row, 1]ᵀ``."""
        return np.array([[self.a, self.b, self.c], [self.d, self.e, self.f], [0.0, 0.0, 1.0]])

    @property
    def determinant(self) -> float:
        return self.a * self.e - self.b * self.d

    @property
    def is_north_up(self) -> bool:
        return self.b == 0.0 and self.d == 0.0 and self.a > 0.0 and self.e < 0.0

    def __matmul__(self, other: GeoTransform) -> GeoTransform:
        """Composition: ``(t1 @ t2)(p) == t1(t2(p))``."""
        if not isinstance(other, GeoTransform):
            return NotImplemented
        return GeoTransform(
            self.a * other.a + self.b * other.d, self.a * other.b + self.b * other.e,
            self.a * other.c + self.b * other.f + self.c,
            self.d * other.a + self.e * other.d, self.d * other.b + self.e * other.e,
            self.d * other.c + self.e * other.f + self.f,
        )

    def __invert__(self) -> GeoTransform:
        """The inverse map ``(x, y) → (col, row)``; ``DegenerateError`` when ``a·e - b·d`` is
        0 (the pixel grid collapses onto a line)."""
        det = self.determinant
        inv = 1.0 / det if det != 0.0 else math.inf
        if not math.isfinite(inv):
            raise DegenerateError(f"GeoTransform: a·e - b·d is {det!r} for (a, b, d, e) = "
                                  f"{(self.a, self.b, self.d, self.e)}: not invertible")
        ia, ib, id_, ie = self.e * inv, -self.b * inv, -self.d * inv, self.a * inv
        return GeoTransform(ia, ib, -(ia * self.c + ib * self.f),
                            id_, ie, -(id_ * self.c + ie * self.f))

    def __call__(self, cols, rows):
        """``(xs, ys)`` of pixel coordinates (scalars or arrays), as float64."""
        cols = np.asarray(cols, dtype=np.float64)
        rows = np.asarray(rows, dtype=np.float64)
        xs = self.a * cols + self.b * rows + self.c
        ys = self.d * cols + self.e * rows + self.f
        if xs.ndim == 0:
            return float(xs), float(ys)
        return xs, ys


_CORNER_FROM_CENTRE = GeoTransform.translation(0.5, 0.5)
_CENTRE_FROM_CORNER = GeoTransform.translation(-0.5, -0.5)


def world_file_path(image_path: str | os.PathLike) -> Path:
    """The world file written beside an image: the extension's first and last letters and
    ``w`` (``.png → .pgw``, ``.jpeg → .jgw``, ``.TIF → .TFW``); ``.wld`` without one."""
    path = Path(image_path)
    ext = path.suffix
    if len(ext) < 2:
        return path.with_name(path.name + ".wld")
    w = "W" if ext[1:].isupper() else "w"
    return path.with_suffix("." + ext[1] + ext[-1] + w)


def georeferencing_files(image_path: str | os.PathLike) -> list[Path]:
    """The world files GDAL's ``GDALReadWorldFile`` looks for, in its order: ``x.pgw``,
    ``x.pngw``, ``x.wld``, each in lower then upper case, without repeats."""
    path = Path(image_path)
    ext = path.suffix[1:]
    names = [ext[0] + ext[-1] + "w", ext + "w"] if len(ext) >= 2 else []
    found = []
    for name in [*names, "wld"]:
        found += [path.with_suffix("." + name.lower()), path.with_suffix("." + name.upper())]
    return list(dict.fromkeys(found))


def write_world_file(image_path: str | os.PathLike,
                     transform: GeoTransform | Sequence[float], *,
                     overwrite: bool = False, outputs: OutputSet | None = None) -> Path:
    """Write the world file at :func:`world_file_path`, into ``outputs`` if given.

    ``transform`` is a :class:`GeoTransform` or the six numbers ``A, D, B, E, C, F``,
    written with ``repr`` precision so that :func:`read_world_file` gives the same floats;
    ``DegenerateError`` when ``A·E - B·D == 0``.
    """
    if not isinstance(transform, GeoTransform):
        transform = GeoTransform.from_world_file(transform)
    if transform.determinant == 0.0:
        a, d, b, e = transform.to_world_file()[:4]
        raise DegenerateError(f"world file: A·E - B·D is 0 for (A, D, B, E) = "
                              f"{(a, d, b, e)}: the pixel grid collapses")
    text = "".join(f"{v!r}\n" for v in transform.to_world_file())
    return write_text(world_file_path(image_path), text, overwrite, outputs)


def _find_world_file(path: Path) -> Path:
    ext = path.suffix.lower()
    if ext == ".wld" or (len(ext) > 2 and ext.endswith("w")):
        if not path.is_file():
            raise InputError(f"{path}: no such file")
        return path
    candidates = dict.fromkeys([world_file_path(path), path.with_name(path.name + "w"),
                                path.with_suffix(".wld")])
    found = next((p for p in candidates if p.is_file()), None)
    if found is None:
        names = ", ".join(p.name for p in candidates)
        raise InputError(f"{path}: no world file beside it (looked for {names})")
    return found


def read_world_file(path: str | os.PathLike) -> GeoTransform:
    """Read a world file, given itself (``.wld`` or an extension ending in ``w``) or its
    image, beside which :func:`world_file_path`, the image name plus ``w`` and ``.wld`` are
    looked for in this order; six lines of a number each, blank lines after them allowed.
    """
    found = _find_world_file(Path(path))
    lines = read_text(found, "world file").splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    if len(lines) != 6:
        raise FileFormatError(f"{found}: expected 6 lines (A, D, B, E, C, F), got "
                              f"{len(lines)}")
    return GeoTransform.from_world_file(
        [_world_file_number(found, n, line) for n, line in enumerate(lines, start=1)])


def _world_file_number(path: Path, number: int, line: str) -> float:
    try:
        value = float(line.strip())
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise FileFormatError(f"{path}, line {number}: expected a number, got {line.strip()!r}")
    return value


def write_prj(image_path: str | os.PathLike, wkt: str, *, overwrite: bool = False,
              outputs: OutputSet | None = None) -> Path:
    """Write a CRS given as WKT to ``image_path`` with the extension ``.prj``; ``InputError``
    for empty text, ``OutputError`` when it exists without ``overwrite``."""
    if not isinstance(wkt, str) or not wkt.strip():
        raise InputError(f"prj: expected WKT text, got {wkt!r}")
    return write_text(Path(image_path).with_suffix(".prj"), wkt.strip() + "\n", overwrite,
                      outputs)
