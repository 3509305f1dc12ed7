"""The linescan camera against the real Chandrayaan-2 OHRC ISD and closed-form cases.

The physical checks are those of tests/fixtures/ohrc/README.md, compared with the ISIS
label of the same image. The fixture ISD describes a 100 x 100 crop whose tables span the
whole strip, so the full-size geometry (12000 samples, 101051 lines) is evaluated.
"""

from __future__ import annotations

import dataclasses
import json
from datetime import timedelta
from pathlib import Path

import numpy as np
import pytest
from affine import Affine
from scipy.ndimage import gaussian_filter
from scipy.spatial.transform import Rotation

from pipeline.camera import Adjustment, LinescanCamera, check_isd_matches_label, load_isd
from pipeline.camera import quaternion as quat
from pipeline.camera.interp import lagrange
from pipeline.camera.isd import parse_isd
from pipeline.camera.isd_build import isd_from_kernels
from pipeline.camera.spice_kernels import KernelSet
from pipeline.camera.surface import DemSurface
from pipeline.constants import MOON_RADIUS_M
from pipeline.errors import CameraError, GeometryError
from pipeline.formats.pds4 import read_label
from pipeline.geometry.geodesy import azimuth_elevation, xyz_to_lonlat
from tests.conftest import FIXTURES, ISD_FIXTURE

ISD_PATH = ISD_FIXTURE
FULL_LINES, FULL_SAMPLES, BORESIGHT_SAMPLE = 101051, 12000, 6000.0


@pytest.fixture(scope="module", params=["ale", "spice"])
def isd(request):
    """The real ISD as ALE wrote it, and the same camera built here from the fixture's
    SPICE kernels (pipeline.camera.isd_build): every physical check holds for both."""
    if request.param == "ale":
        return load_isd(ISD_PATH)
    label = read_label(FIXTURES / "ch2_ohr_nrp_20251109T1108358871_d_img_d18_isis.lbl")
    return parse_isd(isd_from_kernels(label, KernelSet.open(FIXTURES / "kernels")).isd)


@pytest.fixture(scope="module")
def camera(isd):
    return LinescanCamera(
        dataclasses.replace(isd, image_lines=FULL_LINES, image_samples=FULL_SAMPLES)
    )


@pytest.fixture(scope="module")
def mid_line(camera):
    return float(camera.line_at_time(0.0))


def test_isd_is_read_in_si_units(isd):
    assert (isd.image_lines, isd.image_samples) == (100, 100)
    assert isd.focal_length_mm == 2080.0
    assert isd.radius_m == MOON_RADIUS_M
    assert len(isd.positions.times) == 101 and len(isd.pointing.times) == 101
    # First position record, km in the file: [74.9179..., 521.4862..., -1750.4366...]
    assert isd.positions.positions[0] == pytest.approx([74917.92066, 521486.26999, -1750436.6085])
    assert isd.line_scan_rate[0] == pytest.approx([0.5, -7.790899991989136, 1.621e-4])


def test_line_time_follows_the_scan_rate(camera, isd):
    # Line 0 is the top edge of the first line: the ISD's starting ephemeris time.
    start = isd.starting_ephemeris_time - isd.center_ephemeris_time
    assert camera.time(0.0) == pytest.approx(start, abs=1e-9)
    assert camera.time(1000.5) - camera.time(0.5) == pytest.approx(1000 * 1.621e-4)
    lines = np.array([0.0, 17.25, 48000.0, 101050.5])
    assert camera.line_at_time(camera.time(lines)) == pytest.approx(lines, abs=1e-8)


def test_altitude_at_mid_strip(camera):
    position, _ = camera.position_velocity(0.0)
    altitude_km = (np.linalg.norm(position) - MOON_RADIUS_M) / 1000
    assert altitude_km == pytest.approx(90.44, abs=0.3)


def test_boresight_off_nadir_angle(camera, mid_line):
    position, look = camera.look_vectors(mid_line, BORESIGHT_SAMPLE)
    nadir = -position / np.linalg.norm(position)
    off_nadir = np.degrees(np.arccos(np.sum(look * nadir)))
    # Label: roll 0.94, pitch -21.45, about 21.5 deg off nadir.
    assert off_nadir == pytest.approx(21.5, abs=2.5)


