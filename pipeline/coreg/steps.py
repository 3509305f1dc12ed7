"""Coregistration of a DEM onto a reference DTM by a rigid transform (docs/architecture.md,
Stages).

The steps follow xDEM's shape: each has ``fit(reference, dem)`` (which returns the step)
and ``apply(dem)``, steps combine by addition into a ``CoregPipeline``, and each reports
what it estimated in its ``figures``. This module holds the DEM in memory (``Elevation``),
the transform helpers, the step base classes and these steps:

- ``VerticalShift``: the median of reference minus DEM over the overlap.
- ``ICP``: point-to-plane iterative closest point (open3d) of the DEM's points against the
  reference's, with a bounded correspondence distance that shrinks in stages and a Tukey
  robust kernel: a small rotation and translation.

The coarse horizontal search, ``CoarseShift``, is in ``pipeline.coreg.coarse_search``.

Frames: x east and y north in metres of the DEM's local map CRS (the local stereographic
projection of the grid stage), z the height in metres above the 1737.4 km sphere. Every
transform is a 4 x 4 matrix acting on column vectors (x, y, z, 1) in that frame, so a
transform fitted after another is applied as ``later @ earlier``. Both elevations given to
a step are in the same CRS. A step that cannot give a trustworthy answer raises
``AlignmentRejected``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import open3d as o3d
import rasterio
from affine import Affine
from rasterio.warp import Resampling, reproject
from rasterio.windows import from_bounds

from pipeline.errors import OhrcError
from pipeline.formats.raster import Grid, read_dem
from pipeline.geometry import gridding
from pipeline.geometry.stats import nmad

REGISTRATION = o3d.pipelines.registration


class AlignmentRejected(OhrcError):
    """A coregistration step found no trustworthy answer; the message says why."""


@dataclass(frozen=True)
class Elevation:
    """A DEM in memory: heights (m above the sphere, NaN = no data) on a north-up grid."""

    heights: np.ndarray
    grid: Grid

    @classmethod
    def read(cls, path: Path | str, max_cells: int | None = None) -> Elevation:
        """A DEM file, averaged onto at most ``max_cells`` cells when given (``read_dem``)."""
        return cls(*read_dem(path, max_cells))

    def bounds(self) -> tuple[float, float, float, float]:
        """(west, south, east, north) map metres of the grid's outer cell edges."""
        rows, cols = self.grid.shape
        return rasterio.transform.array_bounds(rows, cols, self.grid.transform)

    def points(self) -> np.ndarray:
        """(N, 3) map points (x, y, height) of the valid cell centres."""
        x, y = self.grid.centres()
        valid = np.isfinite(self.heights)
        return np.column_stack([x[valid], y[valid], self.heights[valid]])

    def onto(self, grid: Grid, resampling: Resampling = Resampling.bilinear) -> np.ndarray:
        """The heights reprojected onto another grid (NaN where no data reaches); use
        ``Resampling.average`` to go to a coarser grid. In the same CRS only the part of
        this grid around the target is read."""
        heights, transform = self.heights, self.grid.transform
        if self.grid.same_crs(grid):
            west, south, east, north = rasterio.transform.array_bounds(*grid.shape, grid.transform)
            window = from_bounds(west, south, east, north, transform)
            row0 = max(int(np.floor(window.row_off)) - 2, 0)
            col0 = max(int(np.floor(window.col_off)) - 2, 0)
            row1 = int(np.ceil(window.row_off + window.height)) + 2
            col1 = int(np.ceil(window.col_off + window.width)) + 2
            heights = heights[row0 : max(row1, row0), col0 : max(col1, col0)]
            transform = transform @ Affine.translation(col0, row0)
        out = np.full(grid.shape, np.nan)
        if heights.size:
            reproject(
                heights,
                out,
                src_transform=transform,
                src_crs=self.grid.crs,
                dst_transform=grid.transform,
                dst_crs=grid.crs,
                src_nodata=np.nan,
                dst_nodata=np.nan,
                resampling=resampling,
            )
        return out


