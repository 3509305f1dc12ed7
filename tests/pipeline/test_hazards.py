"""Landing-site hazards against closed forms: a tilted plane's slope at both lander
baselines, a boulder field's boulders flagged and the flat ground between them safe, the
safe share of an ellipse around a round hazard, and the window arithmetic."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.geometry.hazards import (
    NO_DATA,
    ROUGHNESS_HAZARD,
    SLOPE_HAZARD,
    Ellipse,
    HazardError,
    ellipse_figures,
    hazard_fractions,
    hazard_map,
    plane_fit,
    window_cells,
)

POSTING = 0.25
BASELINES = (2.0, 5.0)


def centres(shape: tuple[int, int], posting: float = POSTING) -> tuple[np.ndarray, np.ndarray]:
    """Map x (east) and y (north) of the cell centres of a north-up grid at the origin."""
    rows, cols = np.indices(shape, dtype=np.float64)
    return (cols + 0.5) * posting, -(rows + 0.5) * posting


@pytest.mark.parametrize("baseline", BASELINES)
@pytest.mark.parametrize("tilt, azimuth", [(3.0, 30.0), (12.0, 200.0), (25.0, 290.0)])
def test_a_tilted_plane_has_its_tilt_at_both_baselines(baseline, tilt, azimuth):
    x, y = centres((160, 200))
    gradient = np.tan(np.radians(tilt))
    downhill = np.radians(azimuth)
    heights = -1500.0 - gradient * (x * np.sin(downhill) + y * np.cos(downhill))
    noisy = heights + np.random.default_rng(1).normal(0.0, 0.005, heights.shape)
    noisy[40:50, 60:90] = np.nan  # a void: the planes beside it use what is left
    fit = plane_fit(noisy, POSTING, baseline)
    inner = np.isfinite(fit.slope_deg)
    assert inner.mean() > 0.9
    assert np.abs(fit.slope_deg[inner] - tilt).max() < 0.5
    assert np.nanmedian(fit.roughness_m) == pytest.approx(0.005, rel=0.2)
    exact = plane_fit(heights, POSTING, baseline)
    assert np.nanmax(np.abs(exact.slope_deg - tilt)) < 1e-6
    assert np.nanmax(exact.roughness_m) < 1e-5


def test_boulders_are_flagged_and_the_ground_between_them_is_safe():
    shape = (240, 240)
    x, y = centres(shape)
    rng = np.random.default_rng(7)
    heights = 0.05 * x + rng.normal(0.0, 0.01, shape)  # 2.9 deg, smooth
    boulders = [(7.5, -7.5), (30.0, -12.5), (15.0, -40.0), (45.0, -45.0), (50.0, -20.0)]
    for bx, by in boulders:
        distance = np.hypot(x - bx, y - by)
        heights += np.where(
            distance < 0.75, 1.0 * np.sqrt(np.clip(1 - (distance / 0.75) ** 2, 0, 1)), 0.0
        )
    fits = [plane_fit(heights, POSTING, baseline) for baseline in BASELINES]
    codes = hazard_map(fits, max_slope_deg=15.0, max_roughness_m=0.3)
    for bx, by in boulders:
        row, col = int(-by / POSTING), int(bx / POSTING)
        assert codes[row, col] & ROUGHNESS_HAZARD, (bx, by)
    far = np.ones(shape, bool)
    for bx, by in boulders:
        far &= np.hypot(x - bx, y - by) > 0.75 + 5.0 * np.sqrt(2) / 2 + POSTING
    known = codes != NO_DATA
    assert (codes[far & known] == 0).all()
    fractions = hazard_fractions(codes)
    assert 0.5 < fractions["safe"] < 0.999 and fractions["rough"] > 0


def test_a_steep_wall_is_a_slope_hazard_and_thresholds_decide():
    x, _ = centres((80, 80))
    heights = np.tan(np.radians(20.0)) * x
    fits = [plane_fit(heights, POSTING, 2.0)]
    assert (hazard_map(fits, 15.0, 0.3)[10:-10, 10:-10] == SLOPE_HAZARD).all()
    assert (hazard_map(fits, 25.0, 0.3)[10:-10, 10:-10] == 0).all()


def test_the_safe_share_of_an_ellipse_around_a_round_hazard_is_one_minus_the_area_ratio():
    shape = (800, 800)
    x, y = centres(shape, 0.1)
    codes = np.zeros(shape, np.uint8)
    centre = (40.0, -40.0)
    codes[np.hypot(x - centre[0], y - centre[1]) < 10.0] = SLOPE_HAZARD
    ellipse = Ellipse(*centre, semi_major_m=30.0, semi_minor_m=20.0, azimuth_deg=35.0)
    figures = ellipse_figures(codes, x, y, ellipse)
    assert figures["safe_fraction"] == pytest.approx(1 - 10.0**2 / (30.0 * 20.0), abs=2e-3)
    assert figures["area_m2"] == pytest.approx(np.pi * 30.0 * 20.0, rel=2e-3)
    assert figures["no_data_fraction"] == 0.0
    codes[:, :400] = NO_DATA  # the western half has no heights: the share is of the rest
    half = ellipse_figures(codes, x, y, Ellipse(*centre, 30.0, 20.0, 0.0))
    assert half["no_data_fraction"] == pytest.approx(0.5, abs=2e-3)
    assert half["safe_fraction"] == pytest.approx(1 - 10.0**2 / (30.0 * 20.0), abs=3e-3)


def test_an_ellipse_azimuth_turns_its_major_axis_clockwise_from_north():
    ellipse = Ellipse(0.0, 0.0, 10.0, 1.0, azimuth_deg=90.0)
    assert ellipse.inside(np.array([9.0]), np.array([0.0]))[0]  # east
    assert not ellipse.inside(np.array([0.0]), np.array([9.0]))[0]


def test_windows_are_odd_and_bad_parameters_are_refused():
    assert window_cells(2.0, 0.25) == 9 and window_cells(5.0, 0.25) == 21
    assert window_cells(5.0, 0.5) == 11 and window_cells(2.1, 0.5) == 5
    assert window_cells(0.3, 1.0) == 3
    with pytest.raises(HazardError, match="positive length"):
        window_cells(-1.0, 0.25)
    with pytest.raises(HazardError, match="larger than the DEM"):
        plane_fit(np.zeros((10, 10)), 1.0, 50.0)
    with pytest.raises(HazardError, match="holds no cell"):
        x, y = centres((10, 10))
        ellipse_figures(np.zeros((10, 10), np.uint8), x, y, Ellipse(1e4, 1e4, 5.0, 5.0))
