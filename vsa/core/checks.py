"""Argument checks at the package's public boundary, one helper per kind of argument.

Book chapter: ``book/06_closed_loop.ipynb`` (what a controller refuses, and how it says so).

Each helper returns the value in its canonical type or raises one ``ValueError`` line that
names the argument. Only constructors and the controllers' ``control`` call them; the
functions inside trust their callers.
"""
from __future__ import annotations

import math
from numbers import Integral, Real
from typing import Any

import numpy as np


def _real(value: Any) -> bool:
    return isinstance(value, Real) and not isinstance(value, (bool, np.bool_))


def positive(value: Any, name: str, unit: str = "") -> float:
    """``value`` as a finite float > 0.

    Examples
    --------
    >>> positive(0.01, "Ts", "s")
    0.01
    """
    if not (_real(value) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number{f' ({unit})' if unit else ''}, "
                         f"got {value!r}")
    return float(value)


def nonnegative(value: Any, name: str) -> float:
    """``value`` as a finite float >= 0."""
    if not (_real(value) and math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)


def integer(value: Any, name: str, minimum: int = 1) -> int:
    """``value`` as an int >= ``minimum``.

    Examples
    --------
    >>> integer(20, "horizon", 2)
    20
    """
    if not (isinstance(value, Integral) and not isinstance(value, (bool, np.bool_)) and value >= minimum):
        raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}")
    return int(value)


def flag(value: Any, name: str) -> bool:
    """``value`` as a bool (a bool or numpy bool only)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def choice(value: Any, options: tuple, name: str) -> Any:
    """``value`` if it is one of ``options``."""
    if not (isinstance(value, (str, type(None))) and value in options):
        raise ValueError(f"{name} must be one of {options}, got {value!r}")
    return value


def array(value: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    """``value`` as a finite float array of the given shape.

    Examples
    --------
    >>> array([1, 2], (2,), "u").tolist()
    [1.0, 2.0]
    """
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of numbers of shape {shape}, got {value!r}") from None
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    return a


#: Largest accepted weight: beyond it the condensed Hessian loses all precision.
MAX_WEIGHT = 1e12


def weights(value: Any, n: int, name: str, strict: bool) -> tuple[float, ...]:
    """Diagonal weights: ``n`` numbers, each > 0 (``strict``) or >= 0, at most :data:`MAX_WEIGHT`.

    Examples
    --------
    >>> weights((100, 0.1), 2, "Q", strict=False)
    (100.0, 0.1)
    """
    w = array(value, (n,), name)
    if np.any(w > MAX_WEIGHT) or np.any(w <= 0 if strict else w < 0):
        raise ValueError(f"{name} entries must be {'>' if strict else '>='} 0 and <= {MAX_WEIGHT:g}, "
                         f"got {w.tolist()}")
    return tuple(w.tolist())
