"""``ohrc bench paper``: the source study's five regions end to end on the synthetic ``paper``
preset (its terrains grown where they do not cover the images): each region's designed
pair through the whole chain (a 2048 x 2048 left window, or the whole image where it is
smaller; ``reference_dtm`` the region's NAC DTM where it has one), then the report of the
five jobs. The figures say whether the report shows what the study found: region 3
without NAC validation, region 5 flagged for its void fraction, and the void fraction
rising with B/H (Spearman's rank correlation, and whether it is monotonic), both for all
voids and for the stereo voids (those whose matching window holds no cast shadow of the
left image: the two polar regions' 12 deg sun adds shadow voids whatever the B/H,
pipeline.stages.voids); the table is also printed to standard error. Each region is also
run with every (matcher, alignment) of ``VARIANTS`` (the stages before stereo shared), and
their voids and accuracy are tabled side by side, so the choice per B/H can be read off."""

from __future__ import annotations

import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

from scipy.stats import spearmanr

from pipeline.pipelines.report import build_report
from pipeline.pipelines.stereo import run_pipeline
from pipeline.synthetic.archive import build_archive
from pipeline.synthetic.presets import paper

ROI = 2048


def region_spec(manifest: dict, site: dict, root: Path) -> dict:
    """The job spec of a site's designed pair: a centred left window of at most ROI x ROI."""
    pair = next(
        p
        for p in manifest["pairs"]
        if p["site"] == site["name"] and p["target_b_over_h"] is not None
    )
    images = {image["product_id"]: image for image in manifest["images"]}
    left = images[pair["left"]]
    width, height = min(ROI, left["samples"]), min(ROI, left["lines"])
    spec = {
        "left": str(root / left["label"]),
        "right": str(root / images[pair["right"]]["label"]),
        "left_window": [
            (left["samples"] - width) // 2,
            (left["lines"] - height) // 2,
            width,
            height,
        ],
    }
    if site["nac_dtm"]:
        spec["reference_dtm"] = str(root / site["nac_dtm"])
    return spec


def run(work: Path | None = None) -> dict:
    """Build the preset (reused in a given work folder), run the five jobs (finished stages
    are reused), write ``report.html``; return the figures."""
    work = Path(work or tempfile.mkdtemp(prefix="ohrc-bench-paper-"))
    synthetic = work / "synthetic"
    started = time.perf_counter()
    if not (synthetic / "manifest.json").is_file():
        build_archive(paper(), synthetic, progress=lambda m: print(m, file=sys.stderr))
    build_seconds = time.perf_counter() - started
    manifest = json.loads((synthetic / "manifest.json").read_text())
    jobs: dict[tuple[str, str], list[Path | str]] = {variant: [] for variant in VARIANTS}
    for site in manifest["sites"]:
        spec = region_spec(manifest, site, synthetic)
        for matcher, alignment in VARIANTS:
            job = work / "jobs" / _job_name(site["name"], matcher, alignment)
            if (matcher, alignment) != VARIANTS[0]:
                _share_stages(work / "jobs" / site["name"], job)
            print(f"{job.name}: running the chain", file=sys.stderr, flush=True)
            run_pipeline({**spec, "matcher": matcher, "alignment": alignment}, job)
            jobs[(matcher, alignment)].append(job)
    report = build_report(jobs[VARIANTS[0]], work / "report.html")
    figures = {"report": report["html"], "build_seconds": build_seconds, **summary(report)}
    reports = {
        variant: report
        if variant == VARIANTS[0]
        else build_report(found, work / f"report-{_job_name('all', *variant)}.html")
        for variant, found in jobs.items()
    }
    figures["variants"] = variant_table(reports)
    return figures


VARIANTS = (("ncc", "mapproject"), ("ncc", "epipolar"), ("mgm", "mapproject"), ("mgm", "epipolar"))
"""(matcher, alignment) of the stereo stage each region is run with; the first is the
pipeline's default, whose jobs make the report."""
SHARED_STAGES = ("10-crop", "20-match", "30-bundle")
"""Stage folders a variant's job starts from (copied from the default's: same keys)."""


def _job_name(site: str, matcher: str, alignment: str) -> str:
    return site if (matcher, alignment) == VARIANTS[0] else f"{site}-{matcher}-{alignment}"


def _share_stages(source: Path, job: Path) -> None:
    """Copy the default job's stages before stereo into a variant's job folder (the
    pipeline reuses them: their keys do not depend on the stereo stage's parameters)."""
    for name in SHARED_STAGES:
        if (source / name).is_dir() and not (job / name).exists():
            shutil.copytree(source / name, job / name)


