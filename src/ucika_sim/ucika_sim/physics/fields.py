"""The check of bounded numeric fields shared by the settings dataclasses (the fixed constants,
the model options, the motor, a run's limits): a real number, finite (+inf only where allowed)
and within inclusive bounds, or one line naming the field, its value and the limit."""

from __future__ import annotations

import math

import numpy as np


class FieldError(ValueError):
    """A field's value is invalid; ``field``, ``value`` and ``limit`` say why."""

    def __init__(self, field: str, value, limit: str):
        self.field = field
        self.value = value
        self.limit = limit
        super().__init__(f"{field} = {value!r} is invalid: {limit}")


def _range_text(low: float, high: float) -> str:
    if high == math.inf:
        return f"must be >= {low:g}"
    if low == -math.inf:
        return f"must be <= {high:g}"
    return f"must be within [{low:g}, {high:g}]"


def checked_number(name: str, value, low: float = -math.inf, high: float = math.inf, allow_inf: bool = False,
                   error: type = FieldError) -> float:
    """``value`` as a float if it is a real number within [low, high] (or +inf with ``allow_inf``); else ``error``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise error(name, value, "must be a real number")
    value = float(value)
    if math.isnan(value) or (math.isinf(value) and not (allow_inf and value > 0)):
        raise error(name, value, "must be finite" + (" or +inf" if allow_inf else ""))
    if not (low <= value <= high or (allow_inf and value == math.inf)):
        raise error(name, value, _range_text(low, high))
    return value


def check_fields(instance, bounds: dict, error: type = FieldError) -> None:
    """Check the fields of a frozen dataclass named in ``bounds`` and store them as floats.

    bounds: field name -> (low, high) or (low, high, allow_inf), as for :func:`checked_number`.
    """
    for name, limits in bounds.items():
        object.__setattr__(instance, name, checked_number(name, getattr(instance, name), *limits, error=error))
