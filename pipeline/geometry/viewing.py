"""Viewing geometry of two views of one ground point (a stereo pair's baseline, B/H,
convergence and expected precision), and its illumination (docs/architecture.md,
Conventions).

All vectors are Moon body-fixed metres. H is the spacecraft altitude above the ground
point's sphere (|S| - |G|), averaged over the two views. The array functions take (N, 3)
ground points and positions and return one value per row; ``pair_geometry`` is their
one-pair form.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np

from pipeline.geometry.geodesy import azimuth_elevation

MATCHING_PRECISION_PX = 0.2
"""rho of the expected height precision EP = rho * GSD / tan(theta)."""


@dataclass(frozen=True)
class PairGeometry:
    """Baseline, height, B/H, convergence (direct and approximate) and expected precision."""

    baseline_m: float
    height_m: float
    b_over_h: float
    convergence_deg: float
    convergence_approx_deg: float  # 2 arctan(B/H / 2); underestimates at high B/H
    emission1_deg: float
    emission2_deg: float
    expected_precision_m: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angles (deg) between the rows of two (N, 3) arrays of vectors (any lengths)."""
    cos = np.einsum("...i,...i->...", a, b) / (
        np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1)
    )
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def emission_angles(ground: np.ndarray, spacecraft: np.ndarray) -> np.ndarray:
    """Angles (deg) between the local vertical at ground points and the views to spacecraft."""
    return angle_between(ground, spacecraft - ground)


def pair_geometry_arrays(
    ground: np.ndarray,
    s1: np.ndarray,
    s2: np.ndarray,
    gsd_m: np.ndarray | float,
    rho_px: float = MATCHING_PRECISION_PX,
) -> dict[str, np.ndarray]:
    """``PairGeometry`` fields as arrays, for N pairs of positions s1, s2 (N, 3) seeing the
    ground points (N, 3); ``gsd_m`` (metres, scalar or (N,)) scales the expected precision."""
    ground, s1, s2 = (np.atleast_2d(np.asarray(v, dtype=float)) for v in (ground, s1, s2))
    baseline = np.linalg.norm(s1 - s2, axis=-1)
    height = 0.5 * (np.linalg.norm(s1, axis=-1) + np.linalg.norm(s2, axis=-1)) - np.linalg.norm(
        ground, axis=-1
    )
    theta = angle_between(s1 - ground, s2 - ground)
    b_over_h = baseline / height
    with np.errstate(divide="ignore"):
        precision = np.where(
            theta > 0, rho_px * np.asarray(gsd_m) / np.tan(np.radians(theta)), np.inf
        )
    return {
        "baseline_m": baseline,
        "height_m": height,
        "b_over_h": b_over_h,
        "convergence_deg": theta,
        "convergence_approx_deg": np.degrees(2 * np.arctan(b_over_h / 2)),
        "emission1_deg": emission_angles(ground, s1),
        "emission2_deg": emission_angles(ground, s2),
        "expected_precision_m": precision,
    }


def pair_geometry(
    ground: np.ndarray,
    s1: np.ndarray,
    s2: np.ndarray,
    gsd_m: float,
    rho_px: float = MATCHING_PRECISION_PX,
) -> PairGeometry:
    """Geometry of spacecraft positions s1, s2 both seeing the ground point (metres)."""
    arrays = pair_geometry_arrays(ground, s1, s2, gsd_m, rho_px)
    return PairGeometry(**{f.name: float(arrays[f.name][0]) for f in fields(PairGeometry)})


def illumination(
    ground: np.ndarray, spacecraft: np.ndarray, sun: np.ndarray
) -> dict[str, np.ndarray]:
    """Sun incidence (deg from the local vertical), sun azimuth (deg clockwise from north)
    and phase angle (deg, sun to spacecraft as seen from the ground) of views of ground
    points; all inputs (N, 3) body-fixed metres, ``sun`` the Sun's position."""
    azimuth, elevation = azimuth_elevation(ground, sun)
    return {
        "incidence_deg": 90.0 - elevation,
        "sun_azimuth_deg": azimuth,
        "phase_deg": angle_between(sun - ground, spacecraft - ground),
    }
