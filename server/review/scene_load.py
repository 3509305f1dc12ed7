"""Building the 3D scene of a DEM from its files (``server.review.scene`` has the frame and
the pieces): the terrain mesh and texture, the reference surface, the saved profiles and,
for a job DEM, the cameras. Parts that cannot be shown are left out with a note."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pipeline.errors import OhrcError
from pipeline.formats.raster import Grid
from pipeline.geometry.profile import ProfileError, lonlat_to_map
from server.core.file_access import check_job_files
from server.review.dems import DemRef
from server.review.profiles import bounded_spacing, sample_profile
from server.review.rasters import ReviewError, dem_info, grid_of, read_reduced
from server.review.saved import load_profiles, profiles_file
from server.review.scene import (
    PROFILE_POINTS,
    DrapedProfile,
    Scene,
    SceneFrame,
    camera_tracks,
    difference_colours,
    drape,
    grid_surface,
    hillshade_texture,
    mesh_shape,
    ortho_texture,
)
from server.review.warp import difference_limit, warp_onto

TEXTURES = ("hillshade", "ortho")


def build_scene(
    dem: DemRef,
    reference: Path | None,
    data_dir: Path,
    budget: int,
    texture: str,
    roots: Sequence[Path] | None = None,
) -> Scene:
    """The scene of ``dem`` within ``budget`` triangles, textured with ``texture``
    (hillshade or ortho), with the reference surface when there is a reference; a job
    DEM's camera tracks are read from its products' files when they lie inside ``roots``
    (``server.file_access``; None: unchecked)."""
    if texture not in TEXTURES:
        raise ReviewError(f"texture must be one of {', '.join(TEXTURES)}, got {texture!r}")
    grid = grid_of(dem.path)
    heights, mesh_grid = read_reduced(dem.path, mesh_shape(grid.shape[1], grid.shape[0], budget))
    if not np.isfinite(heights).any():
        raise ReviewError(f"{dem.id} has no valid height to show")
    rows, cols = grid.shape
    centre_x, centre_y = grid.transform @ (cols / 2, rows / 2)
    frame = SceneFrame(centre_x, centre_y, float(np.nanmedian(heights)), grid.crs)
    image = hillshade_texture(dem.path) if texture == "hillshade" else ortho_texture(dem)
    scene = Scene(
        dem.id,
        dem.label,
        frame,
        max(cols, rows) * grid.posting_m,
        grid_surface(heights, mesh_grid, frame),
        image,
        texture,
    )
    if reference is not None:
        add_reference(scene, dem.path, reference, heights, mesh_grid)
    add_profiles(scene, dem, reference, data_dir)
    if dem.job_dir is not None:
        add_cameras(scene, dem, roots)
    return scene


def add_reference(
    scene: Scene, dem: Path, reference: Path, heights: np.ndarray, mesh_grid: Grid
) -> None:
    """The reference surface on the mesh grid, textured with DEM - reference."""
    dem_info(reference)  # refuses a reference without a lunar metric CRS
    reference_heights = warp_onto(reference, mesh_grid)
    if not np.isfinite(reference_heights).any():
        scene.notes.append("the reference does not cover this DEM")
        return
    surface = grid_surface(reference_heights, mesh_grid, scene.frame)
    limit = difference_limit(dem, reference)
    scene.reference = surface
    scene.difference_limit_m = limit
    scene.reference_texture = difference_colours(heights, reference_heights, limit)


def add_profiles(scene: Scene, dem: DemRef, reference: Path | None, data_dir: Path) -> None:
    """The DEM's saved profiles, draped, each with its sampled heights."""
    crs, posting = scene.frame.crs, grid_of(dem.path).posting_m
    for feature in load_profiles(profiles_file(data_dir, dem))["features"]:
        name = feature["properties"].get("name", feature.get("id", "profile"))
        coordinates = np.asarray(feature["geometry"]["coordinates"], dtype=np.float64)
        vertices = lonlat_to_map(coordinates[:, 0], coordinates[:, 1], crs)
        try:
            profile = sample_profile(
                dem.path,
                reference,
                vertices,
                bounded_spacing(vertices, posting, PROFILE_POINTS),
                crs,
            )
        except ProfileError as exc:
            scene.notes.append(f"profile {name!r} left out: {exc}")
            continue
        scene.profiles.append(DrapedProfile(name, drape(profile, scene.frame), profile))


def add_cameras(scene: Scene, dem: DemRef, roots: Sequence[Path] | None = None) -> None:
    """The job's camera tracks, or a note saying why there are none (a product file that
    leads outside ``roots`` among the reasons)."""
    job_dir = dem.job_dir
    if job_dir is None:
        scene.notes.append("cameras not shown: the DEM is not a job's")
        return
    try:
        spec = json.loads((job_dir / "job.json").read_text())
        if roots is not None:
            check_job_files(spec, roots)
        scene.cameras = camera_tracks(job_dir, spec, scene.frame)
    except (OhrcError, ReviewError, OSError, KeyError, ValueError) as exc:
        scene.notes.append(f"cameras not shown: {exc}")