def test_detector_is_perpendicular_to_velocity(camera, mid_line):
    g0, g1 = camera.image_to_ground([mid_line, mid_line], [0.0, FULL_SAMPLES])
    _, velocity = camera.position_velocity(0.0)
    detector = (g1 - g0) / np.linalg.norm(g1 - g0)
    angle = np.degrees(np.arccos(abs(detector @ (velocity[0] / np.linalg.norm(velocity)))))
    assert angle == pytest.approx(90.0, abs=1.0)


def test_sun_elevation_and_azimuth_at_the_boresight(camera, mid_line):
    ground = camera.image_to_ground(mid_line, BORESIGHT_SAMPLE)
    azimuth, elevation = azimuth_elevation(ground, camera.sun_position(0.0))
    assert elevation[0] == pytest.approx(3.66, abs=1.0)
    assert azimuth[0] == pytest.approx(290.7, abs=4.0)


def test_gsd_location_swath_and_strip(camera, mid_line):
    ground = camera.image_to_ground([mid_line, mid_line], [BORESIGHT_SAMPLE, BORESIGHT_SAMPLE + 1])
    assert np.linalg.norm(ground[1] - ground[0]) == pytest.approx(0.23, abs=0.02)
    _, lat, _ = xyz_to_lonlat(ground[0])
    assert lat < -80.0
    ul, ur, lr, ll = camera.footprint()
    assert np.linalg.norm(ur - ul) == pytest.approx(3000, rel=0.15)
    assert np.linalg.norm(ll - ul) == pytest.approx(25000, rel=0.1)


def test_boresight_is_the_sensor_z_axis(camera, mid_line):
    """Sample 6000 (detector centre) on the detector line looks along sensor +Z."""
    t = camera.time(np.array([mid_line]))
    _, look = camera.look_vectors(mid_line, BORESIGHT_SAMPLE)
    boresight = quat.rotate(camera.pose(t)[1], np.array([0.0, 0.0, 1.0]))
    assert look[0] == pytest.approx(boresight[0], abs=1e-12)


