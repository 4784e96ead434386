"""Synthetic scenes with known truth for ``rectify ortho``, and the sheet of cube drawings.

Writes, deterministically (seeded), into the folder given (default: this folder)::

    ortho_building.jpg, ortho_building.csv      two façades meeting at a building corner,
                                                photographed diagonally; 3D control points
    ortho_hill.jpg, ortho_hill.csv,             an oblique aerial photograph of a textured
    ortho_hill_dem.tif (+ .tfw)                 hill, its DEM (float32) and 3D control points
    cube_projections.png                        a cube in perspective, parallel, isometric
                                                and cabinet projection

    python samples/make_ortho_samples.py [OUT_DIR]

Conventions are the package's: object x east, y north, z up; image ``(col, row)`` with
pixel centres at integers, y down. The cameras here are built in OpenCV's camera axes
(x right, y down, z forward) by a look-at of their own, ``P = K [R | −R C]``, not through
:mod:`rectify.rotation`, so that the scenes are an independent truth for the tests.

The building stands on ``x ∈ [0, 12]``, ``y ∈ [0, 9]``, 8 m high. Its south façade is the
plane ``y = 0`` (plane axes u = x, v = z, ``rectify ortho --plane y=0``), its east façade
the plane ``x = 12`` (u = y, v = z, ``--plane x=12``); the camera stands south-east of the
corner. Each façade is rendered by ``cv2.warpPerspective`` of its texture through its
exact homography ``P B`` (``B`` the plane's parametrisation), 2x supersampled, and the
façades and the ground are composited by their depth along each pixel's ray.

The hill is a 100 x 100 DEM with 2 m posts (posts at 1, 3, …, 199 m east and north), a
60 m Gaussian hill on gently sloping ground, photographed from 130 m above the ground
south of it, looking 37° down, so that the hill hides the ground behind it. The image is
ray cast against the DEM's bilinear surface and sampled from the orthophoto texture at
each hit.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from rectify.georef import write_world_file
from rectify.warp import OutputGrid

sys.path.insert(0, str(Path(__file__).resolve().parent))  # also when loaded by file path
from cube_drawings import cube_projections  # noqa: E402

SAMPLES = Path(__file__).resolve().parent

SKY_BGR = (235, 206, 170)


# --------------------------------------------------------------------------- cameras


@dataclass(frozen=True)
class Pinhole:
    """``P = K [R | −R C]``: R's rows are the camera's x (right), y (down), z (forward)
    axes in object coordinates, C its centre."""

    K: np.ndarray
    R: np.ndarray
    centre: np.ndarray

    @property
    def P(self) -> np.ndarray:
        """The (3, 4) camera matrix, scaled so that ``P[2, 3] = 1``."""
        P = self.K @ np.hstack([self.R, -(self.R @ self.centre)[:, None]])
        return P / P[2, 3]

    def project(self, X: np.ndarray) -> np.ndarray:
        """Image ``(col, row)`` (N, 2) of object points (N, 3)."""
        h = np.column_stack([X, np.ones(len(X))]) @ self.P.T
        return h[:, :2] / h[:, 2:3]

    def depth(self, X: np.ndarray) -> np.ndarray:
        """Distance along the optical axis, ``r3·(X − C)``."""
        return (X - self.centre) @ self.R[2]

    def rays(self, col: np.ndarray, row: np.ndarray) -> np.ndarray:
        """Unit ray directions (N, 3) in object coordinates through image points."""
        pix = np.column_stack([col, row, np.ones(len(col))])
        d = pix @ np.linalg.inv(self.K).T @ self.R
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def scaled(self, k: int) -> Pinhole:
        """The same camera on a k times finer pixel grid: ``col_k = k (col + ½) − ½``."""
        A = np.array([[k, 0.0, (k - 1) / 2], [0.0, k, (k - 1) / 2], [0.0, 0.0, 1.0]])
        return Pinhole(A @ self.K, self.R, self.centre)


def look_at(position, target, focal_px: float, size: tuple[int, int]) -> Pinhole:
    """A level camera (no roll) at ``position`` aimed at ``target``, square pixels, the
    principal point at the image centre."""
    C = np.asarray(position, dtype=np.float64)
    forward = np.asarray(target, dtype=np.float64) - C
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    w, h = size
    K = np.array([[focal_px, 0.0, (w - 1) / 2], [0.0, focal_px, (h - 1) / 2], [0.0, 0.0, 1.0]])
    return Pinhole(K, np.vstack([right, down, forward]), C)


# --------------------------------------------------------------------------- textures


def smooth_noise(shape: tuple[int, int], feature: float, channels: int,
                 rng: np.random.Generator) -> np.ndarray:
    """Band-limited noise in [0, 1], features of about ``feature`` texels, float32."""
    h, w = shape
    small = rng.random((int(h / feature) + 3, int(w / feature) + 3, channels))
    big = cv2.resize(small.astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)
    return np.clip(big.reshape(h, w, channels), 0.0, 1.0)


def facade_texture(grid: OutputGrid, rng: np.random.Generator, base_bgr, windows) -> np.ndarray:
    """Plaster with smooth blotches, string courses and a grid of windows, uint8 BGR.

    ``grid`` is the façade in its plane coordinates (metres); ``windows`` is
    ``(columns, storeys)``.
    """
    h, w = grid.height, grid.width
    res = grid.res
    noise = smooth_noise((h, w), 0.4 / res, 1, rng)
    tint = smooth_noise((h, w), 1.5 / res, 3, rng)
    tex = np.asarray(base_bgr, np.float32) * (0.7 + 0.45 * noise + 0.15 * tint)
    u = grid.xmin + (np.arange(w) + 0.5) * res
    v = grid.ymax - (np.arange(h) + 0.5) * res
    uu, vv = np.meshgrid(u, v)
    width_m, height_m = grid.xmax - grid.xmin, grid.ymax - grid.ymin
    cols, storeys = windows
    storey = height_m / storeys
    course = np.abs(((vv + 0.1) % storey) - 0.0) < 0.12
    tex[course] *= 0.7
    bay = width_m / cols
    for i in range(cols):
        for k in range(storeys):
            cu, cv = (i + 0.5) * bay, (k + 0.55) * storey
            frame = (np.abs(uu - cu) < 0.36 * bay) & (np.abs(vv - cv) < 0.32 * storey)
            glass = (np.abs(uu - cu) < 0.3 * bay) & (np.abs(vv - cv) < 0.27 * storey)
            tex[frame] = (235, 235, 235)
            shade = 0.35 + 0.3 * rng.random()
            tex[glass] = np.array((120, 90, 60), np.float32) * shade + 40 * noise[glass]
    tex = cv2.GaussianBlur(tex, (0, 0), 0.7)
    return np.clip(tex, 0, 255).astype(np.uint8)


def ground_texture(grid: OutputGrid, rng: np.random.Generator) -> np.ndarray:
    """Fields of smooth colour with a 20 m grid of tracks and a winding road, uint8 BGR."""
    h, w = grid.height, grid.width
    res = grid.res
    fields = smooth_noise((h, w), 12.0 / res, 3, rng)
    detail = smooth_noise((h, w), 2.0 / res, 1, rng)
    tex = (np.array((60, 140, 90), np.float32) * (0.55 + 0.6 * fields)
           * (0.8 + 0.4 * detail))
    x = grid.xmin + (np.arange(w) + 0.5) * res
    y = grid.ymax - (np.arange(h) + 0.5) * res
    xx, yy = np.meshgrid(x, y)
    track = (np.abs((xx % 20.0) - 10.0) < 0.6) | (np.abs((yy % 20.0) - 10.0) < 0.6)
    tex[track] = (150, 170, 185)
    road = np.abs(yy - (100 + 35 * np.sin(xx / 30.0))) < 2.0
    tex[road] = (70, 70, 75)
    tex = cv2.GaussianBlur(tex, (0, 0), 0.6)
    return np.clip(tex, 0, 255).astype(np.uint8)


# --------------------------------------------------------------------------- building


@dataclass(frozen=True)
class Facade:
    """A textured plane: ``[X, 1]ᵀ = B [u, v, 1]ᵀ``, its texture on ``grid`` (plane
    coordinates, texel centres as output pixel centres)."""

    name: str
    B: np.ndarray
    grid: OutputGrid
    texture: np.ndarray

    def homography(self, P: np.ndarray) -> np.ndarray:
        """``image_from_plane = P B``."""
        return P @ self.B


def plane_matrix(origin, u_axis, v_axis) -> np.ndarray:
    """``B`` (4, 3) with columns ``e_u``, ``e_v``, ``o`` over ``(0, 0, 1)``."""
    B = np.zeros((4, 3))
    B[:3, 0], B[:3, 1], B[:3, 2], B[3, 2] = u_axis, v_axis, origin, 1.0
    return B


def render_planes(cam: Pinhole, size: tuple[int, int], facades: list[Facade],
                  supersample: int = 2) -> np.ndarray:
    """Render textured planes, the nearest along each ray in front, over a sky colour.

    Each plane is warped through ``P B T`` (T: texel → plane) at ``supersample`` times the
    resolution, with its coverage; at each pixel the planes are composited from far to
    near by their depth ``r3·(X − C)`` at that pixel, and the result box-filtered down.
    """
    k = supersample
    fine = cam.scaled(k)
    w, h = size[0] * k, size[1] * k
    P = fine.P
    jj, ii = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pix = np.stack([jj.ravel(), ii.ravel(), np.ones(jj.size)])
    layers, alphas, depths = [], [], []
    for f in facades:
        H = f.homography(P) @ f.grid.object_from_grid
        layers.append(cv2.warpPerspective(f.texture, H, (w, h), flags=cv2.INTER_LINEAR,
                                          borderMode=cv2.BORDER_REPLICATE).astype(np.float32))
        ones = np.ones(f.texture.shape[:2], np.float32)
        alpha = cv2.warpPerspective(ones, H, (w, h), flags=cv2.INTER_LINEAR,
                                    borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        uvw = np.linalg.inv(f.homography(P)) @ pix
        uv1 = np.vstack([uvw[:2] / uvw[2], np.ones(uvw.shape[1])])
        X = (f.B @ uv1)[:3].T
        depth = fine.depth(X).reshape(h, w)
        alpha[~(depth > 0)] = 0.0
        alphas.append(alpha)
        depths.append(np.where(alpha > 0, depth, np.inf))
    out = np.empty((h, w, 3), np.float32)
    out[...] = SKY_BGR
    order = np.argsort(-np.stack(depths), axis=0)  # far to near
    stack_l, stack_a = np.stack(layers), np.stack(alphas)
    for rank in range(len(facades)):
        idx = order[rank][None]
        a = np.take_along_axis(stack_a, idx, axis=0)[0][..., None]
        layer = np.take_along_axis(stack_l, idx[..., None], axis=0)[0]
        out = out * (1 - a) + layer * a
    small = cv2.resize(out, size, interpolation=cv2.INTER_AREA)
    return np.clip(small + 0.5, 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class BuildingScene:
    """The building corner: image, true camera, façades, 3D control points."""

    image: np.ndarray
    camera: Pinhole
    facades: dict[str, Facade]
    names: list[str]
    object_points: np.ndarray
    image_points: np.ndarray


def building_scene(size: tuple[int, int] = (960, 720), res: float = 0.02, seed: int = 6,
                   noise: float = 0.2, supersample: int = 2) -> BuildingScene:
    """Two façades at the corner (12, 0) of the building, seen from the south-east.

    ``res`` is the texel size of the façade textures in metres; ``noise`` the standard
    deviation in pixels of the control points' image coordinates.
    """
    rng = np.random.default_rng(seed)
    w, h = size
    cam = look_at((21.0, -11.0, 1.7), (8.3, 3.2, 4.3), 0.95 * w, size)
    south_grid = OutputGrid.from_resolution((0, 0, 12, 8), res)
    east_grid = OutputGrid.from_resolution((0, 0, 9, 8), res)
    south = Facade("south", plane_matrix((0, 0, 0), (1, 0, 0), (0, 0, 1)), south_grid,
                   facade_texture(south_grid, rng, (150, 185, 215), (5, 3)))
    east = Facade("east", plane_matrix((12, 0, 0), (0, 1, 0), (0, 0, 1)), east_grid,
                  facade_texture(east_grid, rng, (165, 175, 190), (4, 3)))
    ground_grid = OutputGrid.from_resolution((-4, -14, 26, 12), 0.1)
    ground = Facade("ground", plane_matrix((0, 0, 0), (1, 0, 0), (0, 1, 0)), ground_grid,
                    ground_texture(ground_grid, rng))
    image = render_planes(cam, size, [ground, south, east], supersample)

    # control points: window corners and façade edges on both façades
    south_uv = [(0.4, 0.3), (3.4, 7.6), (5.8, 2.2), (8.3, 6.1), (11.6, 0.5), (10.1, 4.4),
                (1.7, 5.0)]
    east_uv = [(0.4, 7.5), (2.6, 1.2), (4.9, 5.3), (7.1, 2.8), (8.6, 7.2), (6.0, 0.4)]
    obj = [(u, 0.0, v) for u, v in south_uv] + [(12.0, u, v) for u, v in east_uv]
    names = [f"S{i + 1}" for i in range(len(south_uv))] + [f"E{i + 1}" for i in
                                                           range(len(east_uv))]
    obj = np.array(obj)
    img = cam.project(obj) + rng.normal(0.0, noise, (len(obj), 2))
    return BuildingScene(image, cam, {"south": south, "east": east}, names, obj, img)


# --------------------------------------------------------------------------- hill


def hill_elevation(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The terrain's heights in metres: a 60 m Gaussian hill on ground rising to the east."""
    hill = 60.0 * np.exp(-((x - 100.0) ** 2 + (y - 112.0) ** 2) / (2 * 22.0**2))
    return hill + 0.05 * x + 3.0 * np.sin(x / 15.0) * np.cos(y / 20.0) + 10.0


