"""The 11-parameter mapping put to work: rectification onto a plane of a 3D scene, and
orthophotos over a terrain model with their occlusions.

Conventions
-----------
- Object frame x right or east, y up or north, z up; image ``(col, row)``, y **down**,
  pixel centres at integers, origin at the centre of the top-left pixel.
- The 11-parameter mapping runs object → image (the paper, *Projective Mapping*):
  ``[f, h, 1]ᵀ ∝ P [xᵀ, 1]ᵀ``, ``P = mapping.matrix`` (3, 4), ``P[2, 3] = 1``;
  ``front_sign · (1 + cᵀx) > 0`` in front of the camera.
- A **plane** is ``X(u, v) = o + u e_u + v e_v`` with orthonormal ``e_u, e_v``; its front is
  the side of ``n = e_u × e_v``, from where u runs right and v up. A plane rectification's
  :class:`~rectify.warp.OutputGrid` is in plane coordinates, output x = u, y = v:

  ============  ==========  ==========  ==================================================
  plane         (u, v)      normal      seen from
  ============  ==========  ==========  ==================================================
  ``y=C``       (x, z)      (0, −1, 0)  the south (−y): a façade facing south
  ``x=C``       (y, z)      (1, 0, 0)   the east (+x): a façade facing east
  ``z=C``       (x, y)      (0, 0, 1)   above: the ground, (u, v) are map coordinates
  ============  ==========  ==========  ==================================================

  or a plane through three points ``p0`` (origin), ``p1`` (on +u), ``p2`` (on the +v side).
- An **orthophoto** is an :class:`~rectify.warp.OutputGrid` in the object's (x, y), north
  up: each pixel centre is lifted to the terrain ``z = Z(x, y)`` of a :class:`Dem` and
  mapped into the image through the 11 parameters.

References
----------
- G. Hoffmann, *Euler Angles and Projections*, sections *Camera Angles*, *Orthogonal
  Projection* and *Projective Mapping* (the paper).
- A. F. Habib, E.-M. Kim, C.-J. Kim (2007), New methodologies for true orthophoto
  generation. Photogrammetric Engineering & Remote Sensing 73(1), 25-36,
  doi:10.14358/PERS.73.1.25 (the angle-based radial sweep for occlusions).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tifffile

from rectify import resection, sampler, warp
from rectify.errors import DegenerateError, FileFormatError, InputError
from rectify.files import check_regular_file
from rectify.georef import Crs, GeoTransform, parse_crs, read_world_file
from rectify.image.codecs import DEFAULT_MAX_PIXELS, megapixels, read_image
from rectify.image.geotiff import read_georeferencing
from rectify.lens import Lens
from rectify.projective import ProjectiveMapping
from rectify.warp import GridOptions, OutputGrid

__all__ = ["Plane", "plane_homography", "check_plane_view", "plan_plane_grid", "Dem",
           "OrthoStats", "orthorectify_array", "plan_dem_grid", "dem_reduction"]

#: A plane is seen edge-on below this sine (0.57°): the image would stretch 100 times.
EDGE_ON_SINE = 0.01
#: Control points within this fraction of their box's diagonal of a plane lie on it.
NEAR_PLANE = 0.02
#: Output tile edge of the orthophoto remap: 30 MB a tile, 50 MB with the visibility test.
DEFAULT_ORTHO_TILE = 512
#: Most samples of the occlusion sweep's polar grid (:class:`_Horizon`), 64 MB.
_HORIZON_SAMPLES = 8_000_000




def _points3(value: Any, name: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected (N, 3) numbers, got {value!r}") from None
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"{name}: expected (N, 3) object points, got shape {arr.shape}")
    return arr


def _box(uv: np.ndarray) -> tuple[float, float, float, float]:
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


# --------------------------------------------------------------------------- planes

_AXIS_PLANES = {  # axis: (u axis, v axis); normal = u × v
    "x": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "y": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "z": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
}
_AXIS_SPEC = re.compile(r"^\s*([xyz])\s*=\s*(\S+)\s*$", re.IGNORECASE)
_PLANE_SYNTAX = ("expected x=C, y=C or z=C (C a number or 'mean'), or three points "
                 "X,Y,Z:X,Y,Z:X,Y,Z (origin, a point on +u, a point on the +v side)")


def parse_plane_spec(text: str) -> tuple:
    """``(axis, C)`` for ``x=C`` (C a float or ``"mean"``), or ``(p0, p1, p2)``."""
    m = _AXIS_SPEC.match(text) if isinstance(text, str) else None
    if m and m.group(2).lower() == "mean":
        return (m.group(1).lower(), "mean")
    with contextlib.suppress(ValueError, AttributeError):
        if m and math.isfinite(float(m.group(2))):
            return (m.group(1).lower(), float(m.group(2)))
        pts = tuple(tuple(float(v) for v in part.split(",")) for part in text.split(":"))
        if len(pts) == 3 and all(len(p) == 3 and all(map(math.isfinite, p)) for p in pts):
            return pts
    raise InputError(f"plane: {_PLANE_SYNTAX}, got {text!r}")


@dataclass(frozen=True)
class Plane:
    """A plane of the object with its own frame, ``X(u, v) = o + u e_u + v e_v``; ``name``
    is how it was given (``"y=2"``), for messages."""

    origin: tuple[float, float, float]
    u_axis: tuple[float, float, float]
    v_axis: tuple[float, float, float]
    name: str = ""

    def __post_init__(self) -> None:
        o = resection.vector3(self.origin, "plane origin")
        eu = resection.vector3(self.u_axis, "plane u axis")
        ev = resection.vector3(self.v_axis, "plane v axis")
        if (abs(np.linalg.norm(eu) - 1) > 1e-9 or abs(np.linalg.norm(ev) - 1) > 1e-9
                or abs(eu @ ev) > 1e-9):
            raise InputError(f"plane axes must be orthonormal, got {eu.tolist()}, {ev.tolist()}")
        for name, value in (("origin", o), ("u_axis", eu), ("v_axis", ev)):
            object.__setattr__(self, name, tuple(float(v) for v in value))

    @classmethod
    def axis(cls, axis: str, value: float) -> Plane:
        """The plane ``x = C``, ``y = C`` or ``z = C`` with the axes of the module table."""
        key = str(axis).lower()
        if key not in _AXIS_PLANES:
            raise InputError(f"plane: expected axis x, y or z, got {axis!r}")
        value = float(value)
        if not math.isfinite(value):
            raise InputError(f"plane {key}=C: C must be finite, got {value}")
        o = [0.0, 0.0, 0.0]
        o["xyz".index(key)] = value
        return cls(tuple(o), *_AXIS_PLANES[key], f"{key}={value:g}")

    @classmethod
    def through(cls, p0: Any, p1: Any, p2: Any, name: str | None = None) -> Plane:
        """The plane through ``p0`` (origin), ``p1`` (on +u), ``p2`` (+v side), by Gram-Schmidt."""
        a, b, c = (resection.vector3(p, f"plane point {i}") for i, p in enumerate((p0, p1, p2)))
        du, dv = b - a, c - a
        lu = float(np.linalg.norm(du))
        scale = max(lu, float(np.linalg.norm(dv)))
        if lu <= 1e-12 * max(scale, 1.0):
            raise DegenerateError("plane: the origin and the +u point coincide")
        eu = du / lu
        w = dv - (dv @ eu) * eu
        lw = float(np.linalg.norm(w))
        if lw <= 1e-9 * scale:
            raise DegenerateError(
                f"plane: the points {a.tolist()}, {b.tolist()}, {c.tolist()} are collinear"
            )
        if name is None:
            name = ":".join(",".join(f"{v:g}" for v in p) for p in (a, b, c))
        return cls(tuple(a), tuple(eu), tuple(w / lw), name)

    @classmethod
    def parse(cls, text: str, object_points: Any = None) -> Plane:
        """The plane of :func:`parse_plane_spec`; ``C = mean`` averages ``object_points``."""
        spec = parse_plane_spec(text)
        if len(spec) == 3:
            return cls.through(*spec, name=text.strip())
        key, value = spec
        if value != "mean":
            return cls.axis(key, value)
        if object_points is None:
            raise InputError(f"plane {text!r}: 'mean' needs the control points")
        number = float(_points3(object_points, "object points")[:, "xyz".index(key)].mean())
        return dataclasses.replace(cls.axis(key, number), name=f"{key}=mean ({number:g})")

    @property
    def normal(self) -> np.ndarray:
        """``n = e_u × e_v``, toward the front."""
        return np.cross(self.u_axis, self.v_axis)

    @property
    def object_from_plane(self) -> np.ndarray:
        """``B`` (4, 3): ``[Xᵀ, 1]ᵀ = B [u, v, 1]ᵀ``."""
        B = np.zeros((4, 3))
        B[:3, 0], B[:3, 1], B[:3, 2] = self.u_axis, self.v_axis, self.origin
        B[3, 2] = 1.0
        return B

    @property
    def is_map(self) -> bool:
        """True for ``z = C``: (u, v) are the object's (x, y), so its CRS applies."""
        return self.u_axis == (1.0, 0.0, 0.0) and self.v_axis == (0.0, 1.0, 0.0)

    def to_plane(self, points: Any) -> np.ndarray:
        """``(u, v)`` (N, 2) of the orthogonal projections of object points (N, 3)."""
        d = _points3(points, "points") - np.asarray(self.origin)
        return np.column_stack([d @ np.asarray(self.u_axis), d @ np.asarray(self.v_axis)])

    def distance(self, points: Any) -> np.ndarray:
        """Signed distances (N,) of object points, positive in front."""
        return (_points3(points, "points") - np.asarray(self.origin)) @ self.normal

    def to_object(self, uv: Any) -> np.ndarray:
        """Object points (N, 3) of plane points ``(u, v)`` (N, 2)."""
        uv = np.atleast_2d(np.asarray(uv, dtype=np.float64))
        if uv.ndim != 2 or uv.shape[1] != 2:
            raise InputError(f"expected (N, 2) plane points, got shape {uv.shape}")
        return (np.asarray(self.origin) + uv[:, :1] * np.asarray(self.u_axis)
                + uv[:, 1:] * np.asarray(self.v_axis))

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "origin": list(self.origin), "u_axis": list(self.u_axis),
                "v_axis": list(self.v_axis), "normal": self.normal.tolist()}


