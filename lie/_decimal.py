"""Exact decimal text ↔ integer nanoseconds, for trajectory timestamps.

Parsing (`decimal_ns`, `integer_ns`) never goes through a float: "1305031102.175304" is
1305031102175304000 ns exactly. Formatting (`format_ns`) writes the exact decimal back,
so a file round-trips digit for digit.

The number syntax of the trajectory formats (`NUMBER`): ASCII digits with an optional sign,
decimal point and exponent (``-12``, ``.5``, ``1.``, ``1.5e-3``). Python's `float` and
`decimal.Decimal` read more (``1_000``, other scripts' digits, surrounding Unicode
blanks): the parsers here and the loaders of `lie.io` refuse that. The words ``nan`` and
``inf`` (`NON_FINITE`) are numbers to `float` but not finite: the loaders refuse them as
non-finite values.
"""

from __future__ import annotations

import decimal
import re
from typing import Any

import numpy as np

#: Nanoseconds per second.
NS = 1_000_000_000
#: The largest int64 (stamps are refused beyond ±INT64_MAX ns, about the year 2262).
INT64_MAX = int(np.iinfo(np.int64).max)

_PLAIN_DECIMAL = re.compile(r"([+-]?)([0-9]{0,12})(?:\.([0-9]{0,9}))?")

#: A number as the trajectory formats write it (match with ``fullmatch``).
NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
#: The non-finite words `float` reads (NaN, inf, infinity, any case, signed).
NON_FINITE = re.compile(r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)


def is_number(text: str) -> bool:
    """Whether `text` is a number in the formats' syntax (`NUMBER`), nothing around it."""
    return NUMBER.fullmatch(text) is not None


def decimal_ns(text: str) -> int | None:
    """The exact integer ns of a decimal seconds string, or None if not exact to the ns."""
    plain = _PLAIN_DECIMAL.fullmatch(text)
    if plain is not None and any(
        c.isdigit() for c in text
    ):  # the common case, "1305031102.175304", without Decimal
        sign, whole, frac = plain.groups()
        value = int(whole or "0") * NS + int((frac or "").ljust(9, "0"))
        value = -value if sign == "-" else value
        return value if -INT64_MAX <= value <= INT64_MAX else None
    exact = _decimal_integer(text, 9, 20)
    return exact if exact is not None and -INT64_MAX <= exact <= INT64_MAX else None


def integer_ns(text: str) -> int | None:
    """An exact integer (any decimal notation with an integral value), or None."""
    return _decimal_integer(text, 0, 40)


def _decimal_integer(text: str, shift_digits: int, max_digits: int) -> int | None:
    """The decimal `text` times 10^shift_digits as an exact int, or None when it is not a
    finite decimal or not integral after the shift; a value with more than `max_digits`
    digits gives 10^max_digits (too large, reported by the caller). Only the formats'
    syntax (`NUMBER`) is read: `decimal.Decimal` alone would take ``1_000`` or blanks."""
    if not is_number(text):
        return None
    try:
        d = decimal.Decimal(text)
    except decimal.InvalidOperation:
        return None
    if not d.is_finite():
        return None
    sign, digits, exponent = d.as_tuple()
    assert isinstance(exponent, int)
    mantissa = int("".join(map(str, digits))) if digits else 0
    shift = exponent + shift_digits
    if mantissa == 0:
        return 0
    if shift >= 0:
        if len(digits) + shift > max_digits:  # avoids huge powers of ten
            return 10**max_digits
        value = mantissa * 10**shift
    elif -shift > len(digits):  # a non-zero fraction after the shift
        return None
    else:
        q, r = divmod(mantissa, 10**-shift)
        if r:
            return None
        value = q
    return -value if sign else value


def format_ns(ns: int) -> str:
    """Exact decimal seconds of an integer ns, without trailing zeros ("12.5", "-0.000001")."""
    sign = "-" if ns < 0 else ""
    whole, frac = divmod(abs(int(ns)), NS)
    digits = f"{frac:09d}".rstrip("0") or "0"
    return f"{sign}{whole}.{digits}"


def ns_to_seconds(stamps_ns: Any) -> np.ndarray:
    """Integer nanoseconds → the nearest float64 seconds (correctly rounded, not ns·1e-9).

    Arguments:
        stamps_ns: integers, shape (T,).

    Returns:
        float64 seconds, shape (T,).
    """
    ns = np.asarray(stamps_ns, np.int64)
    if ns.size == 0 or np.max(np.abs(ns)) <= 2**53:
        return ns.astype(np.float64) / 1e9  # exact operands: one correctly rounded division
    # Python's int / int rounds correctly at any size.
    return np.array([int(v) / NS for v in ns.tolist()], np.float64)
