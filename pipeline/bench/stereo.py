"""``ohrc bench stereo``: the crop-to-grid chain on a 2048 x 2048 ROI of a synthetic pair
(sun 20 deg, B/H 0.6, GSD ~0.25 m), its accuracy against the truth, and the dense matcher
beside OpenCV's StereoBM and StereoSGBM (and CNES Pandora when installed) on the same
rectified pair, each timed and scored against the truth disparity."""

from __future__ import annotations

import json
import resource
import tempfile
import time
from pathlib import Path

import cv2
import numba
import numpy as np

from pipeline.camera import LinescanCamera, load_isd
from pipeline.camera.surface import DemSurface
from pipeline.formats.pds4 import read_label
from pipeline.geometry.rectify import apply, warp
from pipeline.matching.ncc import match
from pipeline.pipelines.stereo import run_pipeline
from pipeline.stage import read_finished
from pipeline.stages.chips import crop_windows, read_chip, write_chip
from pipeline.stages.stereo import (
    MIN_NCC,
    NCC_RADIUS,
    opencv_disparity,
    right_for_levels,
    sgbm_disparity,
)
from pipeline.stages.tiles import TilePlacement, read_tile_done
from pipeline.synthetic.archive import Scenario, build_archive
from pipeline.synthetic.evaluate import dem_errors
from pipeline.synthetic.scenario import ImageSpec, PeriodSpec, SiteSpec
from pipeline.synthetic.terrain import TerrainSpec

ROI = 2048
LEVELS, RADIUS = 64, 7


def scenario() -> Scenario:
    period = PeriodSpec(
        sun_elevation_deg=20.0,
        morning=True,
        altitude_m=100e3,
        ascending=True,
        images=(ImageSpec(0), ImageSpec(1, pitch_deg=8.0)),
        pair_b_over_h=(0, 1, 0.6),
    )
    site = SiteSpec(
        "bench",
        25.0,
        -13.0,
        TerrainSpec(size_m=760.0, posting_m=0.125, seed=5),
        (period,),
        lines=2300,
        samples=2200,
        nac=None,
    )
    return Scenario("stereo-bench", (site,), seed=5)


def run(work: Path | None = None) -> dict:
    """Build the pair, run the chain, score it; return the figures. The chain's timing is
    that of its stages (``stage_seconds``), also when a reused job folder skips them."""
    work = Path(work or tempfile.mkdtemp(prefix="ohrc-bench-stereo-"))
    if not (work / "synthetic" / "manifest.json").is_file():  # a given work folder is reused
        build_archive(scenario(), work / "synthetic")
    labels = sorted((work / "synthetic" / "archive" / "bench").glob("*.xml"))
    spec = {"left": str(labels[0]), "right": str(labels[1]), "left_window": [76, 126, ROI, ROI]}
    truth = work / "synthetic" / "truth" / "bench"
    started = time.perf_counter()
    results = run_pipeline(spec, work / "job", selection="crop..grid")
    chain_seconds = time.perf_counter() - started
    figures = {
        "chain_seconds": sum(v["seconds"] for v in results.values()),
        "wall_seconds": chain_seconds,
        "peak_memory_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
        "stage_seconds": {k: v["seconds"] for k, v in results.items()},
        "bundle_rmse_before_px": results["bundle"]["figures"]["reprojection_rmse_before_px"],
        "bundle_rmse_after_px": results["bundle"]["figures"]["reprojection_rmse_after_px"],
        "triangulation_error_median_m": results["triangulate"]["figures"][
            "triangulation_error_median_m"
        ],
        "grid_points_per_second": results["grid"]["figures"]["points_per_second"],
        "dem": dem_errors(work / "job", truth),
        "matchers": compare_matchers(work / "job", truth),
    }
    return figures


