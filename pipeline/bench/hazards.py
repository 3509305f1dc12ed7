"""``ohrc bench hazards``: the cost of landing-site hazard planes (pipeline.geometry.hazards)
against the baseline's window size, on a rough synthetic DEM at 0.25 m posting, and their
agreement with a direct least-squares plane (numpy.linalg.lstsq) at sampled cells.

Box-filtered moments make one baseline O(N) whatever its window: the seconds per baseline
should stay flat from a 9-cell window to an 81-cell one; a direct fit costs O(N w²).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from pipeline.geometry.hazards import plane_fit
from pipeline.synthetic.terrain import fractal_surface

POSTING_M = 0.25
SIZES = (1024, 2048)
BASELINES_M = (2.0, 5.0, 20.0)
CHECKED_CELLS = 200


def direct_slope(heights: np.ndarray, row: int, col: int, cells: int) -> float:
    """Slope (deg) of the least-squares plane over the window about (row, col)."""
    half = cells // 2
    rows, cols = np.mgrid[row - half : row + half + 1, col - half : col + half + 1]
    z = heights[rows, cols].ravel()
    design = np.column_stack([cols.ravel() * POSTING_M, -rows.ravel() * POSTING_M, np.ones(z.size)])
    (a, b, _), *_ = np.linalg.lstsq(design, z, rcond=None)
    return float(np.degrees(np.arctan(np.hypot(a, b))))


def run(work: Path | None = None) -> dict:
    """Seconds and cells per second of each baseline at each size; the largest slope
    difference from the direct fit (deg)."""
    rng = np.random.default_rng(0)
    figures: dict = {"posting_m": POSTING_M, "cases": []}
    for size in SIZES:
        heights = fractal_surface(size, POSTING_M, 0.8, 8.0, rng)
        for baseline in BASELINES_M:
            started = time.perf_counter()
            fit = plane_fit(heights, POSTING_M, baseline)
            seconds = time.perf_counter() - started
            half = fit.window_cells // 2
            picks = rng.integers(half, size - half, (CHECKED_CELLS, 2))
            worst = max(
                abs(direct_slope(heights, r, c, fit.window_cells) - fit.slope_deg[r, c])
                for r, c in picks
            )
            figures["cases"].append(
                {
                    "size": size,
                    "baseline_m": baseline,
                    "window_cells": fit.window_cells,
                    "seconds": round(seconds, 3),
                    "mcells_per_second": round(size * size / seconds / 1e6, 2),
                    "max_slope_difference_deg": float(worst),
                }
            )
    return figures


def table(figures: dict) -> str:
    """The figures as a text table."""
    lines = ["size   baseline  window  seconds  Mcells/s  max |slope - direct| (deg)"]
    for case in figures["cases"]:
        lines.append(
            f"{case['size']:5d}  {case['baseline_m']:6.1f} m  {case['window_cells']:4d}    "
            f"{case['seconds']:6.3f}  {case['mcells_per_second']:8.2f}  "
            f"{case['max_slope_difference_deg']:.2e}"
        )
    return "\n".join(lines)