@dataclass(frozen=True)
class Terrain:
    """Posts ``Z[i, j]`` at ``x = x0 + j s``, ``y = y0 − i s`` and their bilinear surface."""

    Z: np.ndarray
    x0: float
    y0: float
    spacing: float

    @property
    def world(self) -> tuple[float, ...]:
        """The ESRI world file ``(A, D, B, E, C, F)`` of the posts."""
        s = self.spacing
        return (s, 0.0, 0.0, -s, self.x0, self.y0)

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinear heights at ``(x, y)``; NaN outside the posts."""
        s = self.spacing
        n_rows, n_cols = self.Z.shape
        fc, fr = (x - self.x0) / s, (self.y0 - y) / s
        ok = (fc >= 0) & (fc <= n_cols - 1) & (fr >= 0) & (fr <= n_rows - 1)
        j = np.clip(np.floor(fc), 0, n_cols - 2).astype(int)
        i = np.clip(np.floor(fr), 0, n_rows - 2).astype(int)
        a, b = fc - j, fr - i
        Z = self.Z.astype(np.float64)
        z = (Z[i, j] * (1 - a) * (1 - b) + Z[i, j + 1] * a * (1 - b)
             + Z[i + 1, j] * (1 - a) * b + Z[i + 1, j + 1] * a * b)
        return np.where(ok, z, np.nan)


def ray_cast(cam: Pinhole, terrain: Terrain, col: np.ndarray, row: np.ndarray) -> np.ndarray:
    """First intersections (N, 3) of the pixels' rays with the terrain; NaN for a miss.

    Each ray is marched from where it descends below the highest post, within the posts'
    box (a ray that enters the box below the surface hits its side: a miss), by steps that
    cannot cross the surface: with ``f = z_ray − Z`` the height above
    the terrain, ``|g_z|`` the ray's rise and ``L`` the steepest slope of the bilinear
    surface per horizontal metre, the horizontal step ``f / (|g_z| + L)`` (at least a
    quarter of the post spacing) ends above the surface or just past it; the crossing is
    then bisected to 1e-9 m.
    """
    d = cam.rays(col, row)
    C = cam.centre
    Z = terrain.Z.astype(np.float64)
    s = terrain.spacing
    zmin, zmax = float(Z.min()), float(Z.max())
    L = math.sqrt(2.0) * max(np.abs(np.diff(Z, axis=0)).max(), np.abs(np.diff(Z, axis=1)).max()) / s
    n_rows, n_cols = Z.shape
    box = (terrain.x0, terrain.y0 - (n_rows - 1) * s, terrain.x0 + (n_cols - 1) * s, terrain.y0)
    horiz = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)
    g = d / horiz[:, None]  # per horizontal metre
    t0 = np.zeros(len(d))
    t1 = np.full(len(d), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for axis, lo, hi in ((0, box[0], box[2]), (1, box[1], box[3])):
            a, b = (lo - C[axis]) / g[:, axis], (hi - C[axis]) / g[:, axis]
            t0 = np.maximum(t0, np.fmin(a, b))
            t1 = np.minimum(t1, np.fmax(a, b))
        down = g[:, 2] < 0
        t0 = np.where(down, np.maximum(t0, (zmax - C[2]) / g[:, 2]), np.inf)
        t1 = np.minimum(t1, np.where(down, (zmin - C[2]) / g[:, 2], -np.inf))
    hits = np.full((len(d), 3), np.nan)
    idx = np.flatnonzero(t0 < t1)
    t = t0[idx]
    lo = np.full(len(d), np.nan)
    hi = np.full(len(d), np.nan)
    rise = np.abs(g[:, 2])
    # a ray entering the posts' box below the surface meets the box's side, not the terrain
    X = C + t[:, None] * g[idx]
    above = ~(X[:, 2] < terrain.height(X[:, 0], X[:, 1]))
    idx, t = idx[above], t[above]
    while idx.size:
        X = C + t[:, None] * g[idx]
        f = X[:, 2] - terrain.height(X[:, 0], X[:, 1])
        f = np.where(np.isnan(f), 0.0, f)
        step = np.maximum(f / (rise[idx] + L), 0.25 * s)
        t_next = np.minimum(t + step, t1[idx])
        X = C + t_next[:, None] * g[idx]
        below = X[:, 2] <= terrain.height(X[:, 0], X[:, 1])
        lo[idx[below]], hi[idx[below]] = t[below], t_next[below]
        more = ~below & (t_next < t1[idx])
        idx, t = idx[more], t_next[more]
    found = np.flatnonzero(np.isfinite(hi))
    a, b = lo[found], hi[found]
    for _ in range(40):
        m = (a + b) / 2
        X = C + m[:, None] * g[found]
        below = X[:, 2] <= terrain.height(X[:, 0], X[:, 1])
        b = np.where(below, m, b)
        a = np.where(below, a, m)
    hits[found] = C + b[:, None] * g[found]
    return hits


@dataclass(frozen=True)
class HillScene:
    """The hill: image, true camera, terrain, orthophoto texture on its grid, the first
    hit of every pixel's ray (rows x cols x 3, NaN for sky) and 3D control points."""

    image: np.ndarray
    camera: Pinhole
    terrain: Terrain
    texture: np.ndarray
    texture_grid: OutputGrid
    hits: np.ndarray
    names: list[str]
    object_points: np.ndarray
    image_points: np.ndarray


