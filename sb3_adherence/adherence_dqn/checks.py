"""Checks of the learner's arguments: each raises a clear error naming the argument, or returns the value.

Python's ``bool`` is an ``int`` and ``"no"`` is truthy, so numbers and flags are checked by type, not coerced.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def check_bool(value: Any, name: str) -> bool:
    """``value`` as a bool; a bool or a numpy bool only (not ``"no"``, ``0`` or ``None``)."""
    if not isinstance(value, bool | np.bool_):
        raise TypeError(f"{name} must be True or False, got {value!r} ({type(value).__name__}).")
    return bool(value)


def check_positive_int(value: Any, name: str) -> int:
    """``value`` as an int >= 1; an int or a numpy integer only (not a float, a string or a bool)."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        raise TypeError(f"{name} must be a positive integer, got {value!r} ({type(value).__name__}).")
    if value < 1:
        raise ValueError(f"{name} must be at least 1, got {value}.")
    return int(value)


def check_non_negative_float(value: Any, name: str) -> float:
    """``value`` as a finite float >= 0; a real number only (not a string or a bool)."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.integer | np.floating):
        raise TypeError(f"{name} must be a number, got {value!r} ({type(value).__name__}).")
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be finite and >= 0, got {value}.")
    return float(value)


def check_net_arch(value: Any, name: str) -> list[int]:
    """``value`` as a list of hidden layer sizes (positive ints), e.g. ``[64, 64]``; ``[]`` is a linear network."""
    if not isinstance(value, list | tuple) or not all(
        isinstance(size, int | np.integer) and not isinstance(size, bool) and size >= 1 for size in value
    ):
        raise ValueError(f"{name} must be a list of hidden layer sizes (positive integers, e.g. [64, 64]): {value!r}")
    return [int(size) for size in value]