def plane_homography(mapping: ProjectiveMapping, plane: Plane) -> np.ndarray:
    """``image_from_plane = P B`` (3, 3): the 11-parameter mapping restricted to a plane
    (``[Xᵀ, 1]ᵀ = B [u, v, 1]ᵀ``); ``mapping.front_sign`` is its valid sign."""
    resection.image_from_object(mapping)
    return mapping.matrix @ plane.object_from_plane


def check_plane_view(mapping: ProjectiveMapping, plane: Plane, at: Sequence[float]) -> float:
    """The angle (radians, in (0, π/2]) at which the camera sees the plane at ``(u, v)``.

    DegenerateError edge-on (``|n·g| / ‖g‖ <`` :data:`EDGE_ON_SINE`, ``g`` toward the
    camera), from behind (``front_sign · det H > 0``) or behind the camera.
    """
    H = plane_homography(mapping, plane)
    at = np.asarray(at, dtype=np.float64)
    if at.shape != (2,) or not np.all(np.isfinite(at)):
        raise InputError(f"plane {plane.name}: expected a finite point (u, v), got {at.tolist()}")
    u, v = float(at[0]), float(at[1])
    X = plane.to_object([[u, v]])
    if mapping.beyond_horizon(X)[0]:
        raise DegenerateError(
            f"plane {plane.name}: the point (u, v) = ({u:g}, {v:g}) is behind the camera, "
            "outside what the camera saw"
        )
    g = resection.LineOfSight.of(mapping).toward(X)[0]
    sine = abs(float(plane.normal @ g)) / float(np.linalg.norm(g))
    if not sine >= EDGE_ON_SINE:
        raise DegenerateError(
            f"plane {plane.name} is seen edge-on (the line of sight meets it at "
            f"{math.degrees(math.asin(sine)):.2g}°, less than "
            f"{math.degrees(math.asin(EDGE_ON_SINE)):.2g}°): it has no usable image"
        )
    if mapping.front_sign * np.linalg.det(H) > 0:
        n = ", ".join(f"{c:.3g}" for c in plane.normal + 0.0)
        raise DegenerateError(
            f"plane {plane.name} is seen from behind: its front (normal ({n})) faces away "
            "from the camera and the rectified image would be mirrored; give the plane by "
            "three points ORIGIN:U:V with u running to the right as the camera sees it"
        )
    return math.asin(min(1.0, sine))


