"""Stage crop: check the crop windows, propose the right one if absent, write normalised chips.

Chips keep the full-image camera: chip pixel (col, row) is image pixel (x + col, y + row).
They are normalised as ASP does, mean - 2 sigma .. mean + 2 sigma mapping to 0 .. 1, but
not clipped: a crater floor darker than mean - 2 sigma or a slope brighter than mean + 2
sigma keeps its texture for the dense matcher, and a cast shadow stays below the shadow
threshold (``pipeline.matching.shadow_edges``; clipped, a chip whose mean - 2 sigma lies
above 5 % of its mean put every shadow at 0, above a threshold below 0, so no shadow was
ever seen). Conversions to 8 bits (SIFT, OpenCV's matchers) clip to 0 .. 1 themselves.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import rasterio
from shapely.geometry import Polygon, box

from pipeline.errors import OhrcError
from pipeline.formats.product import Product, Window, open_side
from pipeline.geometry.geodesy import enu_basis, xyz_to_lonlat
from pipeline.parameters import Parameter
from pipeline.stage import StageContext
from pipeline.stages.chips import ChipWriter
from pipeline.stages.tiles import map_ordered

log = logging.getLogger("ohrc.pipeline")

COARSE_SIZE_PX = 256
"""Side of the downsampled left chip matched in the right image to refine a proposal."""
MIN_REFINE_SCORE = 0.3
PARAMETERS = (
    Parameter(
        "ground_height_m",
        "number",
        None,
        "height at which the crop windows are projected to the ground",
        unit="m",
        minimum=-20000,
        maximum=20000,
        derived="the reference DTM's median height, else 0",
    ),
    Parameter(
        "geolocation_tolerance_m",
        "number",
        3000.0,
        "how far the supplied cameras may "
        "misplace the images: the right window's search and the overlap check reach "
        "this far",
        unit="m",
        minimum=0,
        maximum=100000,
    ),
)


@dataclass(frozen=True)
class Proposal:
    """A proposed right window, how it was found, and the matching score of the refinement."""

    window: Window
    from_cameras: Window
    score: float | None


def run(context: StageContext) -> dict:
    spec = context.spec
    left, right = open_side(spec, "left"), open_side(spec, "right")
    left_window = Window.of(spec["left_window"], "left_window")
    left_window.check_inside(left.label.lines, left.label.samples, "left_window")
    height = ground_height(spec)
    proposal = None
    if spec.get("right_window") is None:
        proposal = propose_right_window(
            left, right, left_window, height, spec["geolocation_tolerance_m"]
        )
        right_window = proposal.window
    else:
        right_window = Window.of(spec["right_window"], "right_window")
        right_window.check_inside(right.label.lines, right.label.samples, "right_window")
    check_ground_overlap(
        left, left_window, right, right_window, height, spec["geolocation_tolerance_m"]
    )
    context.report(0.5)
    sides = [("left", left_window), ("right", right_window)]
    written = map_ordered(context, write_side, sides, spec, context.out)  # both at once
    stats = {
        name: {"window": window.as_list(), "mean_dn": mean, "sigma_dn": sigma}
        for (name, window), (mean, sigma) in zip(sides, written)
    }
    figures = {
        "left_window": left_window.as_list(),
        "right_window": right_window.as_list(),
        "chips": stats,
    }
    if proposal is not None:
        figures["proposal"] = {
            "from_cameras": proposal.from_cameras.as_list(),
            "refine_score": proposal.score,
        }
    return figures


def ground_height(spec: dict) -> float:
    """Height (m) at which windows are projected: the spec's ``ground_height_m``, else the
    median of the reference DTM (read from its coarsest overview), else 0."""
    if spec.get("ground_height_m") is not None:
        return float(spec["ground_height_m"])
    if spec.get("reference_dtm"):
        with rasterio.open(spec["reference_dtm"]) as src:
            factor = max(1, max(src.width, src.height) // 512)
            heights = src.read(
                1,
                masked=True,
                out_shape=(max(1, src.height // factor), max(1, src.width // factor)),
            )
        if heights.count():
            return float(np.ma.median(heights))
    return 0.0


BAND_LINES = 1024
"""Image lines read at a time when a window is normalised into its chip."""


def write_side(side: tuple[str, Window], spec: dict, out: Path) -> tuple[float, float]:
    """Write the chip of one side (name, window) of the spec into ``out``/<name>.tif."""
    name, window = side
    return write_normalised(open_side(spec, name), window, out / f"{name}.tif")


def write_normalised(product: Product, window: Window, path: Path) -> tuple[float, float]:
    """Write the window's chip normalised (``normalise``) by bands of ``BAND_LINES``, so that
    a window of any size needs a band's memory; return its mean and sigma (DN)."""
    bands = [
        Window(window.x, y, window.width, min(BAND_LINES, window.y + window.height - y))
        for y in range(window.y, window.y + window.height, BAND_LINES)
    ]
    total, squares = 0.0, 0.0
    for band in bands:  # exact sums: 8-bit DN in float64 over at most ~1e9 pixels
        pixels = product.read(band).astype(np.float64)
        total, squares = total + pixels.sum(), squares + np.square(pixels).sum()
    count = window.width * window.height
    mean = total / count
    sigma = float(np.sqrt(max(squares / count - mean * mean, 0.0)))
    with ChipWriter(path, (window.height, window.width)) as writer:
        for band in bands:
            chip = normalise(product.read(band).astype(np.float32), mean, sigma)
            writer.write(band.y - window.y, chip)
    return float(mean), sigma


