"""The stereo core on the tiny synthetic archive: crop to gridded DEM, accuracy against the
truth, resume, right-window proposal, and bad input that fails early with a reason."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import rasterio

from pipeline.camera import LinescanCamera, load_isd
from pipeline.errors import OhrcError
from pipeline.formats.product import Product, Window
from pipeline.pipelines.stereo import run_pipeline, validate_spec
from pipeline.stage import StageError, read_done
from pipeline.stages.crop import project_window, propose_right_window
from pipeline.synthetic.archive import build_archive
from pipeline.synthetic.evaluate import dem_errors
from pipeline.synthetic.presets import tiny

FULL = [0, 0, 256, 320]


@pytest.fixture(scope="module")
def archive(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("tiny-stereo")
    build_archive(tiny(), out)
    return out


@pytest.fixture(scope="module")
def labels(archive) -> list[Path]:
    return sorted((archive / "archive" / "tiny").glob("*.xml"))


@pytest.fixture(scope="module")
def job(archive, labels, tmp_path_factory) -> tuple[Path, dict]:
    job_dir = tmp_path_factory.mktemp("job")
    spec = {"left": str(labels[0]), "right": str(labels[1]), "left_window": FULL}
    return job_dir, run_pipeline(spec, job_dir)


def test_every_stage_writes_its_outputs_and_done_json(job):
    job_dir, results = job
    assert list(results) == [
        "crop",
        "match",
        "bundle",
        "stereo",
        "triangulate",
        "grid",
        "align",
        "offset",
        "fill",
        "mosaic",
        "validate",
    ]
    for folder in (
        "10-crop",
        "20-match",
        "30-bundle",
        "40-stereo",
        "50-triangulate",
        "60-grid",
        "70-align",
        "75-offset",
        "80-fill",
        "90-mosaic",
        "95-validate",
    ):
        done = read_done(job_dir / folder)
        assert done is not None and done["seconds"] >= 0 and "figures" in done
    for name in ("dem.tif", "error.tif", "count.tif", "ortho.tif"):
        with rasterio.open(job_dir / "60-grid" / name) as src:
            assert src.crs is not None and src.driver == "GTiff"
            assert src.overviews(1) is not None  # COG layout
    assert (job_dir / "job.json").is_file()
    assert "stage validate: done" in (job_dir / "log.txt").read_text()


def test_bundle_adjustment_removes_the_relative_camera_error(job):
    figures = job[1]["bundle"]["figures"]
    assert figures["reprojection_rmse_before_px"] > 3.0
    assert figures["reprojection_rmse_after_px"] < 0.3


def test_dem_accuracy_against_the_truth(job, archive):
    job_dir, results = job
    errors = dem_errors(job_dir, archive / "truth" / "tiny")
    assert errors["nmad_m"] < 0.2  # looser than the 2048 x 2048 benchmark's 0.15 m
    assert errors["rmse_m"] < 0.4
    assert errors["alignment_shift_m"] > 100  # the supplied cameras' geolocation error
    assert results["triangulate"]["figures"]["triangulation_error_median_m"] < 0.10
    assert results["grid"]["figures"]["valid_fraction"] > 0.8


def test_resume_skips_finished_stages(job, labels):
    job_dir, results = job
    spec = {"left": str(labels[0]), "right": str(labels[1]), "left_window": FULL}
    again = run_pipeline(spec, job_dir)
    assert {k: v["finished"] for k, v in again.items()} == {
        k: v["finished"] for k, v in results.items()
    }
    changed = run_pipeline({**spec, "posting_m": 0.5}, job_dir, selection="grid")
    assert changed["grid"]["figures"]["posting_m"] == 0.5
    assert changed["stereo"]["finished"] == results["stereo"]["finished"]


def test_right_window_proposal_finds_the_same_ground(labels, archive):
    left, right = Product.open(labels[0]), Product.open(labels[2])
    window = Window(64, 80, 128, 128)
    proposal = propose_right_window(left, right, window)
    truth = [
        LinescanCamera(
            load_isd(archive / "truth" / "tiny" / f"{p.label.product_id}_truth_isd.json")
        )
        for p in (left, right)
    ]
    lines, samples = project_window(
        Product(left.label, truth[0]), window, Product(right.label, truth[1]), 0.0
    )
    assert abs(proposal.window.x - samples.min()) < 12 and abs(proposal.window.y - lines.min()) < 12
    assert proposal.score is not None and proposal.score > 0.5


@pytest.mark.parametrize(
    "window, message",
    [
        ([200, 0, 100, 100], "outside the image"),
        ([0, 0, 0, 50], "zero size"),
        ([0, 0, 10.5, 10, 3], "four whole numbers"),
    ],
)
def test_bad_windows_fail_in_the_crop_stage(labels, tmp_path, window, message):
    spec = {"left": str(labels[0]), "right": str(labels[1]), "left_window": window}
    with pytest.raises((OhrcError, StageError), match=message):
        run_pipeline(spec, tmp_path)
    assert not (tmp_path / "20-match").exists()


def test_windows_apart_on_the_ground_fail_before_matching(labels, tmp_path):
    spec = {
        "left": str(labels[0]),
        "right": str(labels[0]),
        "left_window": [0, 0, 32, 32],
        "right_window": [224, 288, 32, 32],
        "geolocation_tolerance_m": 0.0,
    }
    with pytest.raises(StageError, match="do not overlap on the ground"):
        run_pipeline(spec, tmp_path)
    assert (tmp_path / "10-crop.failed").is_dir() and not (tmp_path / "10-crop").exists()


def test_unmatched_images_fail_in_the_match_stage_with_the_count(labels, tmp_path):
    folder = tmp_path / "noise"
    folder.mkdir()
    rng = np.random.default_rng(0)
    copies = []
    for label in labels[:2]:
        for suffix in (".xml", ".json"):
            shutil.copy(label.with_suffix(suffix), folder)
        noise = rng.integers(0, 256, 256 * 320, dtype=np.uint8)
        noise.tofile(folder / label.with_suffix(".img").name)
        copies.append(folder / label.name)
    spec = {"left": str(copies[0]), "right": str(copies[1]), "left_window": FULL}
    with pytest.raises(StageError, match=r"stage match failed: only \d+ tie points"):
        run_pipeline(spec, tmp_path / "job")
    assert read_done(tmp_path / "job" / "10-crop") is not None  # earlier output kept
    assert not (tmp_path / "job" / "20-match").exists()
    assert "stage match failed" in (tmp_path / "job" / "log.txt").read_text()


def test_sgbm_matcher_option(job, archive, labels, tmp_path):
    job_dir, _ = job
    spec = {"left": str(labels[0]), "right": str(labels[1]), "left_window": FULL, "matcher": "sgbm"}
    for folder in ("10-crop", "20-match", "30-bundle"):
        shutil.copytree(job_dir / folder, tmp_path / folder)
    results = run_pipeline(spec, tmp_path, selection="crop..grid")
    assert results["stereo"]["figures"]["matcher"] == "sgbm"
    errors = dem_errors(tmp_path, archive / "truth" / "tiny")
    assert errors["nmad_m"] < 0.3 and results["grid"]["figures"]["valid_fraction"] > 0.8


def test_spec_validation_names_the_field(labels):
    base = {"left": str(labels[0]), "right": str(labels[1]), "left_window": FULL}
    with pytest.raises(OhrcError, match="unknown job parameter"):
        validate_spec({**base, "colour": "red"})
    with pytest.raises(OhrcError, match="posting_m must be a number"):
        validate_spec({**base, "posting_m": "fine"})
    with pytest.raises(OhrcError, match="matcher must be one of ncc, mgm, sgbm"):
        validate_spec({**base, "matcher": "census"})
    with pytest.raises(OhrcError, match="right: no file"):
        validate_spec({**base, "right": "/nowhere.xml"})
