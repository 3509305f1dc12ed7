"""How DEM tiles are drawn: hillshades, colour relief, slope and the difference map, as RGBA
arrays (transparent where there is no value), and the legends of the colour scales.

Frames: heights in metres on north-up grids whose rows run south; slopes and angles in
degrees; azimuths clockwise from north (map up), as ``pipeline.formats.raster.hillshade``.

- ``hillshade``: ``pipeline.formats.raster.hillshade`` at the request's sun azimuth and elevation.
- ``multidirectional``: four suns at azimuths 225, 270, 315 and 360 deg, each weighted by
  cos^2(aspect - azimuth) (the weights add up to 2 for any aspect), so every slope is lit
  mostly along its own fall line and no slope orientation is flattened as under one sun;
  a flat cell gets sin(elevation), as a single-sun hillshade.
- ``color-relief``: heights on the RELIEF ramp between the DEM's lowest and highest height.
- ``slope``: slope angle on the SLOPE ramp, 0 to SLOPE_MAX_DEG.
- ``difference``: DEM - reference on the diverging DIFFERENCE ramp, symmetric about 0.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from pipeline.formats.raster import gradients, hillshade, slope_deg

STYLES = ("hillshade", "multidirectional", "color-relief", "slope", "difference")
MULTIDIRECTIONAL_AZIMUTHS = (225.0, 270.0, 315.0, 360.0)
RAMP_LEVELS = 1021
"""Colours in a ramp's table: 255 grey levels fall exactly on table entries (1020 = 4 x 255)."""
SLOPE_MAX_DEG = 45.0
"""Top of the slope colour scale: steeper cells get its last colour."""


@dataclass(frozen=True)
class Ramp:
    """A colour ramp: stops as (fraction 0..1, (r, g, b) 0..255), linear in between."""

    stops: tuple[tuple[float, tuple[int, int, int]], ...]

    def colours(self, values: np.ndarray, low: float, high: float) -> np.ndarray:
        """RGB uint8 (..., 3) of values mapped low..high onto the ramp (clamped), through a
        table of RAMP_LEVELS colours (at most a quarter of a colour level off)."""
        fraction = (values - low) / (high - low) if high > low else np.zeros_like(values)
        index = np.rint(np.clip(fraction, 0.0, 1.0) * (RAMP_LEVELS - 1)).astype(np.intp)
        return self.table()[index]

    def table(self) -> np.ndarray:
        """The ramp's RAMP_LEVELS colours, RGB uint8 (RAMP_LEVELS, 3)."""
        return _ramp_table(self.stops)

    def legend(self, low: float, high: float) -> list[dict]:
        """The stops as values between low and high with their colours (hex)."""
        return [
            {"value": low + stop * (high - low), "color": "#{:02x}{:02x}{:02x}".format(*colour)}
            for stop, colour in self.stops
        ]


@functools.cache
def _ramp_table(stops: tuple[tuple[float, tuple[int, int, int]], ...]) -> np.ndarray:
    """A ramp's RAMP_LEVELS colours, RGB uint8 (RAMP_LEVELS, 3), made once per ramp."""
    where = [stop for stop, _ in stops]
    fraction = np.linspace(0.0, 1.0, RAMP_LEVELS)
    channels = [np.interp(fraction, where, [colour[k] for _, colour in stops]) for k in range(3)]
    return np.rint(np.stack(channels, axis=-1)).astype(np.uint8)


GREY = Ramp(((0.0, (0, 0, 0)), (1.0, (255, 255, 255))))
RELIEF = Ramp(
    (
        (0.0, (38, 70, 83)),
        (0.25, (42, 157, 143)),
        (0.5, (233, 196, 106)),
        (0.75, (244, 162, 97)),
        (1.0, (250, 250, 250)),
    )
)
SLOPE = Ramp(
    ((0.0, (255, 255, 255)), (0.33, (254, 224, 139)), (0.66, (244, 109, 67)), (1.0, (120, 0, 30)))
)
DIFFERENCE = Ramp(
    (
        (0.0, (5, 48, 97)),
        (0.25, (67, 147, 195)),
        (0.5, (247, 247, 247)),
        (0.75, (214, 96, 77)),
        (1.0, (103, 0, 31)),
    )
)
"""Blue: the DEM lies below the reference; red: above it."""


def multidirectional(heights: np.ndarray, posting_m: float, elevation_deg: float) -> np.ndarray:
    """The multidirectional hillshade of the module docstring, 0..1 (NaN where undefined)."""
    east, north = gradients(heights, posting_m)
    aspect = np.arctan2(-east, -north)  # downslope direction, clockwise from north
    total = np.zeros_like(heights)
    for azimuth in MULTIDIRECTIONAL_AZIMUTHS:
        weight = np.cos(aspect - np.radians(azimuth)) ** 2
        total += weight * hillshade(heights, posting_m, azimuth, elevation_deg)
    return total / 2.0


def rgba(rgb: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """RGBA uint8 (..., 4): the colours where ``valid``, transparent black elsewhere."""
    out = np.empty((*valid.shape, 4), np.uint8)
    out[..., :3] = rgb * valid[..., None]
    out[..., 3] = valid * np.uint8(255)
    return out


@dataclass(frozen=True)
class Style:
    """A drawing request: the style, sun angles (deg) and the colour scale's limits (the
    height range for colour relief, the difference half-width for the difference map)."""

    name: str
    azimuth_deg: float = 315.0
    elevation_deg: float = 45.0
    low: float = 0.0
    high: float = 1.0


def scalar_field(style: Style, heights: np.ndarray, posting_m: float) -> np.ndarray:
    """The value each pixel shows: shade 0..1, height (m), slope (deg) or difference (m)
    (for ``difference``, ``heights`` holds the differences)."""
    if style.name == "hillshade":
        return hillshade(heights, posting_m, style.azimuth_deg, style.elevation_deg)
    if style.name == "multidirectional":
        return multidirectional(heights, posting_m, style.elevation_deg)
    if style.name == "slope":
        return slope_deg(heights, posting_m)
    return heights


def draw(style: Style, heights: np.ndarray, posting_m: float, margin: int) -> np.ndarray:
    """RGBA (n, n, 4) of ``heights`` (n + 2 margin square; the margin feeds the gradients
    so that neighbouring tiles join without seams) drawn in ``style``."""
    values = scalar_field(style, heights, posting_m)
    if margin:
        values = values[margin:-margin, margin:-margin]
    ramp, low, high = colour_scale(style)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(values)
    return rgba(ramp.colours(np.nan_to_num(values), low, high), valid)


def colour_scale(style: Style) -> tuple[Ramp, float, float]:
    """The ramp and the value range it spans for a style."""
    if style.name in ("hillshade", "multidirectional"):
        return GREY, 0.0, 1.0
    if style.name == "slope":
        return SLOPE, 0.0, SLOPE_MAX_DEG
    if style.name == "difference":
        return DIFFERENCE, style.low, style.high
    return RELIEF, style.low, style.high


def legend(style: Style) -> dict:
    """The colour stops of a style with its limits and units (m, deg, or none for shades)."""
    ramp, low, high = colour_scale(style)
    units = {"slope": "deg", "color-relief": "m", "difference": "m"}.get(style.name, "")
    return {
        "style": style.name,
        "units": units,
        "min": low,
        "max": high,
        "stops": ramp.legend(low, high),
    }
