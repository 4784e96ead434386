"""What the page edits: one image, its control points, their fit and the rectified preview.

Conventions
-----------
- Points travel as in the JSON control-point format (``docs/points.md``):
  ``{"name", "image": [col, row], "object": [x, y(, z)], "enabled"}``, image coordinates
  ``(col, row)`` with pixel centres at integers and y down, on the image **as shown** (EXIF
  orientation applied) unless the session reads or writes QGIS ``.points`` files, which
  refer to the stored pixels (as ``rectify warp`` reads them). A point just placed may
  have ``"object": null``: it is kept but takes no part in the fit until measured.
- The fit is the library's: :func:`rectify.jobs.solve_points`, the report ``rectify solve
  --json`` prints.
- The preview is ``rectify warp``'s own path: the grid of :func:`rectify.jobs.plan_grid`
  (extent of the points, ``width`` pixels across) warped by :func:`rectify.jobs.warp_pixels`
  from a decode reduced as the warp itself would reduce it; for a large image (decoded
  apart, :attr:`~rectify.pick.tiles.TileSource.separate`) reduced instead from the pixels
  the server holds (:func:`~rectify.image.codecs.reduce_area`, ``read_image``'s reduction
  of formats other than JPEG): a second decode would hold the file and a reduced copy
  besides the image, and the server's memory would pass twice the image.
"""

from __future__ import annotations

import dataclasses
import json
import os
import threading
from pathlib import Path

import numpy as np

from rectify import points as points_io
from rectify.errors import DegenerateError, InputError, OutputError
from rectify.image.codecs import DEFAULT_MAX_PIXELS, Image, image_size, read_image, reduce_area
from rectify.pick.folder import Folder, PathRefused
from rectify.pick.tiles import TileSource, display_bytes
from rectify.points import json_kind

__all__ = ["PickSession", "NoFit", "Exists", "MAX_POINTS", "PREVIEW_WIDTHS"]

#: Most control points a session holds.
MAX_POINTS = 10_000
#: A reduced decode for the preview is kept if at most this many bytes (as 8-bit RGB).
KEEP_REDUCED = 16 << 20
#: Preview widths accepted, in pixels.
PREVIEW_WIDTHS = (16, 2048)

class NoFit(InputError):
    """The points determine no mapping yet (too few, degenerate, not measured)."""


class Exists(OutputError):
    """The file to save exists, and the page has not confirmed replacing it."""


def parse_points(doc, where: str = "request") -> tuple[list[dict], points_io.ControlPoints | None]:
    """The points of a request ``{"points": [...]}``, checked as the JSON file format checks
    them (messages name ``where`` and ``points[i]``): every point as plain data, and the
    measured ones (``object`` not null) as ControlPoints (None when there are none)."""
    if not isinstance(doc, dict) or not isinstance(doc.get("points"), list):
        got = json_kind(doc.get("points") if isinstance(doc, dict) else doc)
        raise InputError(f'{where}: expected {{"points": [...]}}, a list, got {got}')
    items = doc["points"]
    if len(items) > MAX_POINTS:
        raise InputError(f"{where}: {len(items)} points, at most {MAX_POINTS}")
    for i, item in enumerate(items):
        if not isinstance(item, dict):
            raise InputError(f"{where}, points[{i}]: expected an object, got {json_kind(item)}")
    measured = [i for i, item in enumerate(items) if item.get("object") is not None]
    if not items:
        return [], None
    # pending points borrow a measured point's object so that the file format's checks
    # (names, numbers, the same dimension throughout) name every point by its position
    stand_in = items[measured[0]]["object"] if measured else [0.0, 0.0]
    checked = [item if item.get("object") is not None else {**item, "object": stand_in}
               for item in items]
    pts = points_io.parse_json(json.dumps({"points": checked}), where)
    has_object = set(measured)
    rows = [{"name": pts.names[i], "image": pts.image[i].tolist(),
             "object": pts.object[i].tolist() if i in has_object else None,
             "enabled": bool(pts.enabled[i])} for i in range(pts.n)]
    if not measured:
        return rows, None
    keep = np.array(measured)
    return rows, points_io.ControlPoints(
        image=pts.image[keep], object=pts.object[keep], names=[pts.names[i] for i in measured],
        enabled=pts.enabled[keep])


def points_rows(pts: points_io.ControlPoints) -> list[dict]:
    """ControlPoints as the page's plain data."""
    return [{"name": name, "image": ij.tolist(), "object": xyz.tolist(), "enabled": bool(on)}
            for name, ij, xyz, on in zip(pts.names, pts.image, pts.object, pts.enabled)]


def solve_points(pts: points_io.ControlPoints) -> tuple[dict, object]:
    """The ``rectify solve --json`` report of ``pts`` (no lens) and its mapping;
    :class:`NoFit` when there is none."""
    from rectify.jobs import solve_points as solve

    try:
        report, fit = solve(pts)
    except (InputError, DegenerateError) as exc:
        raise NoFit(str(exc)) from None
    return report, fit.mapping