def lattice_grid(like: Grid, bounds: tuple[float, float, float, float], posting: float) -> Grid:
    """A grid of ``posting`` in the CRS of ``like`` whose cell edges fall on the lattice of
    ``like``'s origin, covering ``bounds`` (west, south, east, north)."""
    x0, y0 = like.transform.c, like.transform.f
    west = x0 + np.floor((bounds[0] - x0) / posting) * posting
    north = y0 - np.floor((y0 - bounds[3]) / posting) * posting
    cols = int(np.ceil((bounds[2] - west) / posting))
    rows = int(np.ceil((north - bounds[1]) / posting))
    return Grid(
        Affine(posting, 0.0, west, 0.0, -posting, north), (max(rows, 1), max(cols, 1)), like.crs
    )


def common_grid(reference: Elevation, dem: Elevation) -> Grid:
    """The grid on the reference's lattice, at the coarser of the two postings, that
    covers the DEM: where the DEM is compared with the reference cell for cell."""
    posting = max(reference.grid.posting_m, dem.grid.posting_m)
    return lattice_grid(reference.grid, dem.bounds(), posting)


def translation(dx: float = 0.0, dy: float = 0.0, dz: float = 0.0) -> np.ndarray:
    """The 4 x 4 matrix of a translation (m)."""
    matrix = np.eye(4)
    matrix[:3, 3] = dx, dy, dz
    return matrix


def transform_points(points: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """(N, 3) map points moved by a 4 x 4 matrix."""
    return points @ matrix[:3, :3].T + matrix[:3, 3]


def rotation_deg(matrix: np.ndarray) -> float:
    """The angle (deg) of a 4 x 4 rigid transform's rotation."""
    cosine = (np.trace(matrix[:3, :3]) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))))


def transform_elevation(dem: Elevation, matrix: np.ndarray) -> Elevation:
    """A DEM moved by a rigid transform. A pure translation moves the grid exactly; with a
    rotation the moved cell centres are regridded at the same posting by the grid stage's
    inverse-distance splatting within one posting."""
    if np.array_equal(matrix[:3, :3], np.eye(3)):
        dx, dy, dz = matrix[:3, 3]
        grid = Grid(Affine.translation(dx, dy) @ dem.grid.transform, dem.grid.shape, dem.grid.crs)
        return Elevation(dem.heights + dz, grid)
    return grid_points(transform_points(dem.points(), matrix), dem.grid.posting_m, dem.grid.crs)


def grid_points(points: np.ndarray, posting: float, crs: str) -> Elevation:
    """Map points (N, 3) gridded by the grid stage's inverse-distance splatting within one
    posting, on its grid of ``posting`` over the points (cells with none are no-data)."""
    x, y = points[:, 0], points[:, 1]
    transform, shape = gridding.grid_for(x, y, posting)
    sums, weights, counts = gridding.splat(x, y, points[:, 2:3], transform, shape, posting)
    with np.errstate(invalid="ignore", divide="ignore"):
        heights = np.where(counts > 0, sums[..., 0] / weights, np.nan)
    return Elevation(heights, Grid(transform, shape, crs))


class Coreg:
    """One coregistration step: ``fit`` estimates ``matrix`` (4 x 4, DEM map frame) and
    ``figures``; ``apply`` moves a DEM, ``apply_points`` map points (N, 3)."""

    name = "coreg"

    def __init__(self) -> None:
        self.matrix: np.ndarray | None = None
        self.figures: dict[str, Any] = {}

    def fit(self, reference: Elevation, dem: Elevation) -> Coreg:
        """Estimate the transform that moves ``dem`` onto ``reference`` (same CRS)."""
        self.figures, self.matrix = {}, None
        self.matrix = self._fit(reference, dem)
        return self

    def _fit(self, reference: Elevation, dem: Elevation) -> np.ndarray:
        raise NotImplementedError

    def fitted(self) -> np.ndarray:
        """The fitted 4 x 4 matrix; OhrcError before ``fit``."""
        if self.matrix is None:
            raise OhrcError(f"{self.name}: call fit(reference, dem) before applying it")
        return self.matrix

    def apply(self, dem: Elevation) -> Elevation:
        return transform_elevation(dem, self.fitted())

    def apply_points(self, points: np.ndarray) -> np.ndarray:
        return transform_points(np.asarray(points, dtype=np.float64), self.fitted())

    def __add__(self, other: Coreg) -> CoregPipeline:
        return CoregPipeline([*_steps(self), *_steps(other)])


