"""Landing-site hazards of a DEM: slope and roughness over a lander baseline, a combined
hazard map under thresholds, and the safe share of a landing ellipse.

Slope and roughness come from a least-squares plane fitted to the heights inside a square
window about each cell whose side is the baseline (an odd number of cells, at least 3):
the slope is the plane's tilt (deg), the roughness the RMS residual of the heights about
the plane (m). This is the lander's view of the ground (a tilt across its footpads, what
sticks out of that plane), unlike a cell-to-cell gradient, which grows with the posting's
noise. The window's moments (count, sums of x, y, z and their products) are box filters,
so one baseline costs O(N) whatever its size. Cells whose window holds fewer than
``MIN_VALID_SHARE`` valid heights, or whose own height is missing, get NaN.

Frames: a north-up grid, x east and y north in map metres; heights in metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import uniform_filter

from pipeline.errors import OhrcError
from pipeline.geometry.stats import Summary

MIN_VALID_SHARE = 0.5
"""Least share of a window's cells holding a height for its plane to be fitted."""
SLOPE_HAZARD = 1
ROUGHNESS_HAZARD = 2
NO_DATA = 255
"""Hazard map codes: bit 1 slope above the threshold, bit 2 roughness above it (3 both),
0 safe, 255 no height."""


class HazardError(OhrcError):
    """Hazard parameters that cannot be used (a baseline below the posting...)."""


@dataclass(frozen=True)
class PlaneFit:
    """Slope (deg) and roughness (m, RMS residual) of the plane over ``window_cells``
    (``window_m`` metres) about each cell; NaN where undefined."""

    baseline_m: float
    window_cells: int
    window_m: float
    slope_deg: np.ndarray
    roughness_m: np.ndarray


def window_cells(baseline_m: float, posting_m: float) -> int:
    """The window side (cells): the smallest odd count, at least 3, whose span reaches
    ``baseline_m`` (a lander's footprint fits inside its window)."""
    if not (np.isfinite(baseline_m) and baseline_m > 0 and posting_m > 0):
        raise HazardError(f"the baseline must be a positive length in metres, got {baseline_m}")
    cells = int(np.ceil(baseline_m / posting_m - 1e-9))
    return max(3, cells + 1 - cells % 2)


def plane_fit(heights: np.ndarray, posting_m: float, baseline_m: float) -> PlaneFit:
    """Slope and roughness of ``heights`` (rows run south, NaN = no data, m) over a
    lander baseline (m), by least-squares planes from box-filtered moments."""
    size = window_cells(baseline_m, posting_m)
    if size > min(heights.shape):
        raise HazardError(
            f"a {baseline_m} m baseline ({size} cells at {posting_m} m) is larger than the "
            f"DEM ({heights.shape[1]} x {heights.shape[0]} cells): choose a shorter baseline"
        )
    valid = np.isfinite(heights)
    offset = float(np.median(heights[valid])) if valid.any() else 0.0
    z = np.where(valid, heights - offset, 0.0)  # heights about the median, for precision
    rows, cols = np.indices(heights.shape, dtype=np.float64)
    x, y = cols * posting_m, -rows * posting_m
    w = valid.astype(np.float64)

    def box(values: np.ndarray) -> np.ndarray:
        return uniform_filter(values, size, mode="constant") * (size * size)

    n = box(w)
    sx, sy, sz = box(w * x), box(w * y), box(z)
    with np.errstate(invalid="ignore", divide="ignore"):
        suu = box(w * x * x) - sx * sx / n
        svv = box(w * y * y) - sy * sy / n
        suv = box(w * x * y) - sx * sy / n
        suz = box(x * z) - sx * sz / n
        svz = box(y * z) - sy * sz / n
        szz = box(z * z) - sz * sz / n
        det = suu * svv - suv * suv
        a = (svv * suz - suv * svz) / det  # dz/dx (m/m)
        b = (suu * svz - suv * suz) / det  # dz/dy (m/m)
        residual = np.clip(szz - a * suz - b * svz, 0.0, None)
        roughness = np.sqrt(residual / n)
    slope = np.degrees(np.arctan(np.hypot(a, b)))
    fitted = valid & (n >= MIN_VALID_SHARE * size * size) & (det > 1e-12 * suu * svv)
    return PlaneFit(
        baseline_m=float(baseline_m),
        window_cells=size,
        window_m=size * posting_m,
        slope_deg=np.where(fitted, slope, np.nan),
        roughness_m=np.where(fitted, roughness, np.nan),
    )


