"""Scenario presets: ``tiny`` (unit tests, seconds), ``demo`` (the app's embedded archive),
``paper`` (the five regions of the source study, for benchmarks), ``strip`` (two full-width
images, the input of the scale benchmarks)."""

from __future__ import annotations

import math

from pipeline.constants import MOON_RADIUS_M, orbital_period_s
from pipeline.errors import OhrcError
from pipeline.synthetic.archive import Scenario
from pipeline.synthetic.moon import DAY_S, ROTATION_RATE_DEG_DAY
from pipeline.synthetic.scenario import ImageSpec, NacSpec, PeriodSpec, SiteSpec
from pipeline.synthetic.terrain import TerrainSpec


def tiny(seed: int = 0) -> Scenario:
    """One mid-latitude site, three images of 256 x 320 px: a pair at B/H 0.5 and a third
    pass; a coarse NAC DTM with voids."""
    period = PeriodSpec(
        sun_elevation_deg=25.0,
        morning=True,
        altitude_m=100e3,
        ascending=True,
        images=(ImageSpec(0), ImageSpec(1, pitch_deg=8.0), ImageSpec(2)),
        pair_b_over_h=(0, 1, 0.5),
    )
    site = SiteSpec(
        "tiny",
        25.0,
        -13.0,
        TerrainSpec(size_m=130.0, posting_m=0.125, seed=seed, crater_min_diameter_m=3.0),
        (period,),
        lines=320,
        samples=256,
        nac=NacSpec(posting_m=2.0),
    )
    return Scenario("tiny", (site,), seed=seed)


def demo(seed: int = 0) -> Scenario:
    """Two sites, a handful of passes each: pairs of B/H from about 0.2 to 1, two sun
    azimuths at the first site; the two sites' strips do not overlap."""
    equatorial = SiteSpec(
        "mare",
        230.0,
        4.0,
        TerrainSpec(size_m=560.0, posting_m=0.125, seed=seed + 1),
        (
            PeriodSpec(
                sun_elevation_deg=20.0,
                morning=True,
                altitude_m=100e3,
                ascending=True,
                images=(
                    ImageSpec(0),
                    ImageSpec(1, pitch_deg=4.0),
                    ImageSpec(2, pitch_deg=-3.0),
                    ImageSpec(3),
                ),
                pair_b_over_h=(0, 1, 0.45),
            ),
            PeriodSpec(
                sun_elevation_deg=30.0,
                morning=False,
                altitude_m=100e3,
                ascending=False,
                images=(ImageSpec(0), ImageSpec(1)),
                days_after=3.0,
            ),
        ),
        lines=1600,
        samples=1200,
    )
    polar = SiteSpec(
        "south",
        32.0,
        -69.0,
        TerrainSpec(size_m=500.0, posting_m=0.125, seed=seed + 2, rms_slope_deg=8.0),
        (
            PeriodSpec(
                sun_elevation_deg=12.0,
                morning=True,
                altitude_m=100e3,
                ascending=False,
                images=(ImageSpec(0), ImageSpec(3, pitch_deg=10.0)),
                pair_b_over_h=(0, 1, 0.6),
            ),
        ),
        lines=1400,
        samples=1200,
    )
    return Scenario("demo", (equatorial, polar), seed=seed)


