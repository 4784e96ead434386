"""Checks of scalar arguments: each returns the value as a float or raises
:class:`~rectify.errors.InputError` naming the argument and the value it got; and
:func:`jsonable`, the one conversion of results to plain JSON data."""

from __future__ import annotations

import math
import os

from rectify.errors import InputError, OptionError

__all__ = ["number", "positive", "non_negative", "below_right_angle", "jsonable"]


def number(value, name: str) -> float:
    """``value`` as a finite float."""
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(out):
        raise InputError(f"{name}: expected a finite number, got {out}")
    return out


def positive(value, name: str) -> float:
    """``value`` as a finite float > 0."""
    out = number(value, name)
    if out <= 0.0:
        raise InputError(f"{name}: expected a positive number, got {out:g}")
    return out


def non_negative(value, name: str) -> float:
    """``value`` as a finite float >= 0."""
    out = number(value, name)
    if out < 0.0:
        raise InputError(f"{name}: expected a non-negative number, got {out:g}")
    return out


def below_right_angle(value, name: str) -> float:
    """``value`` (radians) as a finite float strictly inside (-π/2, π/2)."""
    out = number(value, name)
    if not abs(out) < math.pi / 2:
        raise InputError(f"{name}: expected an angle with |{name}| < 90°, got "
                         f"{math.degrees(out):.6g}°")
    return out


def as_option(check, value, name: str):
    """``check(value, name)``, its refusal as an :class:`OptionError` of ``name``."""
    try:
        return check(value, name)
    except InputError as exc:
        raise OptionError((name,), str(exc).removeprefix(f"{name}: ")) from None


def jsonable(value):
    """Plain JSON data: numpy scalars and arrays to Python numbers and nested lists, tuples
    to lists, paths to strings, dict keys to strings, NaN and ±inf to None.

    >>> import numpy as np
    >>> jsonable({"rms": np.float64("nan"), 1: (np.arange(2), 0.5)})
    {'rms': None, '1': [[0, 1], 0.5]}
    """
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return jsonable(value.tolist())
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
