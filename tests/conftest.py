"""Fixtures shared by every test package: the real OHRC fixtures and synthetic products."""

from __future__ import annotations

import hashlib
import itertools
from collections.abc import Callable, Sequence
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest
from lxml import etree

from pipeline.formats.pds4 import PDS4_NAMESPACES

REPO_ROOT = Path(__file__).resolve().parents[1]
FIXTURES = REPO_ROOT / "tests/fixtures/ohrc"
"""The repository's copy of the real OHRC fixtures (see its README.md)."""
PDS4_FIXTURE = FIXTURES / "ch2_ohr_ncp_20240316T2008014680_d_img_d18.xml"
ISD_FIXTURE = FIXTURES / "ch2_ohr_nrp_20251109T1108358871_d_img_d18_isd.json"
ISD_START = datetime(2025, 11, 9, 11, 8, 35, 887100, tzinfo=UTC)
"""First-line time of the image the real ISD describes (100 x 100 crop, raw product)."""
ISD_STOP = datetime(2025, 11, 9, 11, 8, 51, 468900, tzinfo=UTC)
"""Last-line time of that image (its ISIS label's StopTime: the whole 15.58 s strip)."""
KERNELS = FIXTURES / "kernels"
"""SPICE kernels covering that image (SPK, CK, SCLK, LSK, PCK excerpts)."""

LINE_TIME_S = 162.1e-6
"""Line time of the fixture label (its line_exposure_duration, 162.100 "ms" meaning us)."""
CORNER_NAMES = ("upper_left", "upper_right", "lower_right", "lower_left")

MakeProduct = Callable[..., Path]


def pds4_time(value: datetime) -> str:
    """A UTC time as PDS4 labels write it: 2024-03-16T20:08:01.4680Z."""
    return f"{value:%Y-%m-%dT%H:%M:%S}.{value.microsecond // 100:04d}Z"


def product_id_at(start: datetime, level: str) -> str:
    """The OHRC product name of an image starting at ``start`` (UTC)."""
    letter = "c" if level == "calibrated" else "r"
    return f"ch2_ohr_n{letter}p_{start:%Y%m%dT%H%M%S}{start.microsecond // 100:04d}_d_img_d18"


def _set(root: etree._Element, xpath: str, text: str) -> None:
    """Set the text of every element at ``xpath`` (at least one must exist)."""
    found = root.xpath(xpath, namespaces=PDS4_NAMESPACES)
    assert found, f"fixture label has no {xpath}"
    for element in found:
        element.text = text


def write_lattice(path: Path, camera, step: int = 10, north_m: float = 0.0) -> Path:
    """Write a download's longitude/latitude lattice (``pipeline.camera.geolocation``: header
    ``Longitude,Latitude,Pixel,Scan``, 0-based indices every ``step`` pixels plus the last)
    of what ``camera`` (a ``LinescanCamera``) sees on its sphere, moved ``north_m`` metres
    north."""
    from pipeline.geometry.geodesy import xyz_to_lonlat

    def indices(count: int) -> list[int]:
        return sorted({*range(0, count, step), count - 1})

    scan, pixel = np.meshgrid(indices(camera.lines), indices(camera.samples), indexing="ij")
    ground = camera.image_to_ground(scan.ravel() + 0.5, pixel.ravel() + 0.5)
    lon, lat, _ = xyz_to_lonlat(ground, camera.isd.radius_m)
    lat = lat + np.degrees(north_m / camera.isd.radius_m)
    rows = [
        f"{a:.10f},{b:.10f},{p},{q}" for a, b, p, q in zip(lon, lat, pixel.ravel(), scan.ravel())
    ]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(["Longitude,Latitude,Pixel,Scan", *rows]) + "\n")
    return path


@pytest.fixture(scope="session")
def fixtures_dir() -> Path:
    """The folder of real Chandrayaan-2 OHRC fixtures (read in place, never modified)."""
    return FIXTURES


@pytest.fixture
def make_product() -> MakeProduct:
    """Write a PDS4 product (label edited from the real fixture, plus a matching IMG).

    ``make(folder, lines, samples, with_image=True, *, start=None, stop=None,
    level="calibrated", sun_elevation=None, corners=None)`` returns the label path;
    ``stop`` defaults to ``lines`` line times after ``start``; ``corners`` are four (lat,
    lon) pairs in image order UL, UR, LR, LL. Each call without ``start`` gets a new start
    time, hence a new product id.
    """
    minutes = itertools.count()

    def make(
        folder: Path,
        lines: int,
        samples: int,
        with_image: bool = True,
        *,
        start: datetime | None = None,
        stop: datetime | None = None,
        level: str = "calibrated",
        sun_elevation: float | None = None,
        corners: Sequence[tuple[float, float]] | None = None,
    ) -> Path:
        start = start or datetime(2024, 3, 16, 20, 8, 1, tzinfo=UTC) + timedelta(
            minutes=next(minutes)
        )
        product_id = product_id_at(start, level)
        pixels = (
            np.random.default_rng(lines * samples)
            .integers(0, 256, lines * samples, dtype=np.uint8)
            .tobytes()
        )
        root = etree.parse(str(PDS4_FIXTURE)).getroot()
        _set(
            root,
            "//pds:logical_identifier",
            f"urn:isro:isda:ch2_cho.ohr:data_{level}:{product_id.lower()}",
        )
        _set(root, "//pds:start_date_time", pds4_time(start))
        _set(
            root,
            "//pds:stop_date_time",
            pds4_time(stop or start + timedelta(seconds=lines * LINE_TIME_S)),
        )
        _set(root, "//pds:processing_level", level.capitalize())
        _set(root, "//pds:Axis_Array[pds:axis_name='Line']/pds:elements", str(lines))
        _set(root, "//pds:Axis_Array[pds:axis_name='Sample']/pds:elements", str(samples))
        _set(root, "//pds:File/pds:file_name", f"{product_id}.img")
        _set(root, "//pds:File/pds:file_size", str(len(pixels)))
        _set(root, "//pds:File/pds:md5_checksum", hashlib.md5(pixels).hexdigest())
        if sun_elevation is not None:
            _set(root, "//isda:sun_elevation", f"{sun_elevation:.6f}")
        for name, (lat, lon) in zip(CORNER_NAMES, corners or ()):
            _set(root, f"//isda:{name}_latitude", f"{lat:.6f}")
            _set(root, f"//isda:{name}_longitude", f"{lon:.6f}")
        folder.mkdir(parents=True, exist_ok=True)
        label_path = folder / f"{product_id}.xml"
        label_path.write_bytes(etree.tostring(root, xml_declaration=True, encoding="UTF-8"))
        if with_image:
            (folder / f"{product_id}.img").write_bytes(pixels)
        return label_path

    return make
