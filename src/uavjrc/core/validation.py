"""Input coercion shared by every reader: strict numbers, finite arrays, normalised weights.

Errors are :class:`~uavjrc.core.errors.InputError` naming the source and the
field (``targets[2]``), so that the command line prints one line.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from .errors import InputError
from .numeric import Array, short_repr, too_large


def as_number_array(value: ArrayLike, name: str, source: str | None = None) -> Array:
    """Strictly convert numbers (nested lists or an array) to a finite float array.

    Unlike ``np.asarray(value, dtype=float)`` this refuses strings (``"1.0"``)
    and booleans, which numpy would silently turn into numbers.
    """
    if isinstance(value, np.ndarray) and value.dtype.kind in "iuf":
        arr = value.astype(float)
    else:
        bad = _first_non_number(value, name)
        if bad is not None:
            where, item = bad
            raise InputError(f"must be a number, got {short_repr(item)}", source, where)
        try:
            arr = np.asarray(value, dtype=float)
        except OverflowError:
            where, item = _first_too_large(value, name)
            raise InputError(too_large(item), source, where) from None
        except (TypeError, ValueError):
            raise InputError("must be numbers (nested lists of the right shape)", source, name) from None
    if not np.all(np.isfinite(arr)):
        k = np.argwhere(~np.isfinite(arr))[0]
        where = name + "".join(f"[{i}]" for i in k)
        raise InputError(f"must be a finite number, got {float(arr[tuple(k)])!r}", source, where)
    return arr


def _first_too_large(value: object, where: str) -> tuple[str, object]:
    """Path and value of the first integer inside nested lists that no float can hold."""
    if isinstance(value, list | tuple):
        for k, item in enumerate(value):
            try:
                np.asarray(item, dtype=float)
            except OverflowError:
                return _first_too_large(item, f"{where}[{k}]")
    return where, value


def _first_non_number(value: object, where: str) -> tuple[str, object] | None:
    """Path and value of the first element of nested lists that is not an int or float."""
    if isinstance(value, list | tuple | np.ndarray):
        for k, item in enumerate(value):
            bad = _first_non_number(item, f"{where}[{k}]")
            if bad is not None:
                return bad
        return None
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.integer | np.floating):
        return where, value
    return None


def normalise_weights(weights: ArrayLike, m: int, source: str | None = None) -> Array:
    """Validate objective weights and scale them to sum to one.

    Weights that already sum to one up to rounding are returned unchanged, so
    that normalising is idempotent and files written with normalised weights
    read back bit for bit.
    """
    w = as_number_array(weights, "weights", source)
    if w.shape != (m,):
        raise InputError(f"must hold {m} numbers (one per target), got shape {w.shape}", source, "weights")
    if np.any(w < 0):
        k = int(np.flatnonzero(w < 0)[0])
        raise InputError(f"must not be negative, got {w[k]:g}", source, f"weights[{k}]")
    with np.errstate(over="ignore"):
        total = float(w.sum())
    if not math.isfinite(total):  # finite weights whose sum overflows (1e308 each): scale by the largest first
        w = w / w.max()
        total = float(w.sum())
    if total <= 0:
        raise InputError("must not all be zero", source, "weights")
    if abs(total - 1.0) <= 8 * m * np.finfo(float).eps:
        return w.copy()
    return w / total


__all__ = ["as_number_array", "normalise_weights"]
