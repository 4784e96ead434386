"""Control-point sets and their three file formats: CSV, JSON and QGIS ``.points``.

Conventions
-----------
- Image coordinates ``(col, row)``: x right, y **down**, pixel centres at integer
  coordinates, origin at the centre of the top-left pixel (its corner is ``(-0.5, -0.5)``).
- Object coordinates: x right or east, y **up** or north, z up (3D).
- QGIS ``.points`` files count from the top-left pixel **corner**, y negative downwards
  (QGIS 3): ``col = sourceX - 0.5``, ``row = -sourceY - 0.5`` (all sourceY <= 0,
  ``qgis_rows="negative"``) or ``row = sourceY - 0.5`` (all >= 0, ``"positive"``); a file
  with both signs is refused, and files are written in the QGIS 3 convention.

Formats, by extension (case-insensitive), UTF-8 text read by :func:`rectify.files.read_text`:
``.csv`` (a header naming ``col``, ``row``, ``x``, ``y`` and optionally ``z``, ``name``,
``enabled``; ``,``-separated, or ``;``-separated with decimal commas), ``.json``
(``{"crs": ..., "points": [{"name", "image", "object", "enabled"}, ...]}``) and ``.points``
(QGIS Georeferencer, ``mapX,mapY,sourceX,sourceY,enable,dX,dY,residual``, points named
``P1``, ``P2``, ... by row); an optional first line ``#CRS: <text>`` in the line-based
formats. Values are written as ``repr`` and the half-pixel shift is exact decimal
arithmetic, so every format reads back the float64 values written. Details:
``docs/points.md``.
"""

from __future__ import annotations

import csv
import dataclasses
import decimal
import json
import math
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from rectify.errors import FileFormatError, InputError, OutputError
from rectify.files import read_text, write_text

__all__ = ["ControlPoints", "SUFFIXES", "read", "write", "parse_json", "read_survey",
           "json_kind"]

#: File extensions understood by :func:`read` and :func:`write`.
SUFFIXES = (".csv", ".json", ".points")

_QGIS_ROWS = ("negative", "positive")
_TRUE = frozenset({"1", "true", "yes"})
_FALSE = frozenset({"0", "false", "no"})
_CRS_PREFIX = "#crs:"
# Enough digits to add or subtract 0.5 exactly to any float64 written by repr()
# (at most 17 significant digits, decimal exponents -324 to 308).
_EXACT = decimal.Context(prec=1000)
_HALF = decimal.Decimal("0.5")


@dataclass(frozen=True, kw_only=True, eq=False, repr=False)
class ControlPoints:
    """A set of control points: image positions and the object points they show.

    Parameters
    ----------
    image : array_like, (N, 2)
        ``(col, row)``, pixel centres at integers, y down.
    object : array_like, (N, 2) or (N, 3)
        ``(x, y)`` or ``(x, y, z)``.
    names : sequence of str, optional
        Unique, non-empty, printable, without surrounding whitespace; default ``P1``...
    enabled : array_like of bool (or 0/1), (N,), optional
        Which points take part in a fit (default all).
    crs : str, optional
        CRS of the object coordinates, carried unchanged (stripped; empty means None).
    source : path, optional
        The file read, named in messages.
    qgis_rows : {"negative", "positive"}, optional
        The ``sourceY`` convention of a QGIS ``.points`` file.

    The arrays are read-only float64 (``enabled`` bool) copies; sets are equal when all
    fields are.
    """

    image: np.ndarray
    object: np.ndarray
    names: tuple[str, ...] = None  # type: ignore[assignment]
    enabled: np.ndarray = None  # type: ignore[assignment]
    crs: str | None = None
    source: Path | None = None
    qgis_rows: str | None = None

    def __post_init__(self) -> None:
        image, obj = _coordinates(self.image, self.object)
        names = _names(self.names, image.shape[0])
        enabled = _enabled_array(self.enabled, image.shape[0])
        crs = self.crs
        if crs is not None:
            if not isinstance(crs, str):
                raise InputError(f"expected the CRS as a str, got {type(crs).__name__}")
            crs = crs.strip() or None
        if self.qgis_rows not in (None, *_QGIS_ROWS):
            raise InputError("expected qgis_rows 'negative', 'positive' or None, got "
                             f"{self.qgis_rows!r}")
        source = None if self.source is None else Path(self.source)
        for array in (image, obj, enabled):
            array.setflags(write=False)
        for field, value in (("image", image), ("object", obj), ("names", names),
                             ("enabled", enabled), ("crs", crs), ("source", source)):
            object.__setattr__(self, field, value)

    @property
    def n(self) -> int:
        """Number of points, enabled or not."""
        return self.image.shape[0]

    @property
    def dim(self) -> int:
        """Dimension of the object points: 2 (plane) or 3 (space)."""
        return self.object.shape[1]

    def used(self) -> ControlPoints:
        """The enabled points, in their order, with the same ``crs``, ``source``, ``qgis_rows``."""
        keep = self.enabled
        return dataclasses.replace(self, image=self.image[keep], object=self.object[keep],
                                   names=tuple(name for name, k in zip(self.names, keep) if k),
                                   enabled=np.ones(int(keep.sum()), dtype=bool))

    def require(self, minimum: int, purpose: str | None = None) -> ControlPoints:
        """``self`` if at least ``minimum`` points are enabled, so that calls chain
        (``read(path).require(4).used()``); else an :class:`InputError` naming ``purpose``
        (default the 8- or 11-parameter mapping)."""
        count = int(self.enabled.sum())
        if count < minimum:
            if purpose is None:
                purpose = "the 8-parameter mapping" if self.dim == 2 else "the 11-parameter mapping"
            label = self.source if self.source is not None else "control points"
            noun = "control point" if count == 1 else "control points"
            raise InputError(f"{label}: {count} enabled {noun}, {purpose} needs at least {minimum}")
        return self

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ControlPoints):
            return NotImplemented
        scalars, arrays = ("names", "crs", "source", "qgis_rows"), ("image", "object", "enabled")
        return (all(getattr(self, k) == getattr(other, k) for k in scalars)
                and all(np.array_equal(getattr(self, k), getattr(other, k)) for k in arrays))

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        crs = self.crs if self.crs is None or len(self.crs) <= 40 else self.crs[:40] + "…"
        return (f"ControlPoints(n={self.n}, dim={self.dim}, enabled={int(self.enabled.sum())}, "
                f"names={self.names!r}, crs={crs!r}, source={self.source!r}, "
                f"qgis_rows={self.qgis_rows!r})")


