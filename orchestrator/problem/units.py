"""Units: the one place where scene values are turned into SI.

Scene files may give a quantity as a plain number (taken as SI) or as a string
``"<number> [pi] <unit>"``, e.g. ``"2 mm"``, ``"2000 MPa"``, ``"20 pi rad/s"``,
``"4.5 Pa s"``. Inside the code everything is SI.
"""

from __future__ import annotations

import math
import re

#: Factor to SI for every unit a scene may use, grouped by the SI unit.
UNITS: dict[str, dict[str, float]] = {
    "m": {"m": 1.0, "mm": 1e-3, "um": 1e-6, "cm": 1e-2},
    "Pa": {"Pa": 1.0, "kPa": 1e3, "MPa": 1e6, "GPa": 1e9},
    "kg/m^3": {"kg/m^3": 1.0, "kg/m3": 1.0, "g/cm^3": 1e3, "g/cm3": 1e3},
    "Pa s": {"Pa s": 1.0, "Pa*s": 1.0, "mPa s": 1e-3, "mPa*s": 1e-3, "cP": 1e-3, "P": 0.1},
    "rad/s": {"rad/s": 1.0, "Hz": 2.0 * math.pi},
    "s": {"s": 1.0, "ms": 1e-3},
    "1": {"": 1.0},
}

_QUANTITY = re.compile(r"^\s*([-+]?[0-9.]+(?:[eE][-+]?[0-9]+)?)?\s*(pi)?\s*(.*?)\s*$")


def to_si(value: float | int | str, dimension: str, key: str = "value") -> float:
    """Convert a scene quantity to SI.

    Parameters
    ----------
    value
        A number (already SI) or a string such as ``"2 mm"`` or ``"20 pi rad/s"``.
    dimension
        The SI unit expected, a key of :data:`UNITS`.
    key
        Scene key, used in error messages.

    Raises
    ------
    ValueError
        If the string cannot be parsed or its unit does not fit ``dimension``.
    """
    if isinstance(value, bool):
        raise ValueError(f"{key}: expected a number in {dimension}, got {value!r}")
    if isinstance(value, (int, float)):
        return float(value)
    if not isinstance(value, str):
        raise ValueError(f"{key}: expected a number in {dimension}, got {value!r}")
    match = _QUANTITY.match(value)
    number, pi, unit = match.groups() if match else (None, None, None)
    if match is None or (number is None and pi is None):
        raise ValueError(f"{key}: cannot read {value!r} as a quantity in {dimension}")
    factors = UNITS[dimension]
    if unit not in factors:
        valid = ", ".join(repr(u) for u in factors)
        raise ValueError(f"{key}: unit {unit!r} in {value!r} is not one of {valid}")
    x = float(number) if number is not None else 1.0
    return x * (math.pi if pi else 1.0) * factors[unit]
