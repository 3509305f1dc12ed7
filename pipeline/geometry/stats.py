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

import math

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


SAMPLE_VALUES = 4_000_000
"""Most differences a ``Summary`` keeps for its median-based figures (median, NMAD,
LE90): its sample is every k-th finite value in the order added, k fixed from the most
values it may be given, so any input of at most this many values is kept whole."""


class Summary:
    """Values (m: elevation differences, errors) added band by band: count, mean, RMSE,
    std, min and max exact over every finite value (sums, and Chan's pairwise update of the squared
    deviations); median, NMAD and LE90 over a bounded deterministic sample (every
    ``stride``-th finite value in the order added: all of them while ``stride`` is 1)."""

    def __init__(self, most: int = 0) -> None:
        """``most``: an upper bound on the values that will be added (0: keep them all)."""
        self.stride = max(1, math.ceil(most / SAMPLE_VALUES)) if most else 1
        self.count, self.total, self.squares, self.deviations = 0, 0.0, 0.0, 0.0
        self.low, self.high = math.inf, -math.inf
        self.parts: list[np.ndarray] = []

    def add(self, differences: np.ndarray) -> Summary:
        """Add the finite values of ``differences`` (any shape, metres)."""
        d = np.asarray(differences, dtype=np.float64)
        d = d[np.isfinite(d)]
        if d.size == 0:
            return self
        total = float(np.sum(d))
        mean = total / d.size
        deviations = float(np.sum((d - mean) * (d - mean)))
        if self.count:
            delta = mean - self.total / self.count
            deviations += delta * delta * self.count * d.size / (self.count + d.size)
        part = d[(-self.count) % self.stride :: self.stride]
        self.parts.append(part.copy() if self.stride > 1 else part)
        self.count += d.size
        self.total += total
        self.squares += float(np.sum(d * d))
        self.deviations += deviations
        self.low, self.high = min(self.low, float(d.min())), max(self.high, float(d.max()))
        return self

    def sample(self) -> np.ndarray:
        """The kept values (1-D, metres): all of them when ``stride`` is 1."""
        return np.concatenate(self.parts) if self.parts else np.empty(0)

    def stats(self) -> dict[str, float]:
        """The figures of the module docstring, plus ``count``; NaN (count 0) for none."""
        if self.count == 0:
            return {"count": 0} | dict.fromkeys(
                ("bias", "median", "rmse", "std", "nmad", "le90", "min", "max"), math.nan
            )
        sample = self.sample()
        return {
            "count": self.count,
            "bias": self.total / self.count,
            "median": float(np.median(sample)),
            "rmse": math.sqrt(self.squares / self.count),
            "std": math.sqrt(self.deviations / self.count),
            "nmad": nmad(sample),
            "le90": float(np.percentile(np.abs(sample), 90)),
            "min": self.low,
            "max": self.high,
        }


def difference_stats(differences: np.ndarray) -> dict[str, float]:
    """The figures of the module docstring over the finite differences, plus ``count``;
    every figure is NaN (count 0) when there are none."""
    return Summary().add(differences).stats()
