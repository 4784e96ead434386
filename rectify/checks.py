"""Checks of scalar arguments: each returns the value as a float or raises
:class:`~rectify.errors.InputError` naming the argument and the value it got."""

from __future__ import annotations

import math

from rectify.errors import InputError

__all__ = ["number", "positive", "non_negative", "below_right_angle"]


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
