"""Pixel types and premultiplied alpha.

Pixels are ``uint8``, ``uint16`` or ``float32``, full scale (white, opaque alpha) ``m`` =
255, 65535 or 1.0. BGRA colour is interpolated premultiplied, ``B·α/m, G·α/m, R·α/m``, so
that no colour of transparent pixels bleeds into their neighbours.
"""

from __future__ import annotations

import numpy as np

from rectify.errors import InputError

__all__ = ["full_scale", "premultiply", "unpremultiply"]

_FULL_SCALE = {np.dtype(np.uint8): 255.0, np.dtype(np.uint16): 65535.0, np.dtype(np.float32): 1.0}
_DTYPE_NAMES = "uint8, uint16 or float32"


def full_scale(dtype: np.dtype | type | str) -> float:
    """255.0, 65535.0 or 1.0 for ``uint8``, ``uint16``, ``float32``; ``InputError`` else."""
    try:
        dtype = np.dtype(dtype)
    except TypeError:
        raise InputError(f"expected a pixel type {_DTYPE_NAMES}, got {dtype!r}") from None
    if dtype not in _FULL_SCALE:
        raise InputError(f"expected a pixel type {_DTYPE_NAMES}, got {dtype}")
    return _FULL_SCALE[dtype]


def _check_bgra(pixels: np.ndarray, what: str) -> None:
    if pixels.ndim != 3 or pixels.shape[2] != 4:
        raise InputError(f"{what}: expected BGRA pixels of shape (H, W, 4), got {pixels.shape}")


def premultiply(pixels: np.ndarray) -> np.ndarray:
    """``(H, W, 4)`` BGRA pixels with colour times ``α/m``, as float32 in the input's scale.

    float32 holds every uint8 and uint16 value, so :func:`unpremultiply` restores them
    exactly where alpha > 0.
    """
    pixels = np.asarray(pixels)
    _check_bgra(pixels, "premultiply")
    if pixels.dtype not in _FULL_SCALE:
        raise InputError(f"premultiply: expected {_DTYPE_NAMES} pixels, got {pixels.dtype}")
    out = pixels.astype(np.float32)
    out[..., :3] *= out[..., 3:4] * np.float32(1.0 / full_scale(pixels.dtype))
    return out


def unpremultiply(pixels: np.ndarray, *, dtype: np.dtype | type) -> np.ndarray:
    """The inverse of :func:`premultiply`, as ``dtype`` (which fixes ``m``).

    Alpha is clipped to ``0 … m`` first (interpolation overshoots); colour is ``·m/α``
    where alpha > 0 and 0 elsewhere, rounded and clipped for integer types. float32
    comes back to the rounding of one float32 product (relative 6e-8).
    """
    pixels = np.asarray(pixels)
    _check_bgra(pixels, "unpremultiply")
    dtype = np.dtype(dtype)
    if dtype not in _FULL_SCALE:
        raise InputError(f"unpremultiply: expected dtype {_DTYPE_NAMES}, got {dtype}")
    full = full_scale(dtype)
    work = pixels.astype(np.float32, copy=True)
    alpha = np.clip(work[..., 3:4], 0.0, full, out=work[..., 3:4])
    colour = work[..., :3]
    np.divide(colour * np.float32(full), alpha, out=colour, where=alpha > 0)
    colour[np.broadcast_to(alpha <= 0, colour.shape)] = 0.0
    if dtype.kind == "u":
        np.clip(np.rint(work, out=work), 0.0, full, out=work)
    return work.astype(dtype, copy=False)
