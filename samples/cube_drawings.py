"""The paper's cube drawings (section *Projective Mapping*: "map cube to image (drawing
perspective, parallel, isometric, cabinet)"): parallel presets of the 11-parameter mapping,
the workstation transformation onto an image, and the sheet ``cube_projections.png``.

Conventions are the package's: object x east, y north, z up; the drawing plane ``(r, t)``
has t up; image ``(col, row)``, pixel centres at integers, y down.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

from rectify.camera import Camera
from rectify.errors import InputError
from rectify.projective import ProjectiveMapping
from rectify.resection import camera_mapping


def isometric() -> ProjectiveMapping:
    """The isometric drawing: a parallel projection along a body diagonal of the axes.

    The camera looks from the south-west and above, toward north-east and down, at azimuth
    γ = −45° and elevation α = −atan(1/√2) = −35.26° (roll 0), so that the three axes are
    foreshortened equally, by √(2/3). From D41 (the paper, *Camera Angles*),
    ``c0 = (1, −1, 0)/√2``, ``c2 = (1, 1, 2)/√6``, and on the drawing plane (r right,
    t up)::

        x axis → (1/√2, 1/√6): to the right, rising 30°
        y axis → (−1/√2, 1/√6): to the left, rising 30°
        z axis → (0, √(2/3)):   straight up

    the classic isometric picture, edges at 120° to each other around the near corner.
    The visible faces of the unit cube are ``x = 0``, ``y = 0`` and ``z = 1``.
    """
    cam = Camera((0.0, 0.0, 0.0), -math.atan(1.0 / math.sqrt(2.0)), 0.0, -math.pi / 4, 1.0)
    return camera_mapping(cam, parallel=True)


def oblique(angle: float, depth: float) -> ProjectiveMapping:
    """An oblique parallel drawing: the front plane ``y = const`` in true shape, the
    receding y axis drawn at ``angle`` to the r axis and shortened by ``depth``::

        r = x + depth cos(angle) y,    t = z + depth sin(angle) y

    The paper's 11 parameters with ``c = 0`` (an affine mapping): ``a = (1, k cos φ, 0)``,
    ``b = (0, k sin φ, 1)``, ``a0 = b0 = 0``. No camera of the paper gives it, since the
    projection rays are not orthogonal to the drawing plane: it is the paper's "general
    algorithm without any fictitious camera".

    Parameters
    ----------
    angle : float
        Direction of the receding axis on the drawing plane, radians, counter-clockwise
        from r (t up).
    depth : float
        Scale of the receding axis, > 0: 1/2 for cabinet, 1 for cavalier drawings.
    """
    angle, depth = float(angle), float(depth)
    if not (math.isfinite(angle) and math.isfinite(depth) and depth > 0):
        raise InputError(f"oblique: expected a finite angle and depth > 0, got {angle}, {depth}")
    k_c, k_s = depth * math.cos(angle), depth * math.sin(angle)
    return ProjectiveMapping.from_matrix(
        [[1.0, k_c, 0.0, 0.0], [0.0, k_s, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
    )


def cabinet(angle: float = math.pi / 4) -> ProjectiveMapping:
    """The cabinet drawing: :func:`oblique` with the receding axis at half length."""
    return oblique(angle, 0.5)


def cavalier(angle: float = math.pi / 4) -> ProjectiveMapping:
    """The cavalier drawing: :func:`oblique` with the receding axis at full length."""
    return oblique(angle, 1.0)


def in_viewport(
    mapping: ProjectiveMapping, window: Sequence[float], size: tuple[int, int]
) -> ProjectiveMapping:
    """Put a frame on the drawing plane and show it in an image (the paper's workstation
    transformation, section *Orthogonal Projection*).

    The window ``(rmin, tmin, rmax, tmax)`` of the drawing plane (t up) is scaled uniformly
    by ``k`` to fit a ``width x height`` image and centred in it; pixel centres are at
    integers with y down::

        col = (width − 1)/2 + k (r − r_c),    row = (height − 1)/2 − k (t − t_c)

    with ``(r_c, t_c)`` the window's centre and ``k = min(width / (rmax − rmin),
    height / (tmax − tmin))``. The composed mapping keeps the front of ``mapping``.
    """
    try:
        rmin, tmin, rmax, tmax = (float(v) for v in window)
    except (TypeError, ValueError):
        raise InputError(f"window: expected RMIN,TMIN,RMAX,TMAX, got {window!r}") from None
    width, height = (int(v) for v in size)
    if not (rmax > rmin and tmax > tmin and width > 0 and height > 0):
        raise InputError(f"window {window!r} or size {size!r} is empty")
    k = min(width / (rmax - rmin), height / (tmax - tmin))
    rc, tc = (rmin + rmax) / 2, (tmin + tmax) / 2
    W = np.array([[k, 0.0, (width - 1) / 2 - k * rc],
                  [0.0, -k, (height - 1) / 2 + k * tc],
                  [0.0, 0.0, 1.0]])
    return ProjectiveMapping.from_matrix(mapping.front_sign * (W @ mapping.matrix))


# --------------------------------------------------------------------------- cube

CUBE_VERTICES = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], float)
# faces as vertex indices, counter-clockwise seen from outside, with their outward normal axis
CUBE_FACES = [
    ((0, 4, 6, 2), "x-"), ((1, 3, 7, 5), "x+"),
    ((0, 1, 5, 4), "y-"), ((3, 2, 6, 7), "y+"),
    ((0, 2, 3, 1), "z-"), ((4, 5, 7, 6), "z+"),
]
FACE_BGR = {"x": (90, 110, 230), "y": (110, 200, 110), "z": (230, 160, 90)}


def draw_cube(mapping, size: int, title: str) -> np.ndarray:
    """One panel: the unit cube drawn through ``mapping`` (object → drawing plane, t up).

    Faces are shaded by their normal's axis (x red, y green, z blue), lighter on the +
    side; a face is drawn when its outline keeps the counter-clockwise order seen from
    outside, which is clockwise in pixels (y down). Hidden edges are dashed.
    """
    rt = mapping(CUBE_VERTICES)
    lo, hi = rt.min(axis=0), rt.max(axis=0)
    pad = 0.18 * float((hi - lo).max())
    window = (lo[0] - pad, lo[1] - pad, hi[0] + pad, hi[1] + pad)
    px = in_viewport(mapping, window, (size, size))(CUBE_VERTICES)
    panel = np.full((size, size, 3), 255, np.uint8)
    visible_edges, hidden_edges = set(), set()
    for face, axis in CUBE_FACES:
        q = px[list(face)]
        area = 0.5 * np.sum(q[:, 0] * np.roll(q[:, 1], -1) - np.roll(q[:, 0], -1) * q[:, 1])
        edges = {tuple(sorted((face[i], face[(i + 1) % 4]))) for i in range(4)}
        if area < 0:
            colour = np.array(FACE_BGR[axis[0]], float)
            if axis[1] == "+":
                colour = 255 - 0.6 * (255 - colour)
            pts = np.round(q * 16).astype(np.int32)
            cv2.fillConvexPoly(panel, pts, tuple(int(c) for c in colour), cv2.LINE_AA, 4)
            visible_edges |= edges
        else:
            hidden_edges |= edges
    for a, b in hidden_edges - visible_edges:
        p, q = px[a], px[b]
        n = max(2, int(np.hypot(*(q - p)) / 6))
        for s in range(0, n, 2):
            u, v = p + (q - p) * s / n, p + (q - p) * (s + 1) / n
            cv2.line(panel, tuple(int(round(c)) for c in u), tuple(int(round(c)) for c in v),
                     (150, 150, 150), 1, cv2.LINE_AA)
    for a, b in visible_edges:
        cv2.line(panel, tuple(int(round(c)) for c in px[a]), tuple(int(round(c)) for c in px[b]),
                 (30, 30, 30), 2, cv2.LINE_AA)
    cv2.putText(panel, title, (12, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 0, 0), 2, cv2.LINE_AA)
    return panel


def cube_projections(panel: int = 400) -> np.ndarray:
    """The four drawings of the paper's *Projective Mapping*, 2 x 2 panels.

    Perspective and parallel (orthogonal) projection through the same camera, from the
    south-west above the cube (:func:`rectify.resection.camera_mapping`), the isometric
    preset (:func:`isometric`) and the cabinet drawing
    (:func:`cabinet`).
    """
    cam = Camera.look_at((-1.6, -2.4, 2.3), (0.5, 0.5, 0.45))
    drawings = [
        ("perspective", camera_mapping(cam)),
        ("parallel", camera_mapping(cam, parallel=True)),
        ("isometric", isometric()),
        ("cabinet", cabinet()),
    ]
    panels = [draw_cube(m, panel, title) for title, m in drawings]
    top, bottom = np.hstack(panels[:2]), np.hstack(panels[2:])
    sheet = np.vstack([top, bottom])
    sheet[panel - 1 : panel + 1, :] = 180
    sheet[:, panel - 1 : panel + 1] = 180
    return sheet