def normalise(
    chip: np.ndarray, mean: float | None = None, sigma: float | None = None
) -> np.ndarray:
    """Map mean +/- 2 sigma (DN; the chip's own when not given) to 0..1, linearly (values
    beyond are kept: see the module's docstring)."""
    mean = float(chip.mean()) if mean is None else mean
    sigma = float(chip.std()) if sigma is None else sigma
    if sigma == 0:
        raise OhrcError(
            f"the chip is uniform (all pixels {mean:.0f} DN): nothing to match; "
            "choose a window with texture"
        )
    low = mean - 2 * sigma
    return ((chip - low) / (4 * sigma)).astype(np.float32)


def project_window(
    source: Product, window: Window, target: Product, height_m: float, grid: int = 5
) -> tuple[np.ndarray, np.ndarray]:
    """Target-image (line, sample) of a grid of the source window's points on the sphere
    of radius R + height (supplied cameras)."""
    lines = np.linspace(window.y, window.y + window.height, grid)
    samples = np.linspace(window.x, window.x + window.width, grid)
    ll, ss = (a.ravel() for a in np.meshgrid(lines, samples, indexing="ij"))
    ground = source.camera.image_to_ground(ll, ss, height_m)
    return target.camera.ground_to_image(ground)


def propose_right_window(
    left: Product,
    right: Product,
    left_window: Window,
    height_m: float = 0.0,
    tolerance_m: float = 3000.0,
) -> Proposal:
    """The right window seeing the left one's ground: projected through the cameras, then
    moved by matching the left chip at coarse resolution over the right image within
    ``tolerance_m`` (the cameras' expected disagreement) of the projection."""
    lines, samples = project_window(left, left_window, right, height_m)
    first = _clip(
        Window(
            int(np.floor(samples.min())),
            int(np.floor(lines.min())),
            int(np.ceil(samples.max() - samples.min())),
            int(np.ceil(lines.max() - lines.min())),
        ),
        right,
    )
    gsd = right.label.pixel_resolution_m or 0.25
    shift, score = _coarse_offset(left, left_window, right, first, int(tolerance_m / gsd))
    if score is None or score < MIN_REFINE_SCORE:
        log.warning(
            "right window: coarse matching inconclusive (score %s); keeping the camera projection",
            score,
        )
        return Proposal(first, first, score)
    moved = _clip(Window(first.x + shift[0], first.y + shift[1], first.width, first.height), right)
    return Proposal(moved, first, score)


