"""Georeferencing: the affine pixel-to-map transform, ESRI world files, ``.prj`` files,
coordinate reference systems and GDAL's PAM sidecar (``.aux.xml``).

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
- A CRS (:class:`Crs`) is what the user or the file gave: an EPSG code and or a WKT
  (OGC 01-009 WKT1, ISO 19162 WKT2). No code is ever inferred from a name or a datum.
- A bare ``EPSG:N`` is looked up in the EPSG dataset's table of CRS codes by kind
  (:mod:`rectify.epsg_codes`, generated from PROJ's ``proj.db`` by
  ``tools/make_epsg_table.py``; no GDAL or PROJ at run time): it must be a projected or
  geographic 2D CRS, and the table says which. A WKT's own code is not checked against it.

The class follows the ``affine`` package (https://github.com/rasterio/affine).
"""

from __future__ import annotations

import math
import os
import re
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from rectify.epsg_codes import EPSG_VERSION, RUNS
from rectify.errors import DegenerateError, FileFormatError, InputError
from rectify.files import OutputSet, read_text, write_text

__all__ = ["GeoTransform", "world_file_path", "georeferencing_files", "write_world_file",
           "read_world_file", "write_prj", "aux_xml_path", "Crs", "parse_crs", "epsg_kind",
           "EPSG_VERSION", "MAP_KINDS", "aux_xml"]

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


def aux_xml_path(image_path: str | os.PathLike) -> Path:
    """GDAL's PAM sidecar of an image: its whole name and ``.aux.xml`` (``x.png.aux.xml``)."""
    path = Path(image_path)
    return path.with_name(path.name + ".aux.xml")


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


# --- coordinate reference systems ---------------------------------------------------------

#: The kinds of EPSG CRS a map raster can be in: its pixels lie on a 2D horizontal grid.
MAP_KINDS = ("projected", "geographic 2D")


@cache
def _epsg_runs() -> tuple[list[int], list[int], list[str]]:
    """The starts, ends and kinds of every run of :data:`rectify.epsg_codes.RUNS`, by start
    (runs of different kinds never overlap: a code names one CRS)."""
    spans = []
    for kind, text in RUNS.items():
        for run in text.split():
            start, _, end = run.partition("-")
            spans.append((int(start), int(end or start), kind))
    spans.sort()
    return [s[0] for s in spans], [s[1] for s in spans], [s[2] for s in spans]


def epsg_kind(code: int) -> str | None:
    """The kind of the CRS with EPSG code ``code`` in the EPSG dataset
    (:data:`EPSG_VERSION`, deprecated codes included): ``"projected"``, ``"geographic 2D"``,
    ``"geographic 3D"``, ``"projected 3D"``, ``"geocentric"``, ``"vertical"``, ``"compound"``
    or ``"engineering"``; None when no CRS of the dataset has that code (a datum's, an
    ellipsoid's or a transformation's code is not a CRS's).

    >>> epsg_kind(4152), epsg_kind(25832), epsg_kind(5703), epsg_kind(999999)
    ('geographic 2D', 'projected', 'vertical', None)
    """
    starts, ends, kinds = _epsg_runs()
    i = bisect_right(starts, code) - 1
    return kinds[i] if i >= 0 and code <= ends[i] else None


_GEOGRAPHIC_ROOTS = {"GEOGCS", "GEOGCRS", "GEOGRAPHICCRS"}
_PROJECTED_ROOTS = {"PROJCS", "PROJCRS", "PROJECTEDCRS"}
_GEODETIC_ROOTS = {"GEODCRS", "GEODETICCRS", "GEOCCS", "BASEGEODCRS"}
_OTHER_ROOTS = {"COMPD_CS", "VERT_CS", "LOCAL_CS", "FITTED_CS", "COMPOUNDCRS", "VERTCRS",
                "VERTICALCRS", "ENGCRS", "ENGINEERINGCRS", "BOUNDCRS", "DERIVEDPROJCRS"}
_EPSG = re.compile(r"\s*EPSG\s*:\s*(\S*)\s*", re.IGNORECASE)


