"""The bundle adjustment's optional height constraint from the reference DTM, on a tiny
synthetic archive whose supplied cameras are tens of metres too low and nearly right
horizontally (the NAC-like DTM is right): with the constraint, the adjusted tie points'
heights come to the truth's; and the adjustment's Jacobian."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest
import rasterio
from affine import Affine
from pyproj import Transformer
from scipy.optimize._numdiff import approx_derivative

from pipeline.camera import LinescanCamera, load_isd
from pipeline.camera.surface import MOON_LONLAT, DemSurface
from pipeline.errors import DtmError, OhrcError
from pipeline.formats.pds4 import read_label
from pipeline.formats.product import open_side
from pipeline.geometry.geodesy import local_crs, lonlat_to_xyz
from pipeline.parameters import resolve
from pipeline.pipelines.stereo import run_pipeline, validate_spec
from pipeline.stage import StageError
from pipeline.stages.bundle import PARAMETERS as BUNDLE_PARAMETERS
from pipeline.stages.bundle import (
    DtmHeights,
    Problem,
    dtm_heights,
    free_parameters,
    initial_points,
)
from pipeline.synthetic.archive import ErrorSpec, build_archive
from pipeline.synthetic.presets import tiny

LON, LAT = 25.0, -13.0  # the tiny site


@pytest.fixture(scope="module")
def archive(tmp_path_factory) -> Path:
    """Supplied cameras off by ~20-40 m radially, a few metres horizontally."""
    out = tmp_path_factory.mktemp("tiny-dtm")
    errors = ErrorSpec(shared_horizontal_m=(0.0, 2.0), shared_radial_m=40.0, independent_m=2.0)
    build_archive(dataclasses.replace(tiny(), errors=errors), out)
    return out


@pytest.fixture(scope="module")
def spec(archive) -> dict:
    labels = sorted((archive / "archive" / "tiny").glob("*.xml"))
    return {
        "left": str(labels[0]),
        "right": str(labels[1]),
        "left_window": [0, 0, 256, 320],
        "reference_dtm": str(archive / "archive" / "tiny" / "nac_tiny.tif"),
    }


@pytest.fixture(scope="module")
def matched(spec, tmp_path_factory) -> Path:
    job = tmp_path_factory.mktemp("matched")
    run_pipeline(spec, job, selection="crop..match")
    return job


def bundle(spec: dict, matched: Path, job: Path) -> dict:
    """The bundle stage alone on copies of the crop and match outputs."""
    for folder in ("10-crop", "20-match"):
        shutil.copytree(matched / folder, job / folder)
    return run_pipeline(spec, job, selection="bundle")["bundle"]["figures"]


def height_errors(job: Path, spec: dict, archive: Path) -> np.ndarray:
    """Adjusted tie point heights minus those triangulated by the truth cameras (m)."""
    ties = np.load(job / "30-bundle" / "tiepoints.npz")
    truth = [
        LinescanCamera(
            load_isd(
                archive / "truth" / "tiny" / f"{read_label(spec[n]).product_id}_truth_isd.json"
            )
        )
        for n in ("left", "right")
    ]
    true_points = initial_points(truth, [ties["left"], ties["right"]])
    return np.linalg.norm(ties["ground"], axis=1) - np.linalg.norm(true_points, axis=1)


def test_the_constraint_brings_tie_point_heights_to_the_truth(spec, matched, archive, tmp_path):
    free = bundle(spec, matched, tmp_path / "free")
    held = bundle({**spec, "bundle_dtm_constraint": True}, matched, tmp_path / "held")
    before = height_errors(tmp_path / "free", spec, archive)
    after = height_errors(tmp_path / "held", spec, archive)
    assert abs(np.median(before)) > 10  # the supplied cameras' vertical error
    assert abs(np.median(after)) < 0.5 and np.abs(after).max() < 2.0
    assert not free["dtm_constraint"] and held["dtm_constraint"]
    assert held["dtm_tie_points"] > 0.8 * held["tie_points"]
    assert abs(held["dtm_height_difference_median_m"]) < 0.5
    assert held["reprojection_rmse_after_px"] < 0.3  # the images still agree


def flat_dtm(
    path: Path,
    height_m: float,
    centre_m: tuple[float, float] = (0.0, 0.0),
    size_m: float = 200.0,
    posting_m: float = 2.0,
) -> Path:
    """A flat DTM in the site's local stereographic projection, with a void in a corner."""
    n = int(size_m / posting_m)
    heights = np.full((n, n), height_m, np.float32)
    heights[:5, :5] = -3.4028226550889045e38
    transform = Affine(
        posting_m, 0, centre_m[0] - size_m / 2, 0, -posting_m, centre_m[1] + size_m / 2
    )
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        width=n,
        height=n,
        count=1,
        dtype="float32",
        crs=local_crs(LON, LAT),
        transform=transform,
        nodata=-3.4028226550889045e38,
    ) as dst:
        dst.write(heights, 1)
    return path


def body(east: np.ndarray, north: np.ndarray, height: np.ndarray) -> np.ndarray:
    """Body-fixed points (N, 3) m at local stereographic (east, north) m and heights."""
    to_lonlat = Transformer.from_crs(local_crs(LON, LAT), MOON_LONLAT, always_xy=True)
    lon, lat = to_lonlat.transform(east, north)
    return lonlat_to_xyz(np.asarray(lon), np.asarray(lat), height)


