"""MGM on a rendered pair (before the sub-pixel step), its handling of no data, and its
memory: bounded by its tiles, not by the image's cost volume."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from pipeline.matching.mgm import TILE_ROWS, mgm, tile_bytes
from tests.pipeline.stereo_support import nmad, rendered_pair


def test_mgm_recovers_the_known_disparity_and_skips_no_data():
    left, right, truth = rendered_pair(128, 200, 24, seed=2)
    left[60:70, 80:90] = np.nan
    disparity = mgm(left, right, 24)
    valid = np.isfinite(disparity)
    assert valid.mean() > 0.85
    assert np.isnan(disparity[60:70, 80:90]).all()
    error = disparity - truth
    assert np.mean(np.abs(error[valid]) > 1) < 0.005
    assert nmad(error) < 0.3  # the parabola on the summed costs: pixel-locked


MEMORY_PROBE = """
import json, sys
import numpy as np
from pipeline.matching.mgm import mgm

def status(field):
    with open("/proc/self/status") as stream:
        line = next(line for line in stream if line.startswith(field + ":"))
    return int(line.split()[1]) * 1024

h, w, levels = (int(v) for v in sys.argv[1:])
rng = np.random.default_rng(0)
mgm(rng.random((64, 64), np.float32), rng.random((64, 64 + levels), np.float32), levels)
left = rng.random((h, w), np.float32)
right = rng.random((h, w + levels), np.float32)
with open("/proc/self/clear_refs", "w") as stream:
    stream.write("5")  # the peak resident size starts again from the current one
before = status("VmRSS")
mgm(left, right, levels)
print(json.dumps({"growth": status("VmHWM") - before}))
"""


def test_mgm_memory_is_bounded_by_its_tiles():
    """A pair of 16 tiles: the whole image's cost, path and sum volumes would take 8 times
    what two tiles at a time (two threads) and the per-pixel arrays take. The peak resident
    size is reset before the call (the compiler's own peak comes before it)."""
    h, w, levels = 16 * TILE_ROWS, 512, 64
    whole = h * w * (levels + 4 * (levels + 2) + 4 * levels)
    out = subprocess.run(
        [sys.executable, "-c", MEMORY_PROBE, str(h), str(w), str(levels)],
        capture_output=True,
        text=True,
        check=True,
        env={"NUMBA_NUM_THREADS": "2", "PYTHONPATH": ".", "PATH": "/usr/bin"},
    )
    growth = json.loads(out.stdout.strip().splitlines()[-1])["growth"]
    per_pixel = h * w * (4 + 1 + 4 + 1 + 4)  # census codes, flags, disparity
    assert growth < 2 * tile_bytes(w, levels) + per_pixel + 40e6
    assert growth < whole / 4
