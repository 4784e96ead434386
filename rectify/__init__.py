"""rectify: photogrammetric rectification of façades, maps and converging verticals.

The mathematics follows G. Hoffmann, *Euler Angles and Projections*. Conventions used
throughout the package (each module restates the ones it relies on):

- vectors are column vectors, matrices apply on the left, frames are right-handed;
- rotations are passive coordinate transformations ``x2 = R21 @ x1``;
- image coordinates are ``(col, row)``, x right, y down, pixel centres at integers;
- object coordinates are x right/east, y up/north, z up;
- the projective mapping runs object → image.
"""

from rectify.errors import DegenerateError, InputError, RectifyError

__version__ = "0.1.0"

__all__ = ["RectifyError", "InputError", "DegenerateError", "__version__"]
