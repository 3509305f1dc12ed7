"""Intersections of convex quadrilaterals in a plane, vectorised over rows.

Sutherland-Hodgman clipping of one convex polygon by the four edges of another; at
1e5 pairs this is some ten times faster than one GEOS call per pair. Polygons are arrays
(N, MAX_VERTICES, 2) with a vertex count (N,); the vertices past the count repeat the
first one, so that sums over every edge (area, centroid) need no mask.
"""

from __future__ import annotations

import numpy as np

MAX_VERTICES = 8
"""Two convex quadrilaterals meet in a convex polygon of at most 8 vertices."""


def convex_quads(quads: np.ndarray) -> np.ndarray:
    """Quadrilaterals (N, 4, 2) as convex ones in counter-clockwise order: corners sorted
    by angle around their mean (crossed corners of a bad footprint are untangled), and a
    corner inside the triangle of the others replaced by its successor (the hull)."""
    centre = quads.mean(axis=1, keepdims=True)
    angle = np.arctan2(quads[..., 1] - centre[..., 1], quads[..., 0] - centre[..., 0])
    quads = np.take_along_axis(quads, np.argsort(angle, axis=1)[..., None], axis=1)
    following = np.roll(quads, -1, axis=1)
    turn = _cross(quads - np.roll(quads, 1, axis=1), following - quads)
    return np.where((turn < 0)[..., None], following, quads)


def clip(subject: np.ndarray, clipper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Intersections of convex counter-clockwise quadrilaterals (N, 4, 2): vertices
    (N, MAX_VERTICES, 2) and counts (N,), 0 where they do not meet. Rows found empty
    after an edge are not clipped further."""
    vertices = np.concatenate([subject, np.repeat(subject[:, :1], MAX_VERTICES - 4, 1)], 1)
    count = np.full(len(subject), 4)
    active = np.arange(len(subject))
    for k in range(4):
        if active.size == 0:
            break
        clipped, remaining = _clip_by_edge(
            vertices[active], count[active], clipper[active, k], clipper[active, (k + 1) % 4]
        )
        vertices[active], count[active] = clipped, remaining
        active = active[remaining > 0]
    return vertices, count


def _clip_by_edge(
    vertices: np.ndarray, count: np.ndarray, start: np.ndarray, end: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The polygons cut to the left of the directed edges start -> end (N, 2)."""
    rows, slots = len(vertices), np.arange(MAX_VERTICES)
    valid = slots < count[:, None]
    following = np.roll(vertices, -1, axis=1)  # the padding repeats the first vertex
    edge = (end - start)[:, None]
    side_here = _cross(edge, vertices - start[:, None])
    side_next = _cross(edge, following - start[:, None])
    inside_here, inside_next = side_here >= 0, side_next >= 0
    with np.errstate(invalid="ignore", divide="ignore"):  # t is used where the sides differ
        t = side_here / (side_here - side_next)
        crossing = vertices + t[..., None] * (following - vertices)
    candidates = np.stack([vertices, crossing], 2).reshape(rows, -1, 2)
    keep = np.stack([valid & inside_here, valid & (inside_here != inside_next)], 2)
    keep = keep.reshape(rows, -1)
    slot = np.cumsum(keep, axis=1) - 1
    keep &= slot < MAX_VERTICES
    clipped = np.zeros_like(vertices)
    clipped[np.nonzero(keep)[0], slot[keep]] = candidates[keep]
    count = keep.sum(axis=1)
    return np.where(slots[None, :, None] < count[:, None, None], clipped, clipped[:, :1]), count


def separated(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Whether the normal of one of the first two edges of either quadrilateral (N, 4, 2)
    separates their corners: a cheap test that proves most disjoint pairs disjoint (never
    an overlapping one), run before clipping."""
    edges = np.concatenate([a[:, 1:3] - a[:, :2], b[:, 1:3] - b[:, :2]], axis=1)
    normals = np.stack([-edges[..., 1], edges[..., 0]], axis=-1)  # (N, 4, 2)
    on_a = np.matmul(normals, np.swapaxes(a, 1, 2))  # (N, 4 axes, 4 corners)
    on_b = np.matmul(normals, np.swapaxes(b, 1, 2))
    return ((on_a.max(-1) < on_b.min(-1)) | (on_b.max(-1) < on_a.min(-1))).any(axis=-1)


def area_and_centroid(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Areas (N,) and centroids (N, 2) of counter-clockwise polygons (padded vertices);
    the centroid is NaN where the area is 0."""
    origin = vertices[:, :1]
    here = vertices - origin
    following = np.roll(here, -1, axis=1)
    cross = _cross(here, following)
    area = 0.5 * cross.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        centroid = ((here + following) * cross[..., None]).sum(axis=1) / (6 * area[:, None])
    return area, centroid + origin[:, 0]


def contains(vertices: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Whether counter-clockwise convex polygons (padded vertices) hold points (N, 2)."""
    edges = np.roll(vertices, -1, axis=1) - vertices
    return np.all(_cross(edges, points[:, None] - vertices) >= 0, axis=1)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z component of the cross product of 2-D vectors (..., 2)."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
