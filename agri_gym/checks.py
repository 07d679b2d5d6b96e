"""The one place that checks numbers given by a caller: sizes, rates, seeds and time limits.

Every public constructor and ``plan()`` of the project validates its numeric arguments here,
so a bad value is refused the same way everywhere: a ``ValueError`` naming the argument and the
value, never a later ``OverflowError`` or a silent cast. Booleans are refused where a number is
expected (``True`` is an ``int`` in Python, never what a caller meant). A value is shown in a
message by :func:`describe`, which never fails: an integer too long to print (Python refuses
``str()`` beyond 4,300 digits) is given by its number of digits, a long repr is cut short.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, TypeGuard

import numpy as np

__all__ = [
    "MAX_TIME_LIMIT_S",
    "cell_array",
    "check_choice",
    "check_finite_float",
    "check_grid",
    "check_int",
    "check_int_pair",
    "check_mapping",
    "check_non_negative_float",
    "check_positive_float",
    "check_positive_int",
    "check_seed",
    "check_time_budget",
    "check_time_limit",
    "describe",
    "is_integer",
]

_INTS = (int, np.integer)
_NUMBERS = (int, float, np.integer, np.floating)
#: What Python and numpy file under integers but no caller means as one: True and False, and
#: numpy's timedelta64 (a subclass of its signed integers; ``NaT`` reads as -2**63).
_NOT_INTS = (bool, np.bool_, np.timedelta64)


def is_integer(value: object) -> TypeGuard[int | np.integer]:
    """Whether ``value`` is a Python or numpy integer (never a bool or a numpy timedelta)."""
    return isinstance(value, _INTS) and not isinstance(value, _NOT_INTS)


#: Longest repr :func:`describe` shows in full.
_MAX_SHOWN = 80


def describe(value: object) -> str:
    """``repr(value)`` for an error message, never raising and never longer than ~80 characters.

    An integer beyond 30 digits is shown by its number of digits (Python refuses to print one
    beyond 4,300); a longer repr is cut, its length given.
    """
    if is_integer(value):
        magnitude = abs(int(value))
        if magnitude >= 10**30:
            digits = math.floor(math.log10(magnitude)) + 1
            sign = "a negative" if value < 0 else "an"
            return f"{sign} integer of {digits:,} digits"
    try:
        shown = repr(value)
    except Exception:  # a repr that fails (a broken object, a too-long integer inside)
        return f"a {type(value).__name__}"
    if len(shown) > _MAX_SHOWN:
        return f"{shown[: _MAX_SHOWN - 20]}... ({len(shown):,} characters)"
    return shown


def _finite(value: object, name: str, wanted: str) -> float:
    """``value`` as a finite float, or a ``ValueError`` saying what ``name`` must be."""
    if isinstance(value, _NOT_INTS) or not isinstance(value, _NUMBERS):
        raise ValueError(f"{name} must be {wanted}, got {describe(value)}")
    try:
        result = float(value)
    except OverflowError:  # a Python int beyond the float range
        raise ValueError(f"{name} must be {wanted}, got {describe(value)}") from None
    if not math.isfinite(result):
        raise ValueError(f"{name} must be {wanted}, got {value!r}")
    return result


def check_finite_float(value: object, name: str) -> float:
    """Any finite number (ints and numpy scalars accepted), as a float."""
    return _finite(value, name, "a finite number")


def check_positive_float(value: object, name: str) -> float:
    """A finite number > 0 (ints and numpy scalars accepted), as a float."""
    result = _finite(value, name, "a positive finite number")
    if result <= 0.0:
        raise ValueError(f"{name} must be a positive finite number, got {describe(value)}")
    return result


def check_non_negative_float(value: object, name: str) -> float:
    """A finite number >= 0, as a float."""
    result = _finite(value, name, "a finite number >= 0")
    if result < 0.0:
        raise ValueError(f"{name} must be a finite number >= 0, got {describe(value)}")
    return result


def check_int(value: object, name: str, minimum: int) -> int:
    """An integer (Python or numpy) >= ``minimum``, as an int."""
    if not is_integer(value) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {describe(value)}")
    return int(value)


def check_positive_int(value: object, name: str) -> int:
    """An integer >= 1."""
    return check_int(value, name, 1)


def check_int_pair(value: object, name: str, minimum: int | None = None) -> tuple[int, int]:
    """Two integers (a tuple, a list or a 1-D array of two), each >= ``minimum`` if given.

    Floats, strings and other iterables are refused (``(2.5, 3)`` is never read as ``(2, 3)``).
    """
    items: list[object] = []
    if isinstance(value, (tuple, list)) or (isinstance(value, np.ndarray) and value.ndim == 1):
        items = list(value)
    if len(items) != 2 or not all(is_integer(v) for v in items):
        raise ValueError(f"{name} must be a pair of integers, got {describe(value)}")
    pair = (int(items[0]), int(items[1]))  # type: ignore[call-overload]
    if minimum is not None and min(pair) < minimum:
        raise ValueError(f"{name} must be a pair of integers >= {minimum}, got {describe(value)}")
    return pair


def cell_array(cells: Sequence[int], n_cells: int) -> np.ndarray:
    """Cell indices as int64, any index outside ``0 .. n_cells - 1`` (of any size) as ``-1``.

    For code that reports bad cells rather than refusing them (the scorer): an integer beyond
    int64 is out of range whatever it is, and never an ``OverflowError``.
    """
    return np.fromiter((c if 0 <= c < n_cells else -1 for c in cells), np.int64, len(cells))


def check_mapping(value: object, name: str) -> dict[str, Any]:
    """A mapping of settings (None: none) as a fresh dict; anything else is a ``TypeError``."""
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise TypeError(f"{name} must be a dict of settings or None, got {describe(value)}")
    return dict(value)


def check_choice(value: object, name: str, choices: tuple[str, ...]) -> str:
    """One of ``choices`` (strings)."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"unknown {name} {describe(value)}; choose one of {', '.join(choices)}")
    return value


