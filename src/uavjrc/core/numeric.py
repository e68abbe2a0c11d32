"""Numeric limits of every input: what a number must be to enter the model.

One place decides which values are numbers (ints and floats, numpy scalars
included; never booleans or strings), that they fit a 64-bit float (a
401-digit integer does not), and how large a coordinate may be. Every parser
(TOML, JSON, ``--set``, the Python API) goes through :func:`finite_float`
or :func:`plain_scalar`, so a bad number is refused the same way wherever it
comes from: as an :class:`~uavjrc.core.errors.InputError` naming its source and
field.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import InputError

#: The package's one array alias: float64 arrays (positions [m], powers, rates, SNRs).
Array = NDArray[np.float64]

#: Largest |coordinate| of the area [m] (a million km). Beyond it a layout's differences
#: (d_g, Delta_r) drown in float rounding and squared distances overflow; no real search
#: area comes near it.
MAX_COORDINATE_M = 1e9
#: Shortest d_g, d_h and H_max [m]: below a millimetre a UAV d_g above its target has a radar
#: SNR (1/d^4, eq. 1) beyond any float, and no UAV flies that close anyway.
MIN_LENGTH_M = 1e-3
#: Longest decimal integer text read as a number (Python itself refuses 4300 digits).
MAX_INTEGER_DIGITS = 400


def plain_scalar(value: Any) -> Any:
    """A numpy scalar as the Python number it holds (``np.int64(10)`` -> ``10``); anything else unchanged.

    numpy integers are not ``int`` subclasses while numpy floats are ``float``
    ones; converting both keeps ``max_iter=np.int64(10)`` as valid as
    ``max_iter=np.float64(0.5)``.
    """
    if isinstance(value, np.generic) and value.dtype.kind in "biuf":
        return value.item()
    return value


def is_number(value: Any) -> bool:
    """True for ints and floats (numpy ones too); false for booleans, strings and the rest."""
    value = plain_scalar(value)
    return isinstance(value, int | float) and not isinstance(value, bool)


def finite_float(value: Any, source: str | None = None, field: str | None = None) -> float:
    """``value`` as a finite float, or :class:`InputError` saying why not.

    Parameters
    ----------
    value : Any
        An int or float (numpy scalars accepted).
    source, field : str, optional
        Where the value came from, for the error message.

    Raises
    ------
    InputError
        For a non-number (booleans and strings included), an integer too large
        for a 64-bit float, NaN or an infinity.
    """
    value = plain_scalar(value)
    if not is_number(value):
        raise InputError(f"must be a number, got {short_repr(value)}", source, field)
    try:
        number = float(value)
    except OverflowError:
        raise InputError(too_large(value), source, field) from None
    if not math.isfinite(number):
        raise InputError(f"must be a finite number, got {number!r}", source, field)
    return number


def too_large(value: Any) -> str:
    """The problem text for an integer beyond the float range."""
    digits = len(str(abs(value))) if isinstance(value, int) and value.bit_length() < 20_000 else None
    size = f"a {digits}-digit integer" if digits else "an integer"
    return f"{size} is too large for a 64-bit float (at most about 1.8e308)"


def short_repr(value: Any, most: int = 60) -> str:
    """``repr(value)`` cut to ``most`` characters (a 5000-digit number stays one readable line)."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 200:
        return f"a {value.bit_length()}-bit integer"
    text = repr(value)
    return text if len(text) <= most else text[: most - 3] + "..."


def check_coordinate(value: float, source: str | None, field: str) -> None:
    """Refuse an area coordinate beyond :data:`MAX_COORDINATE_M`."""
    if abs(value) > MAX_COORDINATE_M:
        raise InputError(
            f"must lie within +-{MAX_COORDINATE_M:g} m, got {value!r} (beyond it float rounding swamps metres)",
            source,
            field,
        )


def check_coordinates(values: np.ndarray, name: str, source: str | None = None) -> None:
    """Refuse any element of a position array beyond :data:`MAX_COORDINATE_M` (named ``name[i][j]``)."""
    beyond = np.abs(values) > MAX_COORDINATE_M
    if beyond.any():
        k = np.argwhere(beyond)[0]
        where = name + "".join(f"[{i}]" for i in k)
        check_coordinate(float(values[tuple(k)]), source, where)
