"""Error statistics of elevation differences (metres), as DEM validation reports them.

Definitions (``d`` the finite differences, DEM minus reference):
- bias: mean of d; median: median of d;
- rmse: sqrt(mean(d**2)), the error including the bias;
- std: the standard deviation of d (population, ddof=0), i.e. the RMSE after removing the
  bias; some studies label this figure "RMSE";
- nmad: 1.4826 * median(|d - median(d)|), the normalised median absolute deviation;
- le90: the 90th percentile of |d| (linear error at 90 % confidence).
"""

from __future__ import annotations

import numpy as np

NMAD_FACTOR = 1.4826
"""Makes the median absolute deviation equal the standard deviation for a normal law."""


def nmad(values: np.ndarray) -> float:
    """Normalised median absolute deviation of the finite values (NaN if none)."""
    finite = np.asarray(values, dtype=np.float64)
    finite = finite[np.isfinite(finite)]
    if finite.size == 0:
        return float("nan")
    return float(NMAD_FACTOR * np.median(np.abs(finite - np.median(finite))))


def difference_stats(differences: np.ndarray) -> dict[str, float]:
    """The figures of the module docstring over the finite differences, plus ``count``;
    every figure is NaN (count 0) when there are none."""
    d = np.asarray(differences, dtype=np.float64)
    d = d[np.isfinite(d)]
    if d.size == 0:
        nan = float("nan")
        return {
            "count": 0,
            "bias": nan,
            "median": nan,
            "rmse": nan,
            "std": nan,
            "nmad": nan,
            "le90": nan,
            "min": nan,
            "max": nan,
        }
    return {
        "count": int(d.size),
        "bias": float(d.mean()),
        "median": float(np.median(d)),
        "rmse": float(np.sqrt(np.mean(d**2))),
        "std": float(d.std()),
        "nmad": nmad(d),
        "le90": float(np.percentile(np.abs(d), 90)),
        "min": float(d.min()),
        "max": float(d.max()),
    }
