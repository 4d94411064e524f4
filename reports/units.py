"""How reports print numbers: lengths in mm and µm as the paper does, times in ms and s.

One unit per quantity, not per value: a worst value and its margin to the limit print in the
unit the limit is best read in (mm for the 1 mm RCM tolerance, µm for the 25 µm insertion
bounds), so a row never mixes them. A value close to its limit is printed with as many digits
as it takes not to look equal to it: 0.99963 mm beside eps = 1 mm prints 0.9996 mm, never
1.000 mm.
"""

from __future__ import annotations

import math

MAX_DECIMALS = 9


def length_scale(reference_m: float | None) -> tuple[str, float, int]:
    """The unit, factor and usual decimals for lengths of about ``reference_m``."""
    if reference_m is not None and math.isfinite(reference_m) and abs(reference_m) < 1e-4:
        return "µm", 1e6, 1
    return "mm", 1e3, 3


def _digits(value: float, limit: float | None, decimals: int) -> int:
    """Decimals enough that ``value`` does not print as ``limit`` unless they are equal."""
    if limit is None or not math.isfinite(limit) or value == limit:
        return decimals
    while decimals < MAX_DECIMALS and f"{value:.{decimals}f}" == f"{limit:.{decimals}f}":
        decimals += 1
    return decimals


def format_number(value: float, decimals: int, limit: float | None = None) -> str:
    return f"{value:.{_digits(value, limit, decimals)}f}"


def format_length(
    value_m: float | None, reference_m: float | None = None, limit_m: float | None = None
) -> str:
    """A length in the unit of ``reference_m`` (default: the value itself), kept apart from
    ``limit_m`` when it is near it."""
    if value_m is None:
        return "-"
    if math.isinf(value_m):
        return "unbounded"
    unit, factor, decimals = length_scale(reference_m if reference_m is not None else value_m)
    limit = None if limit_m is None else limit_m * factor
    return f"{format_number(value_m * factor, decimals, limit)} {unit}"


def format_time(value_s: float | None, limit_s: float | None = None) -> str:
    if value_s is None:
        return "-"
    if math.isinf(value_s):
        return "never"
    if abs(value_s) < 1.0:
        limit = None if limit_s is None else limit_s * 1e3
        return f"{format_number(value_s * 1e3, 0, limit)} ms"
    return f"{format_number(value_s, 3, limit_s)} s"


def format_value(
    value: float | None, unit: str, limit: float | None = None, reference: float | None = None
) -> str:
    """A requirement's value in its unit (SI ``m``, ``s``, or a count such as ``loops``)."""
    if unit == "m":
        return format_length(value, reference if reference is not None else limit, limit)
    if unit == "s":
        return format_time(value, limit)
    if value is None:
        return "-"
    if math.isinf(value):
        return "unbounded"
    return f"{value:g} {unit}".strip()


def format_mm(value_mm: float | None, limit_mm: float | None = None) -> str:
    """A deviation already in mm (summary tables), three decimals, apart from its limit."""
    if value_mm is None:
        return "-"
    return format_number(value_mm, 3, limit_mm)
