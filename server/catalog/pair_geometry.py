"""Image geometry of a catalogued pair for the pair page: the right window proposed for a
window drawn on the left image, and the common footprint outlined on both images.

Both go through the supplied cameras (``pipeline.formats.product.Product``) on the 1737.4 km
sphere (height 0). Image coordinates are CSM (line, sample), returned as [x, y] = [sample,
line]: pixel edges at whole numbers, the first pixel's centre at (0.5, 0.5).

The outline is the part of the left image that sees the right image's ground: the right
image's border, densified, is projected to the ground and into the left image, clipped to
the left image; that polygon is projected into the right image through the ground. It
follows the cameras rather than the labels' corners, which can be kilometres off the
cameras (and then outline nothing on the images), moved by the coarse match of the left
image's centre (``matched_shift``): at height 0 the cameras alone miss terrain that lies
hundreds of metres above the sphere, or cameras off relative to each other. Cameras whose
footprints do not meet (geolocation errors larger than the overlap) give empty polygons;
the coarse match of the proposal still finds the right window.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely

from pipeline.errors import OhrcError
from pipeline.formats.product import Product as ImageProduct
from pipeline.formats.product import Window
from pipeline.stages.crop import (
    MIN_REFINE_SCORE,
    covering_window,
    propose_right_window,
    seen_outline,
)
from pipeline.stages.crop import matched_shift as crop_shift
from server.catalog.checks import processing_problem
from server.core.file_access import check_product_files
from server.core.models import Product
from server.core.paths import PathRefused

CONFIDENT_MATCH_SCORE = 0.5
"""Coarse match scores below this (normalised correlation) leave a proposal in doubt: on
the demo a 0.30 match landed about 700 pixels off the right ground."""
CENTRE_WINDOW_PX = 1024
MIN_CENTRE_WINDOW_PX = 32
"""Largest and smallest side of the left image's central window whose coarse match places
the common footprint (pixels)."""
EDGE_POINTS = 32
"""Points per image edge of the outline (the projected edges bend slightly)."""


class PairGeometryError(OhrcError):
    """A product of the pair lacks its image or camera, or its files cannot be read."""


@dataclass(frozen=True)
class Proposal:
    """A proposed right window, the cameras' projection, the coarse match score,
    whether the match moved the window ("cameras+coarse-match") or not ("cameras"), and
    what to check when the proposal is in doubt (None otherwise)."""

    right_window: list[int]
    projected_window: list[int]
    score: float | None
    method: str
    warning: str | None


def proposal_warning(score: float | None, moved_px: float) -> str | None:
    """Why a proposal whose coarse match scored ``score`` (None: no match) and moved the
    cameras' window by ``moved_px`` pixels needs checking by eye, or None."""
    if score is None:
        return "no coarse match: the window is the cameras' projection, check it on the image"
    if score < MIN_REFINE_SCORE:
        return (
            f"the coarse match scored {score:.2f} (below {MIN_REFINE_SCORE}): the window is "
            "the cameras' projection, which can be hundreds of pixels off; check it on the image"
        )
    if score < CONFIDENT_MATCH_SCORE:
        return (
            f"low coarse match score {score:.2f} (below {CONFIDENT_MATCH_SCORE}): the match "
            f"moved the cameras' window by {moved_px:.0f} px and may have locked onto the wrong "
            "ground; check that both windows show the same features"
        )
    return None


def open_product(row: Product, roots: Sequence[Path]) -> ImageProduct:
    """The catalogued product's label and camera for processing; PairGeometryError when
    its image or camera is missing or its files are unreadable or lead outside ``roots``
    (checked now: a file may have been replaced by a link since ingest)."""
    problem = processing_problem(row)
    if problem is not None:
        raise PairGeometryError(problem)
    assert row.camera is not None  # processing_problem refuses a product without one
    try:
        files = check_product_files(row.label_path, roots, row.camera.built_isd)
        return ImageProduct.open(files.label, files.isd)
    except (PathRefused, OhrcError, OSError) as exc:
        raise PairGeometryError(f"product {row.id}: {exc}") from exc


def propose(
    left_row: Product, right_row: Product, window: Window, roots: Sequence[Path]
) -> Proposal:
    """The right window for a left window inside the left image, as the crop stage
    proposes it with its defaults (height 0, 3 km tolerance)."""
    left, right = open_product(left_row, roots), open_product(right_row, roots)
    found = propose_right_window(left, right, window)
    matched = found.score is not None and found.score >= MIN_REFINE_SCORE
    moved = np.hypot(found.window.x - found.from_cameras.x, found.window.y - found.from_cameras.y)
    return Proposal(
        found.window.as_list(),
        found.from_cameras.as_list(),
        found.score,
        "cameras+coarse-match" if matched else "cameras",
        proposal_warning(found.score, float(moved)),
    )


def matched_shift(left: ImageProduct, right: ImageProduct) -> tuple[float, float]:
    """The shift (``pipeline.stages.crop.matched_shift``) of a window at the left image's
    centre (a third of each side, at most CENTRE_WINDOW_PX) at height 0, when the match is
    confident (CONFIDENT_MATCH_SCORE)."""
    samples, lines = left.label.samples, left.label.lines
    width = max(MIN_CENTRE_WINDOW_PX, min(CENTRE_WINDOW_PX, samples // 3))
    height = max(MIN_CENTRE_WINDOW_PX, min(CENTRE_WINDOW_PX, lines // 3))
    window = Window((samples - width) // 2, (lines - height) // 2, width, height)
    return crop_shift(left, right, window, min_score=CONFIDENT_MATCH_SCORE)


def overlap_outline(
    left: ImageProduct, right: ImageProduct, shift: tuple[float, float] = (0.0, 0.0)
) -> tuple[list[list[float]], list[list[float]]]:
    """The common footprint as closed rings [[x, y], ...] (sample, line) in the left and
    the right image; two empty lists when the cameras' footprints do not meet. ``shift``
    (dx, dy right-image pixels, ``matched_shift``) moves the cameras' projection into the
    right image onto the ground the right image really sees."""
    dx, dy = shift
    seen = seen_outline(right, left, 0.0, shift)
    if seen.is_empty or seen.area == 0:
        return [], []
    width, height = left.label.samples, left.label.lines
    ring = np.array(shapely.segmentize(seen, max(width, height) / EDGE_POINTS).exterior.coords)
    ground = left.camera.image_to_ground(ring[:, 1], ring[:, 0], 0.0)
    right_line, right_sample = right.camera.ground_to_image(ground)
    return ring.tolist(), np.column_stack([right_sample + dx, right_line + dy]).tolist()


def ring_window(ring: list[list[float]], image: ImageProduct) -> list[int] | None:
    """The window <x, y, width, height> (full-image pixels) covering a ring [[x, y], ...]
    of ``overlap_outline`` on ``image``; None for an empty ring."""
    if not ring:
        return None
    corners = np.asarray(ring)
    low, high = corners.min(axis=0), corners.max(axis=0)
    bounds = (float(low[0]), float(low[1]), float(high[0]), float(high[1]))
    return covering_window(bounds, image.label.samples, image.label.lines).as_list()
