"""Benchmark: synthetic archive build time and rendering throughput (`make bench`).

Targets: the tiny preset in at most 5 s, the demo preset in at most 90 s on 2 cores.
"""

from __future__ import annotations

import time
from pathlib import Path

from pipeline.synthetic.archive import build_archive
from pipeline.synthetic.presets import preset


def _build(name: str, out: Path) -> dict:
    started = time.perf_counter()
    manifest = build_archive(preset(name), out)
    seconds = time.perf_counter() - started
    build = manifest["build"]
    print(
        f"\n{name}: {len(manifest['images'])} images, {build['pixels'] / 1e6:.2f} Mpx in "
        f"{seconds:.1f} s ({build['megapixels_per_second']:.2f} Mpx/s overall, "
        f"{build['render_megapixels_per_second']:.2f} Mpx/s rendering with photometry, "
        f"noise and file writing)"
    )
    return {"seconds": seconds, **build}


def test_tiny_and_demo_build_times(tmp_path: Path):
    _build("tiny", tmp_path / "warm-up")  # compiles the numba kernels once
    tiny = _build("tiny", tmp_path / "tiny")
    demo = _build("demo", tmp_path / "demo")
    assert tiny["seconds"] <= 5.0
    assert demo["seconds"] <= 90.0
