"""Product footprints on the sphere: which ones may overlap, and their common footprint.

Footprints are quadrilaterals of four corners (longitude 0..360 east, latitude, degrees) in
image order. Overlaps are computed in a local stereographic projection centred on each
pair (x = 2R e.p / (1 + u.p), y = 2R n.p / (1 + u.p) for unit vectors p and the local
east, north, up basis e, n, u at the centre), so that neither the 0/360 seam nor a pole
cuts a polygon; the neighbour search works on body-fixed unit vectors for the same reason.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from pipeline.constants import MOON_RADIUS_M
from pipeline.geometry.geodesy import lonlat_to_xyz, xyz_to_lonlat
from pipeline.pairs.clipping import area_and_centroid, clip, contains, convex_quads, separated

_POLE_TOLERANCE = 1e-12


def corner_vectors(corners_lonlat: np.ndarray) -> np.ndarray:
    """Unit body-fixed vectors (..., 4, 3) of footprint corners given as (..., 4, 2) lon, lat."""
    corners_lonlat = np.asarray(corners_lonlat, dtype=float)
    return lonlat_to_xyz(corners_lonlat[..., 0], corners_lonlat[..., 1], radius_m=1.0)


def local_basis(centre: np.ndarray) -> np.ndarray:
    """East, north, up unit vectors (N, 3, 3) (rows) at body-fixed points (N, 3); at a pole,
    where east is undefined, east is taken along body +Y."""
    up = centre / np.linalg.norm(centre, axis=-1, keepdims=True)
    east = np.cross([0.0, 0.0, 1.0], up)
    at_pole = np.linalg.norm(east, axis=-1) < _POLE_TOLERANCE
    east[at_pole] = [0.0, 1.0, 0.0]
    east /= np.linalg.norm(east, axis=-1, keepdims=True)
    return np.stack([east, np.cross(up, east), up], axis=-2)


def to_plane(points: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """Stereographic (x, y) metres (N, k, 2) of unit vectors (N, k, 3) about each basis."""
    local = np.matmul(points, np.swapaxes(basis, 1, 2))
    scale = 2 * MOON_RADIUS_M / (1.0 + local[..., 2])
    return local[..., :2] * scale[..., None]


def from_plane(xy: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """Unit vectors (N, 3) of stereographic points (N, 2) metres, one basis per point."""
    x, y = (xy / (2 * MOON_RADIUS_M)).T
    s = x * x + y * y
    local = np.stack([2 * x, 2 * y, 1.0 - s], axis=-1) / (1.0 + s)[:, None]
    return np.einsum("nij,ni->nj", basis, local)


def footprint_caps(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre unit vectors (N, 3) and chord radii (N,) of caps holding each footprint
    (corners as (N, 4, 3) unit vectors)."""
    centre = corners.sum(axis=1)
    centre /= np.linalg.norm(centre, axis=-1, keepdims=True)
    radius = np.linalg.norm(corners - centre[:, None], axis=-1).max(axis=1)
    return centre, radius