def near_plane(plane: Plane, obj: np.ndarray) -> np.ndarray:
    """Which points lie on the plane, within :data:`NEAR_PLANE` of the points' extent."""
    span = float(np.linalg.norm(obj.max(axis=0) - obj.min(axis=0)))
    return np.abs(plane.distance(obj)) <= NEAR_PLANE * span


def plan_plane_grid(mapping: ProjectiveMapping, plane: Plane, object_points: Any,
                    grid: GridOptions = GridOptions(), *,
                    image_size: tuple[int, int] | None = None,
                    lens: Lens | None = None) -> tuple[OutputGrid, dict]:
    """The output grid of a plane rectification (x = u, y = v), and
    ``{"extent_from": …, "points_on_plane": n}``.

    ``"points"``: the box of the control points on the plane (all points when fewer than
    three span an area there); ``"image"``: the footprint clipped to that box grown 4 times
    each way. The default resolution is 1 / the median local scale at the box's points.
    With a ``lens``, ``mapping`` maps onto its ideal image (:func:`rectify.warp.source_ring`).
    """
    obj = _points3(object_points, "object points")
    H = plane_homography(mapping, plane)
    uv = plane.to_plane(obj)
    near = near_plane(plane, obj)
    box_uv, source = uv, "all points"
    if near.sum() >= 3:
        b = _box(uv[near])
        if b[2] > b[0] and b[3] > b[1]:
            box_uv, source = uv[near], "points on the plane"
    extent, resolution, size = grid.extent, grid.resolution, grid.size
    ext = _named_extent(extent, {
        "points": lambda: _area_box(box_uv, f"on plane {plane.name}"),
        "image": lambda: _plane_footprint(H, mapping.front_sign, box_uv, _box(box_uv),
                                          _needs(image_size), lens)})
    kind = extent if isinstance(extent, str) else "given"
    info = {"extent_from": source if kind == "points" else kind,
            "points_on_plane": int(near.sum())}
    if size is not None:
        return OutputGrid.from_size(ext, size[0], size[1]), info
    if resolution is None:
        front = (box_uv @ H[2, :2] + H[2, 2]) * mapping.front_sign > 0
        scale = warp.local_scale(H, box_uv[front]) if front.any() else np.array([])
        resolution = 1.0 / float(np.median(scale)) if scale.size else math.nan
        if not (math.isfinite(resolution) and resolution > 0):
            raise DegenerateError(
                f"cannot derive a resolution on plane {plane.name} from the control points; "
                "give --resolution"
            )
    return OutputGrid.from_resolution(ext, resolution), info


def _named_extent(extent, choices: dict) -> tuple:
    """4 numbers, or the extent of a name in ``choices`` (name → function)."""
    if not isinstance(extent, str):
        return tuple(float(v) for v in extent)
    if extent not in choices:
        names = ", ".join(f"'{c}'" for c in choices)
        raise InputError(f"extent: expected {names} or 4 numbers, got {extent!r}")
    return choices[extent]()


def _area_box(xy: np.ndarray, where: str) -> tuple[float, float, float, float]:
    box = _box(xy)
    if not (box[2] > box[0] and box[3] > box[1]):
        raise DegenerateError(f"the control points span no area {where}; give --extent")
    return box


def _needs(image_size):
    if image_size is None:
        raise InputError("extent 'image' needs the image size")
    return image_size


def _plane_footprint(H: np.ndarray, sign: int, box_uv: np.ndarray, box, image_size, lens):
    """The image's footprint on the plane (:func:`rectify.warp.image_extent`), about the
    points' centroid: the paper's form ``1 + cᵀx`` needs an origin off the horizon."""
    m = box_uv.mean(axis=0)
    shifted = ProjectiveMapping.from_matrix(sign * (H @ warp.translation(m[0], m[1])))
    dx, dy = box[2] - box[0], box[3] - box[1]
    limit = (box[0] - 4 * dx - m[0], box[1] - 4 * dy - m[1],
             box[2] + 4 * dx - m[0], box[3] + 4 * dy - m[1])
    e = warp.image_extent(shifted, image_size, float(shifted.front_sign), limit, lens)
    return (e[0] + m[0], e[1] + m[1], e[2] + m[0], e[3] + m[1])


