"""Benchmark: camera model throughput on the real ISD (full-size OHRC geometry).

Run with `make bench`; prints points per second for each direction.
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np

from pipeline.camera import LinescanCamera, load_isd
from tests.conftest import ISD_FIXTURE

ISD = ISD_FIXTURE


def _rate(function, count: int) -> float:
    start = time.perf_counter()
    function()
    return count / (time.perf_counter() - start)


def test_camera_throughput():
    camera = LinescanCamera(dataclasses.replace(load_isd(ISD), image_lines=101051,
                                                image_samples=12000))
    rng = np.random.default_rng(0)
    n = 200_000
    lines, samples = rng.uniform(0, 101051, n), rng.uniform(0, 12000, n)
    forward = _rate(lambda: camera.image_to_ground(lines, samples), n)
    ground = camera.image_to_ground(lines, samples)
    backward = _rate(lambda: camera.ground_to_image(ground), n)
    print(f"\nimage_to_ground (sphere): {forward / 1e6:.2f} Mpoints/s")
    print(f"ground_to_image:          {backward / 1e6:.2f} Mpoints/s")
    assert forward > 0 and backward > 0
