"""Build a synthetic OHRC archive with known truth (``ohrc synth``).

Layout under the output folder:
- ``archive/<site>/``: per image the PDS4 label, IMG and supplied ISD (``<id>.xml``,
  ``<id>.img``, ``<id>.json``), and the site's NAC-like DTM ``nac_<site>.tif``: what a
  user downloads, ready for ``ohrc ingest``;
- ``truth/<site>/``: the truth DEM and ortho image, and each image's truth ISD;
- ``manifest.json``: the scenario, every image's geometry and errors, the pair geometry.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from shapely.geometry import Polygon

from pipeline.camera import LinescanCamera
from pipeline.camera.isd_writer import write_isd
from pipeline.camera.surface import DemSurface, bilinear
from pipeline.errors import OhrcError
from pipeline.fileio import write_json
from pipeline.formats.pds4_writer import write_image_bands, write_label
from pipeline.geometry.geodesy import LocalFrame, lonlat_to_xyz
from pipeline.synthetic.cameras import CameraErrors, Jitter, make_isd
from pipeline.synthetic.imaging import BAND_ROWS, SensorSpec, form_array, form_image
from pipeline.synthetic.photometry import radiance
from pipeline.synthetic.products import make_label, product_id
from pipeline.synthetic.reference import write_geotiff, write_nac_dtm
from pipeline.synthetic.render import RayCaster
from pipeline.synthetic.scenario import (
    PlannedImage,
    SiteSpec,
    check_coverage,
    geometry_of,
    plan_site,
)
from pipeline.synthetic.terrain import Terrain, make_terrain

Progress = Callable[[str], None]


@dataclass(frozen=True)
class ErrorSpec:
    """Errors of the supplied cameras (metres, radians): a horizontal offset shared by the
    images of a period drawn between the two bounds, its radial part, an independent
    per-image offset, a pointing drift, and the truth's attitude jitter amplitude."""

    shared_horizontal_m: tuple[float, float] = (300.0, 2000.0)
    shared_radial_m: float = 5.0
    independent_m: float = 100.0
    pointing_drift_rad_s: float = 0.5e-6
    jitter_rad: float = 0.5e-6


@dataclass(frozen=True)
class Scenario:
    name: str
    sites: tuple[SiteSpec, ...]
    epoch_et: float = 7.6e8  # 2024-01-31
    sensor: SensorSpec = field(default_factory=SensorSpec)
    errors: ErrorSpec = field(default_factory=ErrorSpec)
    seed: int = 0


def build_archive(
    scenario: Scenario,
    out: Path,
    progress: Progress | None = None,
    band_lines: int = BAND_ROWS,
) -> dict:
    """Render every image of the scenario into ``out``, ``band_lines`` image lines at a
    time (the result does not depend on it); return the manifest (also written)."""
    say = progress or (lambda message: None)
    out = Path(out)
    rng = np.random.default_rng(scenario.seed)
    manifest: dict[str, Any] = {
        "scenario": scenario.name,
        "seed": scenario.seed,
        "created": datetime.now(UTC).isoformat(),
        "sites": [],
        "images": [],
        "pairs": [],
    }
    started = time.perf_counter()
    plans = [plan_site(site, scenario.epoch_et) for site in scenario.sites]
    check_coverage([image for plan in plans for image in plan])
    pixels, render_seconds = 0, 0.0
    for site, planned in zip(scenario.sites, plans):
        say(
            f"site {site.name}: terrain {site.terrain.size_m:.0f} m at "
            f"{site.terrain.posting_m} m, {len(planned)} images"
        )
        terrain = make_terrain(site.terrain, site.lon_deg, site.lat_deg)
        manifest["sites"].append(_write_site(site, terrain, out, rng))
        caster = RayCaster(terrain, LocalFrame.at(site.lon_deg, site.lat_deg))
        images: list[tuple[PlannedImage, dict]] = []
        shared = [_shared_error(scenario.errors, rng) for _ in site.periods]
        for image in planned:
            render_start = time.perf_counter()
            record, scene = _render_image(
                scenario, image, caster, shared[image.period_index], out, rng, band_lines
            )
            render_seconds += time.perf_counter() - render_start
            if not images:  # the ortho image: the truth under the first image's illumination
                ortho = form_array(scene, scenario.sensor, None)
                write_geotiff(
                    ortho, terrain.transform, terrain.crs, out / "truth" / site.name / "ortho.tif"
                )
            images.append((image, record))
            manifest["images"].append(record)
            pixels += image.geometry.lines * image.geometry.samples
            say(
                f"  {record['product_id']}: roll {record['roll_deg']:.2f}, "
                f"pitch {record['pitch_deg']:.2f}"
            )
        manifest["pairs"].extend(_pairs(site, images))
    elapsed = time.perf_counter() - started
    manifest["build"] = {
        "seconds": elapsed,
        "pixels": pixels,
        "megapixels_per_second": pixels / 1e6 / elapsed,
        "render_megapixels_per_second": pixels / 1e6 / render_seconds,
    }
    write_json(manifest, out / "manifest.json")
    return manifest


