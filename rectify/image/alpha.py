"""Pixel types and premultiplied alpha.

Pixels are ``uint8``, ``uint16`` or ``float32``, full scale (white, opaque alpha) ``m`` =
255, 65535 or 1.0. BGRA colour is interpolated premultiplied, ``B·α/m, G·α/m, R·α/m``, so
that no colour of transparent pixels bleeds into their neighbours.
"""

from __future__ import annotations

import cv2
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
    """``(H, W, 4)`` BGRA pixels with colour times ``α/m``, as float32 in the input's scale
    (which holds every uint8 and uint16 value, so :func:`unpremultiply` restores them)."""
    pixels = np.asarray(pixels)
    _check_bgra(pixels, "premultiply")
    if pixels.dtype not in _FULL_SCALE:
        raise InputError(f"premultiply: expected {_DTYPE_NAMES} pixels, got {pixels.dtype}")
    out = pixels.astype(np.float32)  # then one OpenCV pass: numpy's strided slices are slower
    a = out[..., 3] * np.float32(1.0 / full_scale(pixels.dtype))
    return cv2.multiply(out, cv2.merge([a, a, a, np.ones_like(a)]), dst=out)


def unpremultiply(pixels: np.ndarray, *, dtype: np.dtype | type,
                  overwrite: bool = False) -> np.ndarray:
    """The inverse of :func:`premultiply`, as ``dtype`` (which fixes ``m``): alpha clipped to
    ``0 … m`` (interpolation overshoots), colour ``·m/α`` where alpha > 0, else 0, rounded
    and clipped for integer types. ``overwrite`` lets a float32 input be the work array.
    """
    pixels = np.asarray(pixels)
    _check_bgra(pixels, "unpremultiply")
    dtype = np.dtype(dtype)
    if dtype not in _FULL_SCALE:
        raise InputError(f"unpremultiply: expected dtype {_DTYPE_NAMES}, got {dtype}")
    full = np.float32(full_scale(dtype))
    work = pixels.astype(np.float32, copy=not overwrite)
    a = np.clip(work[..., 3], 0.0, full)
    d = np.where(a > 0, a, np.float32(np.inf))  # colour / inf = 0
    work *= full
    cv2.divide(work, cv2.merge([d, d, d, np.full_like(a, full)]), dst=work)
    work[..., 3] = a
    if dtype.kind == "u":
        np.clip(np.rint(work, out=work), 0.0, full, out=work)
    else:
        work += np.float32(0.0)  # -0.0 to 0.0
    return work.astype(dtype, copy=False)
