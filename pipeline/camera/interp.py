"""Lagrange interpolation of ephemeris tables (compiled with numba)."""

from __future__ import annotations

import numba
import numpy as np

MAX_LAGRANGE_ORDER = 8


def lagrange(
    times: np.ndarray, values: np.ndarray, t: np.ndarray, max_order: int = MAX_LAGRANGE_ORDER
) -> np.ndarray:
    """Lagrange interpolation of ``values`` (n, d) sampled at ``times`` (n,), at ``t`` (m,).

    As in USGSCSM's linescan model: the interval holding t is found, and the order is the
    largest even number up to ``max_order`` whose nodes stay centred on that interval
    inside the table (8 in the interior, falling to 2 at the ends). Outside the table the
    end interval is extended (linear extrapolation). Nodes need not be equally spaced.
    """
    t = np.atleast_1d(np.asarray(t, dtype=float))
    out = np.zeros((t.size, values.shape[1]))
    _lagrange(
        np.asarray(times, dtype=float), np.asarray(values, dtype=float), t.ravel(), max_order, out
    )
    return out


@numba.njit(cache=True)
def _lagrange(times, values, t, max_order, out):
    n = times.size
    for p in range(t.size):
        index = min(max(np.searchsorted(times, t[p], side="right") - 1, 0), n - 2)
        half = min(index + 1, n - 1 - index, max_order // 2)
        first = index - half + 1
        for j in range(2 * half):
            weight = 1.0
            for m in range(2 * half):
                if m != j:
                    weight *= (t[p] - times[first + m]) / (times[first + j] - times[first + m])
            for c in range(values.shape[1]):
                out[p, c] += weight * values[first + j, c]
