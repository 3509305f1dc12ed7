"""The Sun seen from the Moon without SPICE kernels: ERFA's Earth and Moon ephemerides
(pyerfa), corrected for light time and stellar aberration as ALE's tables are."""

from __future__ import annotations

import erfa
import numpy as np

from pipeline.camera.isd import KM, StateTable

AU_KM = 149_597_870.7
LIGHT_KM_S = 299_792.458
J2000_JD = 2451545.0


def sun_states(times: np.ndarray) -> StateTable:
    """The Sun from the Moon's centre at ephemeris times (s), J2000 axes, m and m/s.

    ERFA's Earth (``epv00``) and Moon (``moon98``) ephemerides give the barycentric Sun and
    Moon; the position is corrected for light time and stellar aberration (LT+S) as ALE's
    tables are: within 0.1 arcsec of the DE-based kernels. The velocity is geometric.
    """
    positions, velocities = [], []
    for et in np.asarray(times, float):
        sun, sun_velocity, moon, moon_velocity = _barycentric(et)
        for _ in range(3):  # the Sun where it was when its light left it
            light_time = np.linalg.norm(sun - moon) / LIGHT_KM_S
            sun = _barycentric(et - light_time)[0]
        positions.append(_aberrated(sun - moon, moon_velocity))
        velocities.append(sun_velocity - moon_velocity)
    return StateTable(np.asarray(times, float), np.array(positions) * KM, np.array(velocities) * KM)


def _barycentric(et: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Barycentric position (km) and velocity (km/s) of the Sun, then of the Moon, at an
    ephemeris time (ERFA takes it as days from J2000)."""
    day = et / 86400.0
    helio, bary = erfa.epv00(J2000_JD, day)
    geo = erfa.moon98(J2000_JD, day)
    per_second = AU_KM / 86400.0
    return (
        (bary["p"] - helio["p"]) * AU_KM,
        (bary["v"] - helio["v"]) * per_second,
        (bary["p"] + geo["p"]) * AU_KM,
        (bary["v"] + geo["v"]) * per_second,
    )


def _aberrated(vector: np.ndarray, observer_velocity: np.ndarray) -> np.ndarray:
    """``vector`` turned by the stellar aberration of an observer moving at
    ``observer_velocity`` (km/s), to first order, its length kept."""
    unit = vector / np.linalg.norm(vector)
    beta = observer_velocity / LIGHT_KM_S
    turned = unit + beta - np.dot(unit, beta) * unit
    return turned / np.linalg.norm(turned) * np.linalg.norm(vector)