def check_plane_seen(H: np.ndarray, sign: int, grid: OutputGrid, image_size, name: str,
                     lens: Lens | None = None):
    """Raise unless some pixel of ``grid`` shows the image (:func:`rectify.warp.sees_source`;
    through a ``lens``, the box of its ideal image)."""
    if not warp.sees_source(H @ grid.object_from_grid, (grid.height, grid.width),
                            bounds=warp.ideal_bounds(image_size, lens), valid_sign=sign):
        raise DegenerateError(
            f"the output extent {', '.join(f'{v:g}' for v in grid.extent)} on plane {name} "
            "lies outside what the camera saw: no part of it is in the image, the output "
            "would be background only"
        )


# --------------------------------------------------------------------------- DEM


#: Sample types of a DEM TIFF; all become float32 elevations (:meth:`Dem.read`).
DEM_DTYPES = tuple(np.dtype(t) for t in (np.uint8, np.int8, np.uint16, np.int16, np.uint32,
                                         np.int32, np.float32, np.float64))
_TIFF_MAGIC = (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")


@dataclass(frozen=True, eq=False)
class Dem:
    """A gridded elevation model: posts ``Z[row, col]`` (read-only float32, NaN: no data) at
    ``transform(col, row)`` (``world`` = A, D, B, E, C, F), in the coordinate reference
    system ``crs`` (None: not known). Between posts the terrain is bilinear, with
    ``(col, row) = (j + a, i + b)``, ``0 <= a, b < 1``::

        Z = (1 − a)(1 − b) Z[i, j] + a (1 − b) Z[i, j+1] + (1 − a) b Z[i+1, j] + a b Z[i+1, j+1]

    and there is none outside the posts' hull or next to a post without data.
    """

    elevation: np.ndarray
    world: tuple[float, float, float, float, float, float]
    source: Path | None = None
    crs: Crs | None = None
    transform: GeoTransform = field(init=False, repr=False)

    def __post_init__(self) -> None:
        z = np.array(self.elevation, dtype=np.float32)
        if z.ndim != 2 or min(z.shape) < 2:
            raise InputError(f"{self._label}: expected a single-band DEM of at least 2 x 2 "
                             f"posts, got shape {z.shape}")
        if np.isinf(z).any():
            raise InputError(f"{self._label}: the DEM has infinite elevations")
        if not np.isfinite(z).any():
            raise InputError(f"{self._label}: the DEM has no elevations (all no-data)")
        z.setflags(write=False)
        try:
            transform = GeoTransform.from_world_file(self.world)
        except InputError:
            raise InputError(f"{self._label}: expected 6 finite world-file numbers, got "
                             f"{self.world!r}") from None
        if transform.determinant == 0.0:
            raise DegenerateError(f"{self._label}: the world file's A·E − B·D is 0")
        object.__setattr__(self, "elevation", z)
        object.__setattr__(self, "world", transform.to_world_file())
        object.__setattr__(self, "transform", transform)

    @property
    def _label(self) -> str:
        return "DEM" if self.source is None else f"{self.source}"

    @classmethod
    def read(cls, path: str | os.PathLike, *, nodata: float | None = None,
             max_pixels: int | None = DEFAULT_MAX_PIXELS) -> Dem:
        """A single-band elevation raster, georeferenced by its GeoTIFF tags or else its
        world file.

        - A TIFF (tiled or in strips, any compression tifffile and imagecodecs decode) of
          :data:`DEM_DTYPES` samples; other formats as :func:`~rectify.image.codecs.read_image`
          reads them. ``max_pixels`` is checked on the header, before decoding.
        - Elevations become float32: whole numbers up to 2²⁴ (16 777 216) are exact, so int8,
          int16, uint16 samples are kept exactly and int32/uint32 ones up to that magnitude;
          float64 is rounded to 24 significant bits (under 1 mm below 8 192 m).
        - Georeferencing: the GeoTIFF's tie point and pixel scale or ModelTransformation
          (PixelIsArea or PixelIsPoint, :func:`~rectify.image.geotiff.read_georeferencing`)
          and its CRS; without GeoTIFF tags, the world file (``.tfw``, ...) and, when one
          is beside it, the CRS of the ``.prj`` of the same name.
        - No data: NaN posts, and the posts equal to ``nodata`` when given, else to the
          file's GDAL_NODATA tag. ``nodata`` replaces the tag (as GDAL's ``-srcnodata``):
          it corrects a wrong tag, whose value is then an elevation like any other.
        """
        path = Path(path)
        check_regular_file(path, "DEM")
        if _is_tiff(path):
            raw = _read_dem_tiff(path, max_pixels)
            transform, crs, file_nodata = read_georeferencing(path)
        else:
            img = read_image(path, ignore_exif=True, max_pixels=max_pixels)
            if img.channels != 1:
                raise InputError(f"{path}: expected a single-band elevation raster, got "
                                 f"{img.channels} channels")
            raw, transform, crs, file_nodata = img.pixels, None, None, None
        if transform is None:
            transform = _dem_world_file(path)
            crs = _prj_beside(path)
        mark = file_nodata if nodata is None else float(nodata)
        z = raw.astype(np.float32)
        if mark is not None and not math.isnan(mark):
            # compared in the samples' own type: float32(GDAL_NODATA) for float32 samples
            z[raw == (raw.dtype.type(mark) if raw.dtype.kind == "f" else mark)] = np.nan
        return cls(z, transform.to_world_file(), path, crs)

    @staticmethod
    def read_crs(path: str | os.PathLike) -> Crs | None:
        """The CRS :meth:`read` finds for a DEM, from its header or ``.prj`` only."""
        path = Path(path)
        check_regular_file(path, "DEM")
        if _is_tiff(path):
            transform, crs, _ = read_georeferencing(path)
            if transform is not None:
                return crs
        return _prj_beside(path)

    @property
    def shape(self) -> tuple[int, int]:
        return self.elevation.shape

    @property
    def z_range(self) -> tuple[float, float]:
        return float(np.nanmin(self.elevation)), float(np.nanmax(self.elevation))

    def _box(self, lo: float, far: float) -> tuple[float, float, float, float]:
        h, w = self.shape
        x, y = self.transform(np.array([lo, w - 1 + far, lo, w - 1 + far]),
                              np.array([lo, lo, h - 1 + far, h - 1 + far]))
        return float(x.min()), float(y.min()), float(x.max()), float(y.max())

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the posts' centres (where terrain is defined)."""
        return self._box(0.0, 0.0)

    def extent(self) -> tuple[float, float, float, float]:
        """The box of the posts' cells (pixel edges)."""
        return self._box(-0.5, 0.5)

    @property
    def spacing(self) -> float:
        """The smaller post spacing."""
        t = self.transform
        return min(math.hypot(t.a, t.d), math.hypot(t.b, t.e))

    def grid(self) -> OutputGrid:
        """The DEM's own grid, one output pixel per post (north-up, square posts only)."""
        t = self.transform
        if not (t.is_north_up and math.isclose(t.a, -t.e, rel_tol=1e-9)):
            raise InputError(
                f"{self._label}: the DEM grid is rotated or its posts are not square "
                f"(A, D, B, E = {t.a:g}, {t.d:g}, {t.b:g}, {t.e:g}): give a resolution or size"
            )
        x0, _, _, y0, _, _ = t.to_gdal()
        return OutputGrid(x0, y0, t.a, self.shape[1], self.shape[0])

    def sample(self, x: Any, y: Any) -> np.ndarray:
        """Bilinear elevations at object points ``(x, y)`` (any shape); NaN without terrain.
        Post coordinates within 1e-9 of a whole number snap to it (the DEM's own grid samples
        its posts exactly)."""
        col, row = (~self.transform)(x, y)
        h, w = self.shape
        eps = 1e-9
        ok = (col >= -eps) & (col <= w - 1 + eps) & (row >= -eps) & (row <= h - 1 + eps)
        col = np.where(np.abs(col - np.round(col)) <= eps, np.round(col), col)
        row = np.where(np.abs(row - np.round(row)) <= eps, np.round(row), row)
        j = np.clip(np.floor(col), 0, w - 2).astype(np.intp)
        i = np.clip(np.floor(row), 0, h - 2).astype(np.intp)
        a = np.clip(col - j, 0.0, 1.0)
        b = np.clip(row - i, 0.0, 1.0)
        Z = self.elevation
        z = np.zeros(np.broadcast(a, b).shape)
        for weight, zi in (((1 - a) * (1 - b), Z[i, j]), (a * (1 - b), Z[i, j + 1]),
                           ((1 - a) * b, Z[i + 1, j]), (a * b, Z[i + 1, j + 1])):
            # 0 · NaN is NaN: a no-data neighbour with no weight must not void the point
            z = z + np.where(weight > 0, weight * zi, 0.0)
        return np.where(ok, z, np.nan)

    def to_dict(self) -> dict[str, Any]:
        lo, hi = self.z_range
        return {"source": None if self.source is None else str(self.source),
                "shape": list(self.shape), "world_file": list(self.world),
                "crs": None if self.crs is None else str(self.crs), "z_range": [lo, hi]}


def _is_tiff(path: Path) -> bool:
    with open(path, "rb") as f:
        return f.read(4) in _TIFF_MAGIC


def _read_dem_tiff(path: Path, max_pixels: int | None) -> np.ndarray:
    """The first image of a TIFF as ``(H, W)`` samples, its header checked first."""
    try:
        with tifffile.TiffFile(path) as tif:
            page = tif.pages.first
            height, width = int(page.imagelength), int(page.imagewidth)
            if max_pixels is not None and width * height > max_pixels:
                # read_image's words, for every DEM format alike
                raise InputError(
                    f"{path}: the image is {width} x {height} pixels by its header "
                    f"({megapixels(width * height)} MP), more than the limit of "
                    f"{megapixels(max_pixels)} MP on pixels decoded; raise --max-pixels to "
                    "read it")
            if page.samplesperpixel != 1:
                raise InputError(f"{path}: expected a single-band elevation raster, got "
                                 f"{page.samplesperpixel} channels")
            if page.dtype not in DEM_DTYPES:
                raise InputError(f"{path}: unsupported DEM sample type {page.dtype}: expected "
                                 f"{', '.join(d.name for d in DEM_DTYPES)}")
            raw = page.asarray()
    except InputError:
        raise
    except (tifffile.TiffFileError, ValueError, OSError, RuntimeError, KeyError) as exc:
        extra = "; pip install 'rectify[geo]'" if "imagecodecs" in str(exc) else ""
        raise InputError(f"{path}: cannot decode the DEM TIFF ({exc}{extra})") from None
    if raw.size != width * height:
        raise InputError(f"{path}: expected {height} x {width} DEM posts, decoded shape "
                         f"{raw.shape}")
    return raw.reshape(height, width)


def _dem_world_file(path: Path) -> GeoTransform:
    try:
        return read_world_file(path)
    except InputError as exc:
        if isinstance(exc, FileFormatError):
            raise
        detail = str(exc).removeprefix(f"{path}: ")
        raise InputError(f"{path}: the DEM has no georeferencing: {detail}") from None


def _prj_beside(path: Path) -> Crs | None:
    prj = path.with_suffix(".prj")
    return parse_crs(prj) if prj.is_file() else None


@dataclass
class OrthoStats:
    """Output pixels of an orthophoto: ``seen``, ``no_terrain`` (outside the DEM or next to
    no-data), ``outside`` (behind the camera or the image), ``hidden`` (by the terrain)."""

    pixels: int = 0
    seen: int = 0
    no_terrain: int = 0
    outside: int = 0
    hidden: int = 0

    def to_dict(self) -> dict[str, int]:
        return dataclasses.asdict(self)


def _wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


class _Horizon:
    """Terrain occlusion by the angle-based radial sweep (Habib et al. 2007).

    With the camera at ``C``, its nadir ``N = (Cx, Cy)`` and ``k(p) = (Cz − z_p) / r_p`` the
    slope of the line of sight of a terrain point at horizontal distance ``r_p`` from N::

        p is hidden  ⇔  k(p) > min { k(q) : q on p's radial line, r_q < r_p − Δ }

    a running minimum along each radial line. ``Δ`` (one post spacing) keeps a point's own
    patch from hiding it; ``k(p)`` must exceed the minimum by ``τ / r_p``,
    ``τ = 10⁻⁶ (Δ + z_max − z_min)``. The polar grid (full circle, or the sector of the DEM's
    box) samples the terrain at half the post spacing; a point interpolates the two radial
    lines beside it; a camera at infinity is put 1000 DEM extents away. See docs/ortho.md.
    """

    def __init__(self, dem: Dem, sight: resection.LineOfSight):
        zmin, zmax = dem.z_range
        xmin, ymin, xmax, ymax = dem.bounds
        self.step = dem.spacing
        self.tol = 1e-6 * (self.step + zmax - zmin)
        C = sight.centre
        if C is None:
            mid = np.array([(xmin + xmax) / 2, (ymin + ymax) / 2, (zmin + zmax) / 2])
            C = mid + 1000.0 * math.hypot(xmax - xmin, ymax - ymin) * sight.direction
        self.nadir, self.height = C[:2].copy(), float(C[2])
        lo, hi, r0, r1 = self._sector(dem.bounds)
        ds = max(0.5 * self.step, math.sqrt((hi - lo) * r1 * (r1 - r0) / _HORIZON_SAMPLES))
        self.dr, self.r0, self.theta_lo = ds, r0, lo
        self.dtheta = ds / max(r1, ds)
        n_r = max(2, math.ceil((r1 - r0) / ds) + 1)
        n_t = max(2, math.ceil((hi - lo) / self.dtheta) + 2)
        radii = r0 + ds * (np.arange(n_r) + 0.5)
        self.M = np.empty((n_t, n_r))
        chunk = max(1, _HORIZON_SAMPLES // (8 * n_r))
        for l0 in range(0, n_t, chunk):
            theta = self.theta_c + lo + self.dtheta * np.arange(l0, min(n_t, l0 + chunk))
            x = self.nadir[0] + np.cos(theta)[:, None] * radii
            y = self.nadir[1] + np.sin(theta)[:, None] * radii
            k = (self.height - dem.sample(x, y)) / radii
            self.M[l0:l0 + len(theta)] = np.minimum.accumulate(np.nan_to_num(k, nan=np.inf),
                                                               axis=1)

    def _sector(self, bounds) -> tuple[float, float, float, float]:
        """Angles (about ``theta_c``, set here) and radii of the polar grid covering the box."""
        xmin, ymin, xmax, ymax = bounds
        cx, cy = self.nadir
        corners = np.array([[xmin, ymin], [xmax, ymin], [xmin, ymax], [xmax, ymax]]) - self.nadir
        r1 = float(np.hypot(corners[:, 0], corners[:, 1]).max())
        pad = self.step
        if (xmin - pad <= cx <= xmax + pad) and (ymin - pad <= cy <= ymax + pad):
            self.theta_c = 0.0
            return -math.pi, math.pi, 0.0, r1
        self.theta_c = math.atan2((ymin + ymax) / 2 - cy, (xmin + xmax) / 2 - cx)
        rel = _wrap(np.arctan2(corners[:, 1], corners[:, 0]) - self.theta_c)
        r0 = math.hypot(max(xmin - cx, 0.0, cx - xmax), max(ymin - cy, 0.0, cy - ymax))
        return float(rel.min()), float(rel.max()), r0, r1

    def hidden(self, X: np.ndarray) -> np.ndarray:
        """Which terrain points ``X`` (N, 3) the terrain hides from the camera."""
        dx, dy = X[:, 0] - self.nadir[0], X[:, 1] - self.nadir[1]
        r = np.hypot(dx, dy)
        with np.errstate(divide="ignore", invalid="ignore"):
            k_p = (self.height - X[:, 2]) / r
        n_t, n_r = self.M.shape
        m = np.floor((r - self.step - self.r0) / self.dr - 0.5)  # radii up to r − Δ
        has = (m >= 0) & (r > 0)
        m = np.clip(m, 0, n_r - 1).astype(np.intp)
        t = (_wrap(np.arctan2(dy, dx) - self.theta_c) - self.theta_lo) / self.dtheta
        l0 = np.clip(np.floor(t), 0, n_t - 2).astype(np.intp)
        f = np.clip(t - l0, 0.0, 1.0)
        a, b = self.M[l0, m], self.M[l0 + 1, m]
        with np.errstate(invalid="ignore"):
            low = np.where(np.isfinite(a) & np.isfinite(b), (1 - f) * a + f * b, np.inf)
            return has & (k_p > low + self.tol / r)


@dataclass(frozen=True)
class _DemLookup:
    """Output pixels of a tile → terrain points → image and source coordinates."""

    P: np.ndarray  # image_from_object: third row positive in front
    S: np.ndarray  # source_from_image
    dem: Dem
    grid: OutputGrid
    image_size: tuple[int, int]
    source_size: tuple[int, int]
    lens: Lens | None = None  # distorts P's ideal image points

    def crop_of(self, t) -> tuple:
        r0, r1, c0, c1 = t
        jj, ii = np.meshgrid(np.arange(c0, c1, dtype=np.float64),
                             np.arange(r0, r1, dtype=np.float64))
        x, y = self.grid.transform(jj, ii)
        z = self.dem.sample(x, y)
        terrain = np.isfinite(z)
        P, S = self.P, self.S
        zz = np.where(terrain, z, 0.0)
        w = P[2, 0] * x + P[2, 1] * y + P[2, 2] * zz + P[2, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            col = (P[0, 0] * x + P[0, 1] * y + P[0, 2] * zz + P[0, 3]) / w
            row = (P[1, 0] * x + P[1, 1] * y + P[1, 2] * zz + P[1, 3]) / w
        if self.lens is not None:
            seen = terrain & (w > 0)
            col, row = np.where(seen, col, np.nan), np.where(seen, row, np.nan)
            d = self.lens.distort_within(np.column_stack([col.ravel(), row.ravel()]))
            col, row = d[:, 0].reshape(col.shape), d[:, 1].reshape(row.shape)
        # a hard image edge, as in warp_array: only points inside the pixel edges sample
        inside = terrain & (w > 0) & warp.in_image(col, row, self.image_size)
        sc = S[0, 0] * col + S[0, 1] * row + S[0, 2]
        sr = S[1, 0] * col + S[1, 1] * row + S[1, 2]
        crop = None
        if inside.any():
            margin = sampler.KERNEL_RADIUS["lanczos"]  # the widest kernel: one crop for all
            crop = sampler.crop_around(sc[inside], sr[inside], margin, self.source_size)
        return crop, ((x, y, z), terrain, inside, sc, sr)


def _visible(points, horizon: _Horizon | None, stats: OrthoStats) -> np.ndarray:
    """The pixels of a tile to sample; counts all of them into ``stats``."""
    xyz, terrain, inside, _, _ = points
    keep = inside.copy()
    if horizon is not None and inside.any():
        keep[inside] = ~horizon.hidden(np.column_stack([v[inside] for v in xyz]))
        stats.hidden += int((inside & ~keep).sum())
    stats.no_terrain += int((~terrain).sum())
    stats.outside += int((terrain & ~inside).sum())
    stats.seen += int(keep.sum())
    return keep


def orthorectify_array(src: np.ndarray, mapping: ProjectiveMapping, dem: Dem, grid: OutputGrid,
                       *, source_from_image: np.ndarray | None = None,
                       image_size: tuple[int, int] | None = None, interp: str = "linear",
                       background: Any = None, visibility: bool = True,
                       tile: int = DEFAULT_ORTHO_TILE, lens: Lens | None = None
                       ) -> tuple[np.ndarray, OrthoStats]:
    """Orthophoto of ``src`` over ``dem`` on ``grid``, and its :class:`OrthoStats`.

    Output pixel ``(i, j)`` at ``(x, y) = grid.transform(j, i)`` is lifted to
    ``X = (x, y, Z(x, y))`` and sampled at the paper's ``col = (a0 + aᵀX) / D``,
    ``row = (b0 + bᵀX) / D``, ``D = 1 + cᵀX``, valid where ``front_sign · D > 0``; other
    pixels, and with ``visibility`` those the terrain hides, are background.
    ``source_from_image`` maps the full image (``image_size``) to ``src`` (a reduced decode);
    with a ``lens`` (at the full image's size) the mapping's points are ideal, and the lens
    distorts them.
    """
    sampler.interpolation_flags(interp)
    if isinstance(background, str):
        background = warp.parse_background(background)
    P = resection.image_from_object(mapping)
    S = np.eye(3) if source_from_image is None else np.asarray(source_from_image, float)
    if S.shape != (3, 3) or np.any(S[2] != (0.0, 0.0, 1.0)):
        raise InputError("source_from_image must be a (3, 3) affine matrix")
    if not 1 <= int(tile) < sampler.SHRT_MAX:
        raise InputError(f"tile: expected 1 to {sampler.SHRT_MAX - 1} pixels, got {tile}")
    source = sampler.Source.of(src, background)
    lookup = _DemLookup(P, S, dem, grid, tuple(image_size or source.size), source.size, lens)
    horizon = _Horizon(dem, resection.LineOfSight.of(mapping)) if visibility else None
    out = source.output((grid.height, grid.width))
    stats = OrthoStats(pixels=grid.pixels)
    tiles = sampler.plan_tiles(out.shape[:2], int(tile), lookup.crop_of)
    for (r0, r1, c0, c1), crop, points in tiles:
        block = out[r0:r1, c0:c1]
        keep = _visible(points, horizon, stats)
        if keep.any():
            sampler.sample_points(block, source, crop, points[3], points[4], keep, interp)
        else:
            block[...] = source.fill
    return out, stats


def plan_dem_grid(dem: Dem, mapping: ProjectiveMapping, object_points: Any,
                  grid: GridOptions = GridOptions(extent=None), *,
                  image_size: tuple[int, int] | None = None,
                  lens: Lens | None = None) -> OutputGrid:
    """The orthophoto grid in (x, y) over ``extent``: ``None``/``"dem"`` (the DEM's own grid
    without resolution or size), ``"points"``, ``"image"`` (posts seen, through ``lens``) or
    pixel edges."""
    resolution, size = grid.resolution, grid.size
    extent = "dem" if grid.extent is None else grid.extent
    if isinstance(extent, str) and extent == "dem" and resolution is None and size is None:
        return dem.grid()
    ext = _named_extent(extent, {
        "dem": dem.extent,
        "points": lambda: _area_box(_points3(object_points, "object points")[:, :2], "in (x, y)"),
        "image": lambda: _dem_footprint(dem, mapping, _needs(image_size), lens)})
    if size is not None:
        return OutputGrid.from_size(ext, size[0], size[1])
    return OutputGrid.from_resolution(ext, dem.spacing if resolution is None else resolution)


def _dem_footprint(dem: Dem, mapping: ProjectiveMapping, image_size,
                   lens: Lens | None = None) -> tuple:
    """The box of the posts seen in the image (at most 257 x 257), grown by a post, clipped
    to the DEM's extent."""
    h, w = dem.shape
    cols = np.unique(np.linspace(0, w - 1, min(w, 257)).round())
    rows = np.unique(np.linspace(0, h - 1, min(h, 257)).round())
    cc, rr = np.meshgrid(cols, rows)
    z = dem.elevation[rr.astype(np.intp), cc.astype(np.intp)].astype(np.float64)
    x, y = dem.transform(cc, rr)
    ok = np.isfinite(z)
    X = np.column_stack([x[ok], y[ok], z[ok]])
    fh = _observed(mapping(X), lens)
    seen = warp.in_image(fh[:, 0], fh[:, 1], image_size)
    if not seen.any():
        raise DegenerateError("the DEM lies outside what the camera saw: no post is in the image")
    pad = dem.spacing
    lo, hi = X[seen, :2].min(axis=0) - pad, X[seen, :2].max(axis=0) + pad
    e = dem.extent()
    return (max(lo[0], e[0]), max(lo[1], e[1]), min(hi[0], e[2]), min(hi[1], e[3]))


def _observed(ideal: np.ndarray, lens: Lens | None) -> np.ndarray:
    """Where ``lens`` images ideal image points (NaN beyond its valid radius)."""
    return ideal if lens is None else lens.distort_within(ideal)


def _lifted(mapping: ProjectiveMapping, dem: Dem, grid: OutputGrid, j, i,
            lens: Lens | None = None) -> np.ndarray:
    """Image points of output pixel centres ``(j, i)`` lifted onto the terrain."""
    x, y = grid.transform(j, i)
    return _observed(mapping(np.column_stack([x, y, dem.sample(x, y)])), lens)


def dem_reduction(mapping: ProjectiveMapping, dem: Dem, grid: OutputGrid,
                  lens: Lens | None = None) -> int:
    """Power-of-two source reduction, ``<= s_min / 1.5`` with the local scale ``√|det J|`` by
    one-pixel differences over the terrain (9 x 9 lattice; through ``lens`` if given)."""
    jj, ii = np.meshgrid(np.linspace(0, max(grid.width - 2, 0), 9),
                         np.linspace(0, max(grid.height - 2, 0), 9))
    j, i = jj.ravel(), ii.ravel()
    p0 = _lifted(mapping, dem, grid, j, i, lens)
    a = _lifted(mapping, dem, grid, j + 1, i, lens) - p0
    b = _lifted(mapping, dem, grid, j, i + 1, lens) - p0
    s = np.sqrt(np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
    s = s[np.isfinite(s)]
    return warp.power_of_two(float(s.min()) / 1.5) if s.size else 1


def check_dem_seen(dem: Dem, mapping: ProjectiveMapping, grid: OutputGrid, image_size,
                   lens: Lens | None = None):
    """Refuse an orthophoto grid none of whose 65 x 65 lattice points, lifted onto the
    terrain, maps into the image (through ``lens``) and which the box of the posts seen
    misses."""
    jj, ii = np.meshgrid(np.linspace(0, grid.width - 1, 65), np.linspace(0, grid.height - 1, 65))
    fh = _lifted(mapping, dem, grid, jj.ravel(), ii.ravel(), lens)
    if np.any(warp.in_image(fh[:, 0], fh[:, 1], image_size)):
        return
    with contextlib.suppress(DegenerateError):  # no post in the image
        seen = _dem_footprint(dem, mapping, image_size, lens)
        pad = max(1.0, (max(dem.shape) - 1) / 256) * dem.spacing  # the lattice step
        if (seen[0] - pad < grid.xmax and seen[2] + pad > grid.xmin
                and seen[1] - pad < grid.ymax and seen[3] + pad > grid.ymin):
            return
    x0, y0, x1, y1 = grid.extent
    raise DegenerateError(
        f"the orthophoto (x {x0:.6g} to {x1:.6g}, y {y0:.6g} to {y1:.6g}) lies outside what "
        "the camera saw: no part of it is in the image, the output would be background only")
