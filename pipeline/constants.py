"""Physical constants shared by the pipeline (SI units)."""

from __future__ import annotations

import numpy as np

MOON_RADIUS_M = 1737400.0
"""Mean lunar radius (IAU 2015), metres: the reference sphere of every height in the project."""

GM_MOON_M3_S2 = 4.9028e12
"""The Moon's gravitational parameter, m^3/s^2."""


def orbital_period_s(altitude_m: np.ndarray | float) -> np.ndarray | float:
    """Period (s) of a circular lunar orbit at altitudes (m) above the reference sphere."""
    return 2 * np.pi * np.sqrt((MOON_RADIUS_M + np.asarray(altitude_m)) ** 3 / GM_MOON_M3_S2)
