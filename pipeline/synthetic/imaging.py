"""Image formation of synthetic images by bands of rows: optical blur, exposure, photon and
read noise, 8-bit quantisation.

The radiance of rows [lo, hi) comes from a ``RowSource`` called band after band, so only
one band (plus the blur's halo of rows) is in memory at a time, whatever the image size.
The blurred radiance waits in a scratch file between the passes that need the whole image:
the exposure (a percentile of every pixel), the photon noise of every pixel, then the read
noise of every pixel (drawn in that order from one generator). The bands equal, bit for
bit, the image formed from the whole array at once.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import BinaryIO

import numpy as np
from scipy.ndimage import gaussian_filter

RowSource = Callable[[int, int], np.ndarray]
"""Radiance (float64, relative units) of rows lo to hi (excluded) of an image."""
BAND_ROWS = 256
"""Rows per band: a 12 000-sample band is about 25 MB of float64 per array."""
BLUR_TRUNCATE = 4.0
"""The Gaussian kernel's reach in standard deviations (``gaussian_filter``'s default)."""


@dataclass(frozen=True)
class SensorSpec:
    """Image formation: Gaussian blur (px), full well (electrons at 255 DN), read noise
    (DN), and the exposure: this percentile of the scene maps to ``exposure_dn``."""

    blur_sigma_px: float = 0.5
    full_well_e: float = 20000.0
    read_noise_dn: float = 0.8
    exposure_percentile: float = 99.9
    exposure_dn: float = 230.0


def form_image(
    source: RowSource,
    rows: int,
    sensor: SensorSpec,
    rng: np.random.Generator | None,
    band_rows: int = BAND_ROWS,
) -> Iterator[np.ndarray]:
    """The uint8 bands (top to bottom) of the image whose radiance ``source`` gives: blurred,
    exposed, with photon and read noise (none without ``rng``), quantised."""
    with tempfile.TemporaryFile(prefix="ohrc-synth-") as scratch:
        count, top = 0, TopValues(sensor.exposure_percentile)
        shapes = []
        for band in _blurred_bands(source, rows, sensor.blur_sigma_px, band_rows):
            top.add(band, rows * band.shape[1])
            scratch.write(np.ascontiguousarray(band).data)
            count += band.size
            shapes.append(band.shape)
        level = top.percentile(count)
        scale = sensor.exposure_dn / level if level > 0 else 1.0
        electrons_per_dn = sensor.full_well_e / 255.0
        if rng is not None:  # every pixel's photon noise first, as one draw would give
            scratch.seek(0)
            for shape in shapes:
                dn = _read(scratch, shape) * scale
                photons = rng.poisson(np.clip(dn, 0, None) * electrons_per_dn) / electrons_per_dn
                scratch.seek(-photons.nbytes, 1)
                scratch.write(photons.data)
        scratch.seek(0)
        for shape in shapes:
            dn = _read(scratch, shape)
            if rng is None:
                dn = dn * scale
            else:
                dn = dn + rng.normal(0.0, sensor.read_noise_dn, dn.shape)
            yield np.clip(np.rint(dn), 0, 255).astype(np.uint8)


def form_array(
    scene: np.ndarray, sensor: SensorSpec, rng: np.random.Generator | None
) -> np.ndarray:
    """``form_image`` of a whole radiance array, as one uint8 array."""
    bands = form_image(lambda lo, hi: scene[lo:hi].astype(np.float64), scene.shape[0], sensor, rng)
    return np.concatenate(list(bands))


def _blurred_bands(
    source: RowSource, rows: int, sigma_px: float, band_rows: int
) -> Iterator[np.ndarray]:
    """Gaussian-blurred bands: each read with a halo of the kernel's radius in rows, so
    that its rows equal those of the whole image blurred (edges reflected)."""
    halo = int(BLUR_TRUNCATE * sigma_px + 0.5) if sigma_px > 0 else 0
    for lo in range(0, rows, band_rows):
        hi = min(lo + band_rows, rows)
        first, last = max(0, lo - halo), min(rows, hi + halo)
        values = source(first, last)
        if sigma_px > 0:
            values = gaussian_filter(values, sigma_px, truncate=BLUR_TRUNCATE)
        yield values[lo - first : hi - first]


def _read(stream: BinaryIO, shape: tuple[int, ...]) -> np.ndarray:
    return np.frombuffer(stream.read(8 * int(np.prod(shape))), dtype=np.float64).reshape(shape)


class TopValues:
    """The largest values of an image seen band by band: as many as its linear percentile
    (``np.percentile``'s default method) needs, which it then gives exactly."""

    def __init__(self, percentile: float) -> None:
        self.quantile = percentile / 100
        self.values = np.empty(0)

    def _index(self, count: int) -> float:
        return (count - 1) * self.quantile

    def add(self, band: np.ndarray, count: int) -> None:
        """Keep the values of ``band`` that can be among those needed for ``count`` values."""
        keep = min(count, count - int(np.floor(self._index(count))) + 1)
        merged = np.concatenate([self.values, band.ravel()])
        if merged.size > keep:
            merged = np.partition(merged, merged.size - keep)[merged.size - keep :]
        self.values = merged

    def percentile(self, count: int) -> float:
        """The percentile of all ``count`` values, with numpy's arithmetic to the last bit."""
        index = self._index(count)
        below = int(np.floor(index))
        ordered = np.sort(self.values)
        offset = count - ordered.size  # rank of ordered[0] among all values
        a = ordered[below - offset]
        b = ordered[min(below + 1, count - 1) - offset]
        gamma = index - below
        diff = b - a
        return float(b - diff * (1 - gamma) if gamma >= 0.5 else a + diff * gamma)
