"""The 3D scene of a DEM as arrays, for the viser view (``server.review.view3d``).

Scene frame: x east and y north are the DEM's map metres minus the DEM's centre, z is the
height (m above the 1737.4 km sphere) minus the DEM's median height, so the terrain sits
around the origin and a vertical exaggeration e is a scale (1, 1, e) about z = 0.

- Terrain: the DEM averaged down to the largest regular grid whose quads make at most the
  triangle budget (2 triangles a quad), one vertex per cell centre, no-data cells and the
  triangles touching them left out; texture coordinates place the texture image (hillshade
  of the DEM, or the job's ortho image) over the DEM's extent (OpenGL convention: v = 0 at
  the bottom edge).
- Reference surface: the reference sampled on the same grid (``server.review.warp``), textured with
  an image of DEM - reference on the same grid, on the difference map's diverging scale
  (grey where the DEM has no value).
- Profiles: the saved profiles sampled along the DEM (at most PROFILE_POINTS each), draped
  PROFILE_LIFT_M above it, with their reference heights for the charts.
- Cameras: for a job DEM, the two cameras (adjusted by the bundle stage when it ran) at
  CAMERA_LINES lines spread over each crop window: spacecraft positions, and the look
  direction of the window's centre sample down to where it meets the median height.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.camera import LinescanCamera
from pipeline.errors import OhrcError
from pipeline.formats.product import open_side
from pipeline.formats.raster import Grid, hillshade
from pipeline.geometry.geodesy import xyz_to_lonlat
from pipeline.geometry.profile import Profile, lonlat_to_map
from pipeline.stage import read_done
from pipeline.stages.cameras import adjusted_cameras
from server.review.dems import DemRef
from server.review.rasters import ReviewError, grid_of, read_reduced, reduced_grid, reduced_shape
from server.review.styles import DIFFERENCE
from server.review.warp import warp_onto

DEFAULT_TRIANGLE_BUDGET = 500_000
TEXTURE_SIDE = 2048
"""Longest side of the texture image (pixels), never finer than the DEM."""
PROFILE_POINTS = 2000
PROFILE_LIFT_M = 0.5
CAMERA_LINES = 5
NO_DIFFERENCE_GREY = (150, 150, 150)


@dataclass(frozen=True)
class SceneFrame:
    """The scene frame of the module docstring: its origin in map metres and height (m)."""

    x0: float
    y0: float
    z0: float
    crs: str

    def local(self, x: np.ndarray, y: np.ndarray, height: np.ndarray) -> np.ndarray:
        """(N, 3) float32 scene coordinates of map points (m) at heights (m)."""
        return np.column_stack(
            [np.ravel(x) - self.x0, np.ravel(y) - self.y0, np.ravel(height) - self.z0]
        ).astype(np.float32)

    def from_body_fixed(self, xyz: np.ndarray) -> np.ndarray:
        """(N, 3) scene coordinates of body-fixed points (IAU_MOON metres)."""
        lon, lat, height = xyz_to_lonlat(xyz)
        mapped = lonlat_to_map(lon, lat, self.crs)
        return self.local(mapped[:, 0], mapped[:, 1], height)


@dataclass(frozen=True)
class Surface:
    """A triangle mesh over grid cells: vertices (V, 3) scene metres, faces (F, 3)
    counter-clockwise seen from above, texture coordinates (V, 2), and the flat index of
    each vertex's grid cell."""

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    cells: np.ndarray


@dataclass(frozen=True)
class DrapedProfile:
    """A saved profile in the scene: its name, polyline points (N, 3) with NaN rows at
    gaps, and the sampled profile (distances, DEM and reference heights, figures)."""

    name: str
    points: np.ndarray
    profile: Profile


@dataclass(frozen=True)
class CameraTrack:
    """One camera over its crop window: spacecraft positions (K, 3) and where the look
    directions meet the ground (K, 3), scene metres."""

    name: str
    positions: np.ndarray
    ground: np.ndarray


@dataclass
class Scene:
    """Everything the 3D view shows for one DEM."""

    dem_id: str
    label: str
    frame: SceneFrame
    extent_m: float
    terrain: Surface
    texture: np.ndarray
    texture_kind: str
    reference: Surface | None = None
    reference_texture: np.ndarray | None = None
    difference_limit_m: float | None = None
    profiles: list[DrapedProfile] = field(default_factory=list)
    cameras: list[CameraTrack] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def mesh_shape(width: int, height: int, budget: int) -> tuple[int, int]:
    """(rows, cols) of the largest grid of the DEM's aspect, never finer than the DEM,
    whose 2 (rows - 1)(cols - 1) triangles fit in ``budget``."""
    if budget < 2:
        raise ReviewError(f"the triangle budget must be at least 2, got {budget}")
    factor = max(1.0, np.sqrt(2.0 * width * height / budget))
    while True:
        rows, cols = max(2, int(height / factor)), max(2, int(width / factor))
        if 2 * (rows - 1) * (cols - 1) <= budget:
            return min(rows, height), min(cols, width)
        factor *= 1.01


