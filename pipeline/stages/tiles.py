"""Tiles of a job's left chip, and work mapped over them (docs/architecture.md, Tiles).

A job's left window is cut into square cores of ``tile_px`` chip pixels (the last row and
column of tiles take what is left); the cores partition the window, so each left pixel's
disparity, ground point and share of the DEM come from exactly one tile. Each tile is a
unit of work of the stages from stereo to grid: it runs as a Dask task when the job has a
client (one tile a worker at a time, so memory is bounded by the tile size, not the
window), otherwise in the job's process, one after the other.

A tile's outputs live in ``<stage folder>/tiles/<id>/`` and its ``done.json`` is written
last, so a stage interrupted mid-way resumes without redoing its finished tiles
(``pipeline.stage``: a stage's unfinished folder is kept while its key is unchanged). A tile
that fails is tried once more, then the stage fails naming the tile and its window.
Results do not depend on where or in which order tiles ran: each is written by its own task
and what is assembled from them is assembled in tile order.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numba
import numpy as np

from pipeline.errors import OhrcError
from pipeline.fileio import write_json
from pipeline.geometry.rectify import Rectification
from pipeline.parameters import Parameter
from pipeline.stage import Cancelled, StageContext

log = logging.getLogger("ohrc.pipeline")

TILE_PX = 2048
"""Default tile side (chip px): a tile's chips, disparity, points and grid fit in about
1.5 GB of one worker, whatever the window."""
TILE_SIZE = Parameter(
    "tile_px",
    "integer",
    TILE_PX,
    "side of the square tiles the left window is cut into for stereo, triangulation and "
    "gridding (each tile one unit of work; memory grows with its square)",
    unit="px",
    minimum=64,
    maximum=8192,
)
FAILED = "failed.json"
"""Written in a tile's folder when it failed twice: its error."""
RETRIES = 1
"""Times a failed tile is tried again before its stage fails."""


@dataclass(frozen=True)
class Tile:
    """One tile: its id (``r<row>c<col>``) and core <x, y, width, height> in left chip px."""

    id: str
    x: int
    y: int
    width: int
    height: int

    def as_dict(self) -> dict[str, Any]:
        return {"id": self.id, "window": [self.x, self.y, self.width, self.height]}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Tile:
        return cls(data["id"], *data["window"])

    def contains(self, x: Any, y: Any) -> Any:
        """Whether chip points (x, y: OpenCV convention, pixel centres at integers) fall in
        the core, as a boolean array: the cores of a layout partition the chip."""
        x0, y0, x1, y1 = self.bounds()
        return (x >= x0) & (x < x1) & (y >= y0) & (y < y1)

    def bounds(self) -> tuple[float, float, float, float]:
        """The core's extent (x0, y0, x1, y1) in chip px: a point lies in it when x0 <= x <
        x1 and y0 <= y < y1 (its pixels' edges, half a pixel off their centres)."""
        return (
            self.x - 0.5,
            self.y - 0.5,
            self.x + self.width - 0.5,
            self.y + self.height - 0.5,
        )


