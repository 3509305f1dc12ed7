"""The align and offset stages: injected offsets recovered against the truth, the bias
removed, composable steps, the masked NCC against a direct computation, bad references
that fail with a reason, soft rejections that keep the unaligned DEM, and the real chain
on the tiny archive."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import rasterio
from affine import Affine
from pyproj import CRS, Transformer
from scipy.spatial.transform import Rotation

from pipeline.bench.align import displaced_dem, injection, residual, site_terrain, write_reference
from pipeline.camera import LinescanCamera, load_isd
from pipeline.camera.surface import MOON_LONLAT, DemSurface
from pipeline.coreg.coarse_search import CoarseShift, masked_ncc, subcell_peak
from pipeline.coreg.steps import (
    ICP,
    AlignmentRejected,
    CoregPipeline,
    VerticalShift,
    rotation_deg,
    transform_points,
    translation,
)
from pipeline.errors import DtmError, OhrcError
from pipeline.formats.pds4 import read_label
from pipeline.formats.raster import NODATA, Grid, read_dem, resample_onto, write_dem
from pipeline.geometry.geodesy import local_crs, xyz_to_lonlat
from pipeline.geometry.profile import bilinear
from pipeline.geometry.rigid import MovedCamera, kabsch
from pipeline.geometry.stats import difference_stats
from pipeline.parameters import resolve
from pipeline.pipelines.stereo import STAGES, run_pipeline, validate_spec
from pipeline.stage import Stage, StageContext, read_done, run_stages
from pipeline.stages import offset
from pipeline.stages.align import default_pipeline, reference_around, residuals
from pipeline.stages.bundle import initial_points
from pipeline.stages.cameras import adjusted_cameras
from pipeline.stages.tiled_grid import from_map, to_map
from pipeline.stages.tiles import Tile, map_tiles, save_layout
from pipeline.synthetic.archive import build_archive
from pipeline.synthetic.evaluate import dem_points
from pipeline.synthetic.presets import tiny

SEARCH_M = 3000.0


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """A 3 km truth terrain (2 m) and its NAC-like DTM (noise 0.4 m, 4 % voids)."""
    folder = tmp_path_factory.mktemp("align-site")
    terrain = site_terrain(3000.0)
    return terrain, write_reference(terrain, folder / "nac.tif")


def displaced(site, centre, injected, size_m=256.0):
    """A 0.5 m DEM of the site's terrain around ``centre``, moved by ``injected``."""
    case = displaced_dem(site[0], centre, size_m, 0.5, injected)
    return case, case.elevation(site[0].crs)


@pytest.mark.parametrize(
    "centre, shift",
    [
        ((-900.0, -800.0), (1400.0, 1400.0, 100.0)),  # 1980 m
        ((1000.0, 200.0), (-2000.0, 0.0, -100.0)),
        ((1200.0, 1200.0), (0.0, 1500.0, 40.0)),  # claimed place off the NAC
        ((0.0, 0.0), (20.0, -15.0, 100.0)),
    ],
)
def test_injected_offsets_are_recovered(site, centre, shift):
    case, dem = displaced(site, centre, injection(*shift, rotation_deg=0.05))
    reference = reference_around(site[1], dem.grid, SEARCH_M)
    pipeline = default_pipeline(SEARCH_M).fit(reference, dem)
    left = residual(pipeline.matrix, case)
    assert left["horizontal_m"] <= 0.5 and left["vertical_m"] <= 0.15, (left, pipeline.figures)
    assert pipeline.figures["coarse"]["confidence"] > 2.0
    assert pipeline.figures["icp"]["fitness"] > 0.85  # NAC voids and edges


def test_a_tilted_dem_is_placed_with_confidence(site):
    """A DEM tilted by 1 deg (a supplied camera's attitude error) and moved by 1.7 km: the
    coarse search compares its candidates with the tilt removed, so the true placement
    wins by far and lands within a coarse cell of the injected shift."""
    centre = np.array([-300.0, 500.0, 0.0])
    tilt = np.eye(4)
    tilt[:3, :3] = Rotation.from_rotvec(np.radians(1.0) * np.array([1.0, 0.4, 0.0])).as_matrix()
    moved = translation(1200.0, -1200.0, 30.0) @ translation(*centre) @ tilt
    case, dem = displaced(site, tuple(centre[:2]), moved @ translation(*-centre))
    coarse = CoarseShift(SEARCH_M)
    coarse.fit(reference_around(site[1], dem.grid, SEARCH_M), dem)
    assert coarse.figures["confidence"] > 2.0, coarse.figures
    shift = np.array([coarse.figures["shift_x_m"], coarse.figures["shift_y_m"]])
    assert np.hypot(*(shift + np.array([1200.0, -1200.0]))) < 2 * coarse.figures["posting_m"]


