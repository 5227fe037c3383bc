"""How a LaneChange-v0 config value is checked: by the kind of its key (``check``), with errors that say what to change.

:class:`~sb3_adherence.envs.lane_change.config.LaneChangeConfig` calls :func:`checked` on each key's value, with the
key's metadata (its check, unit and bounds).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from sb3_adherence.envs.lane_change.logic import RIGHT_TURN, STRAIGHT
from sb3_adherence.envs.lane_change.recommenders import RULES
from sb3_adherence.human.compliance import check_finite, check_learning_rate

BASELINE_NAMES = ("paper", "mobil")
#: The human's compliance models (config key ``compliance``; see :mod:`.compliance`).
COMPLIANCE_NAMES = ("constant", "contextual", "drift", "trust")


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _finite(value: Any) -> float | None:
    """``value`` as the float it is stored as, or None if it is not a finite number (a huge int overflows)."""
    if not _is_number(value):
        return None
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


def _number(key: str, value: Any, what: str = "a finite number") -> float:
    number = _finite(value)
    if number is None:
        raise ValueError(f"Config key {key!r} must be {what}, got {value!r} ({type(value).__name__}).")
    return number


def checked(key: str, value: Any, metadata: Mapping[str, Any]) -> Any:
    """``value`` of config key ``key`` in its stored type, or a ValueError naming the key, type and range."""
    value = _converted(key, value, metadata["check"], metadata["minimum"], metadata["maximum"])
    maximum = metadata["maximum"]
    if maximum is not None and value > maximum:
        raise ValueError(
            f"Config key {key!r} must be at most {maximum:g} {metadata['unit']}, got {value!r}: larger values leave "
            "the scenario's physical range or overflow its arithmetic (see the bounds in "
            "sb3_adherence/envs/lane_change/config.py)."
        )
    return value


def _converted(key: str, value: Any, check: str, minimum: int | None, maximum: float | None) -> Any:
    """``value`` of config key ``key`` in its stored type, checked against everything but the upper bound."""
    if check == "int":
        if not _is_int(value) or value < minimum:
            raise ValueError(f"Config key {key!r} must be an integer >= {minimum} (at most {maximum}), got {value!r}.")
        return int(value)
    if check == "bool":
        if not isinstance(value, (bool, np.bool_)):
            raise ValueError(f"Config key {key!r} must be True or False, got {value!r}.")
        return bool(value)
    # The trust model's arguments, checked as TrustCompliance checks them.
    if check == "rate":
        return check_learning_rate(value, f"Config key {key!r}")
    if check == "finite":
        return check_finite(value, f"Config key {key!r}")
    if check == "positive":
        number = _number(key, value, "a finite number > 0")
        if number <= 0:
            raise ValueError(f"Config key {key!r} must be positive (a finite number > 0), got {value!r}.")
        return number
    if check == "non_negative":
        number = _number(key, value, "a finite number >= 0")
        if number < 0:
            raise ValueError(f"Config key {key!r} must be >= 0 (a finite number), got {value!r}.")
        return number
    if check == "probability":
        number = _number(key, value, "a probability (a number in [0, 1])")
        if not 0 <= number <= 1:
            raise ValueError(f"Config key {key!r} must be a probability in [0, 1], got {value!r}.")
        return number
    # A name must be a str: an array's == would compare elementwise and pass the membership test.
    if check == "baseline":
        if not callable(value) and not (isinstance(value, str) and value in BASELINE_NAMES):
            raise ValueError(
                f"Config key 'baseline' is {value!r}: use one of {BASELINE_NAMES} or a callable "
                "(TrafficSnapshot, RoadLayout) -> probabilities over (left, keep, right)."
            )
        return value
    if check == "recommender":
        if value is not None and not (isinstance(value, str) and value in RULES):
            raise ValueError(f"Config key {key!r} is {value!r}: use None or a rule's name, one of {sorted(RULES)}.")
        return value
    if check == "compliance":
        if not (isinstance(value, str) and value in COMPLIANCE_NAMES):
            raise ValueError(
                f"Config key 'compliance' is {value!r} ({type(value).__name__}): use one of the names "
                f"{COMPLIANCE_NAMES}, a str (see the README, section Dynamic compliance)."
            )
        return value
    if check == "lanes":
        if isinstance(value, (str, bytes)) or not np.iterable(value) or not len(value):
            raise ValueError(f"Config key {key!r} must be a non-empty list of lane numbers, got {value!r}.")
        if not all(_is_int(lane) for lane in value) or len(set(value)) != len(value):
            raise ValueError(f"Config key {key!r} must be distinct integers (lane numbers), got {value!r}.")
        return tuple(int(lane) for lane in value)
    if check == "positions":
        if isinstance(value, (str, bytes)) or not np.iterable(value):
            raise ValueError(f"Config key {key!r} must be a list of finite numbers [m], got {value!r}.")
        return tuple(_number(f"{key}[{i}]", item) for i, item in enumerate(value))
    if check == "vehicles":
        return tuple(_fixed_vehicle(key, entry) for entry in _iterable(key, value))
    raise AssertionError(f"unknown check {check!r}")


def _iterable(key: str, value: Any) -> Any:
    if isinstance(value, (str, bytes)) or not np.iterable(value):
        raise ValueError(f"Config key {key!r} must be a list of [position, lane, destination], got {value!r}.")
    return value


def _fixed_vehicle(key: str, entry: Any) -> tuple[float, int, int]:
    expected = f"[position (finite number, m), lane (integer), destination ({STRAIGHT} straight or {RIGHT_TURN} right)]"
    if isinstance(entry, (str, bytes)) or not np.iterable(entry) or len(entry) != 3:
        raise ValueError(f"Config key {key!r}: entry {entry!r} must be {expected}.")
    x, lane, destination = entry
    if _finite(x) is None or not _is_int(lane) or not _is_int(destination) or destination not in (STRAIGHT, RIGHT_TURN):
        raise ValueError(f"Config key {key!r}: entry {list(entry)!r} must be {expected}.")
    return float(x), int(lane), int(destination)
