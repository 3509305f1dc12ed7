"""Stereo pair identification and ranking (pipeline.pairs): closed-form geometry, the
synthetic archive's truth, the 0/360 seam and the poles, the real labels, scoring."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from datetime import timedelta
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import shapely

from pipeline.camera import LinescanCamera, load_isd
from pipeline.constants import MOON_RADIUS_M
from pipeline.errors import OhrcError
from pipeline.formats.pds4 import read_label
from pipeline.geometry.geodesy import lonlat_to_xyz, xyz_to_lonlat
from pipeline.geometry.viewing import emission_angles, pair_geometry
from pipeline.pairs import PairCriteria, View, explain, find_pairs, pairs_of, score_columns
from pipeline.pairs import footprints as fp
from pipeline.pairs.clipping import area_and_centroid, clip, convex_quads
from pipeline.pairs.geometry import pair_table
from pipeline.pairs.label_model import (
    LABEL_POINTING_ERROR_DEG,
    UNKNOWN_POINTING_ERROR_DEG,
    label_poses,
)
from pipeline.pairs.states import camera_states
from pipeline.synthetic.archive import build_archive
from pipeline.synthetic.footprints import polar_track_views
from pipeline.synthetic.presets import tiny

R = MOON_RADIUS_M


def symmetric_pair(b_over_h: float, altitude_m: float = 100e3):
    """Ground point and two spacecraft at altitude h symmetric about its vertical, at the
    B/H asked for; and the analytic convergence angle (deg) there."""
    radius = R + altitude_m
    half = math.asin(0.5 * b_over_h * altitude_m / radius)
    s1 = radius * np.array([math.cos(half), -math.sin(half), 0.0])
    s2 = radius * np.array([math.cos(half), math.sin(half), 0.0])
    theta = 2 * math.degrees(math.atan2(radius * math.sin(half), radius * math.cos(half) - R))
    return np.array([R, 0.0, 0.0]), s1, s2, theta


# --- closed form ------------------------------------------------------------------------


@pytest.mark.parametrize("b_over_h", [0.2, 0.5, 0.9, 1.2])
def test_symmetric_cameras_give_the_analytic_b_over_h_and_convergence(b_over_h):
    ground, s1, s2, theta = symmetric_pair(b_over_h)
    geometry = pair_geometry(ground, s1, s2, gsd_m=0.25)
    assert geometry.b_over_h == pytest.approx(b_over_h, abs=1e-6)
    assert geometry.convergence_deg == pytest.approx(theta, abs=1e-6)
    assert geometry.emission1_deg == pytest.approx(geometry.emission2_deg, abs=1e-9)
    expected = 0.2 * 0.25 / math.tan(math.radians(theta))
    assert geometry.expected_precision_m == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize(
    "b_over_h, altitude_km, study_deg",
    [(0.396, 102.0, 22), (0.414, 124.0, 23), (0.559, 99.5, 31), (0.877, 104.0, 47)],
)
def test_the_approximation_reproduces_the_source_study_table(b_over_h, altitude_km, study_deg):
    geometry = pair_geometry(*symmetric_pair(b_over_h, altitude_km * 1e3)[:3], gsd_m=0.25)
    assert geometry.convergence_approx_deg == pytest.approx(study_deg, abs=1.0)


def test_the_approximation_underestimates_at_high_b_over_h():
    geometry = pair_geometry(*symmetric_pair(1.161, 76.5e3)[:3], gsd_m=0.25)
    assert geometry.convergence_approx_deg < geometry.convergence_deg
    assert geometry.convergence_deg == pytest.approx(61.0, abs=1.0)  # the study measured ~61


# --- the synthetic archive ----------------------------------------------------------------


@pytest.fixture(scope="module")
def archive(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("tiny_pairs")
    return out, build_archive(tiny(), out)


def archive_views(out: Path, manifest: dict, with_camera: bool) -> list[View]:
    views = []
    for image in manifest["images"]:
        label = read_label(out / image["label"])
        camera = LinescanCamera(load_isd(out / image["label"].replace(".xml", ".json")))
        views.append(View.from_label(label, camera if with_camera else None))
    return views


def test_isd_geometry_matches_the_manifest(archive):
    out, manifest = archive
    figures = find_pairs(archive_views(out, manifest, with_camera=True)).records()
    assert [(f.left_id, f.right_id) for f in figures] == [
        (p["left"], p["right"]) for p in manifest["pairs"]
    ]
    for f, truth in zip(figures, manifest["pairs"]):
        assert f.geometry_source == "isd" and f.b_over_h_error is None
        assert f.b_over_h == pytest.approx(truth["b_over_h"], abs=0.01)
        assert f.convergence_deg == pytest.approx(truth["convergence_deg"], abs=0.5)
        assert f.overlap_fraction == pytest.approx(truth["overlap"], abs=0.01)
        assert f.time_gap_hours == pytest.approx(2.0 * f.orbit_gap, rel=0.05)


def test_label_only_estimate_error_on_the_synthetic_archive(archive):
    out, manifest = archive
    figures = find_pairs(archive_views(out, manifest, with_camera=False)).records()
    errors = [
        (f.b_over_h - t["b_over_h"], f.convergence_deg - t["convergence_deg"])
        for f, t in zip(figures, manifest["pairs"])
    ]
    worst_bh, worst_theta = np.abs(errors).max(axis=0)
    print(f"\nlabel-only vs truth: |dB/H| <= {worst_bh:.4f}, |dtheta| <= {worst_theta:.3f} deg")
    assert worst_bh < 0.005 and worst_theta < 0.2
    for f in figures:
        assert f.geometry_source == "label"
        assert f.b_over_h_error == pytest.approx(
            math.radians(math.hypot(LABEL_POINTING_ERROR_DEG, LABEL_POINTING_ERROR_DEG))
        )
        assert f.b_over_h_error > worst_bh and f.convergence_error_deg > worst_theta


def test_a_point_outside_a_short_image_is_seen_along_the_orbit(archive):
    out, manifest = archive
    camera = LinescanCamera(load_isd(out / manifest["images"][0]["label"].replace(".xml", ".json")))
    ground = camera.image_to_ground(np.array([0.5 * camera.lines]), np.array([128.0]))
    _, velocity = camera.position_velocity(0.0)
    far = ground + 3000.0 * velocity / np.linalg.norm(velocity)  # 3 km along the track
    states = camera_states(camera, np.vstack([ground, far]))
    moved = states.position[1] - states.position[0]
    altitude = np.linalg.norm(states.position[0]) - R
    assert np.linalg.norm(moved) == pytest.approx(3000.0 * (R + altitude) / R, rel=0.01)
    assert moved @ velocity[0] > 0.999 * np.linalg.norm(moved) * np.linalg.norm(velocity)


# --- footprints: seam, poles, neighbours -------------------------------------------------


def strip(lon: float, lat: float, offset_m=(0.0, 0.0), size_m=(3000.0, 25000.0)) -> np.ndarray:
    """Corners (4, 2) lon, lat of a rectangle size (across, along) centred ``offset`` (east,
    north metres) from (lon, lat), in the local frame there."""
    basis = fp.local_basis(lonlat_to_xyz(lon, lat)[None])[0]
    centre = np.array([*offset_m, 0.0])
    half = 0.5 * np.array(size_m)
    local = [
        centre + [sx * half[0], sy * half[1], 0.0]
        for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))
    ]
    points = basis[2] + np.array(local) @ basis / R  # tangent plane, then onto the sphere
    lon_, lat_, _ = xyz_to_lonlat(points)
    return np.column_stack([lon_, lat_])


@pytest.mark.parametrize(
    "lon, lat",
    [(180.0, 0.0), (0.0, 0.0), (359.999, 30.0), (0.0, -90.0), (137.0, 89.95), (12.0, -60.0)],
)
def test_overlap_is_the_same_on_the_seam_and_at_the_poles(lon, lat):
    a = fp.corner_vectors(strip(lon, lat)[None])
    b = fp.corner_vectors(strip(lon, lat, offset_m=(1000.0, 8000.0))[None])
    common = fp.common_footprints(a, b)
    # 2000 m x 17000 m in common, of a 3000 m x 25000 m strip (sphere curvature: 1e-5)
    assert common.area_m2[0] == pytest.approx(2000.0 * 17000.0, rel=1e-4)
    assert common.overlap_fraction[0] == pytest.approx(34.0 / 75.0, rel=1e-4)
    centroid_lon, centroid_lat, height = xyz_to_lonlat(common.centroid[0])
    lon_min, lon_max, lat_min, lat_max = common.boxes[0]
    if abs(lat) < 89:
        assert (lon_min > lon_max) == (lon in (0.0, 359.999))  # the seam rule
        assert lat_min < centroid_lat < lat_max
    else:  # the pole is inside both footprints: the box covers every longitude
        assert (lon_min, lon_max) == (0.0, 360.0)
        assert (lat_min if lat < 0 else lat_max) == math.copysign(90.0, lat)
    assert height == pytest.approx(0.0, abs=1e-6)


def test_disjoint_footprints_have_no_common_footprint():
    a = fp.corner_vectors(strip(0.0, -89.0)[None])
    b = fp.corner_vectors(strip(0.0, -89.0, offset_m=(3100.0, 0.0))[None])
    assert fp.common_footprints(a, b).index.size == 0


def test_clipping_agrees_with_shapely():
    rng = np.random.default_rng(3)
    a = convex_quads(rng.normal(0, 1, (300, 4, 2)) + rng.normal(0, 1, (300, 1, 2)))
    b = convex_quads(rng.normal(0, 1, (300, 4, 2)))
    vertices, count = clip(a, b)
    area, centroid = area_and_centroid(vertices)
    for k in range(300):
        truth = shapely.Polygon(a[k]).convex_hull.intersection(shapely.Polygon(b[k]).convex_hull)
        assert area[k] == pytest.approx(truth.area, abs=1e-9)
        if truth.area > 1e-9:
            assert centroid[k] == pytest.approx([truth.centroid.x, truth.centroid.y], abs=1e-7)


def test_neighbour_search_finds_every_overlap_without_comparing_all_pairs(monkeypatch):
    views = polar_track_views(400, seed=4, polar_fraction=0.9, polar_spread_deg=2.0)
    compared = []
    real = fp.common_footprints

    def counting(a, b):
        compared.append(len(a))
        return real(a, b)

    monkeypatch.setattr("pipeline.pairs.geometry.common_footprints", counting)
    found = find_pairs(views)
    i, j = np.triu_indices(len(views), k=1)
    everything = pair_table(views, i, j)

    def key(t):
        return set(zip(t.columns["left_id"].tolist(), t.columns["right_id"].tolist()))

    assert len(found) > 100 and key(found) == key(everything)
    assert compared[0] < 0.1 * len(i)


def test_incremental_pairs_equal_the_batch():
    views = polar_track_views(150, seed=5, polar_fraction=1.0, polar_spread_deg=1.5)
    batch = {(f.left_id, f.right_id): f for f in find_pairs(views).records()}
    incremental = {}
    for k, view in enumerate(views):
        incremental |= {(f.left_id, f.right_id): f for f in pairs_of(view, views[:k]).records()}
    assert incremental.keys() == batch.keys()
    for key, figures in batch.items():
        assert incremental[key].b_over_h == pytest.approx(figures.b_over_h, rel=1e-9)


# --- real labels -----------------------------------------------------------------------------


def real_views(fixtures_dir: Path) -> list[View]:
    return [View.from_label(read_label(path)) for path in sorted(fixtures_dir.glob("*.xml"))]


def test_real_labels_get_label_only_geometry(fixtures_dir):
    views = real_views(fixtures_dir)
    poses = label_poses(views)
    for view, position, centre in zip(views, poses.position, poses.centre):
        assert np.linalg.norm(position) - R == pytest.approx(view.altitude_m, abs=1.0)
        off_nadir = math.acos(
            math.cos(math.radians(view.roll_deg)) * math.cos(math.radians(view.pitch_deg))
        )
        emission = math.degrees(math.asin((R + view.altitude_m) / R * math.sin(off_nadir)))
        assert emission_angles(centre[None], position[None])[0] == pytest.approx(emission, abs=0.01)
    # The two real strips (ascending and descending, 16 days apart) cross near 85.3 S
    (real,) = find_pairs(views).records()
    assert real.geometry_source == "label"
    assert real.overlap_fraction == pytest.approx(0.23, abs=0.01)
    verdict = explain(real)
    assert not verdict.candidate
    assert verdict.rejections[0] == "overlap 23 % below the minimum 30 %"
    assert verdict.rejections[1].startswith("sun azimuth differs by 168 deg")


def test_a_non_overlapping_or_identical_product_is_never_paired(fixtures_dir):
    view = real_views(fixtures_dir)[0]
    far = replace(
        view, product_id="far", corners=tuple((lon + 10.0, lat) for lon, lat in view.corners)
    )
    assert len(pairs_of(far, [view])) == 0
    assert len(pairs_of(view, [view])) == 0


def test_a_label_only_pair_of_the_real_geometry(fixtures_dir):
    view = real_views(fixtures_dir)[1]
    later = replace(
        view,
        product_id="copy",
        start_utc=view.start_utc + timedelta(hours=2),
        stop_utc=view.stop_utc + timedelta(hours=2),
        roll_deg=view.roll_deg + 20,
        orbit_number=view.orbit_number + 1,
    )
    (figures,) = pairs_of(later, [view]).records()
    assert figures.geometry_source == "label" and figures.overlap_fraction == pytest.approx(1.0)
    assert 0.2 < figures.b_over_h < 1.0 and math.isfinite(figures.convergence_deg)
    assert figures.sun_azimuth_diff_deg == pytest.approx(0.0, abs=1e-6)
    assert figures.orbit_gap == 1 and figures.time_gap_hours == pytest.approx(2.0)


def test_labels_without_pointing_assume_nadir_with_a_large_error(fixtures_dir):
    view = replace(real_views(fixtures_dir)[0], roll_deg=None, pitch_deg=None)
    assert not view.pointing_known
    assert label_poses([view]).error_deg[0] == UNKNOWN_POINTING_ERROR_DEG


# --- scoring -------------------------------------------------------------------------------


def figures(**overrides) -> SimpleNamespace:
    base = dict(
        geometry_source="isd",
        overlap_fraction=0.9,
        b_over_h=0.88,
        b_over_h_error=None,
        convergence_error_deg=None,
        expected_precision_m=0.05,
        incidence_diff_deg=2.0,
        sun_azimuth_diff_deg=3.0,
        sun_elevation_min_deg=20.0,
        time_gap_hours=2.0,
        orbit_gap=1,
        gsd1_m=0.25,
        gsd2_m=0.26,
        gsd_ratio=1.04,
    )
    return SimpleNamespace(**(base | overrides))


def test_explanation_terms_reasons_and_flags():
    verdict = explain(figures())
    reasons = {term.name: term.reason for term in verdict.terms}
    assert reasons["b_over_h"] == "B/H 0.88 inside the recommended 0.3-0.9"
    assert verdict.candidate and verdict.recommended and verdict.flags == []
    assert verdict.score == pytest.approx(sum(t.contribution for t in verdict.terms))
    assert sum(t.weight for t in verdict.terms) == pytest.approx(1.0)
    assert all(t.contribution == pytest.approx(t.weight * t.value) for t in verdict.terms)

    bad = explain(
        figures(
            sun_azimuth_diff_deg=41.0,
            b_over_h=1.05,
            sun_elevation_min_deg=3.0,
            gsd_ratio=1.8,
            geometry_source="label",
            b_over_h_error=0.04,
            convergence_error_deg=2.1,
        )
    )
    reasons = {term.name: term.reason for term in bad.terms}
    assert reasons["sun_azimuth"] == "sun azimuth differs by 41 deg: shadows will not match"
    assert not bad.candidate and bad.rejections == ["sun azimuth differs by 41 deg (at most 30)"]
    assert bad.flags == [
        "B/H 1.05 above 0.9: high void fraction expected",
        "sun elevation 3.0 deg: long shadows",
        "GSD ratio 1.80: large scale difference between the images",
        "label-only geometry: B/H within about +/-0.04, convergence +/-2.1 deg",
    ]


def test_unknown_sun_angles_score_half_and_never_reject():
    verdict = explain(
        figures(incidence_diff_deg=None, sun_azimuth_diff_deg=None, sun_elevation_min_deg=None)
    )
    terms = {term.name: term for term in verdict.terms}
    assert terms["sun_azimuth"].value == 0.5 and "unknown" in terms["sun_azimuth"].reason
    assert verdict.candidate


def test_column_scores_equal_the_explanations():
    rows = [
        figures(b_over_h=x, overlap_fraction=o, sun_azimuth_diff_deg=a, time_gap_hours=h)
        for x, o, a, h in [
            (0.1, 0.9, 1, 2),
            (0.25, 0.2, 5, 100),
            (0.6, 0.5, 35, 9000),
            (1.0, 1.0, np.nan, 30),
            (1.3, 0.4, 10, 2),
        ]
    ]
    columns = {name: np.array([getattr(r, name) for r in rows]) for name in vars(rows[0])}
    criteria = PairCriteria(min_overlap=0.3)
    scored = score_columns(columns, criteria)
    for k, row in enumerate(rows):
        verdict = explain(row, criteria)
        assert scored["score"][k] == pytest.approx(verdict.score)
        assert scored["candidate"][k] == verdict.candidate
        assert scored["recommended"][k] == verdict.recommended


def test_criteria_errors_name_the_field():
    with pytest.raises(OhrcError, match="b_over_h_min must be a finite number >= 0"):
        PairCriteria(b_over_h_min=-1.0)
    with pytest.raises(OhrcError, match="unknown field.*bogus"):
        PairCriteria.from_dict({"bogus": 1.0})
    with pytest.raises(OhrcError, match="recommended_b_over_h_max <= b_over_h_max"):
        PairCriteria(b_over_h_max=0.5)
    stored = json.loads(json.dumps(PairCriteria().as_dict()))
    assert PairCriteria.from_dict(stored) == PairCriteria()