def paper(seed: int = 0) -> Scenario:
    """The source study's five regions: locations, altitudes and B/H (site 3 has no NAC).

    The first image of each pair is taken at nadir, so its GSD is the nominal one of its
    altitude (altitude x 5.2 um / 2080 mm)."""
    regions = [  # name, lon, lat, altitude (m), B/H, NAC, terrain size (m) covering the pair
        ("region1", 32.0, -69.0, 102.0e3, 0.396, True, 900.0),
        ("region2", 234.0, 5.0, 124.0e3, 0.414, True, 950.0),
        ("region3", 342.0, -69.0, 99.5e3, 0.559, False, 900.0),
        ("region4", 25.0, -13.0, 104.0e3, 0.877, True, 1270.0),
        ("region5", 230.0, 4.0, 76.5e3, 1.161, True, 1340.0),
    ]
    sites = []
    for index, (name, lon, lat, altitude, b_over_h, has_nac, size) in enumerate(regions):
        gap = _pass_gap(lat, altitude, b_over_h)
        period = PeriodSpec(
            sun_elevation_deg=12.0 if abs(lat) > 60 else 25.0,
            morning=True,
            altitude_m=altitude,
            ascending=index % 2 == 0,
            images=(ImageSpec(0), ImageSpec(gap, pitch_deg=5.0)),
            pair_b_over_h=(0, 1, b_over_h),
            overhead_pass=0.0,
        )
        sites.append(
            SiteSpec(
                name,
                lon,
                lat,
                TerrainSpec(size_m=size, posting_m=0.125, seed=seed + index),
                (period,),
                lines=2400,
                samples=2000,
                nac=NacSpec() if has_nac else None,
            )
        )
    return Scenario("paper", tuple(sites), seed=seed)


STRIP_SAMPLES = 12_000
STRIP_POSTING_M = 0.5
"""Truth posting of the strip: two pixels of the 0.25 m GSD (see ``strip``)."""
STRIP_HALF_SWATH_M = 1870.0
"""Half the pitched image's swath across the track, with room for relief displacement."""
STRIP_REACH_M = (0.155, 330.0)
"""How far along the track the pitched image's footprint corners reach from the site
centre: per image line (0.25 m lines stretched by the 25 deg pitch), plus the skew of the
footprint and a margin (m)."""


def strip(seed: int = 0, lines: int = 8000) -> Scenario:
    """Two full-width OHRC images (12 000 samples x ``lines``) of one site at 20S 30E from
    consecutive passes at 100 km, B/H 0.6: the first at nadir (0.25 m GSD), the second
    rolled about 17 deg and pitched about 24 deg ahead; sun 20 deg in the morning; a NAC
    DTM at 2 m. The input of the scale benchmarks (``lines`` sets the strip's length).

    The truth terrain covers both footprints (3.7 km across, 0.155 m per line along the
    track plus the skew) posted at 0.5 m rather than the other presets' 0.125 m: a 0.125 m
    grid of the 8000-line strip would hold 900 M cells (7 GB of heights and albedo alone)
    and the matcher resolves nothing finer than a pixel anyway. Each cell's relief still
    shades the image, and the fractal albedo varies down to the cell."""
    if lines < 1:
        raise OhrcError(f"the strip needs at least one image line, got {lines}")
    period = PeriodSpec(
        sun_elevation_deg=20.0,
        morning=True,
        altitude_m=100e3,
        ascending=True,
        images=(ImageSpec(0), ImageSpec(1, pitch_deg=10.0)),
        pair_b_over_h=(0, 1, 0.6),
        overhead_pass=0.0,
    )
    per_line, skew = STRIP_REACH_M
    size = 2 * max(STRIP_HALF_SWATH_M, per_line * lines + skew)
    site = SiteSpec(
        "strip",
        30.0,
        -20.0,
        TerrainSpec(size_m=size, posting_m=STRIP_POSTING_M, seed=seed, crater_max_diameter_m=400.0),
        (period,),
        lines=lines,
        samples=STRIP_SAMPLES,
    )
    return Scenario("strip", (site,), seed=seed)


def _pass_gap(lat_deg: float, altitude_m: float, b_over_h: float) -> int:
    """Orbits between the two passes: the largest gap whose cross-track baseline alone stays
    below the target B/H (pitch supplies the rest)."""
    period = float(orbital_period_s(altitude_m))
    shift = (
        math.radians(ROTATION_RATE_DEG_DAY * period / DAY_S)
        * MOON_RADIUS_M
        * math.cos(math.radians(lat_deg))
    )
    return max(1, int(b_over_h * altitude_m / shift))


PRESETS = {"tiny": tiny, "demo": demo, "paper": paper, "strip": strip}


def preset(name: str, seed: int = 0) -> Scenario:
    """The named preset's scenario."""
    if name not in PRESETS:
        raise OhrcError(f"unknown preset {name!r}: choose one of {', '.join(PRESETS)}")
    return PRESETS[name](seed)
