"""Truth terrain of a synthetic site: fractal relief, a crater population, boulders, albedo.

The terrain is a grid in the site's local stereographic projection (x east, y north,
metres; ``pipeline.geometry.geodesy.local_crs``), heights in metres above the 1737.4 km
sphere, posted at ``posting_m`` (at most GSD/2). Pixel-centre convention of GDAL (transform
at the corner).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from affine import Affine
from scipy import fft

from pipeline.errors import OhrcError
from pipeline.geometry.geodesy import local_crs

EQUILIBRIUM_SFD = 10**-1.1
"""Coefficient c of the equilibrium crater population N(>D) = c D^-2 per m^2 (D in m)."""


@dataclass(frozen=True)
class TerrainSpec:
    """What to generate; lengths in metres, angles in degrees."""

    size_m: float
    posting_m: float
    hurst: float = 0.85
    rms_slope_deg: float = 6.0  # fractal relief's RMS slope over a 1 m baseline
    crater_coefficient: float = EQUILIBRIUM_SFD
    crater_min_diameter_m: float = 2.0
    crater_max_diameter_m: float | None = None  # default: a third of the site
    boulder_coefficient: float = 2e-3  # N(>D) = c D^-2.5 per m^2, D from 0.3 to 3 m
    albedo_mean: float = 0.12
    albedo_variation: float = 0.05  # relative RMS of the gentle albedo field
    seed: int = 0

    def validate(self) -> None:
        if self.size_m <= 0 or self.posting_m <= 0:
            raise OhrcError("terrain size and posting must be positive")
        if not 0.0 < self.hurst < 1.0:
            raise OhrcError(f"Hurst exponent must lie in (0, 1), got {self.hurst}")
        if not 0.0 <= self.rms_slope_deg < 45.0:
            raise OhrcError(f"RMS slope must lie in [0, 45) deg, got {self.rms_slope_deg}")


@dataclass(frozen=True)
class Terrain:
    """A truth terrain grid and the objects it was built from."""

    heights: np.ndarray  # float32 (rows, cols), m above the sphere
    albedo: np.ndarray  # float32 (rows, cols), normal albedo
    transform: Affine
    crs: str
    craters: np.ndarray  # (n, 5): x, y, diameter, depth, freshness (0 degraded .. 1 fresh)

    @property
    def posting_m(self) -> float:
        return float(self.transform.a)


def make_terrain(spec: TerrainSpec, lon_deg: float, lat_deg: float) -> Terrain:
    """Generate the terrain of a site centred on (lon, lat)."""
    spec.validate()
    rng = np.random.default_rng(spec.seed)
    n = int(np.ceil(spec.size_m / spec.posting_m))
    half = n * spec.posting_m / 2
    transform = Affine(spec.posting_m, 0.0, -half, 0.0, -spec.posting_m, half)
    heights = fractal_surface(n, spec.posting_m, spec.hurst, spec.rms_slope_deg, rng)
    craters = sample_craters(spec, n * spec.posting_m, rng)
    _stamp_craters(heights, craters, -half, half, spec.posting_m)
    boulders = sample_boulders(spec, n * spec.posting_m, rng)
    _stamp_boulders(heights, boulders, -half, half, spec.posting_m)
    albedo = _unit_rms(fractal_surface(n, spec.posting_m, 0.5, 1.0, rng))
    albedo *= spec.albedo_variation  # in place: a grid of the strip preset is 1 GB
    albedo += 1.0
    albedo *= spec.albedo_mean
    _brighten_fresh_ejecta(albedo, craters, -half, half, spec.posting_m)
    return Terrain(
        heights.astype(np.float32),
        albedo.astype(np.float32),
        transform,
        local_crs(lon_deg, lat_deg),
        craters,
    )


def fractal_surface(
    n: int, posting_m: float, hurst: float, rms_slope_deg: float, rng: np.random.Generator
) -> np.ndarray:
    """Isotropic fractional Brownian surface (n, n) by spectral synthesis, scaled so that
    its RMS slope over a 1 m baseline is ``rms_slope_deg`` (power spectrum ~ k^-(2H+2))."""
    k = fft.fftfreq(n, d=posting_m)
    kk = np.hypot(k[:, None], k[None, : n // 2 + 1])
    kk[0, 0] = np.inf
    amplitude = np.power(kk, -(hurst + 1.0), out=kk)  # in place, as below: large grids
    noise = fft.rfft2(rng.standard_normal((n, n)), workers=-1)
    noise *= amplitude
    del amplitude, kk
    surface = fft.irfft2(noise, s=(n, n), workers=-1)
    del noise
    lag = max(1, int(round(1.0 / posting_m)))
    sample = surface[::7]  # every 7th row and column: the RMS slope to well under 1 %
    along = np.diff(sample[:, ::lag], axis=1)
    across = np.diff(surface[::lag, ::7], axis=0)
    rms = np.sqrt((np.sum(along**2) + np.sum(across**2)) / (along.size + across.size)) / (
        lag * posting_m
    )
    if rms_slope_deg == 0.0 or rms == 0.0:
        return np.zeros((n, n))
    surface *= np.tan(np.radians(rms_slope_deg))
    surface /= rms
    return surface


def _unit_rms(field: np.ndarray) -> np.ndarray:
    """``field`` shifted to zero mean and scaled to unit RMS, in place."""
    field -= field.mean()
    field /= max(float(field.std()), 1e-12)
    return field


def _power_law(
    rng: np.random.Generator, count: int, d_min: float, d_max: float, exponent: float
) -> np.ndarray:
    """Diameters with cumulative N(>D) ~ D^-exponent between d_min and d_max."""
    a, b = d_min**-exponent, d_max**-exponent
    return (a - rng.random(count) * (a - b)) ** (-1.0 / exponent)


def sample_craters(spec: TerrainSpec, extent_m: float, rng: np.random.Generator) -> np.ndarray:
    """Crater table (n, 5): x, y, diameter, depth, freshness; drawn over an area wider than
    the grid so that craters cut by its edges appear too."""
    d_max = spec.crater_max_diameter_m or extent_m / 3
    d_min = spec.crater_min_diameter_m
    area = (extent_m + d_max) ** 2
    mean_count = area * spec.crater_coefficient * (d_min**-2 - d_max**-2)
    count = rng.poisson(mean_count)
    diameter = _power_law(rng, count, d_min, d_max, 2.0)
    freshness = rng.random(count) ** 2  # most craters are degraded
    depth = diameter * (0.1 + 0.1 * freshness)
    xy = (rng.random((count, 2)) - 0.5) * (extent_m + d_max)
    return np.column_stack([xy, diameter, depth, freshness])


def sample_boulders(spec: TerrainSpec, extent_m: float, rng: np.random.Generator) -> np.ndarray:
    """Boulder table (n, 3): x, y, diameter (0.3 to 3 m)."""
    count = rng.poisson(extent_m**2 * spec.boulder_coefficient * (0.3**-2.5 - 3.0**-2.5))
    diameter = _power_law(rng, count, 0.3, 3.0, 2.5)
    xy = (rng.random((count, 2)) - 0.5) * extent_m
    return np.column_stack([xy, diameter])


@numba.njit(cache=True)
def crater_height(r: float, depth: float, rim: float, freshness: float) -> float:
    """Height (m) of a crater at radial distance r (in radii) from its centre.

    A fresh crater is a paraboloid bowl from ``rim - depth`` at the centre up to the rim
    crest at r = 1, with an ejecta blanket falling off as r^-3 to nothing at r = 2; a
    degraded one blends
    towards a smooth cosine bowl. The rim height is ``crater_rim(diameter, freshness)``.
    """
    if r >= 2.0:
        return 0.0
    if r > 1.0:
        return rim * (1.0 / (r * r * r) - 0.125) / 0.875
    fresh = rim - depth * (1.0 - r * r)
    old = rim - depth * 0.5 * (1.0 + np.cos(np.pi * r))
    return freshness * fresh + (1.0 - freshness) * old


@numba.njit(cache=True)
def crater_rim(diameter: float, freshness: float) -> float:
    """Rim height (m) above the surroundings: 5 % of the diameter fresh, 1 % degraded."""
    return diameter * (0.01 + 0.04 * freshness)


@numba.njit(cache=True)
def _window(cx, cy, reach, x0, y0, posting, rows, cols):
    """Row and column ranges of the grid cells within ``reach`` (m) of (cx, cy)."""
    r_lo = max(0, int((y0 - cy - reach) / posting))
    r_hi = min(rows, int((y0 - cy + reach) / posting) + 1)
    c_lo = max(0, int((cx - reach - x0) / posting))
    c_hi = min(cols, int((cx + reach - x0) / posting) + 1)
    return r_lo, r_hi, c_lo, c_hi


PARALLEL_CRATER_ROWS = 256
"""Craters whose window spans at least this many grid rows are stamped on all cores; the
many small ones one after another (a parallel region per crater would cost more)."""


@numba.njit(cache=True)
def _stamp_craters(heights, craters, x0, y0, posting):
    """Add each crater's ``crater_height`` to the cells within two radii of its centre, in
    the table's order."""
    rows, cols = heights.shape
    for k in range(craters.shape[0]):
        cx, cy, diameter, depth, freshness = craters[k]
        reach = diameter  # two radii
        r_lo, r_hi, c_lo, c_hi = _window(cx, cy, reach, x0, y0, posting, rows, cols)
        if r_hi - r_lo >= PARALLEL_CRATER_ROWS:
            _stamp_rows_parallel(heights, craters[k], r_lo, r_hi, c_lo, c_hi, x0, y0, posting)
        else:
            for i in range(r_lo, r_hi):
                _stamp_row(heights, craters[k], i, c_lo, c_hi, x0, y0, posting)