def compare_matchers(job: Path, truth: Path) -> dict:
    """The matchers on the job's rectified pair over its disparity range (rounded up to a
    multiple of 16 for OpenCV): Mpx/s, valid fraction, NMAD and bias (px) against the truth
    disparity at sampled pixels, and the speed ratio to ours; plus our throughput at the
    reference setting of 64 levels and a 15 x 15 window (``reference_throughput``).
    Mpx/s count the left pixels inside the chip (the rectified frame around it, turned,
    holds as many again without data, which our matcher skips and the others do not)."""
    levels = -(-read_finished(job / "40-stereo")["figures"]["levels"] // 16) * 16
    left, right, reference = _rectified_pair(job, truth, levels)
    pixels = int(np.isfinite(left).sum())
    out = {"ohrc_ncc_64_levels_15x15": reference_throughput(left, right)}
    started = time.perf_counter()
    ours = match(left, right, levels, NCC_RADIUS, MIN_NCC).disparity
    out["ohrc_ncc"] = _score(ours, reference, pixels, time.perf_counter() - started)
    bm = cv2.StereoBM.create(numDisparities=levels, blockSize=2 * NCC_RADIUS + 1)
    for name, run_matcher in (
        ("opencv_stereobm", lambda: opencv_disparity(bm, left, right, levels)),
        ("opencv_stereosgbm", lambda: sgbm_disparity(left, right, levels)),
    ):
        started = time.perf_counter()
        disparity = run_matcher()
        out[name] = _score(disparity, reference, pixels, time.perf_counter() - started)
    out.update(_pandora(left, right, reference, pixels, levels))
    base = out["ohrc_ncc"]["mpx_per_s"]
    for entry in out.values():
        if "mpx_per_s" in entry:
            entry["speed_ratio_to_ohrc"] = entry["mpx_per_s"] / base
    return out


def reference_throughput(left: np.ndarray, right: np.ndarray, runs: int = 3) -> dict:
    """Our matcher at 64 levels and 15 x 15 windows, one full match (window statistics,
    both directions' winners, left-right check, sub-pixel), best of ``runs`` warm runs:
    left pixels inside the chip per second of wall time and per second of CPU time (all
    threads), and rectified-frame pixels per second."""
    right = right[:, : left.shape[1] + LEVELS - 1]
    match(left[:64], right[:64], LEVELS, RADIUS)  # compiled and warm
    wall, cpu = [], []
    for _ in range(runs):
        started, cpu_started = time.perf_counter(), time.process_time()
        match(left, right, LEVELS, RADIUS)
        wall.append(time.perf_counter() - started)
        cpu.append(time.process_time() - cpu_started)
    inside, frame = int(np.isfinite(left).sum()), left.size
    return {
        "mpx_per_s": inside / 1e6 / min(wall),
        "cpu_mpx_per_s": inside / 1e6 / min(cpu),
        "frame_mpx_per_s": frame / 1e6 / min(wall),
        "seconds": min(wall),
        "cpu_seconds": min(cpu),
        "inside_mpx": inside / 1e6,
        "frame_mpx": frame / 1e6,
        "threads": numba.get_num_threads(),
    }


def _from_chip(matrix: np.ndarray, origin: tuple[int, int]) -> np.ndarray:
    """An affine map from sub-chip px made to take whole-chip px (sub-chip = chip - origin)."""
    moved = matrix.copy()
    moved[:, 2] -= matrix[:, :2] @ np.asarray(origin, float)
    return moved


def _rectified_pair(job: Path, truth: Path, levels: int) -> tuple[np.ndarray, np.ndarray, dict]:
    """The stereo stage's rectified chips (levels starting at 0) and the truth disparity at
    sampled left pixels: ((rows, cols), disparity)."""
    tile = job / "40-stereo" / "tiles" / "r0c0"  # the benchmark's window is one tile
    placed = TilePlacement.read(tile)
    rect = placed.rect
    low = read_tile_done(tile)["disparity_min"]
    left_matrix = _from_chip(rect.left, placed.left_origin)
    left = warp(
        read_chip(job / "10-crop" / "left.tif"),
        left_matrix,
        rect.width,
        rect.height,
    )
    right_matrix = _from_chip(right_for_levels(rect, low), placed.right_origin)
    right = warp(
        read_chip(job / "10-crop" / "right.tif"),
        right_matrix,
        rect.width + levels + 2 * RADIUS,
        rect.height,
    )
    rng = np.random.default_rng(0)
    rows, cols = np.nonzero(np.isfinite(left))
    pick = rng.choice(len(rows), size=min(20000, len(rows)), replace=False)
    rows, cols = rows[pick], cols[pick]
    spec = json.loads((job / "job.json").read_text())
    windows = crop_windows(job / "10-crop")
    cameras = [
        LinescanCamera(load_isd(truth / f"{read_label(spec[n]).product_id}_truth_isd.json"))
        for n in ("left", "right")
    ]
    dem = DemSurface.from_raster(truth / "truth_dem.tif")
    x, y = rect.to_chip(left_matrix, cols.astype(float), rows.astype(float))
    ground = cameras[0].image_to_ground_dem(*windows["left"].to_image(x, y), dem)
    ok = np.isfinite(ground[:, 0])
    line, sample = cameras[1].ground_to_image(ground[ok])
    u_right = apply(right_matrix, np.column_stack(windows["right"].to_chip(line, sample)))[:, 0]
    return left, right, {"rows": rows[ok], "cols": cols[ok], "disparity": u_right - cols[ok]}


PANDORA_PIPELINES = {
    "pandora_zncc": {
        "matching_cost": {"matching_cost_method": "zncc", "window_size": 9, "subpix": 1},
        "disparity": {"disparity_method": "wta", "invalid_disparity": "NaN"},
        "refinement": {"refinement_method": "vfit"},
        "validation": {"validation_method": "cross_checking_accurate"},
    },
    "pandora_census_sgm": {
        "matching_cost": {"matching_cost_method": "census", "window_size": 5, "subpix": 1},
        "optimization": {
            "optimization_method": "sgm",
            "penalty": {"penalty_method": "sgm_penalty"},
        },
        "disparity": {"disparity_method": "wta", "invalid_disparity": "NaN"},
        "refinement": {"refinement_method": "vfit"},
        "validation": {"validation_method": "cross_checking_accurate"},
    },
}


PANDORA_ROWS = 512
"""Rows of the rectified pair (a band through its middle) Pandora matches: its cost volumes
are float64 and census + SGM over the whole 8 Mpx frame at 80 levels took more than the
machine's 24 GB."""


def _pandora(left: np.ndarray, right: np.ndarray, truth: dict, pixels: int, levels: int) -> dict:
    """CNES Pandora's ZNCC and census-SGM pipelines on a band of ``PANDORA_ROWS`` rows of
    the same pair (same disparity convention as ours), timed without file input, scored on
    the band's truth pixels, Mpx/s over its pixels inside the chip; skipped with the reason
    when Pandora is absent."""
    try:
        import pandora
        from pandora.check_configuration import check_conf
        from pandora.img_tools import create_dataset_from_inputs
        from pandora.state_machine import PandoraMachine
    except ImportError as exc:
        return {"pandora": {"skipped": f"pandora is not installed ({exc})"}}
    pandora.import_plugin()  # registers the installed plugins' steps (libSGM's "sgm")
    top = max(0, (left.shape[0] - PANDORA_ROWS) // 2)
    left, right = left[top : top + PANDORA_ROWS], right[top : top + PANDORA_ROWS]
    band = (truth["rows"] >= top) & (truth["rows"] < top + PANDORA_ROWS)
    truth = {
        "rows": truth["rows"][band] - top,
        "cols": truth["cols"][band],
        "disparity": truth["disparity"][band],
    }
    pixels = int(np.isfinite(left).sum())
    folder = Path(tempfile.mkdtemp(prefix="ohrc-pandora-"))
    padded = np.full(right.shape, np.nan, np.float32)
    padded[:, : left.shape[1]] = left
    write_chip(padded, folder / "left.tif")
    write_chip(right, folder / "right.tif")
    out = {}
    for name, pipeline in PANDORA_PIPELINES.items():
        user = {
            "input": {
                "left": {"img": str(folder / "left.tif"), "disp": [0, levels - 1], "nodata": "NaN"},
                "right": {"img": str(folder / "right.tif"), "nodata": "NaN"},
            },
            "pipeline": pipeline,
        }
        try:
            machine = PandoraMachine()
            config = check_conf(user, machine)
            images = [
                create_dataset_from_inputs(input_config=config["input"][side])
                for side in ("left", "right")
            ]
            started = time.perf_counter()
            result = pandora.run(machine, images[0], images[1], config)
            seconds = time.perf_counter() - started
        except Exception as exc:  # a missing plugin or an API change: say so, keep going
            out[name] = {"skipped": f"{type(exc).__name__}: {exc}"}
            continue
        disparity = result[0]["disparity_map"].values[:, : left.shape[1]]
        out[name] = _score(disparity.astype(np.float32), truth, pixels, seconds)
    return out


def _score(disparity: np.ndarray, truth: dict, pixels: int, seconds: float) -> dict:
    values = disparity[truth["rows"], truth["cols"]]
    ok = np.isfinite(values)
    difference = values[ok] - truth["disparity"][ok]
    median = np.median(difference) if difference.size else np.nan
    return {
        "mpx_per_s": pixels / 1e6 / seconds,
        "seconds": seconds,
        "valid_fraction": float(np.isfinite(disparity).mean()),
        "nmad_px": float(1.4826 * np.median(np.abs(difference - median)))
        if difference.size
        else None,
        "bias_px": float(median) if difference.size else None,
    }


def _warm_up(levels: int) -> None:
    noise = np.random.default_rng(0).random((64, 64 + levels + 2 * NCC_RADIUS), np.float32)
    match(noise[:, :64], noise, levels, NCC_RADIUS, MIN_NCC)