def hazard_map(fits: list[PlaneFit], max_slope_deg: float, max_roughness_m: float) -> np.ndarray:
    """The combined hazard codes (uint8, module constants) of every baseline's fit: a
    cell is a slope (roughness) hazard when any baseline's slope (roughness) exceeds the
    threshold; NO_DATA where a fit is undefined."""
    if not fits:
        raise HazardError("give at least one lander baseline")
    codes = np.zeros(fits[0].slope_deg.shape, np.uint8)
    missing = np.zeros(codes.shape, bool)
    for fit in fits:
        missing |= ~np.isfinite(fit.slope_deg)
        with np.errstate(invalid="ignore"):
            codes |= np.where(fit.slope_deg > max_slope_deg, SLOPE_HAZARD, 0).astype(np.uint8)
            codes |= np.where(fit.roughness_m > max_roughness_m, ROUGHNESS_HAZARD, 0).astype(
                np.uint8
            )
    codes[missing] = NO_DATA
    return codes


@dataclass(frozen=True)
class Ellipse:
    """A landing ellipse: centre (map m), semi-major and semi-minor axes (m), the major
    axis's azimuth (deg clockwise from north)."""

    x: float
    y: float
    semi_major_m: float
    semi_minor_m: float
    azimuth_deg: float = 0.0

    def inside(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether map points (m) lie inside the ellipse."""
        if not (self.semi_major_m > 0 and self.semi_minor_m > 0):
            raise HazardError("the ellipse's axes must be positive lengths in metres")
        angle = np.radians(self.azimuth_deg)
        dx, dy = np.asarray(x) - self.x, np.asarray(y) - self.y
        along = dx * np.sin(angle) + dy * np.cos(angle)  # along the major axis
        across = dx * np.cos(angle) - dy * np.sin(angle)
        return (along / self.semi_major_m) ** 2 + (across / self.semi_minor_m) ** 2 <= 1.0


def ellipse_figures(codes: np.ndarray, x: np.ndarray, y: np.ndarray, ellipse: Ellipse) -> dict:
    """Inside the ellipse (cell centres ``x``, ``y`` in map m): its area (m², from the
    cells), the safe share of the cells with a height, and the share without a height."""
    inside = ellipse.inside(x, y)
    count = int(inside.sum())
    if count == 0:
        raise HazardError("the landing ellipse holds no cell of the DEM: draw it on the DEM")
    known = inside & (codes != NO_DATA)
    cell_area = abs(float((x[0, 1] - x[0, 0]) * (y[0, 0] - y[1, 0]))) if x.shape[0] > 1 else 0.0
    return {
        "area_m2": count * cell_area,
        "cells": count,
        "safe_fraction": float((known & (codes == 0)).sum() / known.sum()) if known.any() else None,
        "no_data_fraction": float(1.0 - known.sum() / count),
    }


def fit_figures(
    fit: PlaneFit, slope: Summary | None = None, roughness: Summary | None = None
) -> dict:
    """Median, 95th percentile and maximum of a fit's slope (deg) and roughness (m): of the
    fit's own arrays, or of ``slope`` and ``roughness`` gathered over bands of a DEM
    (their percentiles on the summaries' bounded samples, the maximum exact)."""

    def stats(values: Summary) -> dict:
        if values.count == 0:
            return {"median": None, "p95": None, "max": None}
        p50, p95 = np.percentile(values.sample(), [50, 95])
        return {"median": float(p50), "p95": float(p95), "max": values.high}

    return {
        "baseline_m": fit.baseline_m,
        "window_m": fit.window_m,
        "window_cells": fit.window_cells,
        "slope_deg": stats(slope or Summary().add(fit.slope_deg)),
        "roughness_m": stats(roughness or Summary().add(fit.roughness_m)),
    }


def hazard_counts(codes: np.ndarray) -> np.ndarray:
    """Cells with a height, and of them the safe, steep and rough ones (int64, 4)."""
    known = codes[codes != NO_DATA]
    return np.array(
        [
            known.size,
            (known == 0).sum(),
            ((known & SLOPE_HAZARD) > 0).sum(),
            ((known & ROUGHNESS_HAZARD) > 0).sum(),
        ],
        np.int64,
    )


def hazard_fractions(codes: np.ndarray) -> dict:
    """Shares of the cells with a height that are safe, steep, rough (either may be both)."""
    return fractions_of(hazard_counts(codes))


def fractions_of(counts: np.ndarray) -> dict:
    """The shares of ``hazard_fractions`` from ``hazard_counts`` (summed over bands)."""
    total, safe, steep, rough = counts
    if total == 0:
        return {"safe": None, "steep": None, "rough": None}
    return {
        "safe": float(safe / total),
        "steep": float(steep / total),
        "rough": float(rough / total),
    }
