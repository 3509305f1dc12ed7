"""Stereo pair identification and ranking (docs/architecture.md, Layers).

``find_pairs`` compares every product with its spatial neighbours only (a KD-tree over
footprint caps) and returns the figures of each overlapping pair as a ``PairTable``;
``pairs_of`` does the same for one new product against given neighbours (the catalog's
incremental update). ``score_columns`` scores a table under ``PairCriteria``, ``explain``
tells why one pair scores as it does.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pipeline.pairs.footprints import corner_vectors, neighbour_pairs
from pipeline.pairs.geometry import PairFigures, PairTable, common_footprint, pair_table
from pipeline.pairs.scoring import PairCriteria, PairScore, ScoreTerm, explain, score_columns
from pipeline.pairs.view import View

__all__ = [
    "PairCriteria",
    "PairFigures",
    "PairScore",
    "PairTable",
    "ScoreTerm",
    "View",
    "common_footprint",
    "explain",
    "find_pairs",
    "pairs_of",
    "score_columns",
]


def find_pairs(views: Sequence[View]) -> PairTable:
    """Figures of every two views whose footprints overlap."""
    corners = corner_vectors(np.array([v.corners for v in views], float).reshape(-1, 4, 2))
    left, right = neighbour_pairs(corners)
    return pair_table(views, left, right)


def pairs_of(view: View, neighbours: Sequence[View]) -> PairTable:
    """Figures of ``view`` with each of ``neighbours`` it overlaps (itself excluded)."""
    count = len(neighbours)
    return pair_table([view, *neighbours], np.zeros(count, int), np.arange(1, count + 1))
