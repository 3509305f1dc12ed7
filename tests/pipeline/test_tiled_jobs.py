"""A window cut into several tiles (pipeline.stages.tiles): the DEM is the same bits serially
and on 1 or 2 Dask worker processes, a job stopped between tiles resumes without redoing
its finished tiles, a failing tile is named with its window, and the tiles' seams do not
show in the DEM."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import rasterio

from pipeline.errors import OhrcError
from pipeline.geometry.rectify import Rectification
from pipeline.pipelines.stereo import run_pipeline
from pipeline.stage import Cancelled, StageError
from pipeline.stages.tiles import Tile, TilePlacement, layout, load_layout, tile_count
from pipeline.synthetic.archive import build_archive
from pipeline.synthetic.presets import tiny

WINDOW = [0, 0, 256, 320]
TILE_PX = 128
"""Six tiles over the tiny window (2 columns x 3 rows, the last row 64 lines)."""


@pytest.fixture(scope="module")
def labels(tmp_path_factory) -> list[Path]:
    out = tmp_path_factory.mktemp("tiny-tiles")
    build_archive(tiny(), out)
    return sorted((out / "archive" / "tiny").glob("*.xml"))


def spec_of(labels: list[Path], **extra) -> dict:
    return {
        "left": str(labels[0]),
        "right": str(labels[1]),
        "left_window": WINDOW,
        "tile_px": TILE_PX,
        "stages": "crop..grid",
        **extra,
    }


@pytest.fixture(scope="module")
def serial(labels, tmp_path_factory) -> Path:
    job = tmp_path_factory.mktemp("serial")
    run_pipeline(spec_of(labels), job)
    return job


def read(path: Path) -> np.ndarray:
    with rasterio.open(path) as src:
        return src.read(1)


def test_layout_partitions_the_window():
    tiles = layout(1000, 530, 256)
    assert [t.id for t in tiles[:5]] == ["r0c0", "r0c1", "r0c2", "r0c3", "r1c0"]
    covered = np.zeros((530, 1000), int)
    for tile in tiles:
        covered[tile.y : tile.y + tile.height, tile.x : tile.x + tile.width] += 1
    assert (covered == 1).all()
    # a remainder under a quarter tile joins its neighbour: 1000 = 3 x 256 + 232, 530 = 2 x 256 + 18
    assert {t.width for t in tiles} == {256, 232} and {t.height for t in tiles} == {256, 274}
    for width, height in ((1000, 530), (1, 1), (256, 64), (257, 320), (2048 * 5 + 511, 100)):
        assert tile_count(width, height, 256) == len(layout(width, height, 256))
    assert tile_count(10**12, 10**12, 2048) == (10**12 // 2048) ** 2  # counted, not listed
    edge = Tile("t", 0, 0, 2, 2)
    assert edge.contains(np.array([-0.5, 1.49, 1.5]), np.zeros(3)).tolist() == [True, True, False]


def test_a_tiles_core_in_its_rectified_frame_is_where_its_chip_points_fall() -> None:
    """``in_core`` (compiled) against its definition: the rectified pixels whose left chip
    position (``left_chip``) the tile's core contains, on a frame turned by 30 degrees and
    shifted off the chip's origin, with a mask that leaves pixels out."""
    turn = np.radians(30)
    left = np.array([[np.cos(turn), np.sin(turn), 40.0], [-np.sin(turn), np.cos(turn), 300.0]])
    rect = Rectification(left, left.copy(), 500, 520, 0.0)
    placed = TilePlacement(rect, (100, 60), (0, 0))
    tile = Tile("r0c0", 180, 120, 160, 150)
    mask = np.random.default_rng(4).random((520, 500)) < 0.8
    v, u = np.mgrid[0:520, 0:500].astype(float)
    x, y = placed.left_chip(u, v)
    expected = mask & tile.contains(x, y)
    assert expected.sum() > 10000 and (mask & ~expected).sum() > 10000
    np.testing.assert_array_equal(placed.in_core(tile, mask), expected)


