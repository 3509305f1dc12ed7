"""The label-only estimate of where a product's spacecraft was: for products without an
ISD, from the label's altitude, roll, pitch, footprint and sun angles (model in
``LabelPoses``), with its expected error."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.constants import MOON_RADIUS_M
from pipeline.pairs.footprints import corner_vectors, local_basis
from pipeline.pairs.view import View, ViewStates

LABEL_POINTING_ERROR_DEG = 1.5
"""Expected error of a label-only view direction, per image: the real ISD's boresight lies
1.5 deg from its label's roll and pitch (fixtures README), and real label footprints can be
off by kilometres (1 km at 100 km altitude is 0.6 deg)."""
UNKNOWN_POINTING_ERROR_DEG = 25.0
"""Expected error when the label lacks the altitude, roll or pitch and nadir at 100 km is
assumed (OHRC rolls and pitches by up to about 25 deg)."""
NOMINAL_ALTITUDE_M = 100e3
"""Altitude assumed when a label lacks it (the nominal circular orbit)."""
NOMINAL_GSD_M = 0.25
SUN_DISTANCE_M = 1.496e11
_POSE_ITERATIONS = 6


@dataclass(frozen=True)
class LabelPoses:
    """Label-only estimate for N views (body-fixed metres, unit vectors).

    Model: the spacecraft flies at the label's altitude; its velocity is along the
    footprint's line direction (first to last line, on the ground); the boresight, pointed
    by the label's pitch (positive ahead along the velocity) and roll (positive towards the
    orbit normal r x v), meets the sphere at the footprint centre C. Seeing a ground point
    G, the spacecraft has moved along track by G's along-track offset from C times
    (R + h) / R. The Sun is at the label's azimuth and elevation above C, at 1 AU.
    """

    centre: np.ndarray  # (N, 3) footprint centre C on the sphere
    along: np.ndarray  # (N, 3) ground-track direction at C
    position: np.ndarray  # (N, 3) spacecraft position when the boresight sees C
    velocity_dir: np.ndarray  # (N, 3) along-track direction at the spacecraft
    sun: np.ndarray  # (N, 3) Sun position, NaN when the label lacks the sun angles
    gsd_m: np.ndarray  # (N,)
    error_deg: np.ndarray  # (N,)


def label_poses(views: Sequence[View]) -> LabelPoses:
    """The label-only estimate (``LabelPoses``) of every view, vectorised."""
    corners = corner_vectors(np.array([v.corners for v in views], dtype=float))
    centre = corners.sum(axis=1)
    centre = centre / np.linalg.norm(centre, axis=-1, keepdims=True)
    along = _tangent(corners[:, 2] + corners[:, 3] - corners[:, 0] - corners[:, 1], centre)
    values = np.array(
        [
            [
                _or(v.altitude_m, NOMINAL_ALTITUDE_M),
                _or(v.roll_deg, 0.0),
                _or(v.pitch_deg, 0.0),
                _or(v.pixel_resolution_m, NOMINAL_GSD_M),
            ]
            for v in views
        ],
        dtype=float,
    )
    altitude, roll, pitch, gsd = values.T
    position, velocity_dir = _spacecraft(
        centre * MOON_RADIUS_M, along, altitude, np.radians(roll), np.radians(pitch)
    )
    error = np.array(
        [
            LABEL_POINTING_ERROR_DEG if v.pointing_known else UNKNOWN_POINTING_ERROR_DEG
            for v in views
        ]
    )
    return LabelPoses(
        centre * MOON_RADIUS_M, along, position, velocity_dir, _label_sun(views, centre), gsd, error
    )


def _spacecraft(
    centre: np.ndarray, along: np.ndarray, altitude: np.ndarray, roll: np.ndarray, pitch: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Positions (N, 3) at radius R + h whose boresight (roll, pitch in rad) meets the
    centres, and the along-track unit vectors there (fixed-point iterations on the frame)."""
    radius = (MOON_RADIUS_M + altitude)[:, None]
    position = centre / MOON_RADIUS_M * radius
    for _ in range(_POSE_ITERATIONS):
        up = position / radius
        velocity = _tangent(along, up)
        normal = np.cross(up, velocity)
        look = np.sin(pitch)[:, None] * velocity + np.cos(pitch)[:, None] * (
            np.sin(roll)[:, None] * normal - np.cos(roll)[:, None] * up
        )
        c_dot_l = np.einsum("ni,ni->n", centre, look)
        slant = c_dot_l + np.sqrt(c_dot_l**2 - MOON_RADIUS_M**2 + radius[:, 0] ** 2)
        position = centre - slant[:, None] * look
    return position, _tangent(along, position)


def _label_sun(views: Sequence[View], centre: np.ndarray) -> np.ndarray:
    """Sun positions (N, 3) from the labels' azimuth and elevation at the centres."""
    angles = np.radians(
        np.array(
            [[_or(v.sun_azimuth_deg, np.nan), _or(v.sun_elevation_deg, np.nan)] for v in views],
            dtype=float,
        )
    )
    azimuth, elevation = angles.T
    local = np.stack(
        [
            np.sin(azimuth) * np.cos(elevation),
            np.cos(azimuth) * np.cos(elevation),
            np.sin(elevation),
        ],
        axis=-1,
    )
    direction = np.einsum("nij,ni->nj", local_basis(centre), local)
    return centre * MOON_RADIUS_M + SUN_DISTANCE_M * direction


def label_states(poses: LabelPoses, index: np.ndarray, ground: np.ndarray) -> ViewStates:
    """States of views ``index`` (K,) of ``poses`` seeing ground points (K, 3)."""
    offset = np.einsum("ki,ki->k", ground - poses.centre[index], poses.along[index])
    radius = np.linalg.norm(poses.position[index], axis=-1)
    position = (
        poses.position[index]
        + (offset * radius / MOON_RADIUS_M)[:, None] * poses.velocity_dir[index]
    )
    return ViewStates(
        position,
        poses.sun[index],
        poses.gsd_m[index],
        poses.error_deg[index],
        np.zeros(len(index), bool),
    )


def _tangent(vectors: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Unit components (N, 3) of vectors orthogonal to unit ``up`` vectors."""
    flat = vectors - np.einsum("ni,ni->n", vectors, up)[:, None] * up
    return flat / np.linalg.norm(flat, axis=-1, keepdims=True)


def _or(value: float | None, default: float) -> float:
    return default if value is None else value
