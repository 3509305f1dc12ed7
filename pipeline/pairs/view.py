"""What pair geometry needs of one product (``View``), and what it learns of it at ground
points (``ViewStates``)."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from datetime import datetime

import numpy as np

from pipeline.camera import LinescanCamera
from pipeline.errors import OhrcError
from pipeline.formats.label import ProductLabel


@dataclass(frozen=True)
class View:
    """One product for pair geometry. Field names are those of ``ProductLabel``; corners are
    (lon, lat) degrees in image order UL, UR, LR, LL; angles in degrees, lengths metres."""

    product_id: str
    start_utc: datetime
    stop_utc: datetime
    corners: tuple[tuple[float, float], ...]
    orbit_number: int | None = None
    altitude_m: float | None = None
    roll_deg: float | None = None
    pitch_deg: float | None = None
    pixel_resolution_m: float | None = None
    sun_azimuth_deg: float | None = None
    sun_elevation_deg: float | None = None
    camera: LinescanCamera | None = field(default=None, compare=False)

    @classmethod
    def from_label(cls, label: ProductLabel, camera: LinescanCamera | None = None) -> View:
        """The view of a product label (which must have its footprint corners)."""
        if label.corners is None:
            raise OhrcError(
                f"{label.label_path}: the label has no footprint corners, so the "
                "product cannot be paired"
            )
        corners = tuple((corner.lon, corner.lat) for corner in label.corners)
        return cls(
            product_id=label.product_id,
            corners=corners,
            camera=camera,
            **{
                f.name: getattr(label, f.name)
                for f in fields(cls)
                if f.name not in {"product_id", "corners", "camera"}
            },
        )

    @property
    def mid_utc(self) -> datetime:
        return self.start_utc + (self.stop_utc - self.start_utc) / 2

    @property
    def pointing_known(self) -> bool:
        """Whether the label gives the altitude, roll and pitch the label-only estimate uses."""
        return None not in (self.altitude_m, self.roll_deg, self.pitch_deg)


@dataclass(frozen=True)
class ViewStates:
    """Per ground point: spacecraft and Sun positions (K, 3) body-fixed metres (Sun NaN when
    unknown), GSD (K,) metres, expected view-direction error (K,) degrees (0 with a
    camera), and whether a camera gave them (K,)."""

    position: np.ndarray
    sun: np.ndarray
    gsd_m: np.ndarray
    error_deg: np.ndarray
    from_camera: np.ndarray
