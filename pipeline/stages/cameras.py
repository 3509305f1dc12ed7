"""The cameras the stages after bundle look through, and what they see: the bundle stage's
adjusted cameras (``adjusted_cameras``), and one tile of the stereo stage's disparities
triangulated through them (``triangulate_tile``: the triangulate stage, and align's re-pass
through the moved cameras). Ground points are body-fixed metres; rays meet at the
midpoint of their closest approach (``pipeline.geometry.rays.midpoint``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pipeline.camera import Adjustment, LinescanCamera
from pipeline.fileio import save_arrays
from pipeline.formats.product import open_side
from pipeline.geometry.rays import midpoint
from pipeline.geometry.rigid import MovedCamera
from pipeline.stages.chips import crop_windows, read_chip, read_chip_window
from pipeline.stages.tiles import Tile, TilePlacement, tile_folder

CHUNK = 65_536
"""Disparities triangulated at a time: a chunk's rays and their temporaries (a few MB) stay
in the processor's caches. A tile of the strip preset triangulated in 3.0-3.1 s against
3.6-4.8 s with chunks of 1 000 000 (one process), 2.4-3.6 s against 3.3-3.7 s with two
tiles at once; the same points, bit for bit (2026-12-24, AMD EPYC host)."""


def adjusted_cameras(bundle_dir: Path, spec: dict) -> list[LinescanCamera]:
    """The two cameras with the bundle stage's adjustments applied."""
    vectors = json.loads((bundle_dir / "adjustments.json").read_text())
    return [
        open_side(spec, name).camera.with_adjustment(Adjustment.from_vector(vectors[name]))
        for name in ("left", "right")
    ]


def triangulate_tile(
    tile: Tile,
    folder: Path,
    stereo: Path,
    crop: Path,
    bundle: Path,
    spec: dict,
    moved: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict:
    """Triangulate one tile (``pipeline.stages.tiles.TileWork``): the stereo stage's valid
    disparities in the tile's core, through the bundle-adjusted cameras (moved rigidly by
    ``moved`` = (rotation, translation), body-fixed x' = R x + t, when given), into
    ``points.npz`` in ``folder``: xyz (N, 3) body-fixed m, error (m, float32, the rays'
    closest distance), intensity (the left chip's brightness, float32)."""
    cameras: list = adjusted_cameras(bundle, spec)
    if moved is not None:
        cameras = [MovedCamera(camera, *moved) for camera in cameras]
    xyz, error, intensity = _triangulate(tile, tile_folder(stereo, tile), crop, cameras)
    save_arrays(folder / "points.npz", xyz=xyz, error=error, intensity=intensity)
    return {
        "points": int(len(xyz)),
        "error_sum_m": float(np.sum(error, dtype=np.float64)),
        "error_sample_m": error[:: max(1, len(error) // ERROR_SAMPLE)].tolist(),
    }


ERROR_SAMPLE = 2000
"""Triangulation errors a tile keeps in its figures (evenly taken) for the median."""


def _triangulate(
    tile: Tile, matched: Path, crop: Path, cameras: list
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if not (matched / "tile.json").is_file():  # the tile saw nothing of the right chip
        return np.empty((0, 3)), np.empty(0, np.float32), np.empty(0, np.float32)
    placed = TilePlacement.read(matched)
    disparity = read_chip(matched / "disparity.tif")
    windows = crop_windows(crop)
    v, u = np.nonzero(np.isfinite(disparity))
    d = disparity[v, u].astype(np.float64)
    xl, yl = placed.left_chip(u.astype(float), v.astype(float))
    xr, yr = placed.right_chip(u + d, v.astype(float))
    inside = tile.contains(xl, yl)
    xl, yl, xr, yr = xl[inside], yl[inside], xr[inside], yr[inside]
    points = np.empty((len(xl), 3))
    errors = np.empty(len(xl))
    for start in range(0, len(xl), CHUNK):
        part = slice(start, start + CHUNK)
        rays = []
        for camera, (x, y), name in zip(
            cameras, ((xl[part], yl[part]), (xr[part], yr[part])), ("left", "right")
        ):
            rays.append(camera.look_vectors(*windows[name].to_image(x, y)))
        points[part], errors[part] = midpoint(rays[0][0], rays[0][1], rays[1][0], rays[1][1])
    core = (tile.x, tile.y, tile.x + tile.width, tile.y + tile.height)
    chip = read_chip_window(crop / "left.tif", core)
    intensity = chip[
        np.clip(np.rint(yl).astype(int) - tile.y, 0, chip.shape[0] - 1),
        np.clip(np.rint(xl).astype(int) - tile.x, 0, chip.shape[1] - 1),
    ]
    return points, errors.astype(np.float32), intensity.astype(np.float32)
