"""``ohrc bench stereo``: the crop-to-grid chain on a 2048 x 2048 ROI of a synthetic pair
(sun 20 deg, B/H 0.6, GSD ~0.25 m), its accuracy against the truth, and the dense matcher
beside OpenCV's StereoBM and StereoSGBM (and CNES Pandora when installed) on the same
rectified pair, each timed and scored against the truth disparity."""

from __future__ import annotations

import json
import os
import resource
import shutil
import tempfile
import time
from dataclasses import replace
from functools import partial
from pathlib import Path

import cv2
import numba
import numpy as np
from scipy.ndimage import gaussian_filter, map_coordinates

from pipeline.camera import LinescanCamera, load_isd
from pipeline.camera.surface import DemSurface
from pipeline.formats.pds4 import read_label
from pipeline.geometry.rectify import apply, warp, warp_right
from pipeline.matching.dense import (
    MATCHERS,
    REFINED_MATCHERS,
    dense_disparity,
    opencv_disparity,
    opencv_inputs,
    opencv_sgbm,
)
from pipeline.matching.ncc import match
from pipeline.matching.pyramid import coarse_to_fine
from pipeline.pipelines.stereo import run_pipeline
from pipeline.stage import read_finished
from pipeline.stages.chips import crop_windows, read_chip, write_chip
from pipeline.stages.stereo import (
    MIN_NCC,
    NCC_RADIUS,
)
from pipeline.stages.tiles import TilePlacement
from pipeline.synthetic.archive import Scenario, build_archive
from pipeline.synthetic.evaluate import dem_errors
from pipeline.synthetic.scenario import ImageSpec, PeriodSpec, SiteSpec
from pipeline.synthetic.terrain import TerrainSpec

ROI = 2048
LEVELS, RADIUS = 64, 7
SUBPIXEL = "affine"
"""The sub-pixel step of the matchers compared on the rectified pair (the most accurate),
and of the chain run a second time beside the default one."""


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
    refined = _refined_chain(spec, work)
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
        f"{SUBPIXEL}_chain": {
            "stage_seconds": {k: v["seconds"] for k, v in refined.items()},
            "dem": dem_errors(work / f"job-{SUBPIXEL}", truth),
        },
        "matchers": compare_matchers(work / "job", truth, work / f"job-{SUBPIXEL}"),
    }
    return figures


def _refined_chain(spec: dict, work: Path) -> dict:
    """The chain's stereo to grid stages again with ``subpixel: SUBPIXEL``, in
    ``job-SUBPIXEL`` beside the default job, on its crop, match and bundle (hard links)."""
    job = work / f"job-{SUBPIXEL}"
    for stage in ("10-crop", "20-match", "30-bundle"):
        if not (job / stage).exists():
            shutil.copytree(work / "job" / stage, job / stage, copy_function=os.link)
    return run_pipeline({**spec, "subpixel": SUBPIXEL}, job, selection="stereo..grid")