def _random_pixels(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.uniform(0, FULL_LINES, n), rng.uniform(0, FULL_SAMPLES, n)


@pytest.mark.parametrize("height", [0.0, -2500.0, 1800.0])
def test_round_trip_on_the_sphere(camera, height):
    lines, samples = _random_pixels(1000, seed=1)
    ground = camera.image_to_ground(lines, samples, height)
    assert np.allclose(np.linalg.norm(ground, axis=1), MOON_RADIUS_M + height, atol=1e-6)
    back_lines, back_samples = camera.ground_to_image(ground)
    assert np.max(np.abs(back_lines - lines)) < 0.01
    assert np.max(np.abs(back_samples - samples)) < 0.01


def _rough_dem(camera, mid_line, posting=1.0, size=6000, relief=150.0) -> DemSurface:
    """A rough synthetic DEM (filtered noise plus ridges) centred under the strip."""
    lon, lat, _ = xyz_to_lonlat(camera.image_to_ground(mid_line, BORESIGHT_SAMPLE))
    crs = (
        f"+proj=stere +lat_0={lat[0]} +lon_0={lon[0]} +k=1 +x_0=0 +y_0=0 "
        f"+R={MOON_RADIUS_M:.0f} +units=m +no_defs"
    )
    rng = np.random.default_rng(7)
    rows, cols = np.mgrid[0:size, 0:size]
    heights = gaussian_filter(rng.normal(size=(size, size)), 6) * relief * 20
    heights += 40 * np.sin(cols / 37.0) * np.cos(rows / 53.0)
    half = size * posting / 2
    return DemSurface(heights, Affine(posting, 0, -half, 0, -posting, half), crs)


def test_ray_meets_the_dem_surface_and_round_trips(camera, mid_line):
    dem = _rough_dem(camera, mid_line)
    rng = np.random.default_rng(3)
    lines = rng.uniform(mid_line - 9000, mid_line + 9000, 1000)
    samples = rng.uniform(0, FULL_SAMPLES, 1000)
    ground = camera.image_to_ground_dem(lines, samples, dem)
    assert np.isnan(ground[:, 0]).sum() == 0
    _, _, height = xyz_to_lonlat(ground)
    assert np.max(np.abs(height - dem.height_at_xyz(ground))) < 0.01
    back_lines, back_samples = camera.ground_to_image(ground)
    assert np.max(np.abs(back_lines - lines)) < 0.01
    assert np.max(np.abs(back_samples - samples)) < 0.01


def test_flat_dem_equals_the_sphere_at_its_height(camera, mid_line):
    flat = _rough_dem(camera, mid_line, posting=10.0, size=600)
    flat = DemSurface(np.full(flat.heights.shape, 321.0), flat.transform, flat.crs)
    lines = np.linspace(mid_line - 500, mid_line + 500, 50)
    samples = np.linspace(0, FULL_SAMPLES, 50)
    on_dem = camera.image_to_ground_dem(lines, samples, flat)
    on_sphere = camera.image_to_ground(lines, samples, 321.0)
    assert np.max(np.linalg.norm(on_dem - on_sphere, axis=1)) < 0.01


def test_rays_outside_the_dem_give_nan(camera, mid_line):
    dem = _rough_dem(camera, mid_line, posting=1.0, size=200)
    ground = camera.image_to_ground_dem([mid_line + 30000], [100.0], dem)
    assert np.isnan(ground).all()


def test_point_behind_the_camera_is_refused(camera):
    position, _ = camera.position_velocity(0.0)
    with pytest.raises(GeometryError, match="not seen"):
        camera.ground_to_image(2.0 * position)  # above the spacecraft


def test_adjustment_moves_the_camera_rigidly(camera, mid_line):
    lines, samples = _random_pixels(200, seed=5)
    ground = camera.image_to_ground(lines, samples)
    offset = np.array([120.0, -80.0, 15.0])
    shifted = camera.with_adjustment(Adjustment(position_m=offset))
    back_lines, back_samples = shifted.ground_to_image(ground + offset)
    assert np.max(np.abs(back_lines - lines)) < 0.01
    assert np.max(np.abs(back_samples - samples)) < 0.01


def test_adjustment_rotation_turns_the_look_vectors(camera, mid_line):
    rotvec = np.array([2e-5, -1e-5, 3e-5])
    turned = camera.with_adjustment(
        Adjustment(rotation_rad=rotvec, rotation_rate_rad_s=[1e-7, 0, 0])
    )
    lines, samples = _random_pixels(50, seed=6)
    _, look = camera.look_vectors(lines, samples)
    _, turned_look = turned.look_vectors(lines, samples)
    t = camera.time(lines)
    expected = Rotation.from_rotvec(rotvec + t[:, None] * [1e-7, 0, 0]).apply(look)
    assert np.max(np.abs(turned_look - expected)) < 1e-14
    ground = turned.image_to_ground(lines, samples)
    back_lines, back_samples = turned.ground_to_image(ground)
    assert np.max(np.abs(back_lines - lines)) < 0.01
    assert np.max(np.abs(back_samples - samples)) < 0.01
    vector = turned.adjustment.to_vector()
    assert np.array_equal(Adjustment.from_vector(vector).to_vector(), vector)


def test_lagrange_is_exact_for_polynomials_up_to_degree_seven():
    times = np.linspace(0, 20, 21)
    coefficients = np.array([0.3, -1.2, 0.5, 0.02, -0.001, 3e-5, -2e-7, 1e-9])
    values = np.polyval(coefficients, times)[:, None]
    t = np.linspace(3.1, 16.9, 57)  # interior: 8-point windows
    assert lagrange(times, values, t)[:, 0] == pytest.approx(np.polyval(coefficients, t), rel=1e-10)
    # Near the ends the order drops but a straight line stays exact, also beyond the table.
    line = (2.0 * times + 1.0)[:, None]
    t_ends = np.array([-1.0, 0.2, 19.7, 21.5])
    assert lagrange(times, line, t_ends)[:, 0] == pytest.approx(2.0 * t_ends + 1.0)


def test_slerp_reproduces_a_constant_rate_rotation():
    axis = np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81])
    rate = 0.01  # rad/s
    times = np.array([0.0, 10.0, 20.0])
    truth = Rotation.from_rotvec(np.outer(times * rate, axis))
    quats = truth.as_quat()[:, [3, 0, 1, 2]]  # [w, x, y, z] as in ISDs
    t = np.array([-2.0, 3.3, 12.5, 23.0])
    expected = Rotation.from_rotvec(np.outer(t * rate, axis))
    got = Rotation.from_quat(quat.Slerp(times, quats)(t)[:, [1, 2, 3, 0]])
    assert np.max((got.inv() * expected).magnitude()) < 1e-12


