"""The figures of stereo pairs: common footprint, stereo geometry, illumination and timing.

For each two products whose footprints overlap, over the centroid G of their common
footprint: overlap, B, H, B/H, convergence (direct and approximate), expected precision
and emissions (``pipeline.geometry.viewing``), sun incidence, azimuth and phase per image,
time gap, GSDs and the expected DEM posting. The left product is the earlier one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

from pipeline.constants import orbital_period_s
from pipeline.geometry.geodesy import xyz_to_lonlat
from pipeline.geometry.viewing import illumination, pair_geometry_arrays
from pipeline.pairs.footprints import common_footprints, corner_vectors
from pipeline.pairs.label_model import NOMINAL_ALTITUDE_M, label_poses
from pipeline.pairs.states import view_states
from pipeline.pairs.view import View, ViewStates

DEM_POSTING_FACTOR = 1.0
"""Expected DEM posting as a multiple of the coarser image's GSD at G (the source study
gridded its DEMs at 24 to 54 cm from images of 0.2 to 0.3 m, off-nadir GSD included)."""


@dataclass(frozen=True)
class PairFigures:
    """Everything known about one pair, angles in degrees, lengths metres, areas m^2.

    ``geometry_source`` is "isd" when both positions come from cameras, "label" when at
    least one is the label-only estimate; then ``b_over_h_error`` and
    ``convergence_error_deg`` are the expected errors (first order: each view direction off
    by its expected error, in quadrature). Sun figures are None where a label lacks them.
    """

    left_id: str
    right_id: str
    geometry_source: str
    centroid_lon: float
    centroid_lat: float
    overlap_fraction: float  # of the smaller footprint
    overlap_area_m2: float
    baseline_m: float
    height_m: float
    b_over_h: float
    convergence_deg: float
    convergence_approx_deg: float
    expected_precision_m: float
    emission1_deg: float
    emission2_deg: float
    b_over_h_error: float | None
    convergence_error_deg: float | None
    incidence1_deg: float | None
    incidence2_deg: float | None
    incidence_diff_deg: float | None
    sun_azimuth1_deg: float | None
    sun_azimuth2_deg: float | None
    sun_azimuth_diff_deg: float | None
    sun_elevation_min_deg: float | None
    phase1_deg: float | None
    phase2_deg: float | None
    time_gap_hours: float
    orbit_gap: int
    gsd1_m: float
    gsd2_m: float
    gsd_ratio: float
    dem_posting_m: float
    lon_min: float  # box of the common footprint, seam rule of LonLatBox
    lon_max: float
    lat_min: float
    lat_max: float


@dataclass(frozen=True)
class PairTable:
    """The figures of K pairs as columns: ``PairFigures`` field name -> array (K,); sun
    figures are NaN where unknown."""

    columns: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.columns["b_over_h"])

    def records(self) -> list[PairFigures]:
        """One ``PairFigures`` per pair, unknown figures as None."""
        ordered = [nullable_list(self.columns[f.name]) for f in fields(PairFigures)]
        return [PairFigures(*row) for row in zip(*ordered)]


def nullable_list(values: np.ndarray) -> list:
    """The values of an array as a list, NaN as None."""
    missing = np.isnan(values) if values.dtype.kind == "f" else None
    if missing is not None and missing.any():
        values = values.astype(object)
        values[missing] = None
    return values.tolist()


def pair_table(views: Sequence[View], left: np.ndarray, right: np.ndarray) -> PairTable:
    """Figures of the pairs (views[left[k]], views[right[k]]) whose footprints overlap with
    a positive area; the others (and a product paired with itself) are dropped."""
    table = _ViewTable.of(views)
    left, right = table.earlier_first(np.asarray(left, int), np.asarray(right, int))
    distinct = np.flatnonzero(table.code[left] != table.code[right])
    left, right = left[distinct], right[distinct]
    common = common_footprints(table.corners[left], table.corners[right])
    left, right, ground = left[common.index], right[common.index], common.centroid
    if left.size == 0:
        return PairTable({f.name: np.zeros(0) for f in fields(PairFigures)})
    poses = label_poses(views)
    columns = _columns(
        ground, view_states(views, poses, left, ground), view_states(views, poses, right, ground)
    )
    columns.update(table.timing(left, right))
    columns.update(
        left_id=table.ids[left],
        right_id=table.ids[right],
        overlap_fraction=common.overlap_fraction,
        overlap_area_m2=common.area_m2,
        **dict(zip(("lon_min", "lon_max", "lat_min", "lat_max"), common.boxes.T)),
    )
    return PairTable(columns)


def common_footprint(first: View, second: View) -> dict | None:
    """GeoJSON Polygon (lon, lat degrees, longitudes continuous around the pair) of the
    common footprint of two views, None when they do not overlap."""
    corners = corner_vectors(np.array([first.corners, second.corners], dtype=float))
    common = common_footprints(corners[:1], corners[1:])
    return common.geojson(0) if len(common.index) else None


@dataclass(frozen=True)
class _ViewTable:
    """Columns of the views that pairing reads: corners (N, 4, 3) unit vectors, ids and
    their sort codes, mid-image and start times (s, POSIX), orbit numbers (NaN unknown),
    altitudes (m, nominal when unknown)."""

    corners: np.ndarray
    ids: np.ndarray
    code: np.ndarray
    start_s: np.ndarray
    mid_s: np.ndarray
    orbit: np.ndarray
    altitude_m: np.ndarray

    @classmethod
    def of(cls, views: Sequence[View]) -> _ViewTable:
        ids = np.array([v.product_id for v in views], dtype=object)
        _, code = np.unique(ids.astype(str), return_inverse=True)
        return cls(
            corners=corner_vectors(np.array([v.corners for v in views]).reshape(-1, 4, 2)),
            ids=ids,
            code=code,
            start_s=np.array([v.start_utc.timestamp() for v in views]),
            mid_s=np.array([v.mid_utc.timestamp() for v in views]),
            orbit=np.array(
                [np.nan if v.orbit_number is None else v.orbit_number for v in views], dtype=float
            ),
            altitude_m=np.array([v.altitude_m or NOMINAL_ALTITUDE_M for v in views]),
        )

    def earlier_first(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The index pairs ordered so that the left view starts first (then: lower id)."""
        start, code = self.start_s, self.code
        swap = (start[right] < start[left]) | (
            (start[right] == start[left]) & (code[right] < code[left])
        )
        return np.where(swap, right, left), np.where(swap, left, right)

    def timing(self, left: np.ndarray, right: np.ndarray) -> dict[str, np.ndarray]:
        """Time gap (hours, between mid-image times) and orbit gap: from the labels' orbit
        numbers, else the time gap over the orbital period at the mean altitude."""
        seconds = np.abs(self.mid_s[right] - self.mid_s[left])
        period = orbital_period_s(0.5 * (self.altitude_m[left] + self.altitude_m[right]))
        counted = np.abs(self.orbit[right] - self.orbit[left])
        orbits = np.where(np.isnan(counted), np.rint(seconds / period), counted)
        return {"time_gap_hours": seconds / 3600.0, "orbit_gap": orbits.astype(int)}