# --------------------------------------------------------------------------- reading


def read(path: str | os.PathLike) -> ControlPoints:
    """Read a ``.csv``, ``.json`` or ``.points`` file, all points enabled or not, with
    ``source=path``, the file's ``crs`` and (``.points``) ``qgis_rows``.

    Raises
    ------
    InputError
        Unknown extension, or a file :func:`rectify.files.read_text` refuses.
    FileFormatError
        Malformed content; the message names the file, line and column (JSON: point, key).
    """
    path = Path(path)
    reader = {".csv": _read_csv, ".json": _read_json, ".points": _read_points}
    return reader[_suffix(path, InputError)](path, read_text(path, "control-point file"))


def _suffix(path: Path, error: type[Exception]) -> str:
    """The lower-case suffix of a control-point file, or ``error`` naming the others."""
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        got = f"extension {path.suffix!r}" if path.suffix else "no extension"
        raise error(f"{path}: control-point file with {got}, expected one of "
                    f"{', '.join(SUFFIXES)}")
    return suffix


def _read_csv(path: Path, text: str) -> ControlPoints:
    table = _Table.parse(path, text, _CSV_COLUMNS)
    rows = table.rows
    xyz = ("x", "y", "z") if rows[0].has("z") else ("x", "y")
    first_line: dict[str, int] = {}  # the names in order, each with its line
    for k, row in enumerate(rows):
        name = (row.has("name") and row.text("name")) or f"P{k + 1}"
        problem = _name_problem(name)
        if problem:
            raise FileFormatError(f"{row.where('name')}: {problem}")
        if name in first_line:
            raise FileFormatError(f"{row.where('name')}: duplicate name {name!r} (first on line "
                                  f"{first_line[name]})")
        first_line[name] = row.line
    return ControlPoints(
        image=np.array([[row.number("col"), row.number("row")] for row in rows]),
        object=np.array([[row.number(key) for key in xyz] for row in rows]),
        enabled=np.array([row.flag("enabled") if row.has("enabled") else True for row in rows]),
        names=tuple(first_line), crs=table.crs, source=path)


def _read_points(path: Path, text: str) -> ControlPoints:
    table = _Table.parse(path, text, _POINTS_COLUMNS)
    rows = table.rows
    obj = np.array([[row.number("mapx"), row.number("mapy")] for row in rows])
    source = np.array([[row.number("sourcex"), row.number("sourcey")] for row in rows])
    sign = np.sign(source[:, 1])
    if (sign < 0).any() and (sign > 0).any():
        below = [row.line for row, s in zip(rows, sign) if s < 0]
        above = [row.line for row, s in zip(rows, sign) if s > 0]
        raise FileFormatError(f"{path}: column {rows[0].header('sourcey')!r} has both signs "
                              f"(negative on {_lines(below)}, positive on {_lines(above)}); "
                              "expected all <= 0 (QGIS 3, rows counted negative downwards) or all "
                              ">= 0 (positive rows), every point inside the image")
    positive = bool((sign > 0).any())
    image = [[_from_qgis(row.text("sourcex")), _from_qgis(row.text("sourcey"), negate=not positive)]
             for row in rows]
    return ControlPoints(
        image=np.array(image), object=obj, crs=table.crs, source=path,
        enabled=np.array([row.flag("enable") if row.has("enable") else True for row in rows]),
        qgis_rows="positive" if positive else "negative")