def test_quaternion_algebra_agrees_with_scipy():
    rng = np.random.default_rng(11)
    a, b = Rotation.random(50, random_state=1), Rotation.random(50, random_state=2)
    qa, qb = a.as_quat()[:, [3, 0, 1, 2]], b.as_quat()[:, [3, 0, 1, 2]]
    v = rng.normal(size=(50, 3))
    assert quat.rotate(qa, v) == pytest.approx(a.apply(v))
    assert quat.rotate(quat.multiply(qa, qb), v) == pytest.approx((a * b).apply(v))
    assert quat.to_matrix(qa) == pytest.approx(a.as_matrix())
    assert quat.rotate(quat.from_rotvec(a.as_rotvec()), v) == pytest.approx(a.apply(v))
    assert quat.to_rotvec(qa) == pytest.approx(a.as_rotvec())
    for rotation in (a[0], Rotation.from_euler("y", 179.9, degrees=True)):
        q = quat.from_matrix(rotation.as_matrix())
        assert quat.to_matrix(q) == pytest.approx(rotation.as_matrix(), abs=1e-12)


def _write_isd(tmp_path: Path, change) -> Path:
    raw = json.loads(ISD_PATH.read_text())
    change(raw)
    path = tmp_path / "camera.json"
    path.write_text(json.dumps(raw).replace("NaN", "NaN"))
    return path


@pytest.mark.parametrize(
    "change, message",
    [
        (
            lambda raw: raw.__setitem__("name_model", "USGS_ASTRO_FRAME_SENSOR_MODEL"),
            "only USGS_ASTRO_LINE",
        ),
        (
            lambda raw: raw["instrument_position"]["positions"][3].__setitem__(1, float("nan")),
            "NaN",
        ),
        (lambda raw: raw.pop("instrument_pointing"), "instrument_pointing"),
        (lambda raw: raw["instrument_pointing"]["ephemeris_times"].reverse(), "increase"),
        (lambda raw: raw.__setitem__("image_lines", -4), "positive whole number"),
        (
            lambda raw: raw["instrument_pointing"].__setitem__("constant_rotation", [1] * 9),
            "rotation matrix",
        ),
    ],
)
def test_bad_isds_are_refused_with_a_reason(tmp_path, change, message):
    with pytest.raises(CameraError, match=message):
        load_isd(_write_isd(tmp_path, change))


def test_unreadable_isd_files(tmp_path):
    with pytest.raises(CameraError, match="not found"):
        load_isd(tmp_path / "missing.json")
    broken = tmp_path / "broken.json"
    broken.write_text('{"name_model": ')
    with pytest.raises(CameraError, match="not a readable JSON"):
        load_isd(broken)


def test_isd_of_another_image_is_detected(isd):
    label = read_label(FIXTURES / "ch2_ohr_ncp_20240316T2008014680_d_img_d18.xml")
    with pytest.raises(CameraError, match="another image"):
        check_isd_matches_label(isd, label)


def test_isd_matches_the_label_of_its_own_image(isd):
    """The ISIS label of the same image gives the start time; the size is the crop's."""
    own = read_label(FIXTURES / "ch2_ohr_nrp_20251109T1108358871_d_img_d18_isis.lbl")
    check_isd_matches_label(isd, own)
    late = dataclasses.replace(own, start_utc=own.start_utc + timedelta(seconds=2))
    with pytest.raises(CameraError, match="another image"):
        check_isd_matches_label(isd, late)
    full = dataclasses.replace(own, lines=FULL_LINES, samples=FULL_SAMPLES)
    with pytest.raises(CameraError, match="100 lines x 100 samples"):
        check_isd_matches_label(isd, full)


