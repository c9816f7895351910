"""The typed value checks of the scenario files (:mod:`scenarios.core.scenario_file`).

Each ``as_…`` check takes one value as ``tomllib`` parsed it and returns it typed, or raises
:class:`InvalidValue`; the table reader (:class:`scenarios.core.scenario_file.Table`) turns that
into a one-line :class:`controllers.errors.ConfigurationError` naming the file, the key, the value
and what was expected. Units are the key's own (the checks convert none).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np


class InvalidValue(Exception):
    """A value is not what its key expects (raised by the checks; the reader adds the message)."""


def is_finite(v: float) -> bool:
    """Whether the number ``v`` is finite (not ±inf, not NaN)."""
    return math.isfinite(v)


def is_positive(v: float) -> bool:
    """Whether the number ``v`` is finite and > 0."""
    return math.isfinite(v) and v > 0


def as_number(v, ok: Callable[[float], bool]) -> float:
    """``v`` as a float: an int or a float (not a bool, not NaN) for which ``ok`` holds."""
    if isinstance(v, bool) or not isinstance(v, int | float) or math.isnan(v) or not ok(v):
        raise InvalidValue
    return float(v)


def as_integer(v, low: int, high: float = math.inf) -> int:
    """``v`` as an int (not a bool) in [``low``, ``high``]."""
    if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= high:
        raise InvalidValue
    return v


def as_choice(v, choices: Sequence[str]) -> str:
    """``v`` as one of the strings ``choices``."""
    if not isinstance(v, str) or v not in choices:
        raise InvalidValue
    return v


def as_string(v) -> str:
    """``v`` as a string (any, the empty one included)."""
    if not isinstance(v, str):
        raise InvalidValue
    return v


def as_stem(v, max_length: int) -> str:
    """``v`` as a file-name stem: a non-empty string of at most ``max_length`` letters, digits,
    ``_``, ``-`` and ``.``."""
    if not isinstance(v, str) or not 0 < len(v) <= max_length:
        raise InvalidValue
    if not all(c.isalnum() or c in "_-." for c in v):
        raise InvalidValue
    return v


def as_boolean(v) -> bool:
    """``v`` as a bool (``true`` or ``false``; no number stands for one)."""
    if not isinstance(v, bool):
        raise InvalidValue
    return v


def as_vector(v, size: int, ok: Callable[[float], bool] = is_finite) -> tuple[float, ...]:
    """``v`` as a non-empty tuple of ``size`` finite floats for which ``ok`` holds."""
    if not isinstance(v, list) or len(v) != size or not v:
        raise InvalidValue
    return tuple(as_number(x, lambda x: is_finite(x) and ok(x)) for x in v)


def as_rows(v, cols: int) -> np.ndarray:
    """``v`` as an (n, ``cols``) float array, n ≥ 3: a list of points, each a list of ``cols``
    finite numbers."""
    if not isinstance(v, list) or len(v) < 3:
        raise InvalidValue
    return np.array([as_vector(row, cols) for row in v])