def check_seed(seed: object) -> int | None:
    """A seed: None or a non-negative integer (Python or numpy)."""
    if seed is None:
        return None
    if not is_integer(seed) or seed < 0:
        raise ValueError(f"seed must be None or a non-negative int, got {describe(seed)}")
    return int(seed)


def check_time_limit(time_limit_s: object, default: float | None) -> float | None:
    """A time limit: None (then ``default``) or a positive finite number of seconds."""
    if time_limit_s is None:
        return default
    return _finite_seconds(time_limit_s, "time_limit_s")


def check_time_budget(time_limit_s: object, default: float) -> float:
    """Like :func:`check_time_limit`, for a planner that always has a budget (``default``)."""
    return default if time_limit_s is None else _finite_seconds(time_limit_s, "time_limit_s")


#: The longest time limit taken, in seconds (about 31 years): a longer one overflows the
#: operating system's timeouts (``select``, ``poll``) and is never what a caller meant.
MAX_TIME_LIMIT_S = 1e9


def _finite_seconds(value: object, name: str) -> float:
    result = _finite(value, name, "a positive number of seconds")
    if result <= 0.0:
        raise ValueError(f"{name} must be a positive number of seconds, got {value!r}")
    if result > MAX_TIME_LIMIT_S:
        raise ValueError(
            f"{name} must be at most {MAX_TIME_LIMIT_S:,.0f} s (about 31 years), got "
            f"{describe(value)}"
        )
    return result


def check_grid(value: object, name: str, max_cells: int) -> tuple[int, int]:
    """A ``(rows, cols)`` pair of positive ints with at most ``max_cells`` cells.

    The message of the limit says what a canvas cell costs (the env's canvas observation).
    """
    h, w = check_int_pair(value, f"{name} (rows, cols)", 1)
    if h * w > max_cells:
        cells = h * w
        shown = f"{cells:,}" if cells < 10**30 else describe(cells)
        raise ValueError(
            f"a {describe(h)} x {describe(w)} {name} has {shown} cells, over the limit of "
            f"{max_cells:,} (1,000 x 1,000; the canvas observation takes ~170 bytes a cell)"
        )
    return h, w
