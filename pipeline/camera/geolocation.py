"""Geolocation check of a camera against the longitude/latitude lattice of a download.

An OHRC download's ``geometry/<level>/<YYYYMMDD>/<...>_g_grd_<...>.csv`` gives the ground
position ISRO computed for every 100th sample and line of the image.

Column layout, as a public reader of real OHRC and TMC-2 products describes it (this
project holds no real lattice to verify it against): a header row naming the columns
``Longitude,Latitude,Pixel,Scan``, comma-separated; ``Pixel`` counts samples (across track)
and ``Scan`` lines (along track), both 0-based, every 100 with the last index forced to the
image's last (``samples - 1``, ``lines - 1``); longitudes degrees east, latitudes
planetocentric degrees. Columns are found by their header names (any case; ``lon``,
``lat``, ``sample`` and ``line`` are accepted too), never by position; a file without a
header row is refused. The indices are taken as 0-based, so lattice point (Pixel p,
Scan s) is the pixel whose CSM centre is (line, sample) = (s + 0.5, p + 0.5).

The check projects each lattice pixel's centre through the camera onto the camera's sphere
(height 0, ``LinescanCamera.image_to_ground``) and measures the distance (metres) to the
lattice's longitude and latitude on the same sphere. Points outside the image, and rays
that miss the sphere, are left out.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.camera import LinescanCamera
from pipeline.errors import AncillaryError, GeometryError
from pipeline.geometry.geodesy import lonlat_to_xyz

COLUMNS = {
    "lon": ("longitude", "lon"),
    "lat": ("latitude", "lat"),
    "sample": ("pixel", "sample"),
    "line": ("scan", "line"),
}
"""Each lattice column and the header names (lower case) it may carry."""


@dataclass(frozen=True)
class Lattice:
    """Lattice points: 0-based image line and sample indices, longitude (degrees east) and
    planetocentric latitude (degrees), each (N,)."""

    path: Path
    lines: np.ndarray
    samples: np.ndarray
    lon: np.ndarray
    lat: np.ndarray


@dataclass(frozen=True)
class GeolocationCheck:
    """Ground offsets (metres) of a camera from the lattice over ``points`` points."""

    points: int
    median_m: float
    max_m: float


def read_lattice(path: str | Path) -> Lattice:
    """Read a lattice CSV (module doc); AncillaryError naming the file and the problem."""
    path = Path(path)
    try:
        head, _, body = path.read_text(encoding="utf-8", errors="replace").partition("\n")
        columns = _column_indices(path, next(csv.reader([head]), None))
        if not body.strip():
            raise AncillaryError(f"{path}: the lattice holds no point")
        values = np.loadtxt(
            io.StringIO(body), delimiter=",", usecols=list(columns.values()), ndmin=2
        )
    except (OSError, ValueError) as exc:
        raise AncillaryError(f"{path}: not a longitude/latitude lattice ({exc})") from None
    named = dict(zip(columns, values.T))
    if not np.all(np.isfinite(values)) or np.any(np.abs(named["lat"]) > 90):
        raise AncillaryError(
            f"{path}: the lattice holds non-finite values or latitudes beyond 90 degrees"
        )
    return Lattice(path, named["line"], named["sample"], named["lon"], named["lat"])


def _column_indices(path: Path, header: list[str] | None) -> dict[str, int]:
    """Column positions of lon, lat, sample and line in the header row."""
    names = [cell.strip().lower() for cell in header or []]
    found = {}
    for column, aliases in COLUMNS.items():
        matches = [i for i, name in enumerate(names) if name in aliases]
        if not matches:
            raise AncillaryError(
                f"{path}: the header row {header!r} names no "
                f"{'/'.join(aliases)} column (expected Longitude, "
                "Latitude, Pixel, Scan)"
            )
        found[column] = matches[0]
    return found


def check_geolocation(camera: LinescanCamera, lattice: Lattice) -> GeolocationCheck:
    """Median and largest distance (metres) between the camera's ground points of the
    lattice pixels and the lattice's positions (module doc); GeometryError when no lattice
    point lies in the image and is seen on the sphere."""
    inside = (
        (lattice.lines >= 0)
        & (lattice.lines < camera.lines)
        & (lattice.samples >= 0)
        & (lattice.samples < camera.samples)
    )
    offsets = np.empty(0)
    if inside.any():
        ground = camera.image_to_ground(lattice.lines[inside] + 0.5, lattice.samples[inside] + 0.5)
        given = lonlat_to_xyz(lattice.lon[inside], lattice.lat[inside], 0.0, camera.isd.radius_m)
        offsets = np.linalg.norm(ground - given, axis=-1)
        offsets = offsets[np.isfinite(offsets)]
    if offsets.size == 0:
        raise GeometryError(
            f"{lattice.path}: no lattice point lies in the "
            f"{camera.lines} x {camera.samples} image and is seen on the "
            "sphere through the camera"
        )
    return GeolocationCheck(int(offsets.size), float(np.median(offsets)), float(np.max(offsets)))
