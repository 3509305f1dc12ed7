"""Scenario planning: from sites, illumination and passes to the geometry of each image.

Each site is imaged in one or more periods. A period is a run of consecutive orbits of one
circular polar orbit starting when the sun stands at the requested elevation over the site
(in the morning, sun in the east, or the afternoon); pass k of the period is k orbits
later, so the Moon has turned under the orbit and each pass sees the site with another
roll. A period may ask for one pair of its images to have an exact B/H: the second image's
pitch is solved for it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq

from pipeline.camera import LinescanCamera
from pipeline.constants import MOON_RADIUS_M
from pipeline.errors import OhrcError
from pipeline.geometry.geodesy import LocalFrame, azimuth_elevation, lonlat_to_xyz
from pipeline.geometry.viewing import PairGeometry, pair_geometry
from pipeline.synthetic.cameras import ImageGeometry, make_isd
from pipeline.synthetic.moon import DAY_S, ROTATION_RATE_DEG_DAY, body_rotation, sun_position
from pipeline.synthetic.orbit import CircularOrbit, aim, polar_orbit_over
from pipeline.synthetic.terrain import TerrainSpec

SEARCH_STEP_S = 1800.0
SEARCH_DAYS = 30.0


@dataclass(frozen=True)
class ImageSpec:
    """One image of a period: its pass, pitch (deg) and aim point offset (m, east/north)."""

    pass_index: int
    pitch_deg: float = 0.0
    aim_offset_m: tuple[float, float] = (0.0, 0.0)
    level: str = "raw"


@dataclass(frozen=True)
class PeriodSpec:
    """Consecutive passes over a site under one illumination."""

    sun_elevation_deg: float
    morning: bool
    altitude_m: float
    ascending: bool
    images: tuple[ImageSpec, ...]
    days_after: float = 0.0  # from the scenario epoch, before the sun search starts
    pair_b_over_h: tuple[int, int, float] | None = None  # (image i, image j, B/H)
    overhead_pass: float | None = None  # the pass whose track crosses the site (default: mean)


@dataclass(frozen=True)
class NacSpec:
    """The NAC-like reference DTM of a site: posting (m), noise (m RMS), void fraction."""

    posting_m: float = 2.0
    noise_m: float = 0.4
    void_fraction: float = 0.04


@dataclass(frozen=True)
class SiteSpec:
    name: str
    lon_deg: float
    lat_deg: float
    terrain: TerrainSpec
    periods: tuple[PeriodSpec, ...]
    lines: int
    samples: int
    nac: NacSpec | None = field(default_factory=NacSpec)


@dataclass(frozen=True)
class PlannedImage:
    """An image ready to render: its site, period and geometry."""

    site: SiteSpec
    period_index: int
    spec: ImageSpec
    geometry: ImageGeometry
    orbit_number: int


def sun_elevation(et: np.ndarray, site_body: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sun azimuth and elevation (deg) at a body-fixed site, at ephemeris times."""
    et = np.atleast_1d(et)
    sun = body_rotation(et).apply(sun_position(et))
    return azimuth_elevation(np.broadcast_to(site_body, sun.shape), sun)


def period_epoch(site_body: np.ndarray, elevation_deg: float, morning: bool, after: float) -> float:
    """First time after ``after`` when the sun crosses the elevation, rising if morning."""
    if elevation_deg <= 0:
        raise OhrcError(
            f"sun elevation {elevation_deg} deg: an illuminated image needs the "
            "sun above the horizon"
        )
    times = after + np.arange(0.0, SEARCH_DAYS * DAY_S, SEARCH_STEP_S)
    _, elevation = sun_elevation(times, site_body)
    above = elevation >= elevation_deg
    crossings = [i for i in np.flatnonzero(above[1:] != above[:-1]) if above[i + 1] == morning]
    if not crossings:
        raise OhrcError(
            f"the sun never reaches {elevation_deg} deg over this site "
            f"(maximum {elevation.max():.1f} deg)"
        )
    i = crossings[0]
    return brentq(
        lambda t: sun_elevation(t, site_body)[1][0] - elevation_deg,
        times[i],
        times[i + 1],
        xtol=1.0,
    )