def parse_json(text: str, where: str | os.PathLike) -> ControlPoints:
    """Control points from the text of a JSON points file, as :func:`read` reads one;
    messages name ``where``."""
    return _read_json(Path(where), text)


def read_survey(text: str, where: str | os.PathLike) -> dict[str, list[float]]:
    """Object coordinates by name, ``{name: [x, y(, z)]}``, from the text of a CSV of
    surveyed points (columns ``name,x,y[,z]``, read as the ``.csv`` points format is);
    messages name ``where`` and the line."""
    table = _Table.parse(Path(where), text, _SURVEY_COLUMNS)
    xyz = ("x", "y", "z") if table.rows and table.rows[0].has("z") else ("x", "y")
    found: dict[str, list[float]] = {}
    lines: dict[str, int] = {}
    for row in table.rows:
        name = row.text("name")
        if name in lines:
            raise FileFormatError(f"{where}, line {row.line}: the name {name!r} again (line "
                                  f"{lines[name]}): each surveyed point once")
        found[name], lines[name] = [row.number(k) for k in xyz], row.line
    return found


def _read_json(path: Path, text: str) -> ControlPoints:
    doc = _json_document(path, text)
    if not isinstance(doc, dict) or "points" not in doc:
        raise FileFormatError(f'{path}: expected a JSON object with a "points" list, got '
                              f"{json_kind(doc)}")
    crs = doc.get("crs")
    if crs is not None and not isinstance(crs, str):
        raise FileFormatError(f"{path}, key 'crs': expected a string or null, got "
                              f"{json_kind(crs)}")
    items = doc["points"]
    if not isinstance(items, list):
        raise FileFormatError(f"{path}, key 'points': expected a list, got {json_kind(items)}")
    if not items:
        raise FileFormatError(f"{path}, key 'points': no control points, the list is empty")
    image, obj, enabled = [], [], []
    first_index: dict[str, int] = {}  # the names in order, each with its position
    for i, item in enumerate(items):
        label = _json_name(path, i, item, first_index)
        image.append(_json_numbers(item, "image", (2,), label, "[col, row]"))
        if obj:
            dims, expected = (len(obj[0]),), f"{len(obj[0])} coordinates like points[0]"
        else:
            dims, expected = (2, 3), "[x, y] or [x, y, z]"
        obj.append(_json_numbers(item, "object", dims, label, expected))
        flag = item.get("enabled", True)
        if not isinstance(flag, bool):
            raise FileFormatError(f"{label}, key 'enabled': expected true or false, got "
                                  f"{json_kind(flag)}")
        enabled.append(flag)
    return ControlPoints(image=np.array(image), object=np.array(obj), names=tuple(first_index),
                         enabled=np.array(enabled, dtype=bool), crs=crs, source=path)


