"""rectify: photogrammetric rectification of façades, maps and converging verticals.

The mathematics follows G. Hoffmann, *Euler Angles and Projections* ("the paper"). The
conventions, restated by each module that relies on them:

- vectors are column vectors, matrices apply on the left, frames are right-handed;
- rotations are passive coordinate transformations ``x2 = R21 @ x1``;
- image coordinates are ``(col, row)``, x right, y down, pixel centres at integers;
- object coordinates are x right/east, y up/north, z up;
- the projective mapping runs object → image.

The names below are the public API; everything else is reached through its module.
They load on first use, so ``import rectify`` (and the command's start-up) stays light.
"""

from importlib import import_module

from rectify.errors import (
    DegenerateError,
    FileFormatError,
    HorizonError,
    InputError,
    OptionError,
    OutputError,
    RectifyError,
)

__version__ = "0.1.0"

_LAZY = {
    "rotation": "rectify.rotation",
    "camera": "rectify.camera",
    "Camera": "rectify.camera",
    "TiltedViewplane": "rectify.camera",
    "ProjectiveMapping": "rectify.projective",
    "ControlPoints": "rectify.points",
    "GeoTransform": "rectify.georef",
    "WarpOptions": "rectify.jobs",
    "rectify_file": "rectify.jobs",
    "rectify_plane": "rectify.jobs",
    "orthorectify": "rectify.jobs",
    "correct_file": "rectify.jobs",
}

__all__ = [
    "RectifyError", "InputError", "OptionError", "FileFormatError", "DegenerateError",
    "HorizonError", "OutputError", *_LAZY, "__version__",
]


def __getattr__(name: str):
    if name not in _LAZY:
        raise AttributeError(f"module 'rectify' has no attribute {name!r}")
    module = import_module(_LAZY[name])
    value = module if module.__name__ == f"rectify.{name}" else getattr(module, name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