@numba.njit(cache=True, parallel=True)
def _stamp_rows_parallel(heights, crater, r_lo, r_hi, c_lo, c_hi, x0, y0, posting):
    for i in numba.prange(r_lo, r_hi):
        _stamp_row(heights, crater, i, c_lo, c_hi, x0, y0, posting)


@numba.njit(cache=True)
def _stamp_row(heights, crater, i, c_lo, c_hi, x0, y0, posting):
    cx, cy, diameter, depth, freshness = crater
    radius = 0.5 * diameter
    rim = crater_rim(diameter, freshness)
    y = y0 - (i + 0.5) * posting
    for j in range(c_lo, c_hi):
        x = x0 + (j + 0.5) * posting
        r = np.sqrt((x - cx) ** 2 + (y - cy) ** 2) / radius
        heights[i, j] += crater_height(r, depth, rim, freshness)


@numba.njit(cache=True)
def _stamp_boulders(heights, boulders, x0, y0, posting):
    rows, cols = heights.shape
    for k in range(boulders.shape[0]):
        bx, by, diameter = boulders[k]
        radius = 0.5 * diameter
        r_lo, r_hi, c_lo, c_hi = _window(bx, by, radius, x0, y0, posting, rows, cols)
        for i in range(r_lo, r_hi):
            y = y0 - (i + 0.5) * posting
            for j in range(c_lo, c_hi):
                x = x0 + (j + 0.5) * posting
                q = 1.0 - ((x - bx) ** 2 + (y - by) ** 2) / (radius * radius)
                if q > 0.0:
                    heights[i, j] += 0.6 * radius * np.sqrt(q)


@numba.njit(cache=True)
def _brighten_fresh_ejecta(albedo, craters, x0, y0, posting):
    """Fresh craters have brighter rims and ejecta out to 1.5 radii (up to +25 %)."""
    rows, cols = albedo.shape
    for k in range(craters.shape[0]):
        cx, cy, diameter, _, freshness = craters[k]
        if freshness < 0.5:
            continue
        reach = 0.75 * diameter
        r_lo, r_hi, c_lo, c_hi = _window(cx, cy, reach, x0, y0, posting, rows, cols)
        for i in range(r_lo, r_hi):
            y = y0 - (i + 0.5) * posting
            for j in range(c_lo, c_hi):
                x = x0 + (j + 0.5) * posting
                r = np.sqrt((x - cx) ** 2 + (y - cy) ** 2) / reach
                if r < 1.0:
                    albedo[i, j] *= 1.0 + 0.5 * (freshness - 0.5) * (1.0 - r)
