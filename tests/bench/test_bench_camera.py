"""Benchmark: camera model throughput on the real ISD (full-size OHRC geometry), and the
cost of building cameras from SPICE kernels without ISIS (per product, index kept).

Run with `make bench`; prints points per second for each direction and seconds per camera.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from pipeline.camera import LinescanCamera, load_isd
from pipeline.camera.isd_build import isd_from_kernels
from pipeline.camera.spice_kernels import KernelSet, index_file
from pipeline.formats.pds4 import read_label
from tests.conftest import FIXTURES, ISD_FIXTURE, KERNELS

ISD = ISD_FIXTURE


def _rate(function, count: int) -> float:
    start = time.perf_counter()
    function()
    return count / (time.perf_counter() - start)


def test_camera_throughput():
    camera = LinescanCamera(
        dataclasses.replace(load_isd(ISD), image_lines=101051, image_samples=12000)
    )
    rng = np.random.default_rng(0)
    n = 200_000
    lines, samples = rng.uniform(0, 101051, n), rng.uniform(0, 12000, n)
    forward = _rate(lambda: camera.image_to_ground(lines, samples), n)
    ground = camera.image_to_ground(lines, samples)
    backward = _rate(lambda: camera.ground_to_image(ground), n)
    print(f"\nimage_to_ground (sphere): {forward / 1e6:.2f} Mpoints/s")
    print(f"ground_to_image:          {backward / 1e6:.2f} Mpoints/s")
    assert forward > 0 and backward > 0


def test_cameras_from_kernels(tmp_path):
    """Coverage indexed once, then kept: each product loads the text kernels and the few
    binary kernels its time needs."""
    index = index_file(tmp_path, KERNELS)
    started = time.perf_counter()
    KernelSet.open(KERNELS, index)
    first = time.perf_counter() - started
    started = time.perf_counter()
    kernels = KernelSet.open(KERNELS, index)
    kept = time.perf_counter() - started
    label = read_label(FIXTURES / "ch2_ohr_nrp_20251109T1108358871_d_img_d18_isis.lbl")
    count = 20
    started = time.perf_counter()
    for _ in range(count):
        isd_from_kernels(label, kernels)
    each = (time.perf_counter() - started) / count
    print(f"\nkernel coverage index: {first * 1000:.0f} ms to build, {kept * 1000:.1f} ms kept")
    print(f"camera from kernels:   {each * 1000:.0f} ms per product")
    assert each > 0
