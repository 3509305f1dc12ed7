"""The whole chain on the tiny preset through fill, mosaic and validate, with and without a
NAC DTM, and the report of both jobs: its tables, images and flags, as a page and as JSON
(also through ``ohrc report``)."""

from __future__ import annotations

import base64
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from pipeline.formats.raster import read_dem
from pipeline.pipelines.report import accuracy_table, build_report, region
from pipeline.pipelines.stereo import run_pipeline
from pipeline.stages.chips import read_chip
from pipeline.stages.validate import VOID_FRACTION_HIGH
from pipeline.stages.voids import left_chip_pixels
from pipeline.synthetic.archive import build_archive
from pipeline.synthetic.presets import tiny
from server.cli import main

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def jobs(tmp_path_factory) -> dict[str, Path]:
    """Two regions: the tiny pair validated against its NAC, and the same pair without a
    NAC (the stages from align on re-run on the first job's grid)."""
    root = tmp_path_factory.mktemp("report")
    manifest = build_archive(tiny(), root / "synthetic")
    labels = sorted((root / "synthetic" / "archive" / "tiny").glob("*.xml"))
    spec = {
        "left": str(labels[0]),
        "right": str(labels[1]),
        "left_window": [0, 0, 256, 320],
        "bundle_max_points": 150,
        "reference_dtm": str(root / "synthetic" / manifest["sites"][0]["nac_dtm"]),
    }
    run_pipeline(spec, root / "with_nac")
    shutil.copytree(root / "with_nac", root / "without_nac")
    del spec["reference_dtm"]
    run_pipeline(spec, root / "without_nac", selection="align..validate")
    return {"with_nac": root / "with_nac", "without_nac": root / "without_nac", "root": root}


def test_the_chain_writes_fill_mosaic_and_validate_outputs(jobs):
    job = jobs["with_nac"]
    for name in (
        "80-fill/dem.tif",
        "80-fill/source.tif",
        "90-mosaic/dem.tif",
        "90-mosaic/dem_source.tif",
        "95-validate/figures.json",
        "95-validate/difference.tif",
        "95-validate/profiles.csv",
    ):
        assert (job / name).is_file(), name
    mosaic = json.loads((job / "90-mosaic" / "done.json").read_text())["figures"]
    assert mosaic["seams_ok"] is True and mosaic["valid_fraction"] > 0.95
    figures = json.loads((job / "95-validate" / "figures.json").read_text())
    assert 0.1 < figures["native"]["nmad"] < 1.0  # the NAC's 0.4 m noise and 2 m posting
    assert abs(figures["native"]["bias"]) < 0.1  # after the offset stage
    assert figures["horizontal_offset"]["magnitude_m"] < 1.0  # after the align stage
    assert figures["triangulation_error"]["mean_m"] < 0.1
    alone = json.loads((jobs["without_nac"] / "95-validate" / "figures.json").read_text())
    assert alone["reference_dtm"] is None and "native" not in alone
    fill = json.loads((jobs["without_nac"] / "80-fill" / "done.json").read_text())["figures"]
    assert "skipped" in fill and fill["nac_fraction"] == 0


@pytest.fixture(scope="module")
def report(jobs) -> tuple[dict, str]:
    out = jobs["root"] / "report.html"
    figures = build_report([jobs["with_nac"], jobs["without_nac"]], out)
    return figures, out.read_text()


def test_report_tables_hold_geometry_accuracy_and_timing(report):
    figures, page = report
    for caption in ("Pair geometry per region", "Vertical accuracy per region", "Time per stage"):
        assert caption in page
    with_nac, without = figures["regions"]
    assert with_nac["geometry"]["b_over_h"] == pytest.approx(0.5, abs=0.01)
    assert with_nac["geometry"]["geometry_source"] == "isd"
    assert with_nac["native"]["rmse"] > 0 and with_nac["has_nac_validation"]
    assert not without["has_nac_validation"] and without["native"] is None
    assert "no NAC DTM: no NAC validation" in page
    assert set(with_nac["stage_seconds"]) >= {"crop", "grid", "align", "fill", "validate"}
    assert with_nac["total_seconds"] == pytest.approx(sum(with_nac["stage_seconds"].values()))
    assert (
        "std after bias removal (the study&#x27;s RMSE)" in page
        or "std after bias removal (the study's RMSE)" in page
    )