def test_steps_compose_by_addition(site):
    case, dem = displaced(site, (300.0, -400.0), injection(35.0, -12.0, 8.0, 0.0), 128.0)
    reference = reference_around(site[1], dem.grid, 200.0)
    pipeline = (CoarseShift(200.0) + VerticalShift()) + ICP()
    assert isinstance(pipeline, CoregPipeline) and [s.name for s in pipeline.steps] == [
        "coarse",
        "vertical",
        "icp",
    ]
    pipeline.fit(reference, dem)
    coarse = CoarseShift(200.0).fit(reference, dem)
    moved = coarse.apply(dem)
    vertical = VerticalShift().fit(reference, moved)
    icp = ICP().fit(reference, vertical.apply(moved))
    by_hand = icp.matrix @ vertical.matrix @ coarse.matrix
    np.testing.assert_allclose(pipeline.matrix, by_hand, atol=1e-9)
    assert set(pipeline.figures) == {"coarse", "vertical", "icp"}
    assert pipeline.figures["vertical"]["shift_m"] == vertical.figures["shift_m"]
    # a translation moves the grid exactly; apply_points is the reported matrix
    dx, dy, dz = (vertical.matrix @ coarse.matrix)[:3, 3]
    shifted = (CoarseShift(200.0) + VerticalShift()).fit(reference, dem).apply(dem)
    assert shifted.grid.transform.c == pytest.approx(dem.grid.transform.c + dx)
    assert shifted.grid.transform.f == pytest.approx(dem.grid.transform.f + dy)
    np.testing.assert_allclose(shifted.heights, dem.heights + dz)
    points = dem.points()[:100]
    np.testing.assert_allclose(
        pipeline.apply_points(points), points @ pipeline.matrix[:3, :3].T + pipeline.matrix[:3, 3]
    )
    assert residual(pipeline.matrix, case)["horizontal_m"] < 1.0
    assert pipeline.figures["icp"]["rotation_dropped"] is True  # 64 NAC cells across
    with pytest.raises(OhrcError, match="call fit"):
        VerticalShift().apply(dem)


def test_masked_ncc_equals_the_direct_correlation():
    rng = np.random.default_rng(4)
    reference = rng.standard_normal((40, 50))
    reference[rng.random(reference.shape) < 0.1] = np.nan
    template = reference[12:24, 20:36].copy() * 3.0 + 7.0  # NCC ignores gain and offset
    template[0, :5] = np.nan
    ncc, overlap = masked_ncc(reference, template, 20)
    h, w = template.shape
    for row, col in [(12, 20), (3, 30), (-5, 40), (30, -4)]:
        window = np.full(template.shape, np.nan)
        r0, c0 = max(row, 0), max(col, 0)
        r1, c1 = min(row + h, 40), min(col + w, 50)
        window[r0 - row : r1 - row, c0 - col : c1 - col] = reference[r0:r1, c0:c1]
        both = np.isfinite(window) & np.isfinite(template)
        direct = np.corrcoef(window[both], template[both])[0, 1]
        index = (row + h - 1, col + w - 1)
        assert overlap[index] == both.sum()
        assert ncc[index] == pytest.approx(direct, abs=1e-9)
    assert np.nanargmax(ncc) == np.ravel_multi_index((12 + h - 1, 20 + w - 1), ncc.shape)
    assert np.nanmax(ncc) == pytest.approx(1.0)


def test_subcell_peak_of_a_parabola_and_rotation_angle():
    rows, cols = np.mgrid[0:5, 0:5]
    surface = 1.0 - 0.1 * (rows - 2.3) ** 2 - 0.2 * (cols - 1.8) ** 2
    assert subcell_peak(surface, 2, 2) == pytest.approx((0.3, -0.2))
    assert rotation_deg(injection(5.0, 1.0, 2.0, 0.05)) == pytest.approx(0.05)
    assert rotation_deg(translation(1.0, 2.0, 3.0)) == 0.0


