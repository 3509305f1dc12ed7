"""The tile states the jobs page draws (server.jobs.tiles), read from real job folders: a
job stopped during stereo, then finished, then a stage that failed on one tile."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from pipeline.pipelines.stereo import run_pipeline
from pipeline.stage import Cancelled, StageError
from server.jobs.tiles import tile_states


def test_tile_states_follow_the_job(tiny_archive: Path, tmp_path: Path):
    left, right = sorted(tiny_archive.rglob("*.xml"))[:2]
    spec = {
        "left": str(left),
        "right": str(right),
        "left_window": [0, 0, 256, 320],
        "tile_px": 128,
        "stages": "crop..triangulate",
    }
    assert tile_states(tmp_path) == []

    def cancelled() -> bool:
        return len(list(tmp_path.glob("40-stereo.partial/tiles/*/done.json"))) >= 2

    with pytest.raises(Cancelled):
        run_pipeline(spec, tmp_path, cancelled=cancelled)
    (stereo,) = tile_states(tmp_path)
    assert stereo["stage"] == "stereo" and stereo["state"] == "running"
    states = [t["state"] for t in stereo["tiles"]]
    assert states.count("done") == 2 and states.count("pending") == 4
    assert stereo["tiles"][1] == {"id": "r0c1", "window": [128, 0, 128, 128], "state": "done"}
    # a worker starting a tile makes its folder first (pipeline.stages.tiles.run_tile)
    (tmp_path / "40-stereo.partial" / "tiles" / "r1c0").mkdir(parents=True)
    (stereo,) = tile_states(tmp_path)
    assert [t["state"] for t in stereo["tiles"]][2:4] == ["running", "pending"]

    run_pipeline(spec, tmp_path)
    assert [(s["stage"], s["state"]) for s in tile_states(tmp_path)] == [
        ("stereo", "done"),
        ("triangulate", "done"),
    ]
    shutil.rmtree(tmp_path / "50-triangulate")
    (tmp_path / "40-stereo" / "tiles" / "r2c0" / "disparity.tif").write_bytes(b"broken")
    with pytest.raises(StageError, match="tile r2c0"):
        run_pipeline({**spec, "stages": "triangulate"}, tmp_path)
    triangulate = tile_states(tmp_path)[1]
    assert triangulate["state"] == "failed"
    states = {t["id"]: t["state"] for t in triangulate["tiles"]}
    assert states["r2c0"] == "failed" and states["r0c0"] == "done"
    assert states["r2c1"] == "pending"  # not reached: the stage stopped at r2c0
