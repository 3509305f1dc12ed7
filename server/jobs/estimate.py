"""Processing time and output size of a job, before it is queued.

Time: from the crop-to-grid chain's stages on a 2048 x 2048 left window on the development
machine (``BENCH_STAGES``: README, Performance, ``ohrc bench stereo``, 2026-12-25).
``CHAIN_SECONDS`` is that chain with one NCC match a tile (``alignment: epipolar``), one
match being ``STEREO_SHARE`` of it (half the stereo stage of the default alignment, which
matches each tile twice: the pyramid makes the second, narrower search cost about as much
as the first). Every stage but bundle adjustment (``BUNDLE_SECONDS``, counted once) scales
with the pixels it reads, so the estimate is the rest of that time times the windows' mean
area over 2048**2, with the matching scaled by the matcher's measured throughput
(``MATCHER_MPX_S``), by the alignment's matches (``MATCHING_PASSES``), plus the sub-pixel
step's measured cost (``SUBPIXEL_PASSES``).

Size: one point per left-window pixel (every valid disparity becomes one: an upper bound)
at ``POINT_BYTES`` in ``points.npz``; the DEM grid spans the left window's ground (window
pixels times the left GSD) at the posting, plus the one edge cell the grid stage adds, and
holds four COGs: float32 DEM, float32 error, int32 count, uint8 ortho (13 bytes a cell).
Compression assumption: none (ZSTD only makes them smaller), plus a third for the COG
overviews (1/4 + 1/16 + ...): the size is an upper bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pipeline.formats.product import Window
from pipeline.matching.dense import REFINED_MATCHERS
from pipeline.stages.stereo import ALIGNMENT, SUBPIXEL_STEP
from pipeline.stages.tiles import tile_count

BENCH_STAGES = {
    "crop": 0.67,
    "match": 3.11,
    "bundle": 0.70,
    "stereo": 3.02,
    "triangulate": 2.15,
    "grid": 2.25,
}
"""Seconds of each stage of the default chain (``alignment: mapproject``, ncc, parabola) on
``ohrc bench stereo``'s window, 2026-12-25 03:58, after the stereo tiles' compiled row
correction, total disparity and shadow-edge pass (5.8 s for the stereo stage on
2026-12-24; this host's speed moves by a quarter between runs, so every figure here comes
from that one run)."""
MATCHING_PASSES = {"epipolar": 1, "mapproject": 2}
"""Dense matches a tile takes for each ``alignment`` (``pipeline.stages.stereo.ALIGNMENTS``)."""
MATCH_SECONDS = BENCH_STAGES["stereo"] / MATCHING_PASSES["mapproject"]
CHAIN_SECONDS = sum(BENCH_STAGES.values()) - MATCH_SECONDS
CHAIN_PIXELS = 2048 * 2048
STEREO_SHARE = MATCH_SECONDS / CHAIN_SECONDS
"""One NCC match's part of the chain's time with one match a tile."""
BUNDLE_SECONDS = BENCH_STAGES["bundle"]
"""Its cost follows the number of tie points (capped by ``bundle_max_points``), not the
window's area, so it is counted once whatever the window."""
MATCHER_MPX_S = {"ncc": 0.89, "mgm": 0.51, "sgbm": 0.047}
"""Dense matching throughput on the benchmark's rectified pair (README, matchers table),
for each of the pipeline's matchers (``pipeline.stages.stereo.MATCHERS``); ``mgm`` and
``sgbm`` are scaled from their ratios to ``ncc`` on that pair (240 levels), each with its
parabola only (``dense_disparity``, the three in turns, best of 5), on 2026-12-25 after
MGM's line loops: 0.572 and 0.053 (0.348 and 0.054 on 2026-12-24; SGBM's time grows with
the levels, ours does not)."""
SUBPIXEL_PASSES = {"parabola": 0.0, "lucas-kanade": 0.99, "affine": 2.51}
"""The time each ``subpixel`` step adds to a tile, in NCC matches of it (the step runs once
per tile and costs the same whatever the matcher; only ``REFINED_MATCHERS`` take it): on
``ohrc bench stereo``'s pair, 2026-12-25 04:01, the stereo stage (two matches: the default
alignment) rerun in one process on the benchmark's job, its kernels compiled: 3.66 s with
the parabola, 5.47 s with the translation step, 8.25 s with the affine window (on
2026-12-24, before the stereo tiles' compiled steps, 5.8 and 11.3 s with the parabola and
the affine window)."""
NOMINAL_GSD_M = 0.25
POINT_BYTES = 3 * 8 + 4 + 4
"""xyz float64, triangulation error float32, intensity float32 (pipeline.stages.triangulate)."""
CELL_BYTES = 4 + 4 + 4 + 1
OVERVIEW_FACTOR = 4 / 3


