"""Physical constants shared by the pipeline (SI units)."""

MOON_RADIUS_M = 1737400.0
"""Mean lunar radius (IAU 2015), metres: the reference sphere of every height in the project."""