@dataclass(frozen=True)
class TilePlacement:
    """Where a matched tile lies: its rectification (maps from each sub-chip to the
    rectified frame) and the chip px of each sub-chip's first pixel (``left_origin``,
    ``right_origin``, (x, y)): sub-chip (x, y) + origin = chip (x, y)."""

    rect: Rectification
    left_origin: tuple[int, int]
    right_origin: tuple[int, int]

    def left_chip(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Left chip (x, y) of rectified (u, v)."""
        x, y = self.rect.to_chip(self.rect.left, u, v)
        return x + self.left_origin[0], y + self.left_origin[1]

    def right_chip(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Right chip (x, y) of rectified (u, v) (u + disparity for a match)."""
        x, y = self.rect.right_to_chip(u, v)
        return x + self.right_origin[0], y + self.right_origin[1]

    def in_core(self, tile: Tile, mask: np.ndarray) -> np.ndarray:
        """``mask`` (rectified frame) restricted to the pixels whose left chip position
        (``left_chip``) lies in the tile's core (``Tile.contains``)."""
        inverse = cv2.invertAffineTransform(self.rect.left)
        return _in_core(mask, inverse, np.array(self.left_origin, float), np.array(tile.bounds()))

    def as_dict(self) -> dict[str, Any]:
        return {
            "rectification": self.rect.as_dict(),
            "left_origin": list(self.left_origin),
            "right_origin": list(self.right_origin),
        }

    @classmethod
    def read(cls, folder: Path) -> TilePlacement:
        """The placement a tile folder's ``tile.json`` records."""
        data = json.loads((folder / "tile.json").read_text())
        return cls(
            Rectification.from_dict(data["rectification"]),
            tuple(data["left_origin"]),
            tuple(data["right_origin"]),
        )


@numba.njit(cache=True)
def _in_core(
    mask: np.ndarray, inverse: np.ndarray, origin: np.ndarray, bounds: np.ndarray
) -> np.ndarray:
    """``TilePlacement.in_core`` pixel by pixel: the chip position of rectified (u, v) by
    the affine ``inverse`` (2 x 3) plus ``origin``, tested against the core's ``bounds``
    (x0, y0, x1, y1). Compiled: numpy's index and position arrays of every masked pixel
    of a tile's frame took 0.4 s and 0.4 GB (strip preset, 2026-12-25)."""
    h, w = mask.shape
    out = np.zeros((h, w), np.bool_)
    for v in range(h):
        for u in range(w):
            if mask[v, u]:
                x = inverse[0, 0] * u + inverse[0, 1] * v + inverse[0, 2] + origin[0]
                y = inverse[1, 0] * u + inverse[1, 1] * v + inverse[1, 2] + origin[1]
                out[v, u] = bounds[0] <= x < bounds[2] and bounds[1] <= y < bounds[3]
    return out


def layout(width: int, height: int, tile_px: int) -> list[Tile]:
    """Tiles covering a chip of ``width`` x ``height`` px with cores of ``tile_px`` (the
    last row and column take the remainder, merged into their neighbours when under a
    quarter tile so that no sliver tile is left), row by row."""
    columns, rows = _cuts(width, tile_px), _cuts(height, tile_px)
    return [
        Tile(f"r{r}c{c}", x0, y0, x1 - x0, y1 - y0)
        for r, (y0, y1) in enumerate(rows)
        for c, (x0, x1) in enumerate(columns)
    ]


def tile_count(width: int, height: int, tile_px: int) -> int:
    """How many tiles ``layout`` cuts a chip of ``width`` x ``height`` px into, counted
    without listing them (an estimate may be asked for any window)."""
    return _cut_count(width, tile_px) * _cut_count(height, tile_px)


def _cut_count(size: int, step: int) -> int:
    count = max(1, -(-size // step))
    if count > 1 and size - (count - 1) * step < step // 4:
        count -= 1  # the sliver merged into its neighbour, as _cuts does
    return count


def _cuts(size: int, step: int) -> list[tuple[int, int]]:
    edges = list(range(0, size, step)) + [size]
    if len(edges) > 2 and size - edges[-2] < step // 4:
        del edges[-2]
    return list(zip(edges[:-1], edges[1:]))


def save_layout(tiles: list[Tile], folder: Path) -> None:
    write_json({"tiles": [tile.as_dict() for tile in tiles]}, folder / "tiles.json")


def load_layout(folder: Path) -> list[Tile]:
    """The tiles a finished stereo stage's folder lists in its ``tiles.json``."""
    return [Tile.from_dict(t) for t in json.loads((folder / "tiles.json").read_text())["tiles"]]


def tile_folder(stage_folder: Path, tile: Tile) -> Path:
    return stage_folder / "tiles" / tile.id


def read_tile_done(folder: Path) -> dict[str, Any] | None:
    try:
        return json.loads((folder / "done.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


TileWork = Callable[..., dict[str, Any]]
"""Work on one tile: called as ``work(tile, folder, *arguments)``, writes its outputs into
``folder`` (the tile's folder, existing) and returns its figures (JSON-able)."""


def map_tiles(
    context: StageContext, tiles: list[Tile], work: TileWork, *arguments: Any
) -> dict[str, dict[str, Any]]:
    """Run ``work`` on every tile not finished yet (over Dask when the job has a client
    and more than one tile is left);
    return each tile's figures by id, in layout order. Reports progress as tiles finish;
    raises OhrcError naming the tile and its window when one fails twice."""
    figures: dict[str, dict[str, Any]] = {}
    todo = []
    for tile in tiles:
        done = read_tile_done(tile_folder(context.out, tile))
        if done is None:
            todo.append(tile)
        else:
            figures[tile.id] = done
    if len(figures):
        log.info("%d of %d tiles finished before, kept", len(figures), len(tiles))

    def finished(tile: Tile, result: dict[str, Any]) -> None:
        figures[tile.id] = result
        context.report(len(figures) / len(tiles))

    if context.client is None or len(todo) == 1:  # one tile: the job's threads are faster
        for tile in todo:
            context.check_cancelled()
            finished(tile, _with_retry(tile, work, context.out, arguments))
    else:
        _map_dask(context, todo, work, arguments, finished)
    return {tile.id: figures[tile.id] for tile in tiles}


def map_ordered(
    context: StageContext, function: Callable[..., Any], items: list[Any], *arguments: Any
) -> list[Any]:
    """``function(item, *arguments)`` for every item, in order (over Dask when the job has a
    client and there is more than one item): for units of work that need no resume."""
    if context.client is None or len(items) < 2:
        results = []
        for index, item in enumerate(items):
            context.check_cancelled()
            results.append(function(item, *arguments))
            context.report((index + 1) / len(items))
        return results
    futures = [
        context.client.submit(_on_worker, function, item, *arguments, pure=False) for item in items
    ]
    results = []
    for index, future in enumerate(futures):
        results.append(future.result())
        context.report((index + 1) / len(items))
        context.check_cancelled()
    return results


def _on_worker(function: Callable[..., Any], *arguments: Any) -> Any:
    _use_worker_threads()
    return function(*arguments)


def _map_dask(
    context: StageContext,
    todo: list[Tile],
    work: TileWork,
    arguments: tuple[Any, ...],
    finished: Callable[[Tile, dict[str, Any]], None],
) -> None:
    from distributed import as_completed

    futures = {
        context.client.submit(
            run_tile, tile, work, context.out, *arguments, pure=False, retries=RETRIES
        ): tile
        for tile in todo
    }
    try:
        with context.client.as_current():  # as_completed follows the current client
            finishing = as_completed(list(futures))
        for future in finishing:
            tile = futures[future]
            if future.status == "error":
                raise _tile_failed(tile, future.exception(), context.out)
            finished(tile, future.result())
            context.check_cancelled()
    except (Cancelled, OhrcError):
        for future in futures:
            future.cancel()
        raise


def _with_retry(
    tile: Tile, work: TileWork, stage_out: Path, arguments: tuple[Any, ...]
) -> dict[str, Any]:
    for attempt in range(RETRIES + 1):
        try:
            return run_tile(tile, work, stage_out, *arguments)
        except Cancelled:
            raise
        except Exception as exc:
            if attempt == RETRIES:
                raise _tile_failed(tile, exc, stage_out) from exc
            log.warning("tile %s failed (%s): trying it again", tile.id, exc)
    raise AssertionError("unreachable")


def _tile_failed(tile: Tile, exc: BaseException | None, stage_out: Path) -> OhrcError:
    """The stage's error for a tile that failed twice, recorded in the tile's
    ``failed.json`` (the jobs page shows it)."""
    reason = str(exc) if isinstance(exc, OhrcError) else f"{type(exc).__name__}: {exc}"
    folder = tile_folder(stage_out, tile)
    folder.mkdir(parents=True, exist_ok=True)
    write_json({"error": reason}, folder / FAILED)
    return OhrcError(
        f"tile {tile.id} (left chip window x {tile.x}, y {tile.y}, {tile.width} x "
        f"{tile.height} px) failed twice: {reason}"
    )


def run_tile(tile: Tile, work: TileWork, stage_out: Path, *arguments: Any) -> dict[str, Any]:
    """Run ``work`` on one tile into its folder and write the tile's ``done.json`` last
    (the task a Dask worker runs; on a worker, compiled kernels use its threads only)."""
    _use_worker_threads()
    folder = tile_folder(stage_out, tile)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / FAILED).unlink(missing_ok=True)
    figures = work(tile, folder, *arguments)
    write_json(figures, folder / "done.json")
    return figures


def _use_worker_threads() -> None:
    """On a Dask worker, numba's kernels and OpenCV use the worker's threads only (its
    nanny limits the BLAS libraries likewise), so that workers do not oversubscribe cores."""
    try:
        from distributed import get_worker

        threads = get_worker().state.nthreads
    except (ImportError, ValueError, AttributeError):
        return
    import cv2
    import numba

    cv2.setNumThreads(threads)
    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))  # type: ignore[attr-defined]
