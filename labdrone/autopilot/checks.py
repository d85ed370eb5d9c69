"""Boundary checks of the autopilot: convert a value to float and refuse what the loops cannot use.

One place for the finite / positive / at-least checks the gains, setpoints and the controller
apply to their inputs; every message names where the value came from, what was expected and what
came (``"AxisGains.kp must be >= 0.0; got -1.0"``).
"""

from __future__ import annotations

import math

__all__ = ["check_finite", "check_positive", "check_nonnegative", "check_at_least"]


def _as_float(where: str, value: object) -> float:
    if isinstance(value, bool):
        raise TypeError(f"{where} must be a number; got {value!r}")
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise TypeError(f"{where} must be a number; got {type(value).__name__} {value!r}") from None


def check_finite(where: str, value: object) -> float:
    """``value`` as a float; ``ValueError`` if NaN or infinite (``TypeError`` if not a number)."""
    v = _as_float(where, value)
    if not math.isfinite(v):
        raise ValueError(f"{where} must be finite; got {value!r}")
    return v


def check_at_least(where: str, value: object, minimum: float) -> float:
    """A finite float ``>= minimum``."""
    v = check_finite(where, value)
    if v < minimum:
        raise ValueError(f"{where} must be >= {minimum}; got {value!r}")
    return v


def check_positive(where: str, value: object) -> float:
    """A finite float ``> 0``."""
    v = _as_float(where, value)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{where} must be a positive finite number; got {value!r}")
    return v


def check_nonnegative(where: str, value: object, *, allow_inf: bool = False) -> float:
    """A float ``>= 0`` (``+inf`` too with ``allow_inf``, e.g. an unknown error); NaN refused."""
    v = _as_float(where, value)
    if math.isnan(v) or v < 0.0 or (math.isinf(v) and not allow_inf):
        expected = "a number >= 0 (inf allowed)" if allow_inf else "a finite number >= 0"
        raise ValueError(f"{where} must be {expected}; got {value!r}")
    return v