def test_dense_look_vectors_agree_with_the_full_model(camera, mid_line):
    """Many points on few lines take the interpolated-pose path; it matches point by point."""
    rng = np.random.default_rng(12)
    lines = rng.uniform(mid_line, mid_line + 300, 20000)
    samples = rng.uniform(0, FULL_SAMPLES, 20000)
    position, look = camera.look_vectors(lines, samples)
    direct_position, rotation = camera.pose(camera.time(lines))
    direct_look = quat.rotate(rotation, camera.sensor_looks(samples))
    assert np.max(np.linalg.norm(position - direct_position, axis=1)) < 1e-6
    assert np.max(np.linalg.norm(look - direct_look, axis=1)) < 1e-9


@pytest.mark.parametrize(
    "distortion, summing", [([0.0, 0.0, 0.0], 1), ([0.0, 2e-5, 3e-9], 1), ([0.0, 0.0, 0.0], 2)]
)
def test_image_partials_agree_with_differences_of_ground_to_image(camera, distortion, summing):
    """The analytic derivatives of (line, sample) by the ground point and by each of the
    adjustment's 12 parameters against central differences of the iterative model, with
    and without radial distortion, at full resolution and with samples summed by 2."""
    isd = dataclasses.replace(
        camera.isd,
        radial_distortion=np.array(distortion),
        detector_sample_summing=summing,
        image_samples=camera.isd.image_samples // summing,
    )
    vector = np.array([30.0, -20, 5, 0.02, -0.01, 0.03, 2e-5, -1e-5, 3e-5, 1e-7, -2e-7, 1e-7])
    adjusted = LinescanCamera(isd, Adjustment.from_vector(vector))
    lines, samples = _random_pixels(40, seed=7)
    samples = samples / summing  # within the image of summed samples
    ground = adjusted.image_to_ground(lines, samples, 300.0)
    line, _ = adjusted.ground_to_image(ground, initial_line=lines)
    by_ground, by_adjustment = adjusted.image_partials(ground, line)

    def image(camera_: LinescanCamera, points: np.ndarray) -> np.ndarray:
        return np.stack(camera_.ground_to_image(points, line), axis=1)  # (N, 2)

    for axis in range(3):
        step = np.eye(3)[axis] * 0.05
        expected = (image(adjusted, ground + step) - image(adjusted, ground - step)) / 0.1
        assert np.allclose(by_ground[:, :, axis], expected, rtol=1e-5, atol=2e-6)
    steps = np.array([0.05] * 3 + [0.005] * 3 + [1e-7] * 3 + [1e-9] * 3)
    for k, h in enumerate(steps):
        ends = [
            image(
                adjusted.with_adjustment(Adjustment.from_vector(vector + h * s * np.eye(12)[k])),
                ground,
            )
            for s in (1.0, -1.0)
        ]
        expected = (ends[0] - ends[1]) / (2 * h)
        assert np.max(np.abs(by_adjustment[:, :, k] - expected)) < 1e-4 * np.max(
            np.abs(expected)
        ), k


def test_the_rotation_vector_jacobian_composes_rotations():
    """The rotation of v + dv equals that of J(v) dv after that of v, to second order in
    dv, for angles from 1e-6 rad (the series) to 2 rad."""
    rng = np.random.default_rng(4)
    for angle in (1e-6, 1e-3, 0.5, 2.0):
        v = rng.normal(size=(20, 3))
        v *= angle / np.linalg.norm(v, axis=1, keepdims=True)
        dv = rng.normal(size=(20, 3)) * 1e-6
        moved = Rotation.from_rotvec(v + dv)
        turn = np.einsum("nij,nj->ni", quat.rotvec_jacobian(v), dv)
        composed = Rotation.from_rotvec(turn) * Rotation.from_rotvec(v)
        assert np.max((moved * composed.inv()).magnitude()) < 1e-11
    assert np.allclose(quat.skew(v) @ dv[..., None], np.cross(v, dv)[..., None])
