"""An OHRC product opened for processing: its label, camera and image, and crop windows."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.camera import LinescanCamera, check_isd_matches_label, find_isd, load_isd
from pipeline.errors import CameraError, OhrcError
from pipeline.formats.image import OhrcImage
from pipeline.formats.label import ProductLabel
from pipeline.formats.pds4 import read_label


@dataclass(frozen=True)
class Window:
    """A crop window <x, y, width, height> in full-image pixels: x counts samples, y lines,
    from 0 at the first pixel. Pixel (col, row) of a chip is pixel (x + col, y + row) of the
    image, whose CSM centre is (line, sample) = (y + row + 0.5, x + col + 0.5)."""

    x: int
    y: int
    width: int
    height: int

    @classmethod
    def of(cls, values, name: str = "window") -> Window:
        """From a sequence of four whole numbers; raise OhrcError naming ``name`` otherwise."""
        try:
            x, y, w, h = (int(v) for v in values)
            if [x, y, w, h] != [float(v) for v in values]:
                raise ValueError
        except (TypeError, ValueError):
            raise OhrcError(
                f"{name} must be four whole numbers x y width height, got {values!r}"
            ) from None
        return cls(x, y, w, h)

    def check_inside(self, lines: int, samples: int, name: str = "window") -> None:
        """Raise OhrcError unless the window has pixels and lies inside the image."""
        if self.width <= 0 or self.height <= 0:
            raise OhrcError(f"{name} {self.as_list()} has zero size")
        if (
            self.x < 0
            or self.y < 0
            or self.x + self.width > samples
            or self.y + self.height > lines
        ):
            raise OhrcError(
                f"{name} {self.as_list()} is outside the image ({samples} samples x {lines} lines)"
            )

    def as_list(self) -> list[int]:
        return [self.x, self.y, self.width, self.height]

    def to_image(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """CSM image (line, sample) of chip points (x, y) in OpenCV's convention (the first
        chip pixel's centre at 0, 0)."""
        return np.asarray(y) + self.y + 0.5, np.asarray(x) + self.x + 0.5

    def to_chip(self, line: np.ndarray, sample: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Chip (x, y), OpenCV convention, of CSM image points (inverse of ``to_image``)."""
        return np.asarray(sample) - self.x - 0.5, np.asarray(line) - self.y - 0.5

    def corners(self) -> tuple[np.ndarray, np.ndarray]:
        """CSM (line, sample) of the window's four outer corners: UL, UR, LR, LL."""
        lines = np.array([self.y, self.y, self.y + self.height, self.y + self.height], float)
        samples = np.array([self.x, self.x + self.width, self.x + self.width, self.x], float)
        return lines, samples


@dataclass(frozen=True)
class Product:
    """A product ready for processing: the label and the camera of its ISD (the one beside
    the label unless another is named)."""

    label: ProductLabel
    camera: LinescanCamera

    @classmethod
    def open(cls, label_path: str | Path, isd_path: str | Path | None = None) -> Product:
        label = read_label(label_path)
        isd_path = isd_path or find_isd(label)
        if isd_path is None:
            raise CameraError(
                f"{label.label_path}: no camera file beside the label "
                f"({label.product_id}.json or {label.product_id}_isd.json)"
            )
        isd = load_isd(isd_path)
        check_isd_matches_label(isd, label)
        return cls(label, LinescanCamera(isd))

    def read(self, window: Window) -> np.ndarray:
        """The window's pixels (height, width), in the label's data type."""
        with OhrcImage.open(self.label) as image:
            return image.read_window(window.x, window.y, window.width, window.height)


def open_side(spec: dict, side: str) -> Product:
    """The product of a job spec's ``side`` ("left" or "right"): the label ``spec[side]``
    names, with the ISD ``spec["<side>_camera"]`` names (a camera built at ingest) or else
    the one beside the label."""
    return Product.open(spec[side], spec.get(f"{side}_camera"))