def test_height_residuals_on_a_flat_dtm(tmp_path):
    """h - H for points at known heights over a flat DTM at 100 m; none off it or on a void."""
    east = np.array([0.0, 10.0, -20.0, 500.0, -98.0])
    north = np.array([0.0, -5.0, 30.0, 0.0, 98.0])  # the last two: off the DTM, on the void
    height = np.array([103.0, 97.0, 100.5, 100.0, 100.0])
    points = body(east, north, height)
    path = flat_dtm(tmp_path / "flat.tif", 100.0)
    heights = dtm_heights(
        _resolved(
            {"bundle_dtm_constraint": True, "reference_dtm": str(path), "bundle_dtm_sigma_m": 0.5}
        ),
        points[:3],
    )
    assert heights.used.all() and heights.sigma_m == 0.5
    np.testing.assert_allclose(heights.differences(points[:3]), [3.0, -3.0, 0.5], atol=1e-6)
    np.testing.assert_allclose(heights.residuals(points[:3]), [6.0, -6.0, 1.0], atol=1e-5)
    everywhere = DtmHeights(DemSurface.from_raster(path), 2.0, np.ones(5, bool))
    residuals = everywhere.residuals(points)
    assert residuals[3] == 0 and residuals[4] == 0  # off the DTM, on its void: no pull
    assert np.isnan(everywhere.differences(points)[3:]).all()
    figures = heights.figures(points[:3], np.ones(3, bool))
    assert figures["dtm_tie_points"] == 3
    assert figures["dtm_height_difference_median_m"] == pytest.approx(0.5, abs=1e-6)
    assert figures["dtm_height_difference_rms_m"] == pytest.approx(np.sqrt(18.25 / 3), abs=1e-6)
    assert dtm_heights(_resolved({"reference_dtm": str(path)}), points) is None  # off by default


def _resolved(spec: dict) -> dict:
    """The spec as the stage sees it: the bundle's parameters resolved."""
    return resolve(BUNDLE_PARAMETERS, spec)


def test_a_dtm_away_from_the_tie_points_fails_with_the_reason(tmp_path):
    points = body(np.zeros(4), np.zeros(4), np.zeros(4))
    far = flat_dtm(tmp_path / "far.tif", 0.0, centre_m=(50_000.0, 0.0))
    with pytest.raises(DtmError, match="does not cover the tie points"):
        dtm_heights(_resolved({"bundle_dtm_constraint": True, "reference_dtm": str(far)}), points)
    near = flat_dtm(tmp_path / "near.tif", 0.0, centre_m=(2_500.0, 0.0), size_m=100.0)
    with pytest.raises(DtmError, match="heights under only 0 of 4 tie points"):
        dtm_heights(_resolved({"bundle_dtm_constraint": True, "reference_dtm": str(near)}), points)
    with pytest.raises(OhrcError, match="bundle_dtm_sigma_m must be above 0 m, got -1"):
        _resolved(
            {"bundle_dtm_constraint": True, "reference_dtm": str(near), "bundle_dtm_sigma_m": -1.0}
        )


def test_the_constraint_needs_a_reference_dtm(spec, matched, tmp_path):
    without = {k: v for k, v in spec.items() if k != "reference_dtm"}
    with pytest.raises(StageError, match="bundle_dtm_constraint needs a reference_dtm"):
        bundle({**without, "bundle_dtm_constraint": True}, matched, tmp_path)


def test_spec_keys_are_checked(spec):
    with pytest.raises(OhrcError, match="bundle_dtm_constraint must be true or false"):
        validate_spec({**spec, "bundle_dtm_constraint": "yes"})
    with pytest.raises(OhrcError, match="bundle_dtm_sigma_m must be a number"):
        validate_spec({**spec, "bundle_dtm_sigma_m": "2 m"})
    assert validate_spec({**spec, "bundle_dtm_constraint": True, "bundle_dtm_sigma_m": 3})


@pytest.mark.parametrize("drift", [False, True])
def test_the_jacobian_agrees_with_differences_of_the_residuals(spec, matched, drift):
    """The adjustment's analytic Jacobian (cameras' image partials, priors, DTM heights)
    against central differences of its residuals, away from the start."""
    spec = _resolved({**spec, "bundle_dtm_constraint": True})
    cameras = [open_side(spec, name).camera for name in ("left", "right")]
    ties = np.load(matched / "20-match" / "tiepoints.npz")
    observations = [ties["left"][:40], ties["right"][:40]]
    points = initial_points(cameras, observations)
    problem = Problem(
        cameras, observations, points, free_parameters(drift), dtm_heights(spec, points)
    )
    rng = np.random.default_rng(3)
    x = problem.start([np.zeros(12), np.zeros(12)]) + rng.normal(
        0, 2.0, 2 * len(problem.free) + 120
    )
    analytic = problem.jacobian(x).toarray()
    # steps of 1 cm / 0.1 urad: far above ground_to_image's 1e-7 px convergence
    numeric = approx_derivative(problem.residuals, x, method="3-point", abs_step=0.01)
    # a height residual jumps to 0 where a point's 1 cm move reaches a DTM void: there the
    # Jacobian holds 0, the differences the jump
    _, moved = problem.unpack(x)
    near_void = np.zeros(len(moved), bool)
    for step in np.eye(3) * 0.01:
        for sign in (1, -1):
            near_void |= np.isnan(problem.heights.surface.height_at_xyz(moved + sign * step))
    rows = np.ones(len(numeric), bool)
    rows[-len(moved) :] = ~near_void
    assert near_void.sum() < 5
    assert np.allclose(analytic[rows], numeric[rows], rtol=1e-4, atol=1e-6)