def test_icp_that_cannot_converge_is_rejected(site):
    _, dem = displaced(site, (0.0, 0.0), injection(40.0, -30.0, 0.0, 0.0), 128.0)
    reference = reference_around(site[1], dem.grid, 500.0)
    step = ICP()
    with pytest.raises(AlignmentRejected, match="ICP diverged"):
        step.fit(reference, dem)
    assert step.matrix is None and step.figures["centroid_shift_m"] > 0
    with pytest.raises(OhrcError, match="call fit"):
        step.apply_points(np.zeros((1, 3)))


def test_map_points_round_trip_through_body_fixed():
    crs = local_crs(25.0, -13.0)
    points = np.array([[0.0, 0.0, -1500.0], [1200.0, -800.0, 300.0], [-2500.0, 40.0, 0.0]])
    np.testing.assert_allclose(to_map(from_map(points, crs), crs), points, atol=1e-6)


# Bad references fail early with what to fix.


def _grid_at(lon: float, lat: float) -> Grid:
    return Grid(Affine(0.5, 0.0, -64.0, 0.0, -0.5, 64.0), (256, 256), local_crs(lon, lat))


def test_reference_that_does_not_reach_the_dem(site):
    with pytest.raises(
        OhrcError,
        match=r"does not reach within 3000 m of the DEM .*"
        r"align_search_m",
    ):
        reference_around(site[1], _grid_at(25.0, -10.0), SEARCH_M)


def test_reference_of_another_body(site, tmp_path):
    with rasterio.open(site[1]) as src:
        profile, data = src.profile, src.read(1)
    profile.update(crs="+proj=eqc +R=6371000 +units=m +no_defs")
    with rasterio.open(tmp_path / "earth.tif", "w", **profile) as dst:
        dst.write(data, 1)
    with pytest.raises(DtmError, match="another body"):
        reference_around(tmp_path / "earth.tif", _grid_at(25.0, -13.0), SEARCH_M)


def test_mostly_void_reference(site, tmp_path):
    with rasterio.open(site[1]) as src:
        profile, data = src.profile, src.read(1)
    data[np.random.default_rng(0).random(data.shape) < 0.9] = NODATA
    with rasterio.open(tmp_path / "holes.tif", "w", **profile) as dst:
        dst.write(data, 1)
    with pytest.raises(OhrcError, match=r"holds heights in only 1\d% of its cells"):
        reference_around(tmp_path / "holes.tif", _grid_at(25.0, -13.0), SEARCH_M)


# The stages, run by the stage runner from a synthetic point cloud.


def _chain(job_dir: Path, crs: str, case, spec: dict) -> dict:
    """Run a stand-in triangulate stage (the case's points, body-fixed) and then the real
    grid, align and offset stages."""

    def triangulate(context: StageContext) -> dict:
        def points(tile: Tile, folder: Path) -> dict:
            np.savez(
                folder / "points.npz",
                xyz=from_map(case.points, crs),
                error=np.full(len(case.points), 0.05),
                intensity=np.full(len(case.points), 0.5),
            )
            return {"points": len(case.points)}

        tiles = [Tile("r0c0", 0, 0, 1, 1)]  # one tile holding the whole cloud
        save_layout(tiles, context.out)
        map_tiles(context, tiles, points)
        return {}

    stages = [
        Stage("triangulate", "50-triangulate", (), triangulate),
        *[s for s in STAGES if s.name in ("grid", "align", "offset")],
    ]
    return run_stages(stages, {"posting_m": case.posting_m, **spec}, job_dir)


def _true_residual(job_dir: Path, crs: str, case) -> dict[str, float]:
    """The residual of the reported transform (grid DEM frame) against the injection
    (site frame), at the DEM's true corners."""
    grid_crs = Grid.of(job_dir / "60-grid" / "dem.tif").crs
    matrix = np.array(json.loads((job_dir / "70-align" / "transform.json").read_text())["matrix"])
    moved = to_map(from_map(transform_points(case.corners, case.injected), crs), grid_crs)
    aligned = to_map(from_map(transform_points(moved, matrix), grid_crs), crs)
    left = aligned - case.corners
    return {
        "horizontal_m": float(np.hypot(left[:, 0], left[:, 1]).max()),
        "vertical_m": float(np.abs(left[:, 2]).max()),
    }


def test_align_and_offset_stages_recover_the_truth(site, tmp_path):
    terrain, nac = site
    case = displaced_dem(
        terrain, (-600.0, 700.0), 256.0, 0.5, injection(1200.0, -1500.0, 100.0, 0.05)
    )
    results = _chain(tmp_path, terrain.crs, case, {"reference_dtm": str(nac)})
    figures = results["align"]["figures"]
    assert figures["aligned"] is True and figures["coarse_confidence"] > 2.0
    assert figures["horizontal_shift_m"] > 1900 and figures["icp_fitness"] > 0.9
    assert figures["residual_after"]["nmad"] < 0.6 < figures["residual_before"]["nmad"]
    left = _true_residual(tmp_path, terrain.crs, case)
    assert left["horizontal_m"] <= 0.5 and left["vertical_m"] <= 0.15, left
    # the aligned DEM is the point cloud moved by the reported matrix: the grid stage
    # centres its CRS on the median of the moved points
    cloud = np.load(tmp_path / "50-triangulate" / "tiles" / "r0c0" / "points.npz")["xyz"]
    grid_crs = Grid.of(tmp_path / "60-grid" / "dem.tif").crs
    transform = json.loads((tmp_path / "70-align" / "transform.json").read_text())
    assert transform["frame"]["crs"] == grid_crs and transform["aligned"] is True
    moved = from_map(
        transform_points(to_map(cloud, grid_crs), np.array(transform["matrix"])), grid_crs
    )
    lon, lat, _ = xyz_to_lonlat(np.median(moved, axis=0))
    aligned_crs = Grid.of(tmp_path / "70-align" / "dem.tif").crs
    assert _crs_centre(aligned_crs) == pytest.approx((float(lon), float(lat)), abs=2e-9)
    for name in ("dem.tif", "error.tif", "count.tif", "ortho.tif"):
        assert (tmp_path / "75-offset" / name).is_file()
    # the aligned heights lie on the truth
    heights, grid = read_dem(tmp_path / "75-offset" / "dem.tif")
    x, y = grid.centres()
    valid = np.isfinite(heights)
    to_terrain = Transformer.from_crs(grid.crs, terrain.crs, always_xy=True)
    sx, sy = to_terrain.transform(x[valid], y[valid])
    col, row = ~terrain.transform @ (np.asarray(sx), np.asarray(sy))
    truth = bilinear(terrain.heights.astype(float), col - 0.5, row - 0.5)
    assert abs(np.median(heights[valid] - truth)) < 0.15
    # after offset, no bias is left against the NAC
    offset_figures = results["offset"]["figures"]
    assert offset_figures["samples"] > 100_000 and len(offset_figures["transects"]) == 2
    after = residuals(tmp_path / "75-offset" / "dem.tif", nac)
    assert abs(after["median"]) <= 0.05, offset_figures


def _crs_centre(crs: str) -> tuple[float, float]:
    """(lon_0, lat_0) of a stereographic CRS (deg)."""
    parameters = CRS(crs).to_dict()
    return parameters["lon_0"], parameters["lat_0"]


def test_low_confidence_keeps_the_unaligned_dem(site, tmp_path):
    terrain, nac = site
    elsewhere = site_terrain(600.0, seed=11)  # other relief, placed inside the NAC
    case = displaced_dem(elsewhere, (0.0, 0.0), 128.0, 0.5, translation(200.0, 100.0, 0.0))
    results = _chain(tmp_path, terrain.crs, case, {"reference_dtm": str(nac)})
    figures = results["align"]["figures"]
    assert figures["aligned"] is False and "low confidence" in figures["reason"]
    assert figures["steps"]["coarse"]["confidence"] < 1.5
    assert (tmp_path / "70-align" / "dem.tif").read_bytes() == (
        tmp_path / "60-grid" / "dem.tif"
    ).read_bytes()
    transform = json.loads((tmp_path / "70-align" / "transform.json").read_text())
    assert transform["matrix"] == np.eye(4).tolist() and transform["aligned"] is False
    assert "WARNING stage align: keeping the unaligned DEM" in (tmp_path / "log.txt").read_text()


def test_without_a_reference_both_stages_pass_the_dem_through(site, tmp_path):
    terrain, _ = site
    case = displaced_dem(terrain, (0.0, 0.0), 64.0, 0.5, translation(5.0, 0.0, 0.0))
    results = _chain(tmp_path, terrain.crs, case, {})
    assert results["align"]["figures"] == {
        "aligned": False,
        "skipped": "no reference_dtm in the job spec",
    }
    assert "skipped" in results["offset"]["figures"]
    for folder in ("70-align", "75-offset"):
        for name in ("dem.tif", "error.tif", "count.tif", "ortho.tif"):
            assert (tmp_path / folder / name).read_bytes() == (
                tmp_path / "60-grid" / name
            ).read_bytes()


def _offset_run(site, tmp_path, bias, transects=None) -> dict:
    """The offset stage on a DEM placed exactly but ``bias`` m high."""
    terrain, nac = site
    case = displaced_dem(terrain, (200.0, 300.0), 128.0, 0.5, translation(0.0, 0.0, bias))
    source = tmp_path / "align"
    source.mkdir()
    dem = case.elevation(terrain.crs)
    write_dem(dem.heights, dem.grid, source / "dem.tif")
    out = tmp_path / "offset"
    out.mkdir()
    spec = resolve(offset.PARAMETERS, {"reference_dtm": str(nac), "transects": transects})
    figures = offset.run(StageContext(spec, tmp_path, out, {"align": source}))
    return figures, out, dem


def test_offset_removes_the_vertical_bias(site, tmp_path):
    terrain, nac = site
    lon, lat = Transformer.from_crs(terrain.crs, MOON_LONLAT, always_xy=True).transform(
        [150.0, 250.0], [300.0, 310.0]
    )
    line = [[float(a) % 360.0, float(b)] for a, b in zip(lon, lat)]
    transects = {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "properties": {"name": "west-east"},
                "geometry": {"type": "LineString", "coordinates": line},
            }
        ],
    }
    figures, out, dem = _offset_run(site, tmp_path, 0.7, transects)
    assert figures["offset_m"] == pytest.approx(0.7, abs=0.05)
    assert figures["nmad_m"] < 0.6 and figures["samples"] > 40_000
    assert [t["name"] for t in figures["transects"]] == ["west-east"]
    assert figures["transects"][0]["median_m"] == pytest.approx(0.7, abs=0.15)
    after = residuals(out / "dem.tif", nac)
    assert abs(after["median"]) <= 0.05
    heights, _ = read_dem(out / "dem.tif")
    assert abs(difference_stats(heights - resample_onto(nac, dem.grid))["bias"]) <= 0.05


def test_offset_transect_off_the_dem_is_named(site, tmp_path):
    far = {"type": "LineString", "coordinates": [[30.0, -13.0], [30.01, -13.0]]}
    with pytest.raises(OhrcError, match="does not cross the DEM"):
        _offset_run(site, tmp_path, 0.0, far)


def test_offset_chooses_transects_across_the_relief(site, tmp_path):
    figures, _, _ = _offset_run(site, tmp_path, -0.3)
    assert figures["transects_source"] == "automatic" and len(figures["transects"]) == 2
    assert all(t["samples"] > 100 for t in figures["transects"])
    assert figures["transect_offset_m"] == pytest.approx(-0.3, abs=0.15)


def test_spec_validation_of_the_new_keys(tmp_path):
    label = tmp_path / "a.xml"
    label.write_text("<x/>")
    base = {"left": str(label), "right": str(label), "left_window": [0, 0, 8, 8]}
    with pytest.raises(OhrcError, match="align_search_m must be a number"):
        validate_spec({**base, "align_search_m": "far"})
    with pytest.raises(OhrcError, match="transects must be a GeoJSON object"):
        validate_spec({**base, "transects": "north"})


# The real chain on the tiny archive.


@pytest.fixture(scope="module")
def tiny_job(tmp_path_factory):
    archive = tmp_path_factory.mktemp("align-tiny")
    build_archive(tiny(), archive)
    labels = sorted((archive / "archive" / "tiny").glob("*.xml"))
    job = tmp_path_factory.mktemp("align-job")
    spec = {
        "left": str(labels[0]),
        "right": str(labels[1]),
        "left_window": [0, 0, 256, 320],
        "reference_dtm": str(archive / "archive" / "tiny" / "nac_tiny.tif"),
    }
    return archive, job, run_pipeline(spec, job, selection="crop..offset")


