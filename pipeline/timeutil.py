"""UTC to ephemeris time (TDB seconds past J2000), as SPICE's ``str2et`` does it.

Accurate to about 0.1 ms: the leap-second table (NAIF naif0012) gives TAI - UTC,
TT = TAI + 32.184 s, and TDB - TT is the main periodic term (1.657 ms amplitude).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from datetime import UTC, datetime, timedelta

J2000_UTC_NOON = datetime(2000, 1, 1, 12, 0, 0, tzinfo=UTC)
"""12:00 UTC on 2000-01-01; J2000 itself is 12:00 TT, which the offsets below account for."""

# (first UTC day it applies, TAI - UTC in seconds), from naif0012.tls.
_LEAP_SECONDS: tuple[tuple[datetime, int], ...] = tuple(
    (datetime(y, m, 1, tzinfo=UTC), s)
    for y, m, s in (
        (1972, 1, 10),
        (1972, 7, 11),
        (1973, 1, 12),
        (1974, 1, 13),
        (1975, 1, 14),
        (1976, 1, 15),
        (1977, 1, 16),
        (1978, 1, 17),
        (1979, 1, 18),
        (1980, 1, 19),
        (1981, 7, 20),
        (1982, 7, 21),
        (1983, 7, 22),
        (1985, 7, 23),
        (1988, 1, 24),
        (1990, 1, 25),
        (1991, 1, 26),
        (1992, 7, 27),
        (1993, 7, 28),
        (1994, 7, 29),
        (1996, 1, 30),
        (1997, 7, 31),
        (1999, 1, 32),
        (2006, 1, 33),
        (2009, 1, 34),
        (2012, 7, 35),
        (2015, 7, 36),
        (2017, 1, 37),
    )
)
_TT_MINUS_TAI = 32.184


def tai_minus_utc(utc: datetime) -> int:
    """Leap seconds (TAI - UTC) in force at a UTC instant after 1972."""
    starts = [start for start, _ in _LEAP_SECONDS]
    i = bisect_right(starts, utc)
    if i == 0:
        raise ValueError(f"{utc.isoformat()} is before 1972: no leap-second table entry")
    return _LEAP_SECONDS[i - 1][1]


def _tdb_minus_tt(tt_seconds: float) -> float:
    """Periodic TDB - TT term (seconds) at TT seconds past J2000 (Moyer's main term)."""
    mean_anomaly = math.radians(357.528 + 0.9856003 * tt_seconds / 86400.0)
    return 0.001657 * math.sin(mean_anomaly + 0.01671 * math.sin(mean_anomaly))


def utc_to_et(utc: datetime) -> float:
    """Ephemeris time (TDB seconds past J2000) of a timezone-aware UTC datetime."""
    if utc.tzinfo is None:
        raise ValueError("utc_to_et needs a timezone-aware datetime (UTC)")
    utc = utc.astimezone(UTC)
    tt = (utc - J2000_UTC_NOON).total_seconds() + tai_minus_utc(utc) + _TT_MINUS_TAI
    # J2000 is 12:00 TT, i.e. 11:58:55.816 UTC: the offsets above measure from 12:00 UTC.
    return tt + _tdb_minus_tt(tt)


def et_to_utc(et: float) -> datetime:
    """Timezone-aware UTC datetime of an ephemeris time (inverse of ``utc_to_et``, 1 us)."""
    guess = J2000_UTC_NOON + timedelta(seconds=et - 69.184)
    for _ in range(3):
        guess += timedelta(seconds=et - utc_to_et(guess))
    return guess