def plan_site(site: SiteSpec, epoch: float, first_orbit: int = 1000) -> list[PlannedImage]:
    """Geometry of every image of a site (truth cameras follow from ``make_isd``)."""
    site_body = lonlat_to_xyz(site.lon_deg, site.lat_deg)
    planned = []
    for index, period in enumerate(site.periods):
        if period.altitude_m <= 0:
            raise OhrcError(f"{site.name}: orbit altitude must be positive")
        t0 = period_epoch(
            site_body, period.sun_elevation_deg, period.morning, epoch + period.days_after * DAY_S
        )
        probe = polar_orbit_over(
            site.lon_deg, site.lat_deg, period.altitude_m, t0, period.ascending
        )
        turn = ROTATION_RATE_DEG_DAY * probe.period_s / DAY_S  # track shift per orbit, deg
        overhead = period.overhead_pass
        if overhead is None:
            overhead = float(np.mean([image.pass_index for image in period.images]))
        track_lon = site.lon_deg + turn * overhead
        orbit = polar_orbit_over(track_lon, site.lat_deg, period.altitude_m, t0, period.ascending)
        pitches = [image.pitch_deg for image in period.images]
        if period.pair_b_over_h is not None:
            pitches = _solve_pair_pitch(site, period, period.pair_b_over_h, orbit, t0, pitches)
        for image, pitch in zip(period.images, pitches):
            target = _aim_point(site, image)
            pass_time = t0 + image.pass_index * orbit.period_s
            t_c, roll = aim(orbit, pass_time, target, pitch)
            geometry = _with_square_pixels(
                ImageGeometry(orbit, t_c, site.lines, site.samples, 1e-4, roll, pitch)
            )
            orbit_number = first_orbit + int((t_c - epoch) // orbit.period_s)
            planned.append(PlannedImage(site, index, image, geometry, orbit_number))
    return planned


COVERAGE_MARGIN_M = 10.0
"""Terrain kept beyond every footprint corner (relief displaces the footprint a little)."""


def check_coverage(images: list[PlannedImage]) -> None:
    """Raise OhrcError unless each site's terrain covers its images' footprints."""
    for image in images:
        site = image.site
        corners = LinescanCamera(make_isd(image.geometry)).footprint()
        x, y, _ = LocalFrame.at(site.lon_deg, site.lat_deg).to_local(corners)
        reach = float(np.max(np.abs(np.concatenate([x, y]))))
        needed = 2 * (reach + COVERAGE_MARGIN_M)
        if needed > site.terrain.size_m:
            raise OhrcError(
                f"{site.name}: the terrain ({site.terrain.size_m:.0f} m) does not "
                f"cover the footprint of pass {image.spec.pass_index}; enlarge the "
                f"site terrain to at least {needed:.0f} m"
            )


def _aim_point(site: SiteSpec, image: ImageSpec) -> np.ndarray:
    """Body-fixed point (m) the image's boresight is aimed at."""
    east, north = image.aim_offset_m
    dlat = np.degrees(north / MOON_RADIUS_M)
    dlon = np.degrees(east / (MOON_RADIUS_M * np.cos(np.radians(site.lat_deg))))
    return lonlat_to_xyz(site.lon_deg + dlon, site.lat_deg + dlat)


def _with_square_pixels(geometry: ImageGeometry) -> ImageGeometry:
    """The same image with the line time that makes its centre pixel square on the ground."""
    camera = LinescanCamera(make_isd(geometry))
    centre_line, centre_sample = 0.5 * geometry.lines, 0.5 * geometry.samples
    ground = camera.image_to_ground(
        [centre_line, centre_line, centre_line + 100],
        [centre_sample, centre_sample + 1, centre_sample],
    )
    cross = float(np.linalg.norm(ground[1] - ground[0]))
    along_per_line = float(np.linalg.norm(ground[2] - ground[0])) / 100
    line_time = geometry.line_time_s * cross / along_per_line
    return ImageGeometry(
        geometry.orbit,
        geometry.center_time,
        geometry.lines,
        geometry.samples,
        line_time,
        geometry.roll_deg,
        geometry.pitch_deg,
        geometry.yaw_deg,
    )


def geometry_of(images: list[ImageGeometry], ground: np.ndarray) -> PairGeometry:
    """Pair geometry of two images over a body-fixed ground point, from their cameras at the
    times their boresights were aimed (their centre times)."""
    positions = []
    for geometry in images:
        position, _ = geometry.orbit.state(geometry.center_time)
        positions.append(body_rotation(geometry.center_time).apply(position)[0])
    gsd = _gsd(images[0])
    return pair_geometry(ground, positions[0], positions[1], gsd)


def _gsd(geometry: ImageGeometry) -> float:
    camera = LinescanCamera(make_isd(geometry))
    line, sample = 0.5 * geometry.lines, 0.5 * geometry.samples
    ground = camera.image_to_ground([line, line], [sample, sample + 1])
    return float(np.linalg.norm(ground[1] - ground[0]))


def _solve_pair_pitch(
    site: SiteSpec,
    period: PeriodSpec,
    pair: tuple[int, int, float],
    orbit: CircularOrbit,
    t0: float,
    pitches: list[float],
) -> list[float]:
    """Pitches with image j's pitch changed so that images i and j (``pair``: i, j and the
    period's ``pair_b_over_h``) have the target B/H."""
    i, j, target = pair
    site_body = lonlat_to_xyz(site.lon_deg, site.lat_deg)

    def geometry(pitch: float) -> ImageGeometry:
        image = period.images[j]
        t_c, roll = aim(orbit, t0 + image.pass_index * orbit.period_s, site_body, pitch)
        return ImageGeometry(orbit, t_c, site.lines, site.samples, 1e-4, roll, pitch)

    image_i = period.images[i]
    t_i, roll_i = aim(orbit, t0 + image_i.pass_index * orbit.period_s, site_body, pitches[i])
    first = ImageGeometry(orbit, t_i, site.lines, site.samples, 1e-4, roll_i, pitches[i])

    def error(pitch: float) -> float:
        return geometry_of([first, geometry(pitch)], site_body).b_over_h - target

    sign = 1.0 if pitches[j] >= pitches[i] else -1.0
    lo, hi = pitches[i], pitches[i] + sign * 45.0
    if error(lo) > 0 or error(hi) < 0:
        raise OhrcError(
            f"{site.name}: B/H {target} cannot be reached by pitching image {j} "
            f"(pass gap too large or too small)"
        )
    solved = list(pitches)
    solved[j] = brentq(error, min(lo, hi), max(lo, hi), xtol=1e-6)
    return solved