def grid_surface(heights: np.ndarray, grid: Grid, frame: SceneFrame) -> Surface:
    """The mesh of the module docstring over ``heights`` (NaN = no vertex) on ``grid``."""
    rows, cols = heights.shape
    x, y = grid.centres()
    index = np.arange(rows * cols).reshape(rows, cols)
    a, b = index[:-1, :-1].ravel(), index[:-1, 1:].ravel()
    c, d = index[1:, :-1].ravel(), index[1:, 1:].ravel()
    faces = np.concatenate([np.column_stack([a, c, b]), np.column_stack([b, c, d])])
    valid = np.isfinite(heights).ravel()
    faces = faces[valid[faces].all(axis=1)]
    in_faces = np.zeros(rows * cols, bool)
    in_faces[faces.ravel()] = True
    used = np.flatnonzero(in_faces)
    remap = np.full(rows * cols, -1, np.int64)
    remap[used] = np.arange(used.size)
    row, col = np.divmod(used, cols)
    uv = np.column_stack([(col + 0.5) / cols, 1.0 - (row + 0.5) / rows])
    vertices = frame.local(x.ravel()[used], y.ravel()[used], heights.ravel()[used])
    return Surface(vertices, remap[faces].astype(np.uint32), uv, used)


def hillshade_texture(dem: Path) -> np.ndarray:
    """The DEM's hillshade (uint8 grey, 0 at no-data) at TEXTURE_SIDE at most."""
    grid = grid_of(dem)
    heights, reduced = read_reduced(dem, reduced_shape(grid.shape[1], grid.shape[0], TEXTURE_SIDE))
    return np.rint(np.nan_to_num(hillshade(heights, reduced.posting_m)) * 255).astype(np.uint8)


def ortho_path(dem: DemRef) -> Path | None:
    """A job DEM's ortho image: its stage's own ``ortho.tif``, else the grid stage's."""
    if dem.job_dir is None:
        return None
    candidates = (dem.path.with_name("ortho.tif"), dem.job_dir / "60-grid" / "ortho.tif")
    return next((path for path in candidates if path.is_file()), None)


def ortho_texture(dem: DemRef) -> np.ndarray:
    """The job's ortho image (``ortho_path``; uint8 grey, 0 = no data) resampled onto the
    DEM's extent at TEXTURE_SIDE at most."""
    ortho = ortho_path(dem)
    if ortho is None:
        raise ReviewError(f"{dem.id} has no ortho image (only job DEMs do): use texture hillshade")
    grid = grid_of(dem.path)
    shape = reduced_shape(grid.shape[1], grid.shape[0], TEXTURE_SIDE)
    image = warp_onto(ortho, reduced_grid(grid, shape))
    return np.rint(np.clip(np.nan_to_num(image), 0, 255)).astype(np.uint8)


def difference_colours(
    dem_heights: np.ndarray, reference_heights: np.ndarray, limit_m: float
) -> np.ndarray:
    """RGB uint8 (..., 3) of DEM - reference on the diverging scale +/- ``limit_m``; grey
    where the difference is undefined."""
    difference = dem_heights - reference_heights
    colours = DIFFERENCE.colours(np.nan_to_num(difference), -limit_m, limit_m)
    colours[~np.isfinite(difference)] = NO_DIFFERENCE_GREY
    return colours


def drape(profile: Profile, frame: SceneFrame) -> np.ndarray:
    """Polyline points (N, 3) of a profile PROFILE_LIFT_M above the DEM (NaN at gaps)."""
    samples = profile.samples
    return frame.local(samples.x, samples.y, profile.dem_m + PROFILE_LIFT_M)


def crop_windows(job_dir: Path, spec: dict) -> list[list[float]]:
    """The left and right crop windows [x, y, width, height] (full-image pixels): the
    spec's, the right one proposed by the crop stage when the spec has none."""
    right = spec.get("right_window")
    if right is None:
        done = read_done(job_dir / "10-crop") or {}
        right = done.get("figures", {}).get("right_window")
    if right is None:
        raise ReviewError("the job has no right crop window yet (crop stage not finished)")
    return [spec["left_window"], right]


def job_cameras(job_dir: Path, spec: dict) -> list[LinescanCamera]:
    """The job's two cameras, with the bundle stage's adjustments when it has run."""
    bundle_dir = job_dir / "30-bundle"
    if (bundle_dir / "adjustments.json").is_file():
        return adjusted_cameras(bundle_dir, spec)
    return [open_side(spec, name).camera for name in ("left", "right")]


def camera_tracks(job_dir: Path, spec: dict, frame: SceneFrame) -> list[CameraTrack]:
    """The camera tracks of the module docstring (OhrcError or ReviewError when the
    products, cameras or windows cannot be read)."""
    tracks = []
    for name, camera, window in zip(
        ("left", "right"), job_cameras(job_dir, spec), crop_windows(job_dir, spec)
    ):
        x, y, width, height = (float(v) for v in window)
        lines = y + np.linspace(0.0, height, CAMERA_LINES)
        samples = np.full(CAMERA_LINES, x + width / 2)
        positions, _ = camera.look_vectors(lines, samples)
        ground = camera.image_to_ground(lines, samples, frame.z0)
        if not np.isfinite(ground).all():
            raise OhrcError(f"the {name} camera's rays miss the Moon over its crop window")
        tracks.append(
            CameraTrack(name, frame.from_body_fixed(positions), frame.from_body_fixed(ground))
        )
    return tracks
