"""Image tiles of a browse pyramid (``server.catalog.browse``): tile geometry, reading, contrast
stretch and PNG encoding.

Zoom z of Z = ``max_zoom`` shows r = 2**(Z - z) image pixels per tile pixel. Tile (x, y) of
zoom z covers image columns [x * 256 * r, (x + 1) * 256 * r) and rows [y * 256 * r,
(y + 1) * 256 * r), y counted down from the first image row; in CSM image coordinates the
tile pixel (i, j) spans samples [x0 + i r, x0 + (i + 1) r) and lines [y0 + j r, ...), so the
centre of image pixel (column c, row l) is (sample, line) = (c + 0.5, l + 0.5). Tile pixels
hold the AVERAGE overview of the pyramid level of factor r.

A tile is a 256 x 256 PNG: 8-bit greyscale inside the image; a tile that reaches past the
image's right or bottom edge is RGBA (grey in R = G = B, alpha 0 past the edge; OpenCV's
PNG encoder has no grey + alpha mode), so that every tile has the same size.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from rasterio.windows import Window as RasterWindow

from server.catalog.browse import TILE_SIZE, Pyramid, padded_size
from server.core.datasets import open_raster

PNG_COMPRESSION = 1
PNG_OPTIONS = [
    cv2.IMWRITE_PNG_COMPRESSION,
    PNG_COMPRESSION,
    cv2.IMWRITE_PNG_STRATEGY,
    cv2.IMWRITE_PNG_STRATEGY_RLE,
    cv2.IMWRITE_PNG_FILTER,
    cv2.IMWRITE_PNG_FILTER_UP,
]
"""zlib level 1 with run-length coding only, every row filtered against the row above
(PNG's "up" filter): on lunar image tiles (noise-like texture, runs in shadows) the same
size as libpng's adaptive choice among the five filters at a third of the time (1.4
against 3.9 ms, 49 KB both, for a 256 x 256 tile of the tiny archive; 64 KB unfiltered and
uncompressed)."""


class TileRangeError(LookupError):
    """The zoom or tile index lies outside the pyramid."""


@dataclass(frozen=True)
class TileArea:
    """Where a tile reads: the image-pixel window (clipped to the padded pyramid), its
    factor, and how many of the tile's columns and rows show image pixels."""

    window: RasterWindow
    factor: int
    columns: int
    rows: int


def resolutions(max_zoom: int) -> list[int]:
    """Image pixels per tile pixel at zoom 0 .. max_zoom: 2**Z, ..., 2, 1."""
    return [2 ** (max_zoom - z) for z in range(max_zoom + 1)]


def tile_area(pyramid: Pyramid, z: int, x: int, y: int) -> TileArea:
    """The area tile (x, y) of zoom z reads; TileRangeError naming the valid range when
    the tile lies outside the image."""
    if not 0 <= z <= pyramid.max_zoom:
        raise TileRangeError(f"zoom {z} is outside 0..{pyramid.max_zoom}")
    factor = 2 ** (pyramid.max_zoom - z)
    span = TILE_SIZE * factor
    across, down = -(-pyramid.width // span), -(-pyramid.height // span)
    if not (0 <= x < across and 0 <= y < down):
        raise TileRangeError(
            f"tile ({x}, {y}) is outside zoom {z}, which has tiles x 0.."
            f"{across - 1} and y 0..{down - 1}"
        )
    padded_width, padded_height = padded_size(pyramid.width, pyramid.height)
    left, top = x * span, y * span
    window = RasterWindow(left, top, min(span, padded_width - left), min(span, padded_height - top))
    columns = min(TILE_SIZE, -(-(pyramid.width - left) // factor))
    rows = min(TILE_SIZE, -(-(pyramid.height - top) // factor))
    return TileArea(window, factor, columns, rows)


def read_tile(pyramid: Pyramid, area: TileArea) -> np.ndarray:
    """The tile's image DN (rows, columns) uint8 from the pyramid level of its factor
    (GDAL picks the overview that matches the requested out_shape exactly), through the
    pyramid this thread keeps open (``server.core.datasets``)."""
    shape = (int(area.window.height) // area.factor, int(area.window.width) // area.factor)
    src = open_raster(pyramid.path, (pyramid.path.parent,), "browse pyramid")
    data = src.read(1, window=area.window, out_shape=shape)
    return data[: area.rows, : area.columns]


def stretch_table(low: float, high: float) -> np.ndarray:
    """Lookup table (256,) uint8 of the linear stretch: DN low -> 0, high -> 255, rounded
    half up, clipped outside."""
    dn = np.arange(256, dtype=np.float64)
    return np.clip(np.floor((dn - low) * 255.0 / (high - low) + 0.5), 0, 255).astype(np.uint8)


def tile_png(dn: np.ndarray, low: float, high: float) -> bytes:
    """The PNG tile of DN (rows, columns), stretched low..high: greyscale when it fills
    the tile, RGBA padded with transparent pixels otherwise."""
    grey = stretch_table(low, high)[dn]
    if grey.shape != (TILE_SIZE, TILE_SIZE):
        rgba = np.zeros((TILE_SIZE, TILE_SIZE, 4), np.uint8)
        rgba[: grey.shape[0], : grey.shape[1], :3] = grey[..., None]
        rgba[: grey.shape[0], : grey.shape[1], 3] = 255
        grey = rgba
    return encode_png(grey)


def encode_png(pixels: np.ndarray) -> bytes:
    """PNG bytes of uint8 pixels: (rows, cols) grey, or (rows, cols, 3 or 4) in OpenCV's
    BGR(A) order."""
    ok, encoded = cv2.imencode(".png", pixels, PNG_OPTIONS)
    if not ok:
        raise RuntimeError(f"OpenCV could not encode a PNG of shape {pixels.shape}")
    return encoded.tobytes()
