"""Saved profiles: named polylines stored with a DEM as a GeoJSON FeatureCollection.

The file is a FeatureCollection of LineString features whose coordinates are [lon, lat]
degrees on the 1737.4 km sphere, longitudes 0..360 east; each feature's ``properties``
hold ``id``, ``name``, ``dem`` (the DEM id it was drawn on) and ``created`` (UTC, ISO 8601),
and the feature's ``id`` repeats the profile id. This is the format the offset stage takes
as its ``transects`` spec key, so a job folder's ``profiles.geojson`` can be passed as the
transects of that job's offset stage.

Where the file lives (``profiles_file``): a job DEM's in its job folder
(``<job>/profiles.geojson``, shared by the job's stage DEMs, which share their map); a
mosaic's beside it (``<data dir>/mosaics/<stem>.profiles.geojson``); a reference DTM's in
``<data dir>/profiles/dtm-<id>.geojson`` (archive folders may be read-only). The file is
rewritten atomically under a lock held by this process.
"""

from __future__ import annotations

import json
import threading
import uuid
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from pyproj import Transformer

from pipeline.fileio import write_json
from server.review.dems import DemRef

LUNAR_LONLAT = "+proj=longlat +R=1737400 +no_defs"
_lock = threading.Lock()


def profiles_file(data_dir: Path, dem: DemRef) -> Path:
    """Where the saved profiles of ``dem`` are kept (the module docstring)."""
    job_dir = dem.job_dir  # a job DEM's (None for other kinds)
    if job_dir is not None:
        return job_dir / "profiles.geojson"
    if dem.kind == "mosaic":
        return dem.path.with_name(f"{dem.path.stem}.profiles.geojson")
    return data_dir / "profiles" / f"{dem.id.replace(':', '-')}.geojson"


def map_to_lonlat(points: np.ndarray, crs: str) -> np.ndarray:
    """(N, 2) map metres of ``crs`` to [lon, lat] degrees (lon 0..360 east)."""
    transformer = Transformer.from_crs(crs, LUNAR_LONLAT, always_xy=True)
    lon, lat = transformer.transform(points[:, 0], points[:, 1])
    return np.column_stack([np.mod(lon, 360.0), lat])


def load_profiles(path: Path) -> dict[str, Any]:
    """The FeatureCollection of a profiles file (empty when there is none yet)."""
    if not path.is_file():
        return {"type": "FeatureCollection", "features": []}
    return json.loads(path.read_text(encoding="utf-8"))


def add_profile(path: Path, name: str, lonlat: np.ndarray, dem_id: str) -> dict[str, Any]:
    """Append a profile (lon/lat vertices, degrees) and rewrite the file; the new feature."""
    profile_id = uuid.uuid4().hex[:12]
    created = datetime.now(UTC).isoformat(timespec="seconds")
    feature = {
        "type": "Feature",
        "id": profile_id,
        "properties": {"id": profile_id, "name": name, "dem": dem_id, "created": created},
        "geometry": {
            "type": "LineString",
            "coordinates": [[float(lon), float(lat)] for lon, lat in lonlat],
        },
    }
    with _lock:
        collection = load_profiles(path)
        collection["features"].append(feature)
        path.parent.mkdir(parents=True, exist_ok=True)
        write_json(collection, path)
    return feature


def delete_profile(path: Path, profile_id: str) -> bool:
    """Remove the profile ``profile_id`` and rewrite the file; False if it was not there."""
    with _lock:
        collection = load_profiles(path)
        kept = [f for f in collection["features"] if f.get("id") != profile_id]
        if len(kept) == len(collection["features"]):
            return False
        write_json({**collection, "features": kept}, path)
    return True