class PickSession:
    """An image and the control points picked on it, for the server to serve.

    ``image``: the photograph or scan; ``points``: a control-point file to start from
    (anywhere); ``output``: where saving goes by default (inside ``root``; default the
    ``points`` file if it is inside, else its name or the image's name with ``.csv`` in
    ``root``); ``root``: the only folder the page reads and writes (default the current
    one). Thread-safe.
    """

    def __init__(self, image: str | os.PathLike, points: str | os.PathLike | None = None, *,
                 output: str | os.PathLike | None = None, root: str | os.PathLike = ".",
                 max_pixels: int | None = DEFAULT_MAX_PIXELS):
        self.folder = Folder(root)
        self.image_path = Path(image)
        start = None if points is None else points_io.read(points)
        self.output = self._output(output, points)
        # QGIS files refer to the stored pixels, every other format to the image as shown
        qgis = start.qgis_rows is not None if start else self.output.suffix.lower() == ".points"
        self.ignore_exif = qgis
        self.size = image_size(image, ignore_exif=qgis)
        self.max_pixels = max_pixels
        self.tiles = TileSource(image, self.size, ignore_exif=qgis, max_pixels=max_pixels)
        self._lock = threading.Lock()
        self._reduced: dict[int, Image] = {self.tiles.overview.scale: self.tiles.overview}
        self._rows: list[dict] = []
        self._pts: points_io.ControlPoints | None = None
        self._mapping = None
        # files this session wrote, by their state then: replaced without asking while unchanged
        self._written: dict[Path, tuple] = {}
        self.crs = None if start is None else start.crs
        self.version = 0
        if start is not None:
            self._set(points_rows(start), start)

    def _output(self, output, points) -> Path:
        """Where the page saves by default: ``output``, else the points file when it can be
        written in the folder, else its name or the image's with ``.csv`` in the folder."""
        if output is not None:
            return self.folder.resolve(os.fspath(output), writing=True)
        names = [] if points is None else [points, Path(points).name]
        for name in [*names, self.image_path.with_suffix(".csv").name]:
            try:
                return self.folder.resolve(os.fspath(name), writing=True)
            except PathRefused:  # a link, or outside: the next one
                continue
        raise PathRefused(f"{self.image_path.with_suffix('.csv').name}: cannot be saved in "
                          f"{self.folder.root}; give -o")

    # ------------------------------------------------------------------ state

    def state(self) -> dict:
        """``{"image": {...}, "points": [...], "output", "report"}``: what the page starts
        from (``report`` None when there is no fit)."""
        with self._lock:
            rows, report = list(self._rows), self._report_or_error()
        width, height = self.size
        orientation = 1 if self.ignore_exif else (self.tiles.overview.orientation or 1)
        return {"image": {"width": width, "height": height, "name": self.image_path.name,
                          "orientation": orientation, "stored_pixels": self.ignore_exif,
                          **self.tiles.describe()},
                "points": rows, "output": self.folder.shown(self.output), "folder":
                str(self.folder.root), "version": self.version, "report": report}

    def _report_or_error(self) -> dict:
        try:
            return self._report()
        except NoFit as exc:
            return {"error": str(exc)}

    def _report(self) -> dict:
        if self._pts is None:
            raise NoFit("no measured control points yet (a point needs object coordinates)")
        report, self._mapping = solve_points(self._with_source(self._pts))
        return report

    def _with_source(self, pts: points_io.ControlPoints) -> points_io.ControlPoints:
        qgis = "negative" if self.output.suffix.lower() == ".points" else None
        return dataclasses.replace(pts, source=Path(self.folder.shown(self.output)),
                                   crs=self.crs, qgis_rows=qgis)

    def _set(self, rows: list[dict], pts: points_io.ControlPoints | None) -> None:
        self._rows, self._pts, self._mapping = rows, pts, None
        self.version += 1

    def set_points(self, doc) -> dict:
        """Replace the points by those of ``doc`` (``{"points": [...]}``) and answer their
        fit report (:class:`NoFit` when there is none: the points are kept)."""
        rows, pts = parse_points(doc)
        with self._lock:
            self._set(rows, pts)
            report = self._report()
        _release_freed_memory()
        return report

    # ------------------------------------------------------------------ preview

    def preview(self, width: int) -> bytes:
        """The rectified image as PNG, ``width`` pixels across (:data:`PREVIEW_WIDTHS`)."""
        from rectify.jobs import WarpOptions, plan_grid, warp_pixels
        from rectify.warp import GridOptions, reduction_factor

        lo, hi = PREVIEW_WIDTHS
        if not lo <= width <= hi:
            raise InputError(f"preview width {width}: expected {lo} to {hi} pixels")
        with self._lock:
            if self._mapping is None:
                self._report()
            mapping, pts = self._mapping, self._pts.used()
        if pts.dim != 2:
            raise NoFit("the preview rectifies onto a plane: it needs 2D object points")
        grid = plan_grid(mapping, pts, GridOptions(extent="points", size=(width, None)),
                          self.size)
        options = WarpOptions(ignore_exif=self.ignore_exif, max_pixels=self.max_pixels)
        sign = float(mapping.front_sign)
        factor = reduction_factor(mapping.matrix @ grid.object_from_grid,
                                  (grid.height, grid.width), valid_sign=sign)
        pixels, _ = warp_pixels(self._decoded(factor), mapping.matrix, grid, "preview.png",
                                options, valid_sign=sign)
        _release_freed_memory()
        return display_bytes(pixels, ".png")

    def _decoded(self, factor: int) -> Image | Path:
        """The image as decoded at ``factor`` for the warp: the full one, the overview, a
        reduction of the full one for a large image (module notes), or a reduced decode kept
        when at most :data:`KEEP_REDUCED` bytes or a sixteenth of the full image, else the
        file (read by the warp each time)."""
        if factor == 1:
            return self.tiles.full(timeout=120)
        with self._lock:
            if factor in self._reduced:
                return self._reduced[factor]
        if self.tiles.separate:
            full = self.tiles.full(timeout=120)
            return dataclasses.replace(full, pixels=reduce_area(full.pixels, factor),
                                       scale=factor)
        width, height = self.size
        keep = factor >= 4 or width * height * 3 // factor ** 2 <= KEEP_REDUCED
        with self._lock:
            if factor not in self._reduced and keep:
                self._reduced[factor] = read_image(self.image_path, ignore_exif=self.ignore_exif,
                                                   reduce=factor, max_pixels=self.max_pixels)
            return self._reduced.get(factor, self.image_path)

    # ------------------------------------------------------------------ files

    def save(self, path=None, overwrite: bool = False) -> dict:
        """Write the points to ``path`` (default :attr:`output`) inside the folder, by its
        extension; :class:`Exists` when it exists and ``overwrite`` is false."""
        target = self.output if path is None else self.folder.resolve(path, writing=True)
        with self._lock:
            rows, pts = list(self._rows), self._pts
        pending = [r["name"] for r in rows if r["object"] is None]
        if pending:
            raise InputError(f"{self.folder.shown(target)}: points without object coordinates "
                             f"({', '.join(pending[:5])}{', …' if len(pending) > 5 else ''}); "
                             "measure or delete them first")
        if pts is None:
            raise InputError(f"{self.folder.shown(target)}: no control points to save")
        self._check_frame(target)
        mine = target in self._written and self._written[target] == _file_state(target)
        if os.path.lexists(target) and not (overwrite or mine):
            raise Exists(f"{self.folder.shown(target)}: exists already")
        points_io.write(dataclasses.replace(pts, crs=self.crs), target,
                        overwrite=overwrite or mine)
        self._written[target] = _file_state(target)
        self.output = target
        return {"saved": self.folder.shown(target), "points": len(rows)}

    def _check_frame(self, target: Path) -> None:
        qgis = target.suffix.lower() == ".points"
        if qgis != self.ignore_exif and self.tiles.overview.exif.orientation not in (None, 1):
            frame = "stored pixels" if self.ignore_exif else "image as shown"
            raise InputError(
                f"{self.folder.shown(target)}: these points refer to the {frame} (EXIF "
                f"orientation {self.tiles.overview.exif.orientation}), which a "
                f"{'.points' if qgis else target.suffix} file does not; save as "
                f"{'.csv or .json' if qgis else '.points'}")

    def load(self, path) -> dict:
        """Replace the points by those of a control-point file inside the folder."""
        source = self.folder.resolve(path)
        pts = points_io.read(source)
        if (pts.qgis_rows is not None) != self.ignore_exif:
            self._check_frame(source)
        with self._lock:
            self._set(points_rows(pts), pts)
            self.crs = pts.crs
        return self.state()

    def survey(self, path=None, text: str | None = None) -> dict:
        """Object coordinates by name from a CSV of surveyed points (``name,x,y[,z]``): a
        file inside the folder, or its ``text``. Answers ``{"coordinates": {name: [x, y(,
        z)]}}``; the page applies them to the points of the same names."""
        if (path is None) == (text is None):
            raise InputError('expected "path" or "text" of a CSV of surveyed points')
        if text is None:
            where = self.folder.resolve(path)
            from rectify.files import read_text
            text = read_text(where, "CSV of surveyed points")
        elif not isinstance(text, str):
            raise InputError(f'"text": expected a string, got {json_kind(text)}')
        else:
            where = Path("surveyed points")
        return {"coordinates": points_io.read_survey(text, where)}


def _release_freed_memory() -> None:
    """Hand the heap that a fit or a preview freed back to the system (glibc's
    ``malloc_trim``): the server's resident memory stays near the image it holds."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):  # not glibc
        pass


def _file_state(path: Path) -> tuple | None:
    """``(device, inode, size, mtime_ns)`` of a file, None when there is none."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns
