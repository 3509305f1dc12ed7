"""The synthetic OHRC archive: real formats read by independent readers, geometry and
photometry checked against closed-form cases, and bad scenarios refused."""

from __future__ import annotations

import dataclasses
import json
import warnings
from pathlib import Path

import numpy as np
import pytest
import rasterio
from affine import Affine
from shapely.geometry import Polygon

from pipeline.camera import LinescanCamera, check_isd_matches_label, load_isd
from pipeline.camera.surface import DemSurface
from pipeline.errors import OhrcError
from pipeline.formats.image import OhrcImage
from pipeline.formats.pds4 import read_label
from pipeline.geometry.geodesy import LocalFrame, local_crs, lonlat_to_xyz
from pipeline.geometry.viewing import pair_geometry
from pipeline.synthetic.archive import build_archive
from pipeline.synthetic.cameras import ImageGeometry, make_isd
from pipeline.synthetic.imaging import TopValues
from pipeline.synthetic.orbit import aim, polar_orbit_over
from pipeline.synthetic.photometry import cast_shadows, radiance
from pipeline.synthetic.presets import paper, preset, strip, tiny
from pipeline.synthetic.render import RayCaster
from pipeline.synthetic.scenario import ImageSpec, check_coverage, geometry_of, plan_site
from pipeline.synthetic.terrain import Terrain, TerrainSpec, crater_rim


@pytest.fixture(scope="module")
def archive(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("tiny")
    return out, build_archive(tiny(), out)


def _labels(out: Path) -> list[Path]:
    return sorted((out / "archive").rglob("*.xml"))


def test_layout_and_manifest(archive):
    out, manifest = archive
    assert json.loads((out / "manifest.json").read_text()) == manifest
    assert len(manifest["images"]) == 3 and len(_labels(out)) == 3
    site = manifest["sites"][0]
    assert (out / site["truth_dem"]).is_file() and (out / site["nac_dtm"]).is_file()
    assert all((out / image["truth_isd"]).is_file() for image in manifest["images"])


def test_pds4_tools_reads_every_label_and_array(archive):
    pds4_tools = pytest.importorskip("pds4_tools")
    out, _ = archive
    for label_path in _labels(out):
        label = read_label(label_path)
        structures = pds4_tools.read(str(label_path), lazy_load=True, quiet=True)
        data = structures[0].data
        assert data.shape == (label.lines, label.samples) and data.dtype == np.uint8
        with OhrcImage.open(label) as image:
            assert np.array_equal(
                np.asarray(data), image.read_window(0, 0, label.samples, label.lines)
            )


def test_gdal_pds4_driver_reads_the_same_pixels(archive):
    out, _ = archive
    for label_path in _labels(out):
        label = read_label(label_path)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
            with rasterio.open(label_path) as dataset:
                pixels = dataset.read(1)
        with OhrcImage.open(label, verify_md5=True) as image:
            assert np.array_equal(pixels, image.read_window(0, 0, label.samples, label.lines))


def test_own_reader_and_camera_accept_everything(archive):
    out, manifest = archive
    for record in manifest["images"]:
        label = read_label(out / record["label"])
        check_isd_matches_label(load_isd(label.label_path.with_suffix(".json")), label)
        check_isd_matches_label(load_isd(out / record["truth_isd"]), label)
        assert label.missing == ()
        assert label.line_time_s == pytest.approx(record["line_time_s"], rel=1e-6)


def test_label_corners_match_the_truth_footprint_to_a_pixel(archive):
    out, manifest = archive
    with rasterio.open(out / manifest["sites"][0]["truth_dem"]) as src:
        dem = DemSurface(src.read(1), src.transform, src.crs)
    for record in manifest["images"]:
        label = read_label(out / record["label"])
        camera = LinescanCamera(load_isd(out / record["truth_isd"]))
        lon = np.array([c.lon for c in label.corners])
        lat = np.array([c.lat for c in label.corners])
        height = dem.height_at_xyz(lonlat_to_xyz(lon, lat))
        lines, samples = camera.ground_to_image(lonlat_to_xyz(lon, lat, height))
        expected_lines = [0, 0, label.lines, label.lines]
        expected_samples = [0, label.samples, label.samples, 0]
        assert np.max(np.abs(lines - expected_lines)) < 1.0
        assert np.max(np.abs(samples - expected_samples)) < 1.0


def test_supplied_cameras_carry_the_configured_errors(archive):
    out, manifest = archive
    for record in manifest["images"]:
        label_path = out / record["label"]
        truth = LinescanCamera(load_isd(out / record["truth_isd"]))
        supplied = LinescanCamera(load_isd(label_path.with_suffix(".json")))
        offset = np.linalg.norm(supplied.pose(0.0)[0] - truth.pose(0.0)[0])
        assert offset == pytest.approx(
            np.linalg.norm(record["camera_errors"]["position_m"]), rel=1e-6
        )
        assert 200.0 < offset < 2500.0  # shared period error plus the independent part


def test_manifest_pair_geometry_matches_the_cameras(archive):
    out, manifest = archive
    site = manifest["sites"][0]
    ground = lonlat_to_xyz(site["lon_deg"], site["lat_deg"])
    cameras = {
        r["product_id"]: LinescanCamera(load_isd(out / r["truth_isd"])) for r in manifest["images"]
    }

    def seen_from(camera: LinescanCamera) -> np.ndarray:
        line, _ = camera.ground_to_image(ground)
        return camera.pose(camera.time(line))[0][0]

    for pair in manifest["pairs"]:
        left, right = cameras[pair["left"]], cameras[pair["right"]]
        geometry = pair_geometry(ground, seen_from(left), seen_from(right), 0.25)
        assert geometry.b_over_h == pytest.approx(pair["b_over_h"], abs=0.01)
        assert geometry.convergence_deg == pytest.approx(pair["convergence_deg"], abs=0.01)
        if pair["target_b_over_h"] is not None:
            assert geometry.b_over_h == pytest.approx(pair["target_b_over_h"], abs=0.01)


def _flat_terrain(albedo: np.ndarray, posting: float, lon: float, lat: float) -> Terrain:
    half = albedo.shape[0] * posting / 2
    return Terrain(
        np.zeros(albedo.shape, np.float32),
        albedo.astype(np.float32),
        Affine(posting, 0, -half, 0, -posting, half),
        local_crs(lon, lat),
        np.zeros((0, 5)),
    )


def _nadir_camera(lon: float, lat: float, lines: int, samples: int) -> LinescanCamera:
    orbit = polar_orbit_over(lon, lat, 100e3, 7.6e8, True)
    t_c, roll = aim(orbit, 7.6e8, lonlat_to_xyz(lon, lat), 0.0)
    return LinescanCamera(make_isd(ImageGeometry(orbit, t_c, lines, samples, 1.2e-4, roll, 0.0)))


def test_planar_albedo_pattern_renders_where_the_camera_projects_it():
    lon, lat, posting, wavelength = 25.0, -13.0, 0.125, 5.0
    n = 800
    centres = (np.arange(n) + 0.5) * posting - n * posting / 2
    x, y = np.meshgrid(centres, -centres)

    def pattern(x, y):
        return 0.1 + 0.04 * np.sin(2 * np.pi * x / wavelength) * np.cos(2 * np.pi * y / wavelength)

    terrain = _flat_terrain(pattern(x, y), posting, lon, lat)
    camera = _nadir_camera(lon, lat, 160, 160)
    frame = LocalFrame.at(lon, lat)
    xs, ys = RayCaster(terrain, frame).trace(camera, np.arange(160), np.arange(160))
    lines, samples = np.meshgrid(np.arange(160) + 0.5, np.arange(160) + 0.5, indexing="ij")
    gx, gy, _ = frame.to_local(camera.image_to_ground(lines.ravel(), samples.ravel()))
    assert np.max(np.hypot(xs.ravel() - gx, ys.ravel() - gy)) < 0.005  # metres
    # The rendered image against the analytic pattern at the projected points:
    t = terrain.transform
    from pipeline.camera.surface import bilinear

    rendered = bilinear(
        terrain.albedo.astype(float), (t.f - ys) / t.a - 0.5, (xs - t.c) / t.a - 0.5
    )
    analytic = pattern(gx, gy).reshape(160, 160)
    d_line, d_sample = np.gradient(analytic)
    shift, *_ = np.linalg.lstsq(
        np.column_stack([d_line.ravel(), d_sample.ravel()]),
        (rendered - analytic).ravel(),
        rcond=None,
    )
    assert np.max(np.abs(shift)) < 0.05  # pixels


def test_crater_shadow_length_matches_the_geometry():
    """Sun from the east at 15 deg: the east rim's shadow on the floor of a fresh crater
    ends where the sun ray from the rim crest meets the bowl, x = R^2 tan(e) / depth - R."""
    posting, n, diameter = 0.125, 480, 20.0
    radius, depth = diameter / 2, 0.2 * diameter
    centres = (np.arange(n) + 0.5) * posting - n * posting / 2
    x, y = np.meshgrid(centres, -centres)
    r = np.hypot(x, y) / radius
    rim = crater_rim(diameter, 1.0)
    heights = np.where(
        r <= 1, rim - depth * (1 - r**2), np.where(r < 2, rim * (r**-3.0 - 0.125) / 0.875, 0.0)
    )
    elevation = np.radians(15.0)
    sun = np.array([np.cos(elevation), 0.0, np.sin(elevation)])  # from the east
    shadow = cast_shadows(heights, posting, sun)
    row = n // 2
    shaded_x = centres[shadow[row] & (np.abs(centres) < radius)]
    expected_end = radius**2 * np.tan(elevation) / depth - radius
    assert shaded_x.max() == pytest.approx(radius, abs=2 * posting)
    assert shaded_x.min() == pytest.approx(expected_end, abs=2 * posting)  # 1 px at 0.25 m GSD
    # And the rendered image shows it: dark pixels across the crater, as long as that.
    terrain = Terrain(
        heights.astype(np.float32),
        np.full(heights.shape, 0.12, np.float32),
        Affine(posting, 0, -n * posting / 2, 0, -posting, n * posting / 2),
        local_crs(25.0, 0.0),
        np.zeros((0, 5)),
    )
    scene = radiance(terrain.heights, terrain.albedo, posting, sun, np.array([0.0, 0.0, 1.0]))
    floor = scene[row, np.abs(centres) < radius]
    dark = floor < 0.2 * np.median(scene)
    assert dark.sum() * posting == pytest.approx(radius - expected_end, abs=2 * posting)


def test_local_frame_is_the_local_stereographic_projection():
    from pyproj import CRS, Transformer

    from pipeline.camera.surface import MOON_LONLAT

    frame = LocalFrame.at(342.0, -69.0)
    rng = np.random.default_rng(4)
    lon, lat = 342.0 + rng.uniform(-0.5, 0.5, 50), -69.0 + rng.uniform(-0.2, 0.2, 50)
    x, y, h = frame.to_local(lonlat_to_xyz(lon, lat, 12.5))
    px, py = Transformer.from_crs(
        MOON_LONLAT, CRS.from_user_input(local_crs(342.0, -69.0)), always_xy=True
    ).transform(lon, lat)
    assert np.max(np.abs(x - px)) < 1e-6 and np.max(np.abs(y - py)) < 1e-6
    assert h == pytest.approx(12.5)


def test_paper_preset_reproduces_the_study_geometry():
    expected = {
        "region1": (0.396, 102.0),
        "region2": (0.414, 124.0),
        "region3": (0.559, 99.5),
        "region4": (0.877, 104.0),
        "region5": (1.161, 76.5),
    }
    scenario = paper()
    for site in scenario.sites:
        first, second = plan_site(site, scenario.epoch_et)
        ground = lonlat_to_xyz(site.lon_deg, site.lat_deg)
        b_over_h, altitude_km = expected[site.name]
        assert geometry_of([first.geometry, second.geometry], ground).b_over_h == pytest.approx(
            b_over_h, abs=0.02
        )
        camera = LinescanCamera(make_isd(first.geometry))
        line, sample = first.geometry.lines / 2, first.geometry.samples / 2
        g = camera.image_to_ground([line, line], [sample, sample + 1])
        nominal_gsd = altitude_km * 1e3 * 5.2e-6 / 2.08
        assert np.linalg.norm(g[1] - g[0]) == pytest.approx(nominal_gsd, abs=0.02)
    assert [s.nac is None for s in scenario.sites] == [False, False, True, False, False]


@pytest.mark.parametrize("lines", [8000, 16000])
def test_strip_preset_geometry_without_rendering(lines):
    """The scale benchmarks' input, planned only: two full-width images of ``lines`` lines,
    B/H 0.6 seen from the cameras' positions, footprints overlapping over most of their
    length, a terrain covering both and a NAC DTM."""
    scenario = preset("strip") if lines == 8000 else strip(lines=lines)
    (site,) = scenario.sites
    planned = plan_site(site, scenario.epoch_et)
    check_coverage(planned)
    assert [(p.geometry.samples, p.geometry.lines) for p in planned] == [(12000, lines)] * 2
    assert site.nac is not None and site.terrain.posting_m == 0.5
    cameras = [LinescanCamera(make_isd(p.geometry)) for p in planned]
    ground = lonlat_to_xyz(site.lon_deg, site.lat_deg)
    positions = []
    for camera in cameras:  # where each camera is when it sees the site centre
        line, _ = camera.ground_to_image(ground)
        positions.append(camera.pose(camera.time(line))[0][0])
    assert pair_geometry(ground, *positions, 0.25).b_over_h == pytest.approx(0.6, abs=0.01)
    centre = [lines / 2, lines / 2], [6000.0, 6001.0]
    nadir = cameras[0].image_to_ground(*centre)
    assert np.linalg.norm(nadir[1] - nadir[0]) == pytest.approx(0.25, abs=0.005)
    frame = LocalFrame.at(site.lon_deg, site.lat_deg)
    footprints = [Polygon(zip(*frame.to_local(c.footprint())[:2])) for c in cameras]
    common = footprints[0].intersection(footprints[1])
    assert common.area / footprints[0].area > 0.9
    _, south, _, north = common.bounds
    _, first_south, _, first_north = footprints[0].bounds
    assert (north - south) / (first_north - first_south) > 0.9  # along the track


def test_banded_rendering_equals_bit_for_bit(archive, tmp_path):
    """Bands of 50 lines (seven, each blurred with its halo) give the same images as the
    default bands of 256 (two for the tiny preset's 320 lines)."""
    out, manifest = archive
    build_archive(tiny(), tmp_path, band_lines=50)
    for record in manifest["images"]:
        image = Path(record["label"]).with_suffix(".img")
        assert (tmp_path / image).read_bytes() == (out / image).read_bytes()


def test_banded_exposure_percentile_is_numpys():
    rng = np.random.default_rng(3)
    for rows in (1, 7, 300):
        values = rng.gamma(2.0, size=(rows, 53)).round(2)  # many ties
        top = TopValues(99.9)
        for band in np.array_split(values, 5):
            top.add(band, values.size)
        assert top.percentile(values.size) == np.percentile(values, 99.9)


def _tiny_with(**period_changes):
    scenario = tiny()
    site = scenario.sites[0]
    period = dataclasses.replace(site.periods[0], **period_changes)
    return dataclasses.replace(scenario, sites=(dataclasses.replace(site, periods=(period,)),))


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"altitude_m": -5e3}, "altitude must be positive"),
        ({"sun_elevation_deg": -2.0}, "sun above the horizon"),
        ({"sun_elevation_deg": 80.0}, "never reaches"),  # 13 S: the noon sun stays lower
        ({"images": (ImageSpec(0), ImageSpec(1, pitch_deg=85.0))}, "never seen at pitch"),
        ({"images": (ImageSpec(0), ImageSpec(1, aim_offset_m=(0.0, 3000.0)))}, "does not cover"),
    ],
)
def test_impossible_scenarios_fail_fast_with_a_reason(tmp_path, changes, message):
    with pytest.raises(OhrcError, match=message):
        build_archive(_tiny_with(pair_b_over_h=None, **changes), tmp_path)


def test_unknown_preset_and_bad_terrain():
    with pytest.raises(OhrcError, match="unknown preset"):
        preset("huge")
    with pytest.raises(OhrcError, match="Hurst"):
        TerrainSpec(100.0, 0.125, hurst=1.5).validate()