def test_report_leads_with_the_applied_geolocation_shift_and_maps_hazards(report, jobs):
    figures, page = report
    assert page.index("Geolocation: the shift the alignment applied") < page.index(
        "Pair geometry per region"
    )
    with_nac, without = figures["regions"]
    done = json.loads((Path(with_nac["job_dir"]) / "70-align" / "done.json").read_text())
    shift = with_nac["geolocation"]
    assert shift["aligned"] == done["figures"]["aligned"]
    if shift["aligned"]:
        assert shift["horizontal_m"] == pytest.approx(done["figures"]["horizontal_shift_m"])
        assert shift["vertical_m"] == pytest.approx(done["figures"]["translation_m"][2])
    assert without["geolocation"]["aligned"] is False  # no reference: kept in place
    assert "no reference_dtm" in without["geolocation"]["reason"]
    assert "Landing-site hazards" in page
    for entry in (with_nac, without):
        baselines = entry["hazards"]["baselines"]
        assert [b["baseline_m"] for b in baselines] == [2.0, 5.0]
        assert 0.0 <= entry["hazards"]["fractions"]["safe"] <= 1.0


def test_report_embeds_hillshades_difference_map_and_profiles(report):
    figures, page = report
    images = re.findall(r"data:image/png;base64,([A-Za-z0-9+/=]+)", page)
    profiles = len(figures["regions"][0]["profiles"])
    assert profiles == 2
    # hillshades, difference, hazards, profiles; hillshade, hazards
    assert len(images) == 1 + 1 + 1 + profiles + 1 + 1
    assert all(base64.b64decode(image)[:8] == PNG for image in images)


def test_a_region_with_a_high_void_fraction_is_flagged(jobs):
    entry = region(jobs["with_nac"])
    assert "void fraction above" not in accuracy_table([entry])
    assert "void fraction above" in accuracy_table(
        [entry | {"void_fraction_high": True, "void_fraction": 0.3}]
    )
    assert entry["void_fraction_high"] == (entry["void_fraction"] > VOID_FRACTION_HIGH)


def test_ohrc_report_command(jobs, tmp_path, capsys):
    out = tmp_path / "page.html"
    assert main(["report", str(jobs["without_nac"]), "--out", str(out)]) == 0
    assert "no NAC validation" in capsys.readouterr().out and out.is_file()
    assert main(["report", str(tmp_path), "--out", str(out)]) == 2
    assert "not a job folder" in capsys.readouterr().err


def test_void_cells_are_traced_to_the_left_image_and_split_by_cause(jobs):
    job = jobs["with_nac"]
    spec = json.loads((job / "job.json").read_text())
    heights, grid = read_dem(job / "60-grid" / "dem.tif")
    ortho, _ = read_dem(job / "60-grid" / "ortho.tif")
    chip = read_chip(job / "10-crop" / "left.tif")
    rows, cols = np.nonzero(np.isfinite(heights))
    rows, cols = rows[::50], cols[::50]
    col, row, seen = left_chip_pixels(
        rows, cols, heights[rows, cols], grid, job / "10-crop", job / "30-bundle", spec, chip.shape
    )
    assert seen.mean() > 0.99  # valid cells came from the chip
    # the grid's ortho is the chip's brightness at the cells' points, averaged by the splat
    brightness = (ortho[rows, cols][seen] - 1) / 254
    assert np.corrcoef(brightness, chip[row[seen], col[seen]])[0, 1] > 0.9
    causes = json.loads((job / "95-validate" / "figures.json").read_text())["void_causes"]
    figures = json.loads((job / "95-validate" / "figures.json").read_text())
    assert causes["void_fraction_shadow"] + causes["void_fraction_stereo"] == pytest.approx(
        figures["void_fraction"]
    )
    assert causes["grid"]["void_samples"] > 0 and 0 <= causes["grid"]["shadow_share"] <= 1