def compare_matchers(job: Path, truth: Path, refined: Path | None = None) -> dict:
    """The chain's disparity (and that of the ``refined`` job beside it, when given), then
    every matcher on the job's rectified pair over its disparity range (rounded up to a
    multiple of 16 for OpenCV), one after the other in this run: Mpx/s, valid fraction,
    NMAD and bias (px) against the truth disparity at sampled pixels, the histogram of the
    sub-pixel fractions, and the speed ratio to our NCC; then the throughput figures at
    the reference settings (``reference_throughput``) on this pair and on a plain textured
    one, and MGM against SGBM 3-way over this pair's range (``range_throughput``). Mpx/s
    count the left pixels inside the chip (the rectified frame around it,
    turned, holds as many again without data, which our matchers skip and OpenCV's do
    not). The matchers were compiled before they are timed."""
    levels = -(-read_finished(job / "40-stereo")["figures"]["levels"] // 16) * 16
    left, right, reference, sharp = _rectified_pair(job, truth, levels)
    pixels = int(np.isfinite(left).sum())
    _warm_up(levels)
    out = {"chain": _chain_disparity(job, reference, pixels)}
    if refined is not None:
        out[f"chain_{SUBPIXEL}"] = _chain_disparity(refined, reference, pixels)
    for matcher in MATCHERS:
        started = time.perf_counter()
        disparity, _ = dense_disparity(
            left,
            right,
            levels,
            matcher=matcher,
            radius=NCC_RADIUS,
            min_score=MIN_NCC,
            subpixel=SUBPIXEL,
            fit_pair=sharp if matcher in REFINED_MATCHERS else None,
        )
        seconds = time.perf_counter() - started
        out[f"ohrc_{matcher}"] = _score(disparity, reference, pixels, seconds)
    bm = cv2.StereoBM.create(numDisparities=levels, blockSize=2 * NCC_RADIUS + 1)
    bm.setDisp12MaxDiff(1)
    started = time.perf_counter()
    disparity = opencv_disparity(bm, left, right, levels)
    seconds = time.perf_counter() - started
    out["opencv_stereobm"] = _score(disparity, reference, pixels, seconds)
    out.update(_pandora(left, right, reference, pixels, levels))
    base = out["ohrc_ncc"]["mpx_per_s"]
    for entry in out.values():
        if "mpx_per_s" in entry:
            entry["speed_ratio_to_ohrc"] = entry["mpx_per_s"] / base
    out["reference_throughput"] = {
        "rectified_chips": reference_throughput(left, right),
        "plain_pair": reference_throughput(*plain_pair()),
    }
    out["range_throughput"] = range_throughput(left, right, levels)
    return out


def plain_pair(size: int = ROI) -> tuple[np.ndarray, np.ndarray]:
    """A textured pair of ``size`` x ``size`` left pixels without no data (smoothed white
    noise, correlation length ~1 px), the right image wide enough for ``LEVELS`` levels
    and shifted by a disparity varying smoothly from 12 to 36 levels (sub-pixel values)."""
    rng = np.random.default_rng(7)
    width = size + LEVELS + 2 * RADIUS
    right = gaussian_filter(rng.random((size, width)), 1.0)
    right = ((right - right.min()) / np.ptp(right)).astype(np.float32)
    rows, cols = np.mgrid[0:size, 0:size].astype(np.float32)
    shift = 24 + 8 * np.sin(rows / 300) + 4 * np.cos(cols / 250)
    left = map_coordinates(right, [rows, cols + shift], order=3).astype(np.float32)
    return left, right


def reference_throughput(left: np.ndarray, right: np.ndarray, runs: int = 5) -> dict:
    """Throughput at ``LEVELS`` levels, best of ``runs`` warm runs taken in turns (one
    run of every candidate a round), left pixels with data per second of wall time: our
    NCC sweep (window statistics, coarse-to-fine search,
    both directions' winners, left-right check, parabola), the same with the sub-pixel
    step (the ``ncc`` matcher), and OpenCV's StereoBM with its left-right check
    (``setDisp12MaxDiff(1)``), all with (2 ``RADIUS`` + 1)^2 windows; our MGM and OpenCV's
    SGBM in its 3-way mode (5 x 5 blocks, left-right check), each with its own sub-pixel
    interpolation (MGM's parabola through the summed costs: the matcher against the
    matcher; the sub-pixel step is the same whatever the matcher and timed in ``ncc``).
    OpenCV is timed on its own call (``compute`` on the 8-bit pair), not the conversions
    around it. Ratios: ours over OpenCV's Mpx/s (``_ratios``)."""
    right = right[:, : left.shape[1] + LEVELS + 2 * RADIUS]
    inside = int(np.isfinite(left).sum())
    ours_right, ours_left = opencv_inputs(left, right, LEVELS)
    bm = cv2.StereoBM.create(numDisparities=LEVELS, blockSize=2 * RADIUS + 1)
    bm.setDisp12MaxDiff(1)
    sgbm = opencv_sgbm(LEVELS, cv2.STEREO_SGBM_MODE_SGBM_3WAY)
    ours = partial(
        dense_disparity, left, right, LEVELS, radius=RADIUS, min_score=0.5, subpixel=SUBPIXEL
    )
    candidates = {
        "ohrc_ncc_sweep": lambda: coarse_to_fine(left, right, LEVELS, RADIUS, 0.5),
        "ohrc_ncc": lambda: ours(matcher="ncc"),
        "opencv_stereobm_lr": lambda: bm.compute(ours_right, ours_left),
        "ohrc_mgm": lambda: ours(matcher="mgm", subpixel="parabola"),
        "opencv_sgbm_3way": lambda: sgbm.compute(ours_right, ours_left),
    }
    out: dict = {"levels": LEVELS, "window": 2 * RADIUS + 1, "inside_mpx": inside / 1e6}
    _warm_up(LEVELS)
    out.update(_in_turns(candidates, inside, runs))
    for mine, theirs, name in (
        ("ohrc_ncc_sweep", "opencv_stereobm_lr", "ncc_sweep_to_stereobm"),
        ("ohrc_ncc", "opencv_stereobm_lr", "ncc_to_stereobm"),
        ("ohrc_mgm", "opencv_sgbm_3way", "mgm_to_sgbm_3way"),
    ):
        out.update(_ratios(out, mine, theirs, name))
    return out


def range_throughput(left: np.ndarray, right: np.ndarray, levels: int, runs: int = 3) -> dict:
    """MGM (its parabola) and OpenCV's SGBM 3-way over the pair's own search range
    (``levels``, a multiple of 16), as ``reference_throughput`` times them, best of
    ``runs``: the reference setting's 64 levels do not cover the benchmark's rectified
    chips (their disparities reach 240 levels), and MGM's time, unlike SGBM's, does not
    grow with the range."""
    inside = int(np.isfinite(left).sum())
    ours_right, ours_left = opencv_inputs(left, right, levels)
    sgbm = opencv_sgbm(levels, cv2.STEREO_SGBM_MODE_SGBM_3WAY)
    ours = partial(dense_disparity, left, right, levels, radius=RADIUS, min_score=0.5)
    candidates = {
        "ohrc_mgm": lambda: ours(matcher="mgm", subpixel="parabola"),
        "opencv_sgbm_3way": lambda: sgbm.compute(ours_right, ours_left),
    }
    out: dict = {"levels": levels, **_in_turns(candidates, inside, runs)}
    out.update(_ratios(out, "ohrc_mgm", "opencv_sgbm_3way", "mgm_to_sgbm_3way"))
    return out


def _ratios(timed: dict, ours: str, theirs: str, name: str) -> dict:
    """Our throughput over theirs (``_in_turns``'s figures): from the best runs
    (``ratio_<name>``) and the median of the rounds' own ratios
    (``ratio_<name>_median_of_rounds``, as ``pipeline.bench.scale`` reads its speed-up: a
    slow spell of the host falls on one round's pair of runs)."""
    rounds = np.array(timed[theirs]["rounds_s"]) / np.array(timed[ours]["rounds_s"])
    return {
        f"ratio_{name}": timed[ours]["mpx_per_s"] / timed[theirs]["mpx_per_s"],
        f"ratio_{name}_median_of_rounds": float(np.median(rounds)),
    }


def _in_turns(candidates: dict, inside: int, runs: int) -> dict:
    """Each candidate's best wall time of ``runs`` warm runs taken in turns (one run of
    every candidate a round, so that the host's slower minutes fall on all of them alike),
    its throughput over the ``inside`` left pixels with data (Mpx/s) and every round's
    time, with the numba threads they ran on."""
    wall: dict[str, list[float]] = {name: [] for name in candidates}
    for _ in range(runs):
        for name, call in candidates.items():
            started = time.perf_counter()
            call()
            wall[name].append(time.perf_counter() - started)
    out: dict = {"threads": numba.get_num_threads()}
    for name, seconds in wall.items():
        out[name] = {
            "mpx_per_s": inside / 1e6 / min(seconds),
            "seconds": min(seconds),
            "rounds_s": seconds,
        }
    return out


def _from_chip(matrix: np.ndarray, origin: tuple[int, int]) -> np.ndarray:
    """An affine map from sub-chip px made to take whole-chip px (sub-chip = chip - origin)."""
    moved = matrix.copy()
    moved[:, 2] -= matrix[:, :2] @ np.asarray(origin, float)
    return moved


def _rectified_pair(
    job: Path, truth: Path, levels: int
) -> tuple[np.ndarray, np.ndarray, dict, tuple[np.ndarray, np.ndarray]]:
    """The stereo stage's rectified chips (levels starting at 0; bilinear, as matched), the
    truth disparity at sampled left pixels ((rows, cols), disparity), and the same chips
    resampled sharp (the sub-pixel fit's, ``pipeline.geometry.rectify.warp``)."""
    tile = job / "40-stereo" / "tiles" / "r0c0"  # the benchmark's window is one tile
    placed = TilePlacement.read(tile)
    rect = placed.rect
    low = read_finished(tile)["disparity_min"]
    left_matrix = _from_chip(rect.left, placed.left_origin)
    whole = replace(rect, right=_from_chip(rect.right, placed.right_origin))
    flat = np.zeros((rect.height, rect.width + levels + 2 * RADIUS), np.float32)
    chips = [read_chip(job / "10-crop" / f"{side}.tif") for side in ("left", "right")]
    (left, right), sharp = (
        (
            warp(chips[0], left_matrix, rect.width, rect.height, kind),
            warp_right(chips[1], whole, flat, low, kind),
        )
        for kind in (False, True)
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
    u_right = apply(whole.right, np.column_stack(windows["right"].to_chip(line, sample)))[:, 0]
    u_right -= low
    reference = {"rows": rows[ok], "cols": cols[ok], "disparity": u_right - cols[ok]}
    return left, right, reference, sharp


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


def _chain_disparity(job: Path, truth: dict, pixels: int) -> dict:
    """The chain's own disparity (the stereo stage's ``disparity.tif``: its alignment,
    matcher, sub-pixel step and filters) scored as the matchers are, with the stage's time;
    its alignment and matcher named."""
    tile = job / "40-stereo" / "tiles" / "r0c0"
    low = read_finished(tile)["disparity_min"]
    stage = read_finished(job / "40-stereo")
    disparity = read_chip(tile / "disparity.tif") - np.float32(low)
    scored = _score(disparity, truth, pixels, stage["seconds"])
    figures = stage["figures"]
    return {"alignment": figures["alignment"], "matcher": figures["matcher"], **scored}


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
        "subpixel_histogram": subpixel_histogram(disparity),
    }


def subpixel_histogram(disparity: np.ndarray, bins: int = 10) -> list[float]:
    """The valid disparities' fractional parts in ``bins`` equal bins over [0, 1), each
    count over the mean count: all 1 without pixel locking (the disparities spread over
    many levels), high at the ends and low in the middle with it."""
    fractions = np.mod(disparity[np.isfinite(disparity)], 1.0)
    counts = np.histogram(fractions, bins=bins, range=(0.0, 1.0))[0]
    return [round(float(c), 3) for c in counts / max(counts.mean(), 1e-12)]


def _warm_up(levels: int) -> None:
    """Every kernel compiled (or loaded from numba's cache) on a small noise pair."""
    noise = np.random.default_rng(0).random((160, 160 + levels + 2 * NCC_RADIUS), np.float32)
    match(noise[:64, :64], noise[:64], levels, NCC_RADIUS, MIN_NCC)
    for matcher in MATCHERS:
        dense_disparity(
            noise[:, :160],
            noise,
            levels,
            matcher=matcher,
            radius=NCC_RADIUS,
            min_score=MIN_NCC,
            subpixel=SUBPIXEL,
        )