def _steps(step: Coreg) -> list[Coreg]:
    return list(step.steps) if isinstance(step, CoregPipeline) else [step]


class CoregPipeline(Coreg):
    """Steps fitted in turn, each on the DEM as moved by the ones before; the matrix is
    their product and the figures are keyed by step name (numbered when repeated)."""

    name = "pipeline"

    def __init__(self, steps: list[Coreg]) -> None:
        super().__init__()
        self.steps = steps

    def fit(self, reference: Elevation, dem: Elevation) -> CoregPipeline:
        self.figures, self.matrix, total, current = {}, None, np.eye(4), dem
        try:
            for index, step in enumerate(self.steps):
                step.fit(reference, current)
                self.figures[self._key(step)] = step.figures
                total = step.fitted() @ total
                if index < len(self.steps) - 1:
                    current = step.apply(current)
        except AlignmentRejected:
            self.figures[self._key(step)] = step.figures
            raise
        self.matrix = total
        return self

    def _key(self, step: Coreg) -> str:
        names = [s.name for s in self.steps]
        if names.count(step.name) == 1:
            return step.name
        return f"{step.name}_{[s for s in self.steps if s.name == step.name].index(step) + 1}"


class VerticalShift(Coreg):
    """Vertical shift: the median of reference minus DEM over their overlap, on the
    common grid (``common_grid``: the DEM averaged, the reference resampled bilinearly)."""

    name = "vertical"

    def _fit(self, reference: Elevation, dem: Elevation) -> np.ndarray:
        grid = common_grid(reference, dem)
        difference = reference.onto(grid) - dem.onto(grid, Resampling.average)
        difference = difference[np.isfinite(difference)]
        if difference.size < 16:
            raise AlignmentRejected(
                f"vertical shift: only {difference.size} DEM cells lie on the reference DTM"
            )
        shift = float(np.median(difference))
        self.figures.update(shift_m=shift, nmad_m=nmad(difference), samples=int(difference.size))
        return translation(dz=shift)


def surface_normals(elevation: Elevation) -> np.ndarray:
    """(N, 3) unit normals of the surface at the valid cells' points (``points`` order),
    from the height gradient (NaN where a neighbour is void)."""
    posting = elevation.grid.posting_m
    dz_drow, dz_dx = np.gradient(elevation.heights, posting)
    valid = np.isfinite(elevation.heights)
    normals = np.column_stack([-dz_dx[valid], dz_drow[valid], np.ones(int(valid.sum()))])
    return normals / np.linalg.norm(normals, axis=1, keepdims=True)