@dataclass(frozen=True)
class Crs:
    """A coordinate reference system as given: an EPSG code, a WKT, or both.

    ``epsg`` comes only from the WKT's own top-level authority (``AUTHORITY["EPSG",…]`` of
    WKT1, ``ID["EPSG",…]`` of WKT2) or an ``EPSG:N`` string, never from a nested datum's or
    base CRS's. ``geographic`` is True for a geographic (latitude, longitude) CRS, False for a
    projected one, None when unknown: from the WKT's root keyword (a WKT's code is not looked
    up: the WKT is the authority), and for a bare code from the EPSG dataset
    (:func:`epsg_kind`), where :func:`parse_crs` takes only projected and geographic 2D codes.
    """

    epsg: int | None
    wkt: str | None
    geographic: bool | None

    def __str__(self) -> str:
        return f"EPSG:{self.epsg}" if self.epsg is not None else _first_words(self.wkt or "")


def _first_words(text: str, n: int = 60) -> str:
    text = " ".join(text.split())
    return text if len(text) <= n else text[:n] + "…"


def parse_crs(text: str | os.PathLike) -> Crs:
    """A :class:`Crs` from ``"EPSG:N"`` (any case), a WKT1 or WKT2 string, or the path of a
    ``.prj`` file holding a WKT; ``InputError`` naming the value otherwise.

    ``N`` must be a projected or geographic 2D CRS of the EPSG dataset (:func:`epsg_kind`),
    which also says whether it is geographic; a WKT is read as it is, its code kept unchecked.

    >>> parse_crs("epsg:4326")
    Crs(epsg=4326, wkt=None, geographic=True)
    >>> parse_crs("EPSG:25832").geographic
    False
    >>> parse_crs("EPSG:5703")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    rectify.errors.InputError: EPSG:5703 is a vertical CRS; a map raster needs a projected ...
    >>> parse_crs('PROJCS["x",GEOGCS["WGS 84",AUTHORITY["EPSG","4326"]]]').epsg is None
    True
    """
    if isinstance(text, os.PathLike) or (isinstance(text, str) and
                                         text.strip().lower().endswith(".prj")):
        path = Path(text)
        return _parse_text(read_text(path, ".prj file").strip(), f"{path}: ")
    if not isinstance(text, str):
        raise InputError(f"CRS: expected EPSG:N, a WKT or a .prj file, got {text!r}")
    return _parse_text(text.strip(), "")


def _parse_text(text: str, where: str) -> Crs:
    match = _EPSG.fullmatch(text)
    if match:
        digits = match.group(1)
        if not digits.isascii() or not digits.isdigit() or not 0 < int(digits) < 2**31:
            raise InputError(f"{where}CRS {text!r}: expected EPSG:N with N a positive whole "
                             "number")
        return _epsg_crs(int(digits), where)
    if "[" not in text and "(" not in text:
        raise InputError(f"{where}CRS {_first_words(text)!r}: expected EPSG:N, a WKT or a "
                         ".prj file")
    root, children = _wkt_root(text, where)
    keyword = root.upper()
    if keyword in _GEOGRAPHIC_ROOTS:
        geographic = True
    elif keyword in _PROJECTED_ROOTS:
        geographic = False
    elif keyword in _GEODETIC_ROOTS:
        geographic = _geodetic_is_geographic(children)
    elif keyword in _OTHER_ROOTS:
        geographic = None
    else:
        raise InputError(f"{where}CRS WKT: unknown root keyword {root!r} in "
                         f"{_first_words(text)!r}")
    return Crs(_authority_code(children), text, geographic)


def _epsg_crs(code: int, where: str) -> Crs:
    """The :class:`Crs` of a bare EPSG code: ``InputError`` for a code that is no CRS in the
    dataset, or one a map raster cannot be in (vertical, compound, geocentric, 3D…)."""
    kind = epsg_kind(code)
    if kind is None:
        raise InputError(f"{where}EPSG:{code} is not a CRS in the EPSG dataset {EPSG_VERSION}")
    if kind not in MAP_KINDS:
        article = "an" if kind[0] in "aeiou" else "a"
        raise InputError(f"{where}EPSG:{code} is {article} {kind} CRS; a map raster needs a "
                         "projected or geographic 2D CRS")
    return Crs(code, None, kind == "geographic 2D")