def test_several_tiles_make_one_dem(serial):
    assert len(load_layout(serial / "40-stereo")) == 6
    dem = read(serial / "60-grid" / "dem.tif")
    valid = dem > -1e30
    assert valid.mean() > 0.8
    figures = (serial / "40-stereo" / "done.json").read_text()
    assert '"tiles": 6' in figures
    for tile in load_layout(serial / "40-stereo"):  # the parts are gone once assembled
        assert not (serial / "60-grid" / "tiles" / tile.id / "part.npy").exists()


@pytest.mark.parametrize("workers", [1, 2])
def test_dask_workers_give_the_serial_dem_bit_for_bit(labels, serial, tmp_path, workers):
    from distributed import Client, LocalCluster

    with (
        LocalCluster(n_workers=workers, threads_per_worker=1, processes=True) as cluster,
        Client(cluster) as client,
    ):
        run_pipeline(spec_of(labels), tmp_path, client=client)
    for name in ("dem.tif", "error.tif", "count.tif", "ortho.tif"):
        assert np.array_equal(read(tmp_path / "60-grid" / name), read(serial / "60-grid" / name))


def test_a_stopped_job_resumes_without_redoing_its_finished_tiles(labels, serial, tmp_path):
    finished = []

    def cancelled() -> bool:  # the user cancels once two tiles of the stereo stage are done
        finished[:] = list((tmp_path / "40-stereo.partial" / "tiles").glob("*/done.json"))
        return len(finished) >= 2

    with pytest.raises(Cancelled):
        run_pipeline(spec_of(labels), tmp_path, cancelled=cancelled)
    kept = {path: path.stat().st_mtime_ns for path in finished}
    assert len(kept) == 2
    run_pipeline(spec_of(labels), tmp_path)
    log = (tmp_path / "log.txt").read_text()
    assert "2 of 6 tiles finished before, kept" in log
    for path in kept:  # now inside the finished stage folder, untouched
        moved = tmp_path / "40-stereo" / path.relative_to(tmp_path / "40-stereo.partial")
        assert moved.stat().st_mtime_ns == kept[path]
    assert np.array_equal(
        read(tmp_path / "60-grid" / "dem.tif"), read(serial / "60-grid" / "dem.tif")
    )


def test_a_failing_tile_is_named_with_its_window(labels, serial, tmp_path):
    job = tmp_path / "job"
    shutil.copytree(serial, job)
    (job / "40-stereo" / "tiles" / "r1c1" / "disparity.tif").write_bytes(b"not a GeoTIFF")
    shutil.rmtree(job / "50-triangulate")
    with pytest.raises(StageError) as caught:
        run_pipeline({**spec_of(labels), "stages": "triangulate"}, job)
    message = str(caught.value)
    assert "stage triangulate failed: tile r1c1 (left chip window x 128, y 128, 128 x 128 px)" in (
        message
    )
    assert "failed twice" in message
    log = (job / "log.txt").read_text()
    assert "tile r1c1 failed" in log and "trying it again" in log
    # the tiles finished before the failure are kept beside the log
    assert (job / "50-triangulate.failed" / "tiles" / "r0c0" / "points.npz").is_file()


def test_the_seams_do_not_show_in_the_dem(labels, serial):
    """Near the tiles' seams the DEM is as accurate as away from them, and its error does
    not step across a seam more than between any two neighbouring cells."""
    from pipeline.synthetic.seams import seam_errors

    truth = labels[0].parents[2] / "truth" / "tiny"
    seams = seam_errors(serial, truth, reach=5)
    assert seams["near_cells"] > 1000 and seams["away_cells"] > 1000
    assert seams["near_nmad_m"] <= 1.1 * seams["away_nmad_m"], seams
    assert seams["step_ratio"] < 1.1, seams


def test_tiny_tiles_are_refused(labels, tmp_path):
    with pytest.raises(OhrcError, match="tile_px must be at least 64"):
        run_pipeline(spec_of(labels, tile_px=16), tmp_path)