TILE_WORKER_BYTES = int(1.62 * 2**30)
"""Peak resident memory of a Dask worker running 2048 px tiles with the default alignment
(``ohrc bench scale``, 12 000 x 8 000 and 12 000 x 16 000 windows of the strip preset,
2026-12-24: 1.62 and 1.60 GB, since the workers keep glibc's allocator thresholds
(``pipeline/dask.yaml``; 1.18 and 1.17 GB before, with Dask's, and slower); 1.97 GB on
2026-12-23, before the rectification's warps worked by bands of rows); a tile's memory
grows with its area."""
JOB_PROCESS_BYTES = int(0.93 * 2**30)
"""Peak resident memory of the job process (tie points, bundle adjustment, a sample of the
points for the DEM's frame): 0.92 and 0.93 GB on 12 000 x 8 000 and 12 000 x 16 000 on
2026-12-24, since the DEM's COGs are written by units of work of their own (1.01 and
1.25 GB when the job process wrote them; docs/architecture.md, Tiles)."""


@dataclass(frozen=True)
class Estimate:
    """Seconds on this machine, output bytes, DEM size (columns, rows), point count, and the
    peak resident memory of the largest process of the job (bytes) and the number of tiles
    its tiled stages run (``pipeline.stages.tiles.tile_count`` of the left window)."""

    seconds: float
    output_bytes: int
    dem_size: tuple[int, int]
    points: int
    peak_memory_bytes: int
    tiles: int


def peak_memory(tile_px: int = 2048) -> int:
    """Bytes: the larger of the job process's peak and a worker's for tiles of ``tile_px``."""
    return max(JOB_PROCESS_BYTES, int(TILE_WORKER_BYTES * (tile_px / 2048) ** 2))


def estimate(
    left: Window,
    right: Window | None,
    posting_m: float | None = None,
    matcher: str = "ncc",
    alignment: str = ALIGNMENT,
    gsd_m: tuple[float | None, float | None] = (None, None),
    tile_px: int = 2048,
    subpixel: str = SUBPIXEL_STEP,
) -> Estimate:
    """The estimate for windows (pixels) of images of GSD ``gsd_m`` (left, right; metres,
    nominal when unknown) at ``posting_m`` (default, as the grid stage: the coarser GSD)."""
    left_gsd, right_gsd = (g or NOMINAL_GSD_M for g in gsd_m)
    posting = posting_m or max(left_gsd, right_gsd)
    left_pixels = left.width * left.height
    right_pixels = right.width * right.height if right is not None else left_pixels
    passes = MATCHING_PASSES[alignment]
    matching = passes * MATCHER_MPX_S["ncc"] / MATCHER_MPX_S[matcher]
    matching += SUBPIXEL_PASSES[subpixel] if matcher in REFINED_MATCHERS else 0.0
    scaled = CHAIN_SECONDS - BUNDLE_SECONDS
    seconds = BUNDLE_SECONDS + (
        scaled
        * 0.5
        * (left_pixels + right_pixels)
        / CHAIN_PIXELS
        * (1.0 + CHAIN_SECONDS / scaled * STEREO_SHARE * (matching - 1.0))
    )
    columns = math.ceil(left.width * left_gsd / posting) + 1
    rows = math.ceil(left.height * left_gsd / posting) + 1
    raster_bytes = columns * rows * CELL_BYTES * OVERVIEW_FACTOR
    return Estimate(
        seconds,
        int(raster_bytes + left_pixels * POINT_BYTES),
        (columns, rows),
        left_pixels,
        peak_memory(tile_px),
        tile_count(left.width, left.height, tile_px),
    )
