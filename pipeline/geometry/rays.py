"""Ray triangulation: the midpoint of the closest approach of two rays."""

from __future__ import annotations

import numpy as np


def midpoint(
    o1: np.ndarray, d1: np.ndarray, o2: np.ndarray, d2: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Midpoints (N, 3) of the shortest segments between rays o + s d (unit d), and their
    lengths (N,): the triangulation error. Same units as the origins (metres)."""
    w = o1 - o2
    b = np.einsum("ij,ij->i", d1, d2)
    d = np.einsum("ij,ij->i", d1, w)
    e = np.einsum("ij,ij->i", d2, w)
    denominator = 1.0 - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (b * e - d) / denominator
        t = (e - b * d) / denominator
    p1 = o1 + s[:, None] * d1
    p2 = o2 + t[:, None] * d2
    return 0.5 * (p1 + p2), np.linalg.norm(p1 - p2, axis=1)