def _write_site(site: SiteSpec, terrain: Terrain, out: Path, rng: np.random.Generator) -> dict:
    truth = out / "truth" / site.name
    truth.mkdir(parents=True, exist_ok=True)
    (out / "archive" / site.name).mkdir(parents=True, exist_ok=True)
    write_geotiff(terrain.heights, terrain.transform, terrain.crs, truth / "truth_dem.tif")
    record = {
        "name": site.name,
        "lon_deg": site.lon_deg,
        "lat_deg": site.lat_deg,
        "crs": terrain.crs,
        "truth_dem": f"truth/{site.name}/truth_dem.tif",
        "ortho": f"truth/{site.name}/ortho.tif",
        "craters": len(terrain.craters),
        "nac_dtm": None,
    }
    if site.nac is not None:
        name = f"archive/{site.name}/nac_{site.name}.tif"
        write_nac_dtm(terrain, site.nac, site.lat_deg, out / name, rng)
        record["nac_dtm"] = name
    return record


def _shared_error(spec: ErrorSpec, rng: np.random.Generator) -> np.ndarray:
    """(along, cross, radial) metres shared by the images of one period."""
    angle = rng.uniform(0, 2 * np.pi)
    size = rng.uniform(*spec.shared_horizontal_m)
    return np.array(
        [size * np.cos(angle), size * np.sin(angle), rng.uniform(-1, 1) * spec.shared_radial_m]
    )