def _clip(window: Window, product: Product) -> Window:
    """The window moved (and if need be shrunk) to lie inside the product's image."""
    width = min(max(window.width, 1), product.label.samples)
    height = min(max(window.height, 1), product.label.lines)
    x = min(max(window.x, 0), product.label.samples - width)
    y = min(max(window.y, 0), product.label.lines - height)
    return Window(x, y, width, height)


def _coarse_offset(
    left: Product, left_window: Window, right: Product, proposal: Window, margin_px: int
) -> tuple[tuple[int, int], float | None]:
    """Offset (dx, dy) in full pixels from the proposal to where the left chip matches best
    in the right image within ``margin_px`` of it, at a resolution where the chip is about
    COARSE_SIZE_PX wide."""
    factor = max(1, int(round(max(proposal.width, proposal.height) / COARSE_SIZE_PX)))
    area = _clip(
        Window(
            proposal.x - margin_px,
            proposal.y - margin_px,
            proposal.width + 2 * margin_px,
            proposal.height + 2 * margin_px,
        ),
        right,
    )
    template = cv2.resize(
        _read_downsampled(left, left_window, factor),
        (max(1, proposal.width // factor), max(1, proposal.height // factor)),
        interpolation=cv2.INTER_AREA,
    )
    search = _read_downsampled(right, area, factor)
    if template.shape[0] >= search.shape[0] or template.shape[1] >= search.shape[1]:
        return (0, 0), None
    scores = cv2.matchTemplate(search, template, cv2.TM_CCOEFF_NORMED)
    _, best, _, (bx, by) = cv2.minMaxLoc(scores)
    return (area.x + bx * factor - proposal.x, area.y + by * factor - proposal.y), float(best)


def _read_downsampled(
    product: Product, window: Window, factor: int, band_lines: int = 4096
) -> np.ndarray:
    """The window area-averaged by ``factor``, read in bands so memory stays bounded."""
    band = max(factor, band_lines // factor * factor)
    columns = window.width // factor
    rows = []
    for y in range(window.y, window.y + window.height - factor + 1, band):
        height = min(band, window.y + window.height - y) // factor * factor
        pixels = product.read(Window(window.x, y, columns * factor, height)).astype(np.float32)
        rows.append(pixels.reshape(height // factor, factor, columns, factor).mean(axis=(1, 3)))
    return np.vstack(rows)


def check_ground_overlap(
    left: Product,
    left_window: Window,
    right: Product,
    right_window: Window,
    height_m: float,
    tolerance_m: float,
) -> None:
    """Raise OhrcError when the windows' ground footprints (supplied cameras, on the sphere
    at ``height_m``) stay apart by more than ``tolerance_m``, the cameras' expected
    geolocation error."""
    footprints = []
    for product, window in ((left, left_window), (right, right_window)):
        footprints.append(product.camera.image_to_ground(*window.corners(), height_m))
    centre = np.mean(np.vstack(footprints), axis=0)
    basis = enu_basis(centre)
    polygons = [Polygon((points - centre) @ basis[:2].T) for points in footprints]
    gap = polygons[0].distance(polygons[1])
    if gap > tolerance_m:
        lon, lat, _ = xyz_to_lonlat(centre)
        raise OhrcError(
            f"the windows do not overlap on the ground: {gap:.0f} m apart near "
            f"lon {float(lon):.3f}, lat {float(lat):.3f} (tolerance "
            f"{tolerance_m:.0f} m); draw the right window over the same terrain"
        )


EDGE_PX = 1e-3
"""Projection round-off (px) not counted as a further pixel at a window's edges."""
BORDER_POINTS = 64
"""Points per image side projected into the other image."""


def whole_overlap_window(
    left: Product, right: Product, height_m: float = 0.0, tolerance_m: float = 3000.0
) -> Window:
    """The left window covering the pair's whole common footprint ("whole overlap"), full
    image pixels: the bounding box of ``seen_part`` of the left image, with the shift the
    coarse match of that part's middle half finds (``matched_shift``)."""
    first = seen_part(right, left, height_m)
    middle = Window(
        first.x + first.width // 4,
        first.y + first.height // 4,
        max(1, first.width // 2),
        max(1, first.height // 2),
    )
    shift = matched_shift(left, right, middle, height_m, tolerance_m, MIN_REFINE_SCORE)
    return seen_part(right, left, height_m, shift)


def matched_shift(
    left: Product,
    right: Product,
    window: Window,
    height_m: float = 0.0,
    tolerance_m: float = 3000.0,
    min_score: float = MIN_REFINE_SCORE,
) -> tuple[float, float]:
    """Where the right image really sees a left window, relative to the cameras' projection
    on the sphere of radius R + ``height_m``: (dx, dy) right-image pixels, from the coarse
    match of the window (``propose_right_window``) measured from the unclipped projection;
    (0, 0) when the match scores below ``min_score``. The cameras' relative error and the
    terrain's height above that sphere shift the projection; this measures both."""
    found = propose_right_window(left, right, window, height_m, tolerance_m)
    if found.score is None or found.score < min_score:
        return 0.0, 0.0
    projected_line, projected_sample = project_window(left, window, right, height_m)
    return (
        float(found.window.x - np.floor(projected_sample.min())),
        float(found.window.y - np.floor(projected_line.min())),
    )


def image_border(
    lines: int, samples: int, points: int = BORDER_POINTS
) -> tuple[np.ndarray, np.ndarray]:
    """CSM (line, sample) of ``points`` points per edge along an image's outer border,
    clockwise on screen from the upper-left corner."""
    steps = np.arange(points) / points
    line = np.concatenate(
        [np.zeros(points), steps * lines, np.full(points, lines), (1 - steps) * lines]
    )
    sample = np.concatenate(
        [steps * samples, np.full(points, samples), (1 - steps) * samples, np.zeros(points)]
    )
    return line, sample


def seen_outline(
    source: Product, target: Product, height_m: float, shift: tuple[float, float] = (0, 0)
) -> Polygon:
    """The part of ``target``'s image (sample, line polygon) inside ``source``'s border
    projected into it through the cameras on the sphere of radius R + ``height_m``; empty
    when they do not meet. ``shift`` (dx, dy source px, ``matched_shift``) is where the
    cameras misplace the source image: its pixel (x, y) sees what they project at
    (x - dx, y - dy). A bent border can clip into pieces: the largest is kept."""
    line, sample = image_border(source.label.lines, source.label.samples)
    ground = source.camera.image_to_ground(line - shift[1], sample - shift[0], height_m)
    seen_line, seen_sample = target.camera.ground_to_image(ground)
    outline = Polygon(np.column_stack([seen_sample, seen_line])).buffer(0)
    seen = outline.intersection(box(0, 0, target.label.samples, target.label.lines))
    if seen.geom_type != "Polygon":
        seen = max(getattr(seen, "geoms", [seen]), key=lambda part: part.area)
    return seen


def seen_part(
    source: Product, target: Product, height_m: float, shift: tuple[float, float] = (0, 0)
) -> Window:
    """The window (bounding box) of ``seen_outline``; OhrcError when the images do not meet."""
    part = seen_outline(source, target, height_m, shift)
    if part.is_empty or part.area < 1:
        raise OhrcError(
            f"{source.label.product_id} and {target.label.product_id} have no common "
            "footprint through their cameras: choose a pair that overlaps"
        )
    return covering_window(part.bounds, target.label.samples, target.label.lines)


def covering_window(bounds: tuple[float, float, float, float], samples: int, lines: int) -> Window:
    """The whole pixels covering ``bounds`` (x0, y0, x1, y1: sample, line, pixel edges at
    whole numbers) inside an image of ``samples`` x ``lines``."""
    x0, y0, x1, y1 = bounds
    left, top = (max(0, int(np.floor(v + EDGE_PX))) for v in (x0, y0))
    right, bottom = (int(np.ceil(v - EDGE_PX)) for v in (x1, y1))
    right, bottom = min(samples, right), min(lines, bottom)
    return Window(left, top, right - left, bottom - top)