_WKT_TOKEN = re.compile(r'\s*(?:("(?:[^"]|"")*")|([\[\(])|([\]\)])|(,)|([^\s,\[\]\(\)"]+))')


def _wkt_tree(text: str, where: str):
    """``(keyword, [children])`` of a WKT, a child being such a pair, a quoted string (its
    quotes kept) or a bare word or number; ``InputError`` for brackets that do not balance."""
    stack: list[tuple[str, list]] = [("", [])]
    closers = [""]  # the bracket each open node expects
    pos, last_word = 0, None
    while pos < len(text):
        m = _WKT_TOKEN.match(text, pos)
        if m is None or m.end() == pos:
            if text[pos:].strip():
                raise InputError(f"{where}CRS WKT: cannot read {text[pos:pos + 20]!r} at "
                                 f"character {pos + 1}")
            break
        pos = m.end()
        quoted, opening, closing, _comma, word = m.groups()
        if opening:
            if last_word is None:
                raise InputError(f"{where}CRS WKT: a bracket without a keyword at "
                                 f"character {m.start(2) + 1}")
            stack[-1][1].pop()
            stack.append((last_word, []))
            closers.append("]" if opening == "[" else ")")
        elif closing:
            if closing != closers[-1]:
                raise InputError(f"{where}CRS WKT: unbalanced brackets (an unexpected "
                                 f"{closing!r} at character {m.start(3) + 1})")
            closers.pop()
            node = stack.pop()
            stack[-1][1].append(node)
        elif quoted or word:
            stack[-1][1].append(quoted or word)
        last_word = word
    if len(stack) != 1:
        raise InputError(f"{where}CRS WKT: unbalanced brackets ({len(stack) - 1} not closed)")
    return stack[0][1]


def _wkt_root(text: str, where: str) -> tuple[str, list]:
    top = _wkt_tree(text, where)
    if len(top) != 1 or not isinstance(top[0], tuple):
        raise InputError(f"{where}CRS WKT: expected one KEYWORD[...] node, got "
                         f"{_first_words(text)!r}")
    return top[0]


def _unquote(value) -> str:
    return value[1:-1].replace('""', '"') if isinstance(value, str) and value[:1] == '"' \
        else str(value)


def _authority_code(children: list) -> int | None:
    """The EPSG code of a root node's own ``AUTHORITY`` or ``ID`` child, None without one."""
    for child in children:
        if isinstance(child, tuple) and child[0].upper() in ("AUTHORITY", "ID") and \
                len(child[1]) >= 2 and _unquote(child[1][0]).upper() == "EPSG":
            code = _unquote(child[1][1]).strip()
            if code.isascii() and code.isdigit() and 0 < int(code) < 2**31:
                return int(code)
    return None


def _geodetic_is_geographic(children: list) -> bool | None:
    """A WKT2 geodetic CRS is geographic with an ellipsoidal coordinate system."""
    for child in children:
        if isinstance(child, tuple) and child[0].upper() == "CS" and child[1]:
            kind = _unquote(child[1][0]).lower()
            return True if kind == "ellipsoidal" else False if kind == "cartesian" else None
    return None


def aux_xml(crs: Crs) -> str:
    """GDAL's PAM sidecar (``x.png.aux.xml``) holding the CRS: its WKT, or ``EPSG:N`` when
    only the code is known (GDAL reads the ``SRS`` element as user input, which takes both).

    No ``dataAxisToSRSAxisMapping`` attribute: without one GDAL takes the traditional GIS
    order (x is easting or longitude, as in our world files) for any CRS, where ``"1,2"``
    would put latitude first for EPSG:4326 (gcore/gdalpamdataset.cpp, ``XMLInit``).
    """
    text = crs.wkt if crs.wkt is not None else (
        f"EPSG:{crs.epsg}" if crs.epsg is not None else None)
    if text is None:
        raise InputError("aux.xml: the CRS has neither a WKT nor an EPSG code")
    # escaped by hand: xml.sax.saxutils imports urllib.request, 70 ms of every start-up
    text = text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    return f"<PAMDataset>\n  <SRS>{text}</SRS>\n</PAMDataset>\n"