def variant_table(reports: dict[tuple[str, str], dict]) -> list[dict]:
    """Per region and (matcher, alignment): the figures of ``region_row`` with the matcher
    and alignment, ordered by B/H; printed to standard error as well."""
    rows = [
        {**region_row(r), "matcher": matcher, "alignment": alignment}
        for (matcher, alignment), report in reports.items()
        for r in report["regions"]
    ]
    rows.sort(key=lambda row: (row["b_over_h"], row["matcher"], row["alignment"]))
    print(
        f"{'REGION':8} {'B/H':>6} {'MATCHER':8} {'ALIGNMENT':10} {'VOID%':>6} {'STEREO':>6} "
        f"{'NMAD':>6} {'RMSE':>6} {'SEC':>6}",
        file=sys.stderr,
    )
    for row in rows:
        print(
            f"{row['region']:8} {row['b_over_h']:6.3f} {row['matcher']:8} {row['alignment']:10} "
            + _cells(row, ("void_fraction", "stereo_void_fraction"), percent=True)
            + " "
            + _cells(row, ("nmad_m", "rmse_m"))
            + f" {row['seconds']:6.0f}",
            file=sys.stderr,
        )
    return rows


def region_row(r: dict) -> dict:
    """One region of a report (``build_report``) as a row of the tables: B/H, void
    fractions (all, shadow, stereo) and its flag, NAC validation, vertical figures against
    the NAC DTM (m) and the chain's seconds; the region named by its site (a variant's job
    is named ``<site>-<matcher>-<alignment>``)."""
    native = r["native"] or {}
    return {
        "region": r["name"].split("-")[0],
        "b_over_h": r["geometry"].get("b_over_h"),
        "void_fraction": r["void_fraction"],
        "void_flag": r["void_fraction_high"],
        "stereo_void_fraction": r["void_causes"].get("void_fraction_stereo"),
        "shadow_void_fraction": r["void_causes"].get("void_fraction_shadow"),
        "nac_validation": r["has_nac_validation"],
        "nac_dtm": r["reference_dtm"] is not None,
        "rmse_m": native.get("rmse"),
        "std_after_bias_removal_m": native.get("std_after_bias_removal"),
        "nmad_m": native.get("nmad"),
        "seconds": r["total_seconds"],
    }


def _cells(row: dict, keys: tuple[str, ...], percent: bool = False) -> str:
    """The row's figures under ``keys`` as 6-character cells (percent: times 100, one
    decimal; else three decimals), ``-`` where there is none."""
    return " ".join(
        "     -" if row[k] is None else (f"{100 * row[k]:6.1f}" if percent else f"{row[k]:6.3f}")
        for k in keys
    )


def summary(report: dict) -> dict:
    """The regions' table and what the study found: the void fraction against B/H, region 3
    without NAC validation, region 5 flagged; the table is printed to standard error."""
    table = [region_row(r) for r in report["regions"]]
    print_table(table)
    rows = {row["region"]: row for row in table}
    return {
        "chain_seconds": sum(row["seconds"] for row in table),
        "regions": table,
        "void_fraction_trend": trend(table, "void_fraction"),
        "stereo_void_fraction_trend": trend(table, "stereo_void_fraction"),
        "region3_without_nac_validation": not rows["region3"]["nac_validation"],
        "validated_regions": [row["region"] for row in table if row["nac_validation"]],
        "region5_flagged": rows["region5"]["void_flag"],
        "all_five_regions": len(table) == 5,
    }


def trend(table: list[dict], key: str) -> dict:
    """How ``key`` follows B/H over the regions: Spearman's rank correlation and whether it
    never falls as B/H grows (None without the figure for every region)."""
    ordered = sorted(table, key=lambda row: row["b_over_h"])
    values = [row[key] for row in ordered]
    if any(value is None for value in values):
        return {"spearman": None, "monotonic": None}
    return {
        "spearman": float(spearmanr([row["b_over_h"] for row in ordered], values).statistic),
        "monotonic": all(a <= b for a, b in zip(values, values[1:])),
    }


def print_table(table: list[dict]) -> None:
    """The regions as a readable table on standard error."""
    print(
        f"{'REGION':8} {'B/H':>6} {'VOID%':>6} {'SHADOW':>6} {'STEREO':>6} {'RMSE':>6} "
        f"{'STD':>6} {'NMAD':>6}  NOTES",
        file=sys.stderr,
    )
    for row in table:
        notes = (
            []
            if row["nac_validation"]
            else ["no NAC validation" + ("" if row["nac_dtm"] else " (no NAC DTM)")]
        ) + (["void fraction flagged"] if row["void_flag"] else [])
        voids = ("void_fraction", "shadow_void_fraction", "stereo_void_fraction")
        print(
            f"{row['region']:8} {row['b_over_h']:6.3f} "
            + _cells(row, voids, percent=True)
            + " "
            + _cells(row, ("rmse_m", "std_after_bias_removal_m", "nmad_m"))
            + f"  {', '.join(notes)}",
            file=sys.stderr,
        )