def _columns(ground: np.ndarray, first: ViewStates, second: ViewStates) -> dict[str, np.ndarray]:
    """Geometry, illumination and GSD columns (K,) of pairs seeing ground points (K, 3)."""
    coarser = np.maximum(first.gsd_m, second.gsd_m)
    columns = pair_geometry_arrays(ground, first.position, second.position, coarser)
    for suffix, states in (("1", first), ("2", second)):
        light = illumination(ground, states.position, states.sun)
        columns[f"incidence{suffix}_deg"] = light["incidence_deg"]
        columns[f"sun_azimuth{suffix}_deg"] = light["sun_azimuth_deg"]
        columns[f"phase{suffix}_deg"] = light["phase_deg"]
        columns[f"gsd{suffix}_m"] = states.gsd_m
    columns["incidence_diff_deg"] = np.abs(columns["incidence1_deg"] - columns["incidence2_deg"])
    azimuth_step = columns["sun_azimuth1_deg"] - columns["sun_azimuth2_deg"]
    columns["sun_azimuth_diff_deg"] = np.abs((azimuth_step + 180.0) % 360.0 - 180.0)
    columns["sun_elevation_min_deg"] = 90.0 - np.maximum(
        columns["incidence1_deg"], columns["incidence2_deg"]
    )
    columns["gsd_ratio"] = coarser / np.minimum(first.gsd_m, second.gsd_m)
    columns["dem_posting_m"] = DEM_POSTING_FACTOR * coarser
    error = np.hypot(first.error_deg, second.error_deg)
    label = ~(first.from_camera & second.from_camera)
    columns["b_over_h_error"] = np.where(label, np.radians(error), np.nan)
    columns["convergence_error_deg"] = np.where(label, error, np.nan)
    columns["geometry_source"] = np.where(label, "label", "isd")
    lon, lat, _ = xyz_to_lonlat(ground)
    columns["centroid_lon"], columns["centroid_lat"] = lon, lat
    return columns
