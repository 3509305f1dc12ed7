"""Elevation profiles of a DEM and its reference along a polyline, for the API: the line
from map metres or lon/lat, the sample budget, and the CSV export.

Sampling is ``pipeline.geometry.profile``'s: points every ``spacing_m`` metres of arc length in
the DEM's map CRS (``sample_polyline``), bilinear between cell centres, a gap (None)
wherever any of the four surrounding cells is no-data or outside, read by bounded windows
along the line (``sample_raster``) from rasters kept open (``server.review.rasters``). The
points are projected into the reference's CRS once, with a cached transformer.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pipeline.geometry.profile import (
    Profile,
    ProfileError,
    Samples,
    lonlat_to_map,
    sample_polyline,
    sample_raster,
)
from server.review.rasters import grid_of, open_raster
from server.review.warp import transformer

MAX_PROFILE_SAMPLES = 50_000
"""Most samples one profile may have; a finer spacing is refused with the smallest allowed."""
CHECK_SAMPLES = 2000
"""Samples at most used to check that a line to save crosses the DEM."""
CSV_COLUMNS = ("distance_m", "x", "y", "lon", "lat", "dem_m", "reference_m", "difference_m")
"""Distance along the line and map position (m, the DEM's CRS), longitude (0..360 east) and
planetocentric latitude (deg), DEM, reference and DEM - reference heights (m)."""
LUNAR_LONLAT = "+proj=longlat +R=1737400 +no_defs"


def line_vertices(
    crs: str,
    line: Sequence[Sequence[float]] | None = None,
    lonlat: Sequence[Sequence[float]] | None = None,
) -> np.ndarray:
    """The polyline (N, 2) in the DEM's map metres, from map metres or lon/lat degrees
    (0..360 east); ProfileError unless exactly one is given, as pairs of numbers."""
    if (line is None) == (lonlat is None):
        raise ProfileError(
            "give the profile as either line (map metres) or lonlat "
            "(degrees, 0..360 east), not both or neither"
        )
    points = np.asarray(line if line is not None else lonlat, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2 or not np.isfinite(points).all():
        raise ProfileError("a profile line is a list of [x, y] (or [lon, lat]) number pairs")
    if lonlat is not None:
        points = lonlat_to_map(points[:, 0], points[:, 1], crs)
    return points


def line_length(vertices: np.ndarray) -> float:
    """Length (m) of a polyline (N, 2) of map metres (0 for fewer than two vertices)."""
    return float(np.hypot(*np.diff(vertices, axis=0).T).sum()) if len(vertices) > 1 else 0.0


def bounded_spacing(vertices: np.ndarray, spacing_m: float, points: int) -> float:
    """``spacing_m``, or coarser so that the line gets at most ``points`` samples."""
    return max(spacing_m, line_length(vertices) / (points - 2))


def check_sample_count(vertices: np.ndarray, spacing_m: float) -> None:
    """ProfileError when the line at this spacing gives more than MAX_PROFILE_SAMPLES."""
    length = line_length(vertices)
    if spacing_m > 0 and length / spacing_m + 2 > MAX_PROFILE_SAMPLES:
        smallest = length / (MAX_PROFILE_SAMPLES - 2)
        raise ProfileError(
            f"a spacing of {spacing_m:g} m along {length:.1f} m gives more than "
            f"the limit of {MAX_PROFILE_SAMPLES} samples: use spacing_m >= "
            f"{smallest:.4g}"
        )


def sample_profile(
    dem: Path, reference: Path | None, vertices: np.ndarray, spacing_m: float, crs: str
) -> Profile:
    """The DEM and the reference (NaN throughout when there is none) along the line;
    ProfileError for one vertex, zero length, too many samples or a line off the DEM."""
    check_sample_count(vertices, spacing_m)
    samples = sample_polyline(vertices, spacing_m)
    heights = sample_raster(open_raster(dem), samples.x, samples.y)
    if not np.isfinite(heights).any():
        raise ProfileError("the profile line does not cross the DEM's valid cells")
    if reference is None:
        return Profile(samples, heights, np.full_like(heights, np.nan))
    x, y = transformer(crs, grid_of(reference).crs).transform(samples.x, samples.y)
    return Profile(samples, heights, sample_raster(open_raster(reference), x, y))


def sample_columns(profile: Profile, crs: str) -> list[list[float | None]]:
    """The CSV_COLUMNS of a profile sampled in the map CRS ``crs`` as lists of floats,
    None at gaps."""
    samples: Samples = profile.samples
    lon, lat = transformer(crs, LUNAR_LONLAT).transform(samples.x, samples.y)
    columns = []
    for column in (
        samples.distance_m,
        samples.x,
        samples.y,
        np.mod(np.asarray(lon), 360.0),
        np.asarray(lat),
        profile.dem_m,
        profile.reference_m,
        profile.difference_m,
    ):
        cells = column.astype(object)
        cells[~np.isfinite(column)] = None
        columns.append(cells.tolist())
    return columns


def sample_records(profile: Profile, crs: str) -> list[dict[str, float | None]]:
    """One record per sample, as ``Profile.rows`` (None = gap), built column-wise."""
    return [dict(zip(CSV_COLUMNS, row)) for row in zip(*sample_columns(profile, crs))]


def check_line(dem: Path, vertices: np.ndarray, crs: str, posting_m: float) -> None:
    """ProfileError unless the line has two vertices or more, a length, and crosses the
    DEM's valid cells (looked at in CHECK_SAMPLES points at most)."""
    sample_profile(dem, None, vertices, bounded_spacing(vertices, posting_m, CHECK_SAMPLES), crs)


def profile_csv(profile: Profile, crs: str) -> str:
    """The samples as CSV with a header (CSV_COLUMNS); gaps are empty fields."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    writer.writerows(zip(*sample_columns(profile, crs)))  # the csv module writes None as ""
    return out.getvalue()