def hill_scene(size: tuple[int, int] = (400, 300), dem_shape: tuple[int, int] = (100, 100),
               spacing: float = 2.0, texture_res: float = 1.0, seed: int = 7,
               noise: float = 0.2, n_points: int = 12, supersample: int = 1) -> HillScene:
    """An oblique photograph of the hill from the south, with its DEM and control points.

    The orthophoto texture covers the DEM's cells, ``(0, 0)`` to ``(cols s, rows s)``, at
    ``texture_res`` metres per texel; each rendered pixel takes the texture, bilinearly, at
    its ray's first hit (averaged over ``supersample²`` rays).
    """
    rng = np.random.default_rng(seed)
    n_rows, n_cols = dem_shape
    x0, y0 = spacing / 2, n_rows * spacing - spacing / 2
    xs = x0 + spacing * np.arange(n_cols)
    ys = y0 - spacing * np.arange(n_rows)
    Z = hill_elevation(*np.meshgrid(xs, ys)).astype(np.float32)
    terrain = Terrain(Z, x0, y0, spacing)
    extent_m = (0.0, 0.0, n_cols * spacing, n_rows * spacing)
    tgrid = OutputGrid.from_resolution(extent_m, texture_res)
    texture = ground_texture(tgrid, rng)
    cx, cy = extent_m[2] / 2, extent_m[3] / 2
    w, h = size
    cam = look_at((cx, cy - 140.0, 130.0), (cx, cy + 15.0, 15.0), 0.9 * w, size)

    k = supersample
    fine = cam.scaled(k)
    jj, ii = np.meshgrid(np.arange(w * k, dtype=np.float64), np.arange(h * k, dtype=np.float64))
    hits_fine = ray_cast(fine, terrain, jj.ravel(), ii.ravel())
    ok = np.isfinite(hits_fine[:, 0])
    mapx = np.full(len(hits_fine), -1e4, np.float32)
    mapy = np.full(len(hits_fine), -1e4, np.float32)
    mapx[ok] = (hits_fine[ok, 0] - tgrid.xmin) / tgrid.res - 0.5
    mapy[ok] = (tgrid.ymax - hits_fine[ok, 1]) / tgrid.res - 0.5
    fine_img = cv2.remap(texture.astype(np.float32), mapx.reshape(h * k, w * k),
                         mapy.reshape(h * k, w * k), cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=SKY_BGR)
    image = cv2.resize(fine_img, size, interpolation=cv2.INTER_AREA)
    image = np.clip(image + 0.5, 0, 255).astype(np.uint8)
    if k == 1:
        hits = hits_fine.reshape(h, w, 3)
    else:
        jj1, ii1 = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        hits = ray_cast(cam, terrain, jj1.ravel(), ii1.ravel()).reshape(h, w, 3)

    names, obj, img = _ground_points(rng, cam, terrain, hits, extent_m, n_points, 3 * spacing)
    img = img + rng.normal(0.0, noise, (len(obj), 2))
    return HillScene(image, cam, terrain, texture, tgrid, hits, names, obj, img)


