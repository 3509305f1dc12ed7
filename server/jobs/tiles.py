"""The tiles of a job's tiled stages as the jobs page draws them (docs/architecture.md,
Tiles): for each tiled stage that started (stereo, triangulate, grid), each tile's core
window in left chip pixels and its state, read from the job folder: ``done`` (its
``done.json`` is written), ``failed`` (it failed twice: its ``failed.json`` holds the
error), ``running`` (its stage is in progress and the tile's folder exists: a worker started
it, ``pipeline.stages.tiles.run_tile``; after a kill, until the job resumes, it is the tile
that was running then) or ``pending`` (queued or not reached)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline.stages.tiles import FAILED, load_layout, read_tile_done, tile_folder

TILED = (("stereo", "40-stereo"), ("triangulate", "50-triangulate"), ("grid", "60-grid"))
"""The tiled stages of the stereo pipeline, with their folders."""


def tile_states(job_dir: Path) -> list[dict[str, Any]]:
    """Per tiled stage that has a folder (finished, in progress or failed): its name, its
    state and its tiles (id, window <x, y, width, height> chip px, state)."""
    layout_source = _stage_folder(job_dir, "40-stereo")
    if layout_source is None or not (layout_source[0] / "tiles.json").is_file():
        return []
    tiles = load_layout(layout_source[0])
    out = []
    for name, folder in TILED:
        found = _stage_folder(job_dir, folder)
        if found is None:
            continue
        path, state = found
        out.append(
            {
                "stage": name,
                "state": state,
                "tiles": [
                    {
                        **tile.as_dict(),
                        "state": _tile_state(tile_folder(path, tile), state),
                    }
                    for tile in tiles
                ],
            }
        )
    return out


def _stage_folder(job_dir: Path, folder: str) -> tuple[Path, str] | None:
    for suffix, state in (("", "done"), (".partial", "running"), (".failed", "failed")):
        path = job_dir / f"{folder}{suffix}"
        if path.is_dir():
            return path, state
    return None


def _tile_state(folder: Path, stage_state: str) -> str:
    if stage_state == "done" or read_tile_done(folder) is not None:
        return "done"
    if (folder / FAILED).is_file():
        return "failed"
    return "running" if stage_state == "running" and folder.is_dir() else "pending"