def _json_document(path: Path, text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise FileFormatError(f"{path}, line {e.lineno}, column {e.colno}: invalid JSON: "
                              f"{e.msg}") from None
    except RecursionError:
        raise FileFormatError(f"{path}: invalid JSON: nested too deeply") from None
    except ValueError:
        # json reads integers with int(), which refuses more digits than the interpreter's
        # limit (sys.get_int_max_str_digits())
        limit = sys.get_int_max_str_digits()
        found = re.search(rf"\d{{{limit + 1},}}", text)
        where = str(path)
        if found is not None:
            where += f", line {text.count(chr(10), 0, found.start()) + 1}"
        raise FileFormatError(f"{where}: an integer of more than {limit} digits, expected "
                              "coordinates as numbers of ordinary size") from None


def _json_name(path: Path, i: int, item: Any, first_index: dict[str, int]) -> str:
    """The label of ``points[i]`` for messages, its name checked and added to ``first_index``."""
    if not isinstance(item, dict):
        raise FileFormatError(f"{path}, points[{i}]: expected an object, got {json_kind(item)}")
    name = item.get("name", f"P{i + 1}")
    label = f"{path}, points[{i}]"
    if not isinstance(name, str):
        raise FileFormatError(f"{label}, key 'name': expected a string, got {json_kind(name)}")
    problem = _name_problem(name)
    if problem:
        raise FileFormatError(f"{label}, key 'name': {problem}")
    label = f"{label} ({name!r})"
    if name in first_index:
        raise FileFormatError(f"{label}, key 'name': duplicate name {name!r} (first at "
                              f"points[{first_index[name]}])")
    first_index[name] = i
    return label


# --------------------------------------------------------------------------- writing


def write(points: ControlPoints, path: str | os.PathLike, overwrite: bool = False, *,
          residuals: ArrayLike | None = None) -> Path:
    """Write a ``.csv``, ``.json`` or ``.points`` file atomically; returns the path.

    ``.points`` files hold 2D object points only, rows at or below the image's top edge
    (``row >= -0.5``) and no names; only they take ``residuals`` (N, 2), ``observed -
    fitted`` in pixels (default zeros). OutputError for an unknown extension or a file that
    exists without ``overwrite``; InputError for points the format cannot hold.
    """
    if not isinstance(points, ControlPoints):
        raise InputError(f"expected ControlPoints, got {type(points).__name__}")
    path = Path(path)
    suffix = _suffix(path, OutputError)
    if points.n == 0:
        raise InputError(f"{path}: no control points to write")
    if residuals is not None and suffix != ".points":
        raise InputError(f"{path}: residuals are written to .points files only, not {suffix}")
    if suffix == ".csv":
        text = _csv_text(points, path)
    elif suffix == ".json":
        text = _json_text(points)
    else:
        text = _points_text(points, path, residuals)
    return write_text(path, text, overwrite)


def _csv_text(points: ControlPoints, path: Path) -> str:
    lines = _crs_line(points, path)
    columns = ["name", "col", "row", "x", "y", "z"][: 5 + (points.dim == 3)] + ["enabled"]
    lines.append(",".join(columns))
    for name, ij, xyz, flag in zip(points.names, points.image, points.object, points.enabled):
        values = map(repr, [*ij.tolist(), *xyz.tolist()])
        lines.append(",".join([_quote(name), *values, "1" if flag else "0"]))
    return "\n".join(lines) + "\n"


def _json_text(points: ControlPoints) -> str:
    rows = [json.dumps({"name": name, "image": ij.tolist(), "object": xyz.tolist(),
                        "enabled": bool(flag)}, ensure_ascii=False)
            for name, ij, xyz, flag in zip(points.names, points.image, points.object,
                                           points.enabled)]
    head = "{\n"
    if points.crs is not None:
        head += f'  "crs": {json.dumps(points.crs, ensure_ascii=False)},\n'
    return head + '  "points": [\n    ' + ",\n    ".join(rows) + "\n  ]\n}\n"


def _points_text(points: ControlPoints, path: Path, residuals: ArrayLike | None) -> str:
    if points.dim != 2:
        raise InputError(f"{path}: QGIS .points files hold 2D object points, got 3D")
    above = np.flatnonzero(points.image[:, 1] < -0.5)
    if above.size:
        i = above[0]
        raise InputError(f"{path}: point {points.names[i]!r} has row "
                         f"{float(points.image[i, 1])!r}, above the image's top edge (row -0.5); a "
                         ".points file cannot hold it unambiguously")
    if residuals is None:
        res = None
    else:
        res = _float_array(residuals, "residuals")
        if res.shape != (points.n, 2):
            raise InputError(f"expected ({points.n}, 2) residuals, got {res.shape}")
        if not np.isfinite(res).all():
            raise InputError("expected finite residuals")
    lines = _crs_line(points, path)
    lines.append("mapX,mapY,sourceX,sourceY,enable,dX,dY,residual")
    for i in range(points.n):
        col, row = (float(v) for v in points.image[i])
        x, y = points.object[i].tolist()
        if res is None:
            dxy = "0,0,0"
        else:
            dx, dy = float(res[i, 0]), -float(res[i, 1])
            dxy = f"{dx!r},{dy!r},{math.hypot(dx, dy)!r}"
        source = f"{_to_qgis(col)},{_to_qgis(row, negate=True)}"
        lines.append(f"{x!r},{y!r},{source},{int(points.enabled[i])},{dxy}")
    return "\n".join(lines) + "\n"


def _crs_line(points: ControlPoints, path: Path) -> list[str]:
    if points.crs is None:
        return []
    if "\n" in points.crs or "\r" in points.crs:
        raise InputError(f"{path}: the CRS has line breaks, a {path.suffix} file holds it on one "
                         "line (write JSON, or pass the WKT on one line)")
    return [f"#CRS: {points.crs}"]


# --------------------------------------------------------------------------- helpers


@dataclass(frozen=True)
class _Columns:
    """The columns of a line-based format; ``semicolons``: a header with ``;`` and no ``,``
    makes the file ``;``-separated, with ``,`` (or ``.``) as the decimal point."""

    required: tuple[str, ...]
    optional: tuple[str, ...]
    aliases: dict[str, str]
    numbers: tuple[str, ...]
    semicolons: bool

    def key(self, cell: str) -> str | None:
        """The canonical name of a header cell, or None for a column that is ignored."""
        key = self.aliases.get(cell.lower(), cell.lower())
        return key if key in (*self.required, *self.optional) else None

    @property
    def layout(self) -> str:
        """``"col,row,x,y[,z][,name][,enabled]"``."""
        optional = "".join(f"[,{_case(k)}]" for k in self.optional)
        return ",".join(_case(k) for k in self.required) + optional

    @property
    def expected(self) -> str:
        """The separators and the decimal point the format takes, for messages."""
        text = f"','-separated columns {self.layout} with '.' as the decimal point"
        if self.semicolons:
            return text + ", or ';'-separated ones with ',' as the decimal point"
        return text + ", as QGIS writes them"


_CSV_COLUMNS = _Columns(required=("col", "row", "x", "y"), optional=("z", "name", "enabled"),
                        aliases={"enable": "enabled"},  # QGIS's spelling
                        numbers=("col", "row", "x", "y", "z"), semicolons=True)
_SURVEY_COLUMNS = _Columns(required=("name", "x", "y"), optional=("z",), aliases={},
                           numbers=("x", "y", "z"), semicolons=True)
_POINTS_COLUMNS = _Columns(
    required=("mapx", "mapy", "sourcex", "sourcey"), optional=("enable", "dx", "dy", "residual"),
    aliases={"pixelx": "sourcex", "pixely": "sourcey", "enabled": "enable"},  # QGIS 2
    numbers=("mapx", "mapy", "sourcex", "sourcey", "dx", "dy", "residual"), semicolons=False)

# Separators other than the file's own, tried to explain a header or row that does not
# split as expected; None stands for runs of whitespace.
_OTHER_SEPARATORS = ((",", "','"), (";", "';'"), ("\t", "tabs"), ("|", "'|'"), (None, "spaces"))
# A plain decimal number, as Python's float() reads it but without "_" and non-ASCII digits.
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?", re.ASCII)
_NON_FINITE = re.compile(r"[+-]?(?:nan|inf|infinity)", re.ASCII | re.IGNORECASE)
# A number with either decimal mark: what a header-less first row is made of.
_NUMBER_ANY_MARK = re.compile(r"[+-]?(?:\d+[.,]?\d*|[.,]\d+)(?:[eE][+-]?\d+)?", re.ASCII)
# The text before the first "#" outside double quotes (an unclosed quote runs to the end).
_BEFORE_COMMENT = re.compile(r'(?:[^"#]|"[^"]*(?:"|$))*')


@dataclass(frozen=True)
class _Table:
    """A ``,``- or ``;``-separated file: optional ``#CRS:`` line, header, rows (cells
    stripped, lines from 1); ``index`` maps canonical column names to cell positions."""

    path: Path
    crs: str | None
    header: list[str]
    index: dict[str, int]
    separator: str
    decimal: str
    rows: list[_Row]

    @classmethod
    def parse(cls, path: Path, text: str, columns: _Columns) -> _Table:
        """Split ``text`` into a checked header and rows of as many cells, or raise a
        :class:`FileFormatError` naming the file and the line."""
        lines = text.split("\n")
        crs = None
        if lines[0].strip().lower().startswith(_CRS_PREFIX):
            crs = lines[0].strip()[len(_CRS_PREFIX) :].strip() or None
            lines[0] = ""
        header_line, header, index, separator = 0, [], {}, ","
        cells_of: list[tuple[int, str, list[str]]] = []
        for number, line in enumerate(lines, start=1):
            content = _BEFORE_COMMENT.match(line).group().strip()
            if not content:
                continue
            if not header_line:
                unquoted = "".join(content.split('"')[::2])  # outside double quotes
                if columns.semicolons and ";" in unquoted and "," not in unquoted:
                    separator = ";"
                header_line = number
                header = _split(path, number, content, separator)
                index = _header_index(path, number, content, header, separator, columns)
                continue
            cells = _split(path, number, content, separator)
            if len(cells) != len(header):
                raise FileFormatError(_count_problem(path, number, content, cells, header_line,
                                                     header, index, separator, columns))
            cells_of.append((number, content, cells))
        if not header_line:
            raise FileFormatError(f"{path}: empty file, expected a header row naming the columns")
        if not cells_of:
            raise FileFormatError(f"{path}: no control points, only the header on line "
                                  f"{header_line}")
        rows: list[_Row] = []
        table = cls(path, crs, header, index, separator, ".", rows)
        rows.extend(_Row(table, number, cells) for number, _, cells in cells_of)
        if separator == ";":
            object.__setattr__(table, "decimal", table._decimal_mark(columns))
        return table

    def _decimal_mark(self, columns: _Columns) -> str:
        """The one decimal point, ``,`` or ``.``, of the numbers of a ``;``-separated file."""
        first: tuple[str, _Row, str] | None = None
        for row in self.rows:
            for key in columns.numbers:
                if not row.has(key):
                    continue
                text = row.text(key)
                marks = [ch for ch in text if ch in ".,"]
                if len(marks) > 1:
                    raise FileFormatError(f"{row.where(key)}: expected a number with at most one "
                                          f"decimal mark, got {text!r} (thousands separators are "
                                          "not read)")
                if not marks:
                    continue
                if first is None:
                    first = (marks[0], row, key)
                elif marks[0] != first[0]:
                    mark, row0, key0 = first
                    raise FileFormatError(f"{row.where(key)}: {marks[0]!r} as the decimal point in "
                                          f"{text!r}, but line {row0.line}, column "
                                          f"{row0.header(key0)!r} has {mark!r} "
                                          f"({row0.text(key0)!r}); expected one decimal point "
                                          "throughout a ';'-separated file")
        return first[0] if first else "."


def _split(path: Path, number: int, content: str, separator: str) -> list[str]:
    """The stripped cells of one line."""
    try:
        row = next(csv.reader([content], delimiter=separator, skipinitialspace=True))
    except csv.Error as e:
        raise FileFormatError(f"{path}, line {number}: {e}") from None
    return [c.strip() for c in row]


def _split_other(content: str, separator: str | None) -> list[str]:
    """``content`` split at ``separator`` (whitespace for None), ignoring quotes."""
    return [c.strip() for c in content.split(separator)]


def _header_index(path: Path, number: int, content: str, header: list[str], separator: str,
                  columns: _Columns) -> dict[str, int]:
    """Positions of the known columns in the header, or the reason it is not one."""
    index: dict[str, int] = {}
    for i, cell in enumerate(header):
        key = columns.key(cell)
        if key is None:
            continue
        if key in index:
            j = index[key]
            raise FileFormatError(f"{path}, line {number}: column {_case(key)!r} appears twice (as "
                                  f"{header[j]!r} in column {j + 1} and {cell!r} in column "
                                  f"{i + 1}), expected each column once")
        index[key] = i
    missing = [key for key in columns.required if key not in index]
    if missing:
        raise FileFormatError(_header_problem(f"{path}, line {number}", content, header, index,
                                              separator, columns, missing))
    return index


def _header_problem(where: str, content: str, header: list[str], index: dict[str, int],
                    separator: str, columns: _Columns, missing: list[str]) -> str:
    """Why a header lacks required columns: numbers, another separator, or just missing."""
    shown = _shown(content)
    for other, _ in _OTHER_SEPARATORS:
        if all(_NUMBER_ANY_MARK.fullmatch(c) for c in _split_other(content, other)):
            return (f"{where}: the first row {shown} holds numbers, not column names; expected "
                    f"a header row first, naming the columns {columns.layout}")
    for other, label in _OTHER_SEPARATORS:
        if other == separator:
            continue
        cells = _split_other(content, other)
        keys = {columns.key(c) for c in cells} - {None}
        if len(cells) > 1 and len(keys & set(columns.required)) > len(index):
            if other == ";" and columns.semicolons:
                return (f"{where}: the header {shown} holds both ';' and ',', expected "
                        f"{columns.expected} (a ';'-separated file has no ',' in its header)")
            hint = {";": " (a spreadsheet's decimal-comma export?)",
                    "\t": " (a spreadsheet's tab-separated export?)"}.get(other, "")
            return (f"{where}: the header {shown} is separated by {label}, expected "
                    f"{columns.expected}{hint}")
    return (f"{where}: missing column(s) {', '.join(repr(_case(k)) for k in missing)} (found "
            f"{', '.join(repr(c) for c in header)}); expected "
            f"{', '.join(map(_case, columns.required))} and optionally "
            f"{', '.join(map(_case, columns.optional))}")


def _count_problem(path: Path, number: int, content: str, cells: list[str], header_line: int,
                   header: list[str], index: dict[str, int], separator: str,
                   columns: _Columns) -> str:
    """Why a row has another number of cells than the header, as well as can be told."""
    where = f"{path}, line {number}"
    size = len(header)
    if separator == ",":
        if _split_decimal_commas(cells, index, size, columns):
            other = ("or a ';'-separated file, header included" if columns.semicolons
                     else "as QGIS writes it")
            return (f"{where}: {len(cells)} fields where the header on line {header_line} has "
                    f"{size} ({_shown(content)}); numbers with decimal commas? expected '.' as "
                    f"the decimal point ({other})")
    for other, label in _OTHER_SEPARATORS:
        if other == separator or (other is None and len(cells) > 1):
            continue
        if other is None or other in content:
            if len(_split_other(content, other)) == size:
                return (f"{where}: separated by {label} unlike the header on line {header_line}, "
                        f"expected {size} {separator!r}-separated fields as in the header")
    return (f"{where}: expected {size} fields as in the header on line {header_line}, "
            f"got {len(cells)}")


def _split_decimal_commas(cells: list[str], index: dict[str, int], size: int,
                          columns: _Columns) -> bool:
    """Whether joining some neighbours ``integer``, ``digits`` of ``cells`` back with a comma
    gives the header's ``size`` cells with a plain number in every number column."""
    n = len(cells)
    if not size < n <= 2 * size:
        return False
    numeric = {i for key, i in index.items() if key in columns.numbers}
    plain = [bool(_NUMBER.fullmatch(c)) for c in cells]
    joinable = [
        i + 1 < n
        and bool(re.fullmatch(r"[+-]?\d+", cells[i], re.ASCII))
        and bool(re.fullmatch(r"\d+(?:[eE][+-]?\d+)?", cells[i + 1], re.ASCII))
        for i in range(n)
    ]
    # fits[i][j]: cells[i:] can fill columns j, j+1, ... of the header exactly.
    fits = [[False] * (size + 1) for _ in range(n + 2)]
    fits[n][size] = True
    for i in range(n - 1, -1, -1):
        for j in range(size - 1, -1, -1):
            alone = fits[i + 1][j + 1] and (plain[i] or j not in numeric)
            joined = j in numeric and joinable[i] and fits[i + 2][j + 1]
            fits[i][j] = alone or joined
    return fits[0][0]


def _clip(text: str) -> str:
    """``text`` shortened to about 60 characters for a message."""
    return text if len(text) <= 60 else text[:57] + "..."


def _shown(text: str) -> str:
    return repr(_clip(text))


@dataclass(frozen=True)
class _Row:
    """One data row of a :class:`_Table`, its cells looked up by canonical column name."""

    table: _Table
    line: int
    cells: list[str]

    def has(self, key: str) -> bool:
        return key in self.table.index

    def header(self, key: str) -> str:
        """The column's name as the file spells it."""
        return self.table.header[self.table.index[key]]

    def where(self, key: str) -> str:
        """``"points.csv, line 4, column 'x'"``."""
        return f"{self.table.path}, line {self.line}, column {self.header(key)!r}"

    def text(self, key: str) -> str:
        return self.cells[self.table.index[key]]

    def number(self, key: str) -> float:
        """The cell's finite float value, or a :class:`FileFormatError` naming the cell."""
        text = self.text(key)
        plain = text.replace(",", ".") if self.table.decimal == "," else text
        if not _NUMBER.fullmatch(plain):
            if _NON_FINITE.fullmatch(plain):
                raise FileFormatError(f"{self.where(key)}: expected a finite number, got {text!r}")
            if "," in text and self.table.separator == ",":
                raise FileFormatError(f"{self.where(key)}: expected a number with '.' as the "
                                      f"decimal point, got {text!r}")
            raise FileFormatError(f"{self.where(key)}: expected a number, got {text!r}")
        value = float(plain)
        if not math.isfinite(value):
            raise FileFormatError(f"{self.where(key)}: expected a finite number, got {text!r}")
        return value

    def flag(self, key: str) -> bool:
        """The cell's truth value: 1/0, true/false or yes/no (any case)."""
        text = self.text(key).lower()
        if text in _TRUE:
            return True
        if text in _FALSE:
            return False
        raise FileFormatError(f"{self.where(key)}: expected 1 or 0 (true/false, yes/no), got "
                              f"{self.text(key)!r}")


_CANONICAL = {"mapx": "mapX", "mapy": "mapY", "sourcex": "sourceX", "sourcey": "sourceY",
              "dx": "dX", "dy": "dY"}


def _case(key: str) -> str:
    return _CANONICAL.get(key, key)


def _from_qgis(text: str, negate: bool = False) -> float:
    """``±text - 0.5`` for a QGIS corner coordinate, exact in decimal, rounded once."""
    value = decimal.Decimal(text)
    return float(_EXACT.subtract(value.copy_negate() if negate else value, _HALF))


def _to_qgis(value: float, negate: bool = False) -> str:
    """``±(value + 0.5)`` applied exactly to ``repr(value)``: :func:`_from_qgis` reads it back."""
    shifted = _EXACT.add(decimal.Decimal(repr(float(value))), _HALF)
    return format(shifted.copy_negate() if negate else shifted, "f")


def _quote(name: str) -> str:
    """Quote a CSV name that holds a comma, a quote or a comment sign."""
    if any(ch in name for ch in ',"#'):
        return '"' + name.replace('"', '""') + '"'
    return name


def _name_problem(name: str) -> str | None:
    """Why ``name`` is not a valid point name, or None."""
    if not name:
        return "expected a non-empty name"
    if name != name.strip() or not name.isprintable():
        return f"expected a printable name without surrounding whitespace, got {name!r}"
    return None


def _lines(numbers: list[int]) -> str:
    shown = ", ".join(str(n) for n in numbers[:5])
    more = f" and {len(numbers) - 5} more" if len(numbers) > 5 else ""
    return f"line{'s' if len(numbers) > 1 else ''} {shown}{more}"


def _float_array(values: ArrayLike, what: str) -> np.ndarray:
    try:
        return np.array(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"expected numbers as {what}, got {values!r}") from None


def _coordinates(image: ArrayLike, obj: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    image = _float_array(image, "image points")
    obj = _float_array(obj, "object points")
    if image.ndim != 2 or image.shape[1] != 2:
        raise InputError(f"expected (N, 2) image points, got {image.shape}")
    n = image.shape[0]
    if obj.ndim != 2 or obj.shape[1] not in (2, 3):
        raise InputError(f"expected (N, 2) or (N, 3) object points, got {obj.shape}")
    if obj.shape[0] != n:
        raise InputError(f"expected {n} object points like the image points, got {obj.shape[0]}")
    for label, values in (("image", image), ("object", obj)):
        bad = np.flatnonzero(~np.isfinite(values).all(axis=1))
        if bad.size:
            raise InputError(f"expected finite {label} coordinates, got "
                             f"{values[bad[0]].tolist()} at point {bad[0]}")
    return image, obj


def _names(names, n: int) -> tuple[str, ...]:
    if isinstance(names, str):
        raise InputError(f"expected a sequence of names, got the str {names!r}")
    names = tuple(f"P{i + 1}" for i in range(n)) if names is None else tuple(names)
    if not all(isinstance(name, str) for name in names):
        raise InputError(f"expected str names, got {names!r}")
    if len(names) != n:
        raise InputError(f"expected {n} names, got {len(names)}")
    for name in names:
        problem = _name_problem(name)
        if problem:
            raise InputError(problem)
    seen: dict[str, int] = {}
    for i, name in enumerate(names):
        if name in seen:
            raise InputError(f"duplicate name {name!r} at points {seen[name]} and {i}")
        seen[name] = i
    return names


def _enabled_array(values: ArrayLike | None, n: int) -> np.ndarray:
    if values is None:
        return np.ones(n, dtype=bool)
    array = np.array(values)
    if array.shape != (n,):
        raise InputError(f"expected ({n},) enabled flags, got {array.shape}")
    if array.dtype != bool:
        if array.dtype.kind not in "iuf" or not np.isin(array, (0, 1)).all():
            raise InputError(f"expected bool or 0/1 enabled flags, got {array.tolist()}")
        array = array.astype(bool)
    return array


def _json_numbers(item: dict[str, Any], key: str, sizes: tuple[int, ...], label: str,
                  expected: str) -> list[float]:
    if key not in item:
        raise FileFormatError(f"{label}: missing key {key!r}, expected {expected}")
    value = item[key]
    where = f"{label}, key {key!r}"
    if not isinstance(value, list) or len(value) not in sizes:
        raise FileFormatError(f"{where}: expected {expected}, got {_json_text_of(value)}")
    numbers = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise FileFormatError(f"{where}: expected numbers, got {_json_text_of(value)}")
        try:
            f = float(v)
        except OverflowError:
            f = math.inf
        if not math.isfinite(f):
            raise FileFormatError(f"{where}: expected finite numbers, got {_json_text_of(value)}")
        numbers.append(f)
    return numbers


def json_kind(value: object) -> str:
    """How a JSON value is named in messages: "an object", "a list", "null", …"""
    kinds: dict[type, str] = {dict: "an object", list: "a list", str: "a string",
                              bool: "a boolean", int: "a number", float: "a number",
                              type(None): "null"}
    return kinds.get(type(value), type(value).__name__)


def _json_text_of(value: object) -> str:
    return _clip(json.dumps(value, ensure_ascii=False))
