"""UTC <-> ephemeris time against SPICE's own str2et with the leap-second kernel."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np
import pytest
import spiceypy

from pipeline.camera.spice_kernels import loaded
from pipeline.timeutil import et_to_utc, tai_minus_utc, utc_to_et

TIMES = [
    datetime(2019, 9, 7, 0, 0, 0, tzinfo=UTC),
    datetime(2024, 3, 16, 20, 8, 1, 468000, tzinfo=UTC),
    datetime(2025, 11, 9, 11, 8, 35, 887100, tzinfo=UTC),
    datetime(2016, 12, 31, 23, 59, 59, tzinfo=UTC),
    datetime(2017, 1, 1, 0, 0, 0, tzinfo=UTC),
]


@pytest.mark.parametrize("utc", TIMES)
def test_utc_to_et_agrees_with_str2et(utc):
    with loaded(()):
        expected = spiceypy.str2et(utc.strftime("%Y-%m-%dT%H:%M:%S.%f"))
    assert utc_to_et(utc) == pytest.approx(expected, abs=1e-4)


def test_the_leap_second_of_2017_is_counted():
    before = datetime(2016, 12, 31, 23, 59, 59, tzinfo=UTC)
    assert tai_minus_utc(before) == 36 and tai_minus_utc(before + timedelta(seconds=1)) == 37
    # One UTC second across the leap second is two seconds of ephemeris time.
    assert utc_to_et(before + timedelta(seconds=1)) - utc_to_et(before) == pytest.approx(
        2.0, abs=1e-6
    )


def test_round_trip_and_refusals():
    for utc in TIMES:
        assert abs((et_to_utc(utc_to_et(utc)) - utc).total_seconds()) < 2e-6
    with pytest.raises(ValueError, match="timezone-aware"):
        utc_to_et(datetime(2024, 1, 1))
    with pytest.raises(ValueError, match="before 1972"):
        tai_minus_utc(datetime(1970, 1, 1, tzinfo=UTC))
    assert np.isfinite(utc_to_et(TIMES[0]))
