"""Linescan rendering of a truth terrain: ray casting, Lunar-Lambert photometry, cast
shadows, optical blur, photon and read noise, 8-bit quantisation.

Every pixel's ray (from the truth camera, at the pixel centre) is followed to its first
intersection with the terrain; the pixel takes the terrain's radiance there. Terrain grids
are in the site's local stereographic projection (``pipeline.geometry.geodesy.LocalFrame``),
heights above the sphere.
"""

from __future__ import annotations

import numba
import numpy as np
from scipy.ndimage import maximum_filter

from pipeline.camera import LinescanCamera
from pipeline.constants import MOON_RADIUS_M
from pipeline.geometry.geodesy import LocalFrame
from pipeline.synthetic.terrain import Terrain

BLOCK = 8
"""Cells per side of the blocks whose maximum height lets rays skip empty space."""


class RayCaster:
    """Pixel rays against one terrain grid: its height range and the block maxima that let
    rays skip empty space are computed once, for every camera and band of lines."""

    def __init__(self, terrain: Terrain, frame: LocalFrame) -> None:
        self.terrain, self.frame = terrain, frame
        self.block_max = _block_max(terrain.heights)
        self.height_range = float(np.nanmin(terrain.heights)), float(np.nanmax(terrain.heights))

    def trace(
        self, camera: LinescanCamera, lines: np.ndarray, samples: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Local (x, y) of the first terrain point seen by each pixel (centres: CSM line
        l + 0.5 and sample s + 0.5 for integer indices); NaN where a ray misses the grid."""
        origins, rotations = camera.pose(camera.time(np.asarray(lines, dtype=float) + 0.5))
        looks = camera.sensor_looks(np.asarray(samples, dtype=float) + 0.5)
        t = self.terrain.transform
        return _trace(
            origins,
            rotations,
            looks,
            self.frame.basis,
            self.terrain.heights,  # float32: every use is promoted to float64, exactly
            self.block_max,
            t.c,
            t.f,
            t.a,
            *self.height_range,
            MOON_RADIUS_M,
        )


def _block_max(heights: np.ndarray) -> np.ndarray:
    """Maximum height of each BLOCK x BLOCK cell block, dilated by one block each way."""
    rows, cols = (-(-heights.shape[0] // BLOCK)) * BLOCK, (-(-heights.shape[1] // BLOCK)) * BLOCK
    padded = np.full((rows, cols), -np.inf)
    padded[: heights.shape[0], : heights.shape[1]] = heights
    blocks = padded.reshape(rows // BLOCK, BLOCK, cols // BLOCK, BLOCK).max(axis=(1, 3))
    return maximum_filter(blocks, size=3, mode="constant", cval=-np.inf)


@numba.njit(cache=True)
def _local(px, py, pz, basis, radius):
    r = np.sqrt(px * px + py * py + pz * pz)
    e = (basis[0, 0] * px + basis[0, 1] * py + basis[0, 2] * pz) / r
    n = (basis[1, 0] * px + basis[1, 1] * py + basis[1, 2] * pz) / r
    u = (basis[2, 0] * px + basis[2, 1] * py + basis[2, 2] * pz) / r
    return 2 * radius * e / (1 + u), 2 * radius * n / (1 + u), r - radius


@numba.njit(cache=True)
def _height(heights, x, y, x0, y0, post):
    col = (x - x0) / post - 0.5
    row = (y0 - y) / post - 0.5
    rows, cols = heights.shape
    if not (row >= 0 and col >= 0 and row < rows - 1 and col < cols - 1):
        return np.nan
    r0, c0 = int(row), int(col)
    fr, fc = row - r0, col - c0
    return (
        heights[r0, c0] * (1 - fr) * (1 - fc)
        + heights[r0, c0 + 1] * (1 - fr) * fc
        + heights[r0 + 1, c0] * fr * (1 - fc)
        + heights[r0 + 1, c0 + 1] * fr * fc
    )


@numba.njit(cache=True)
def _sphere_distance(ox, oy, oz, dx, dy, dz, radius):
    b = ox * dx + oy * dy + oz * dz
    disc = b * b - (ox * ox + oy * oy + oz * oz - radius * radius)
    if disc < 0:
        return np.nan
    return -b - np.sqrt(disc)


@numba.njit(cache=True)
def _gap(ox, oy, oz, dx, dy, dz, s, basis, heights, x0, y0, post, radius):
    """(x, y, ray height minus terrain height) at distance s along a ray."""
    x, y, h = _local(ox + s * dx, oy + s * dy, oz + s * dz, basis, radius)
    return x, y, h - _height(heights, x, y, x0, y0, post)


@numba.njit(cache=True)
def _refine(ox, oy, oz, dx, dy, dz, a, b, gap_b, basis, heights, x0, y0, post, radius):
    """Locate the surface between a (above) and b (at or below) by the Illinois variant of
    regula falsi, to 1e-5 m in height; returns local (x, y) of the surface point."""
    _, _, gap_a = _gap(ox, oy, oz, dx, dy, dz, a, basis, heights, x0, y0, post, radius)
    x, y = 0.0, 0.0
    side = 0
    for _ in range(30):
        m = b - gap_b * (b - a) / (gap_b - gap_a) if gap_b != gap_a else 0.5 * (a + b)
        x, y, gap_m = _gap(ox, oy, oz, dx, dy, dz, m, basis, heights, x0, y0, post, radius)
        if abs(gap_m) < 1e-5 or np.isnan(gap_m):
            break
        if gap_m > 0:
            a, gap_a = m, gap_m
            if side == -1:
                gap_b *= 0.5
            side = -1
        else:
            b, gap_b = m, gap_m
            if side == 1:
                gap_a *= 0.5
            side = 1
    return x, y


@numba.njit(cache=True, parallel=True)
def _trace(
    origins, rotations, looks, basis, heights, block_max, x0, y0, post, h_min, h_max, radius
):
    n_lines, n_samples = origins.shape[0], looks.shape[0]
    xs = np.full((n_lines, n_samples), np.nan)
    ys = np.full((n_lines, n_samples), np.nan)
    for li in numba.prange(n_lines):
        ox, oy, oz = origins[li, 0], origins[li, 1], origins[li, 2]
        w, qx, qy, qz = rotations[li, 0], rotations[li, 1], rotations[li, 2], rotations[li, 3]
        for si in range(n_samples):
            vx, vy, vz = looks[si, 0], looks[si, 1], looks[si, 2]
            # d = q v q*: the sensor look rotated into the body frame
            tx = 2 * (qy * vz - qz * vy)
            ty = 2 * (qz * vx - qx * vz)
            tz = 2 * (qx * vy - qy * vx)
            dx = vx + w * tx + qy * tz - qz * ty
            dy = vy + w * ty + qz * tx - qx * tz
            dz = vz + w * tz + qx * ty - qy * tx
            s = _sphere_distance(ox, oy, oz, dx, dy, dz, radius + h_max + 0.5)
            s_end = _sphere_distance(ox, oy, oz, dx, dy, dz, radius + h_min - 0.5)
            if np.isnan(s) or np.isnan(s_end):
                continue
            vertical = abs(dx * basis[2, 0] + dy * basis[2, 1] + dz * basis[2, 2])
            horizontal = max(np.sqrt(max(1.0 - vertical * vertical, 0.0)), 1e-3)
            fine = 0.5 * post / horizontal
            coarse = BLOCK * fine
            while s < s_end:
                s_next = min(s + coarse, s_end)
                x, y, _ = _local(ox + s * dx, oy + s * dy, oz + s * dz, basis, radius)
                _, _, h_next = _local(
                    ox + s_next * dx, oy + s_next * dy, oz + s_next * dz, basis, radius
                )
                col = int(np.floor((x - x0) / post)) // BLOCK
                row = int(np.floor((y0 - y) / post)) // BLOCK
                inside = 0 <= row < block_max.shape[0] and 0 <= col < block_max.shape[1]
                if inside and h_next <= block_max[row, col]:
                    a = s
                    while a < s_next:
                        b = min(a + fine, s_next)
                        x, y, h = _local(ox + b * dx, oy + b * dy, oz + b * dz, basis, radius)
                        gap_b = h - _height(heights, x, y, x0, y0, post)
                        if gap_b <= 0:
                            x, y = _refine(
                                ox,
                                oy,
                                oz,
                                dx,
                                dy,
                                dz,
                                a,
                                b,
                                gap_b,
                                basis,
                                heights,
                                x0,
                                y0,
                                post,
                                radius,
                            )
                            xs[li, si], ys[li, si] = x, y
                            s_next = s_end  # done with this ray
                            break
                        a = b
                s = s_next
    return xs, ys