class ICP(Coreg):
    """Point-to-plane ICP (open3d) of the DEM, averaged to the reference's posting, onto the
    reference's cell points and gradient normals, with a Tukey kernel.

    The correspondence distance starts at ``max_distance_m`` (default four reference
    postings) and halves over ``stages`` runs of at most ``max_iterations`` iterations; the
    Tukey width equals the distance of each run. A DEM narrower than ``min_rotation_cells``
    reference postings cannot pin a rotation down (against a 2 m NAC with 0.4 m noise,
    64 m and 128 m DEMs get rotations of 0.1 to 0.4 deg from the noise alone, where 256 m
    ones recover an injected 0.05 deg to 0.015 deg): its rotation is dropped and the ICP's
    displacement of the DEM's centroid kept as a translation. The fit
    is rejected as diverged when fewer than ``min_fitness`` of the DEM's points find a
    correspondence in the last run, when the rotation exceeds ``max_rotation_deg``, or when
    it moves the DEM farther than the first correspondence distance."""

    name = "icp"

    def __init__(
        self,
        max_distance_m: float | None = None,
        stages: int = 3,
        max_iterations: int = 40,
        min_fitness: float = 0.5,
        max_rotation_deg: float = 1.0,
        min_rotation_cells: int = 100,
    ) -> None:
        super().__init__()
        self.max_distance_m, self.stages = max_distance_m, stages
        self.max_iterations = max_iterations
        self.min_fitness, self.max_rotation_deg = min_fitness, max_rotation_deg
        self.min_rotation_cells = min_rotation_cells

    def _fit(self, reference: Elevation, dem: Elevation) -> np.ndarray:
        first = float(self.max_distance_m or 4.0 * reference.grid.posting_m)
        source, target = self._clouds(reference, dem, margin=2 * first)
        matrix = np.eye(4)
        for stage in range(self.stages):
            distance = first / 2**stage
            result = REGISTRATION.registration_icp(
                source,
                target,
                distance,
                matrix,
                REGISTRATION.TransformationEstimationPointToPlane(
                    REGISTRATION.TukeyLoss(k=distance)
                ),
                REGISTRATION.ICPConvergenceCriteria(max_iteration=self.max_iterations),
            )
            matrix = np.asarray(result.transformation)
        centroid = np.asarray(source.points).mean(axis=0, keepdims=True)
        shift = (transform_points(centroid, matrix) - centroid)[0]
        moved, angle = float(np.linalg.norm(shift)), rotation_deg(matrix)
        west, south, east, north = dem.bounds()
        span = min(east - west, north - south) / reference.grid.posting_m
        self.figures.update(
            fitness=float(result.fitness),
            inlier_rmse_m=float(result.inlier_rmse),
            points=len(source.points),
            final_distance_m=distance,
            rotation_deg=angle,
            centroid_shift_m=moved,
            rotation_dropped=bool(span < self.min_rotation_cells),
        )
        if span < self.min_rotation_cells:
            matrix = translation(*shift)
        self.figures["translation_m"] = [float(v) for v in matrix[:3, 3]]
        if result.fitness < self.min_fitness:
            raise AlignmentRejected(
                f"ICP diverged: only {result.fitness:.0%} of the DEM's points "
                f"lie within {distance:.2f} m of the reference surface"
            )
        if angle > self.max_rotation_deg or moved > first:
            raise AlignmentRejected(
                f"ICP diverged: it rotated the DEM by {angle:.3f} deg and moved it {moved:.1f} m "
                f"(limits {self.max_rotation_deg} deg, {first:.1f} m)"
            )
        return matrix

    @staticmethod
    def _clouds(reference: Elevation, dem: Elevation, margin: float):
        """The source cloud (the DEM averaged to the reference posting) and the target
        cloud with normals (the reference within ``margin`` of the DEM)."""
        common = common_grid(reference, dem)
        source = _cloud(Elevation(dem.onto(common, Resampling.average), common))
        west, south, east, north = dem.bounds()
        box = lattice_grid(
            reference.grid,
            (west - margin, south - margin, east + margin, north + margin),
            reference.grid.posting_m,
        )
        near = Elevation(reference.onto(box), box)
        target = _cloud(near, surface_normals(near))
        if len(source.points) < 16 or len(target.points) < 16:
            raise AlignmentRejected(
                f"ICP: too few points ({len(source.points)} on the DEM, "
                f"{len(target.points)} on the reference around it)"
            )
        return source, target


def _cloud(elevation: Elevation, normals: np.ndarray | None = None):
    """An open3d point cloud of a DEM's valid cells (with normals, dropping cells where
    they are undefined)."""
    points = elevation.points()
    cloud = o3d.geometry.PointCloud()
    if normals is not None:
        keep = np.isfinite(normals).all(axis=1)
        points = points[keep]
        cloud.normals = o3d.utility.Vector3dVector(normals[keep])
    cloud.points = o3d.utility.Vector3dVector(points)
    return cloud