def neighbour_pairs(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i < j) of footprints whose holding caps meet: a KD-tree over cap
    centres, never all pairs. ``corners`` are (N, 4, 3) unit vectors."""
    if len(corners) < 2:
        return np.zeros(0, int), np.zeros(0, int)
    centre, radius = footprint_caps(corners)
    tree = cKDTree(centre)
    pairs = tree.query_pairs(2 * float(radius.max()), output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    near = np.linalg.norm(centre[i] - centre[j], axis=-1) <= radius[i] + radius[j]
    i, j = i[near], j[near]
    return np.minimum(i, j), np.maximum(i, j)


@dataclass(frozen=True)
class CommonFootprints:
    """The common footprints of the pairs that overlap with a positive area: which input
    pairs they are (``index``), their areas (m^2), overlap as a fraction of the smaller
    footprint, centroids G on the sphere (K, 3) body-fixed metres, boxes (K, 4): lon_min,
    lon_max, lat_min, lat_max under the 0/360 seam rule of ``LonLatBox``, and vertices
    (K, MAX_VERTICES, 2) lon, lat degrees (longitudes continuous around each pair; past
    ``count`` they repeat the first)."""

    index: np.ndarray
    area_m2: np.ndarray
    overlap_fraction: np.ndarray
    centroid: np.ndarray
    boxes: np.ndarray
    vertices: np.ndarray
    count: np.ndarray

    def geojson(self, k: int) -> dict:
        """GeoJSON Polygon (lon, lat degrees) of common footprint ``k``."""
        ring = self.vertices[k, : self.count[k]].tolist()
        return {"type": "Polygon", "coordinates": [[*ring, ring[0]]]}


def common_footprints(a: np.ndarray, b: np.ndarray) -> CommonFootprints:
    """Common footprints of pairs of footprints, corners (N, 4, 3) unit vectors each; each
    footprint is taken as the convex quadrilateral of its corners (``convex_quads``)."""
    basis = local_basis(a.sum(axis=1) + b.sum(axis=1))
    plane_a, plane_b = convex_quads(to_plane(a, basis)), convex_quads(to_plane(b, basis))
    index = np.flatnonzero(~separated(plane_a, plane_b))
    plane_a, plane_b, basis = plane_a[index], plane_b[index], basis[index]
    vertices, count = clip(plane_a, plane_b)
    area, centroid = area_and_centroid(vertices)
    met = np.flatnonzero((count >= 3) & (area > 0))
    index, basis, vertices, count = index[met], basis[met], vertices[met], count[met]
    plane_a, plane_b, area, centroid = plane_a[met], plane_b[met], area[met], centroid[met]
    smaller = np.minimum(area_and_centroid(plane_a)[0], area_and_centroid(plane_b)[0])
    lonlat = _lonlat(vertices, basis)
    return CommonFootprints(
        index=index,
        area_m2=area,
        overlap_fraction=area / smaller,
        centroid=from_plane(centroid, basis) * MOON_RADIUS_M,
        boxes=_boxes(lonlat, vertices, basis),
        vertices=lonlat,
        count=count,
    )


def _lonlat(vertices: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """Plane vertices (K, M, 2) as lon, lat degrees, longitudes continuous around each
    pair's centre (they may pass 360 or fall below 0)."""
    rows, m, _ = vertices.shape
    unit = from_plane(vertices.reshape(-1, 2), np.repeat(basis, m, axis=0))
    lon, lat, _ = xyz_to_lonlat(unit.reshape(rows, m, 3), radius_m=1.0)
    centre_lon, _, _ = xyz_to_lonlat(basis[:, 2], radius_m=1.0)
    lon = centre_lon[:, None] + (lon - centre_lon[:, None] + 180.0) % 360.0 - 180.0
    return np.stack([lon, lat], axis=-1)


def _boxes(lonlat: np.ndarray, plane: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """Boxes (K, 4) of polygons from their vertices' continuous lon, lat; a polygon that
    holds a pole (tested in the plane) covers every longitude and reaches that pole."""
    low, high = lonlat.min(axis=1), lonlat.max(axis=1)
    boxes = np.column_stack([low[:, 0] % 360.0, high[:, 0] % 360.0, low[:, 1], high[:, 1]])
    north = basis[:, 2, 2] >= 0
    pole = np.zeros((len(basis), 1, 3))
    pole[:, 0, 2] = np.where(north, 1.0, -1.0)
    holds = contains(plane, to_plane(pole, basis)[:, 0])
    boxes[holds, 0], boxes[holds, 1] = 0.0, 360.0
    boxes[holds & north, 3] = 90.0
    boxes[holds & ~north, 2] = -90.0
    return boxes


def corners_from_geojson(text: str) -> tuple[tuple[float, float], ...]:
    """The four corners (lon, lat) of a footprint Polygon GeoJSON (closed ring)."""
    return tuple(tuple(corner) for corner in json.loads(text)["coordinates"][0][:4])