def test_tiny_chain_aligns_the_dem_onto_the_truth(tiny_job):
    archive, job, results = tiny_job
    assert list(results)[-3:] == ["grid", "align", "offset"]
    figures = results["align"]["figures"]
    assert figures["aligned"] is True, figures
    truth = archive / "truth" / "tiny"
    spec = json.loads((job / "job.json").read_text())
    ties = np.load(job / "30-bundle" / "tiepoints.npz")
    cameras = [
        LinescanCamera(load_isd(truth / f"{read_label(spec[n]).product_id}_truth_isd.json"))
        for n in ("left", "right")
    ]
    rotation, shift = kabsch(ties["ground"], initial_points(cameras, [ties["left"], ties["right"]]))
    crs = Grid.of(job / "60-grid" / "dem.tif").crs
    points = to_map(dem_points(job / "60-grid" / "dem.tif"), crs)
    true = to_map(from_map(points, crs) @ rotation.T + shift, crs)
    matrix = np.array(json.loads((job / "70-align" / "transform.json").read_text())["matrix"])
    before = np.hypot(*(true - points)[:, :2].T)
    after = true - transform_points(points, matrix)
    assert np.median(before) > 100.0  # the supplied cameras' geolocation error
    assert np.median(np.hypot(after[:, 0], after[:, 1])) < 1.0
    assert abs(np.median(after[:, 2])) < 0.3
    assert results["offset"]["figures"]["samples"] > 1000
    assert abs(residuals(job / "75-offset" / "dem.tif", spec["reference_dtm"])["median"]) < 0.05


def test_the_repass_corrects_the_cameras_and_regrids_wider(tiny_job, tmp_path):
    archive, job, _ = tiny_job
    spec = json.loads((job / "job.json").read_text())
    repassed = tmp_path / "repass"
    shutil.copytree(job, repassed)
    results = run_pipeline({**spec, "align_repass": True}, repassed, selection="align..align")
    figures = results["align"]["figures"]["repass"]
    assert figures["camera_fit_misfit_max_m"] < 0.01  # the map transform is rigid to 1 cm
    assert figures["cloud_difference_max_m"] < 0.02  # new rays meet where the cloud moved
    assert figures["search_radius_m"] == pytest.approx(
        2 * read_done(job / "60-grid")["figures"]["search_radius_m"]
    )
    assert figures["completeness_after"] >= figures["completeness_before"] > 0.5
    moved = json.loads((repassed / "70-align" / "cameras.json").read_text())
    rotation, translation = np.array(moved["rotation"]), np.array(moved["translation_m"])
    adjusted = adjusted_cameras(job / "30-bundle", spec)[0]
    corrected = MovedCamera(adjusted, rotation, translation)
    # the truth ground under the window's centre: where the truth camera sees it
    truth = archive / "truth" / "tiny"
    left_id = read_label(spec["left"]).product_id
    camera = LinescanCamera(load_isd(truth / f"{left_id}_truth_isd.json"))
    line, sample = np.array([160.5]), np.array([128.5])
    truth_dem = DemSurface.from_raster(truth / "truth_dem.tif")
    ground = camera.image_to_ground_dem(line, sample, truth_dem)
    before = np.hypot(*(np.concatenate(adjusted.ground_to_image(ground)) - [line[0], sample[0]]))
    after = np.hypot(*(np.concatenate(corrected.ground_to_image(ground)) - [line[0], sample[0]]))
    assert before > 50 and after < 4  # pixels: the corrected camera geolocates
    # a moved camera sees the moved point where the camera saw the point (round trip)
    point = adjusted.image_to_ground(line, sample)
    back = corrected.ground_to_image(point @ rotation.T + translation)
    assert np.allclose(np.concatenate(back), [line[0], sample[0]], atol=0.01)


def test_a_large_dem_is_read_averaged_onto_a_coarser_grid(tmp_path):
    """read_dem(max_cells): a tilted plane of 1000 x 600 cells averaged onto at most 60 000
    cells (4 x 4 blocks: the smallest whole factor) keeps its bounds and, at each coarse
    cell centre, the plane's height there."""
    from affine import Affine

    from pipeline.formats.raster import write_cog

    rows, cols = np.mgrid[0:600, 0:1000]
    transform = Affine(0.5, 0.0, 100.0, 0.0, -0.5, 900.0)
    x, y = transform @ (cols + 0.5, rows + 0.5)
    plane = (0.02 * x - 0.01 * y + 5).astype(np.float32)
    write_cog(plane, transform, _grid_at(25.0, -13.0).crs, tmp_path / "plane.tif", NODATA)
    heights, grid = read_dem(tmp_path / "plane.tif", max_cells=60_000)
    assert heights.size <= 60_000 and grid.shape == (150, 250)
    full, full_grid = read_dem(tmp_path / "plane.tif")
    assert full.shape == (600, 1000) and full_grid.posting_m == 0.5
    west, north = grid.transform.c, grid.transform.f
    assert (west, north) == (100.0, 900.0)
    assert (grid.transform.a, grid.transform.e) == (2.0, -2.0)
    cx, cy = grid.centres()
    np.testing.assert_allclose(heights, 0.02 * cx - 0.01 * cy + 5, atol=2e-3)