def _ground_points(rng, cam, terrain, hits, extent_m, n_points: int, near: float):
    """Control points: terrain points the camera sees (the ray cast hits them within
    ``near``), spread over the image."""
    h, w = hits.shape[:2]
    names, obj, img = [], [], []
    tries = 0
    while len(obj) < n_points and tries < 10000:
        tries += 1
        x, y = rng.uniform(20, extent_m[2] - 20), rng.uniform(15, extent_m[3] - 20)
        X = np.array([x, y, float(terrain.height(np.array([x]), np.array([y]))[0])])
        c, r = cam.project(X[None])[0]
        if not (15 <= c <= w - 16 and 15 <= r <= h - 16):
            continue
        hit = hits[int(round(r)), int(round(c))]
        if not np.all(np.isfinite(hit)) or np.linalg.norm(hit - X) > near:
            continue
        if any(np.hypot(*(np.array([c, r]) - q)) < 0.12 * w for q in img):
            continue
        names.append(f"G{len(obj) + 1}")
        obj.append(X)
        img.append(np.array([c, r]))
    return names, np.array(obj), np.array(img)


# --------------------------------------------------------------------------- files


def write_points_csv(path: Path, names, obj: np.ndarray, img: np.ndarray) -> Path:
    """3D control points as CSV: ``name,col,row,x,y,z`` (image rounded to 0.01 px)."""
    lines = ["name,col,row,x,y,z"]
    for n, o, m in zip(names, obj, img):
        lines.append(f"{n},{m[0]:.2f},{m[1]:.2f},{o[0]:.3f},{o[1]:.3f},{o[2]:.3f}")
    path.write_text("\n".join(lines) + "\n")
    return path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", nargs="?", type=Path, default=SAMPLES)
    out = parser.parse_args(argv).out
    out.mkdir(parents=True, exist_ok=True)

    b = building_scene()
    cv2.imwrite(str(out / "ortho_building.jpg"), b.image, [cv2.IMWRITE_JPEG_QUALITY, 88])
    write_points_csv(out / "ortho_building.csv", b.names, b.object_points, b.image_points)

    hill = hill_scene(size=(800, 600), texture_res=0.5, supersample=2, n_points=14)
    cv2.imwrite(str(out / "ortho_hill.jpg"), hill.image, [cv2.IMWRITE_JPEG_QUALITY, 88])
    write_points_csv(out / "ortho_hill.csv", hill.names, hill.object_points, hill.image_points)
    dem_path = out / "ortho_hill_dem.tif"
    cv2.imwrite(str(dem_path), hill.terrain.Z)
    write_world_file(dem_path, hill.terrain.world, overwrite=True)

    cv2.imwrite(str(out / "cube_projections.png"), cube_projections())
    for name in ("ortho_building.jpg", "ortho_building.csv", "ortho_hill.jpg", "ortho_hill.csv",
                 "ortho_hill_dem.tif", "ortho_hill_dem.tfw", "cube_projections.png"):
        print(f"{out / name}  {(out / name).stat().st_size / 1024:.0f} KB")


if __name__ == "__main__":
    main()
