"""Timestamps: int64 nanoseconds, parsed from decimal text without ever going through a float.

A float64 ``sec.nsec`` near 1.7e9 s only resolves ~0.2 µs, so ``"1305031102.160407"`` is read digit by
digit: ``t_ns = sec · 10⁹ + frac · 10^(9 - len(frac))``.
"""

from __future__ import annotations

import re
from decimal import ROUND_HALF_EVEN, Decimal, InvalidOperation

import numpy as np

_DECIMAL = re.compile(r"^([+-]?)(\d*)(?:\.(\d*))?$")
NS_PER_S = 1_000_000_000
_INT64 = (-(2**63), 2**63 - 1)


def _int64(ns: int) -> int:
    if not _INT64[0] <= ns <= _INT64[1]:
        raise ValueError(f"{ns} ns is outside the int64 range (years 1677–2262)")
    return ns


def seconds_text_to_ns(text: str) -> int:
    """Exact nanoseconds of a decimal seconds string (``"12.5"``, ``"1.7e+09"``); ValueError if not one.

    More than 9 fractional digits are rounded half-to-even to the nanosecond.
    """
    t = text.strip()
    m = _DECIMAL.match(t)
    if m and (m.group(2) or m.group(3)):
        sign, whole, frac = m.group(1), m.group(2) or "0", m.group(3) or ""
        if len(frac) <= 9:
            if len(whole) > 20:
                raise ValueError(f"{text!r} is outside the int64 nanosecond range")
            ns = int(whole) * NS_PER_S + int(frac.ljust(9, "0"))
            return _int64(-ns if sign == "-" else ns)
    try:
        d = Decimal(t)
    except InvalidOperation:
        raise ValueError(f"{text!r} is not a decimal number of seconds") from None
    if not d.is_finite() or abs(d.adjusted()) > 30:
        raise ValueError(f"{text!r} is not finite or outside the int64 nanosecond range")
    return _int64(int(d.scaleb(9).to_integral_value(rounding=ROUND_HALF_EVEN)))


def ns_to_seconds_text(t_ns: int) -> str:
    """``"<sec>.<nsec:09d>"`` — the exact inverse of :func:`seconds_text_to_ns`."""
    t_ns = int(t_ns)
    sign = "-" if t_ns < 0 else ""
    sec, nsec = divmod(abs(t_ns), NS_PER_S)
    return f"{sign}{sec}.{nsec:09d}"


def sec_nsec_to_ns(sec: int, nsec: int) -> int:
    """``sec · 10⁹ + nsec`` for integer columns (VILENS CSV, g2o); ValueError unless 0 ≤ nsec < 10⁹."""
    if not 0 <= nsec < NS_PER_S:
        raise ValueError(f"nsec {nsec} outside [0, 1e9)")
    return _int64(int(sec) * NS_PER_S + int(nsec))


def ns_to_sec_nsec(t_ns) -> tuple[np.ndarray, np.ndarray]:
    """Integer (sec, nsec) arrays with 0 ≤ nsec < 10⁹ (floor division, also for negative stamps)."""
    t = np.asarray(t_ns, dtype=np.int64)
    return t // NS_PER_S, t % NS_PER_S
