"""Stereo geometry of two views of one ground point (DESIGN section 5).

All vectors are Moon body-fixed metres. H is the spacecraft altitude above the ground
point's sphere (|S| - |G|), averaged over the two views.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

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


def emission_angle(ground: np.ndarray, spacecraft: np.ndarray) -> float:
    """Angle (deg) between the local vertical at the ground point and the view to the spacecraft."""
    up = ground / np.linalg.norm(ground)
    view = (spacecraft - ground) / np.linalg.norm(spacecraft - ground)
    return float(np.degrees(np.arccos(np.clip(up @ view, -1.0, 1.0))))


def pair_geometry(ground: np.ndarray, s1: np.ndarray, s2: np.ndarray, gsd_m: float,
                  rho_px: float = MATCHING_PRECISION_PX) -> PairGeometry:
    """Geometry of spacecraft positions s1, s2 both seeing the ground point (metres)."""
    ground, s1, s2 = (np.asarray(v, dtype=float).reshape(3) for v in (ground, s1, s2))
    baseline = float(np.linalg.norm(s1 - s2))
    radius = np.linalg.norm(ground)
    height = float(0.5 * (np.linalg.norm(s1) + np.linalg.norm(s2)) - radius)
    v1 = (s1 - ground) / np.linalg.norm(s1 - ground)
    v2 = (s2 - ground) / np.linalg.norm(s2 - ground)
    theta = float(np.arccos(np.clip(v1 @ v2, -1.0, 1.0)))
    b_over_h = baseline / height
    return PairGeometry(
        baseline_m=baseline,
        height_m=height,
        b_over_h=b_over_h,
        convergence_deg=float(np.degrees(theta)),
        convergence_approx_deg=float(np.degrees(2 * np.arctan(b_over_h / 2))),
        emission1_deg=emission_angle(ground, s1),
        emission2_deg=emission_angle(ground, s2),
        expected_precision_m=float(rho_px * gsd_m / np.tan(theta)) if theta > 0 else float("inf"),
    )
