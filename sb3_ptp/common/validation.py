"""Checks of user-given settings shared by the package's constructors."""

from __future__ import annotations

import math
from numbers import Integral, Real
from typing import Any


def is_whole_number(value: Any) -> bool:
    """Whether ``value`` is an integer or a float with an integer value (not a bool, NaN,
    inf or a string), so that a constructor's own check names the bad setting instead of
    ``int()`` raising for NaN or a string first."""
    if isinstance(value, bool):
        return False
    if isinstance(value, Integral):
        return True
    return isinstance(value, Real) and math.isfinite(value) and float(value).is_integer()