def _render_image(
    scenario: Scenario,
    image: PlannedImage,
    caster: RayCaster,
    shared: np.ndarray,
    out: Path,
    rng: np.random.Generator,
    band_lines: int,
) -> tuple[dict, np.ndarray]:
    """Render by bands of lines, write label, IMG and both ISDs; return the manifest record
    and the scene radiance grid."""
    site, geometry, terrain, frame = image.site, image.geometry, caster.terrain, caster.frame
    errors = scenario.errors
    jitter = Jitter(errors.jitter_rad, phases=rng.uniform(0, 2 * np.pi, (3, 2)))
    truth = make_isd(geometry, jitter=jitter)
    camera = LinescanCamera(truth)
    centre = np.array([geometry.lines / 2]), np.array([geometry.samples / 2])
    sun_body = camera.sun_position(0.0)[0]
    ground = camera.image_to_ground(*centre)[0]
    sun = frame.direction_enu(ground, sun_body)
    view = frame.direction_enu(ground, camera.pose(0.0)[0][0])
    if sun[2] <= 0:
        raise OhrcError(
            f"{site.name}: the sun is below the horizon for pass "
            f"{image.spec.pass_index}: no illuminated image can be rendered"
        )
    scene = radiance(terrain.heights, terrain.albedo, terrain.posting_m, sun, view)
    t = terrain.transform
    samples = np.arange(geometry.samples)

    def lines_radiance(first: int, last: int) -> np.ndarray:
        xs, ys = caster.trace(camera, np.arange(first, last), samples)
        if np.isnan(xs).any():
            raise OhrcError(
                f"{site.name}: {int(np.isnan(xs).sum())} rays of pass "
                f"{image.spec.pass_index} (lines {first} to {last}) missed the terrain grid"
            )
        return bilinear(scene, (t.f - ys) / t.a - 0.5, (xs - t.c) / t.a - 0.5)

    bands = form_image(lines_radiance, geometry.lines, scenario.sensor, rng, band_lines)
    folder = out / "archive" / site.name
    pid = product_id(geometry.start_time, image.spec.level)
    size_md5 = write_image_bands(bands, folder / f"{pid}.img")
    dem = DemSurface(terrain.heights, terrain.transform, terrain.crs)
    folder = out / "archive" / site.name
    pid = product_id(geometry.start_time, image.spec.level)
    label = make_label(
        geometry, camera, dem, image.spec.level, image.orbit_number, size_md5, folder / f"{pid}.xml"
    )
    write_label(label, folder / f"{pid}.xml", created=datetime(2025, 1, 1, tzinfo=UTC))
    assert label.corners is not None  # make_label always sets the footprint
    independent = rng.normal(0.0, errors.independent_m / 2.0, 3) * np.array([1.0, 1.0, 0.05])
    drift = rng.normal(0.0, errors.pointing_drift_rad_s, 3)
    camera_errors = CameraErrors(position_m=shared + independent, pointing_drift_rad_s=drift)
    write_isd(make_isd(geometry, errors=camera_errors), folder / f"{pid}.json")
    truth_dir = out / "truth" / site.name
    write_isd(truth, truth_dir / f"{pid}_truth_isd.json")
    record = {
        "product_id": pid,
        "site": site.name,
        "period": image.period_index,
        "pass_index": image.spec.pass_index,
        "orbit_number": image.orbit_number,
        "label": f"archive/{site.name}/{pid}.xml",
        "truth_isd": f"truth/{site.name}/{pid}_truth_isd.json",
        "lines": geometry.lines,
        "samples": geometry.samples,
        "line_time_s": geometry.line_time_s,
        "roll_deg": geometry.roll_deg,
        "pitch_deg": geometry.pitch_deg,
        "center_time_et": geometry.center_time,
        "altitude_m": label.altitude_m,
        "gsd_m": label.pixel_resolution_m,
        "sun_azimuth_deg": label.sun_azimuth_deg,
        "sun_elevation_deg": label.sun_elevation_deg,
        "camera_errors": {
            "position_m": list(camera_errors.position_m),
            "pointing_drift_rad_s": list(drift),
            "jitter_rad": errors.jitter_rad,
        },
        "aim_offset_m": list(image.spec.aim_offset_m),
        "footprint_local_m": [
            list(xy)
            for xy in zip(
                *frame.to_local(
                    lonlat_to_xyz([c.lon for c in label.corners], [c.lat for c in label.corners])
                )[:2]
            )
        ],
    }
    return record, scene


def _pairs(site: SiteSpec, images: list[tuple[PlannedImage, dict]]) -> list[dict]:
    """Pair geometry of every two images of a site over the site centre (truth cameras),
    with the overlap of their footprints (fraction of the smaller one)."""
    ground = lonlat_to_xyz(site.lon_deg, site.lat_deg)
    targets = {}
    for p, period in enumerate(site.periods):
        if period.pair_b_over_h:
            members = [r["product_id"] for image, r in images if image.period_index == p]
            i, j, value = period.pair_b_over_h
            targets[(members[i], members[j])] = value
    pairs = []
    for (a, ra), (b, rb) in itertools.combinations(images, 2):
        fa, fb = Polygon(ra["footprint_local_m"]), Polygon(rb["footprint_local_m"])
        overlap = fa.intersection(fb).area / min(fa.area, fb.area)
        pairs.append(
            {
                "left": ra["product_id"],
                "right": rb["product_id"],
                "site": site.name,
                "same_period": a.period_index == b.period_index,
                "overlap": overlap,
                "target_b_over_h": targets.get((ra["product_id"], rb["product_id"])),
                **geometry_of([a.geometry, b.geometry], ground).as_dict(),
            }
        )
    return pairs
